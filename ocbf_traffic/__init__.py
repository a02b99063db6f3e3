"""ocbf-traffic: OCBF coordination of connected automated vehicles co-simulated with SUMO.

The Python API (the command line is built on the same functions)::

    import ocbf_traffic as ot

    sc = ot.load_scenario("merging", {"demand.scale": 1.5}, duration=120, seed=2)
    summary = ot.run(sc, "results/merging-x")          # a dict of the run's figures
    res = ot.read_run("results/merging-x")             # steps, vehicles, summary, meta
    comp = ot.compare("merging", [1, 2, 3], "results/cmp", duration=120)   # both arms
    df = ot.sweep("scenarios/sweeps/demand-merging.toml", "results/sweep", workers=2)
    ot.diff_runs("results/a", "results/b")              # empty: the same results
    ot.ssm_agreement(["results/cmp/runs/sumo-s1"])      # SSM conflicts vs the margins

Names are imported on first use, so ``import ocbf_traffic`` stays cheap.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ocbf_traffic._version import __version__
from ocbf_traffic.kernel_cache import drop_stale

# Before any kernel is loaded from numba's cache: drop the cache if the sources changed
# (kernel_cache's rule; numba itself sees an edit of a kernel's own file only).
drop_stale(Path(__file__).parent)

if TYPE_CHECKING:
    from ocbf_traffic.cosim.runner import run
    from ocbf_traffic.errors import SumoError, UserError
    from ocbf_traffic.scenario.config import Scenario, load_scenario
    from ocbf_traffic.study.compare import run_compare as compare
    from ocbf_traffic.study.results import RunResult, diff_runs, read_run
    from ocbf_traffic.study.safety import agreement as ssm_agreement
    from ocbf_traffic.study.sweep import run_sweep as sweep

#: name -> (module, attribute) of the public API
_API = {
    "Scenario": ("ocbf_traffic.scenario.config", "Scenario"),
    "load_scenario": ("ocbf_traffic.scenario.config", "load_scenario"),
    "run": ("ocbf_traffic.cosim.runner", "run"),
    "compare": ("ocbf_traffic.study.compare", "run_compare"),
    "sweep": ("ocbf_traffic.study.sweep", "run_sweep"),
    "read_run": ("ocbf_traffic.study.results", "read_run"),
    "diff_runs": ("ocbf_traffic.study.results", "diff_runs"),
    "RunResult": ("ocbf_traffic.study.results", "RunResult"),
    "ssm_agreement": ("ocbf_traffic.study.safety", "agreement"),
    "UserError": ("ocbf_traffic.errors", "UserError"),
    "SumoError": ("ocbf_traffic.errors", "SumoError"),
}

__all__ = [
    "RunResult",
    "Scenario",
    "SumoError",
    "UserError",
    "__version__",
    "compare",
    "diff_runs",
    "load_scenario",
    "read_run",
    "run",
    "ssm_agreement",
    "sweep",
]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'ocbf_traffic' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
