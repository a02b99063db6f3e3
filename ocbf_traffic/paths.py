"""Where the project's data lives: the networks and scenario files next to the package."""

from __future__ import annotations

import os
from pathlib import Path

#: Root holding ``networks/`` and ``scenarios/``; the package is installed editable from it.
#: ``OCBF_TRAFFIC_HOME`` overrides it (e.g. for a copy of the data elsewhere).
ROOT = Path(os.environ.get("OCBF_TRAFFIC_HOME", Path(__file__).resolve().parents[1]))
NETWORKS_DIR = ROOT / "networks"
SCENARIOS_DIR = ROOT / "scenarios"
