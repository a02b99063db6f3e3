"""``ocbf-traffic suite``: a RESCO map's files and signalised junctions, bad input."""

from __future__ import annotations

from ocbf_traffic.sim.geometry import signalised_junctions
from ocbf_traffic.study.suite import map_files
from tests.conftest import RESCO, needs_maps


@needs_maps
def test_map_files_and_signalised_junctions():
    m = map_files(RESCO / "cologne3")
    assert (m.begin_s, m.end_s) == (25200.0, 28800.0)
    assert m.net.name == "cologne3.net.xml" and m.routes.name == "cologne3.rou.xml"
    assert signalised_junctions(m.net) == [
        "360082", "360086", "cluster_2415878664_254486231_359566_359576"]


def test_suite_bad_input(tmp_path, run_cli):
    r = run_cli("suite", str(tmp_path), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "expected one .sumocfg" in r.stderr
    assert "Traceback" not in r.stderr
