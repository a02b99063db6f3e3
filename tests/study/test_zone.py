"""``ocbf-traffic inspect``: the control zone printed, drawn (cz.png) and as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ocbf_traffic.scenario.junctions import Junction
from ocbf_traffic.sim.geometry import load_geometry
from tests.conftest import cli


@pytest.mark.slow
def test_inspect_prints_and_draws_the_cz(junctions: dict[str, Junction], tmp_path: Path) -> None:
    j = junctions["pair"]
    r = cli("inspect", str(j.net_file), "--junctions", "B1,C1", "--cz-length", "200",
            "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    g = load_geometry(j.net_file, ["B1", "C1"], 200.0, 50.0)
    assert f"paths ({len(g.paths)})" in r.stdout and "shortened: junction" in r.stdout
    d = json.loads((tmp_path / "cz.json").read_text())
    assert [p["name"] for p in d["paths"]] == list(g.paths)
    kinds = {k: sum(1 for c in g.conflict_partners if c.startswith(k + ":"))
             for k in ("merge", "cross")}
    assert d["points"]["merge"] == kinds["merge"] and d["points"]["cross"] == kinds["cross"]
    png = (tmp_path / "cz.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    r = cli("inspect", str(j.net_file), "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "--junctions" in r.stderr and "B1" in r.stderr
    r = cli("inspect", "intersection", "--out", str(tmp_path / "builtin"))
    assert r.returncode == 0 and "CZ junctions: C" in r.stdout
