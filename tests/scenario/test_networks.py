"""The committed SUMO networks: reproducible builds (the city's too), error reporting, key
structure, scenario files that resolve relative to their folder."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ocbf_traffic.errors import UserError
from ocbf_traffic.paths import NETWORKS_DIR
from ocbf_traffic.scenario import networks
from ocbf_traffic.scenario.junctions import Junction


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("nets")
    built = networks.build_all(None, out_root=out)
    return {p.parent.name: p for p in built}


def _net(name: str) -> ET.Element:
    return ET.parse(NETWORKS_DIR / name / f"{name}.net.xml").getroot()


@pytest.mark.parametrize("name", networks.NETWORK_NAMES)
def test_committed_net_matches_fresh_build(fresh: dict[str, Path], name: str) -> None:
    committed = (NETWORKS_DIR / name / f"{name}.net.xml").read_text()
    rebuilt = fresh[name].read_text()
    # only netconvert's header comment (date, version, options incl. temp file) may differ
    assert "generated on" in committed.split("<net ", 1)[0]
    assert networks.strip_header(committed) == networks.strip_header(rebuilt)
    assert "<!--" not in networks.strip_header(committed)


def test_build_leaves_no_temp_files(fresh: dict[str, Path]) -> None:
    for path in fresh.values():
        assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_unknown_network_name_lists_allowed() -> None:
    with pytest.raises(UserError, match=r"unknown network 'nope'.*merging, roundabout"):
        networks.build_all(["merging", "nope"])


def test_broken_source_reports_netconvert_error(tmp_path: Path) -> None:
    src = tmp_path / "merging"
    shutil.copytree(NETWORKS_DIR / "merging", src)
    (src / "merging.net.xml").write_text("previous net\n")
    edg = src / "merging.edg.xml"
    edg.write_text(edg.read_text().replace('from="ramp_start"', 'from="no_such_node"'))
    with pytest.raises(networks.NetworkBuildError) as info:
        networks.build("merging", source_dir=src)
    lines = str(info.value).splitlines()
    assert "'merging'" in lines[0]
    assert any("no_such_node" in ln and ln.startswith("Error") for ln in lines[1:])
    # the failed build kept the previous net and left no temporary file behind
    assert (src / "merging.net.xml").read_text() == "previous net\n"
    assert not list(src.glob("*.part"))


def test_dropped_connection_warning_is_an_error(tmp_path: Path) -> None:
    src = tmp_path / "merging"
    shutil.copytree(NETWORKS_DIR / "merging", src)
    con = src / "merging.con.xml"
    con.write_text(con.read_text().replace('toLane="0"', 'toLane="1"'))  # out has one lane
    with pytest.raises(networks.NetworkBuildError, match="(?s)'merging'.*out_1"):
        networks.build("merging", source_dir=src)


def test_intersection_is_priority_with_exactly_12_movements() -> None:
    root = _net("intersection")
    centre = root.find("junction[@id='C']")
    assert centre is not None and centre.get("type") == "priority"
    assert not root.findall("junction[@type='unregulated']")
    in_edges = {f"{a}in" for a in "NESW"}
    conns = [c for c in root.findall("connection") if c.get("from") in in_edges]
    assert len(conns) == 12
    # lane 0 right, 1 through, 2 left, each into the same lane index of the outgoing edge
    dirs = {"0": "r", "1": "s", "2": "l"}
    for c in conns:
        assert c.get("dir") == dirs[c.get("fromLane")]
        assert c.get("toLane") == c.get("fromLane")


def test_roundabout_ring_has_one_lane_and_is_a_roundabout() -> None:
    root = _net("roundabout")
    rb = root.find("roundabout")
    assert rb is not None
    ring_edges = rb.get("edges").split()
    assert len(ring_edges) == 8
    for eid in ring_edges:
        edge = root.find(f"edge[@id='{eid}']")
        assert len(edge.findall("lane")) == 1
    assert {j.get("type") for j in root.findall("junction") if j.get("id") in
            rb.get("nodes").split()} == {"priority"}
    # ring traffic has priority: entries are minor links, ring links major
    for c in root.findall("connection"):
        if c.get("from", "").endswith("in") and c.get("via"):
            assert c.get("state") == "m"
        if c.get("from") in ring_edges:
            assert c.get("state") == "M"


def test_city_scenario_files_resolve_and_its_net_is_a_fresh_netgenerate_build(
        junctions: dict[str, Junction], tmp_path: Path, monkeypatch) -> None:
    from ocbf_traffic.paths import NETWORKS_DIR, SCENARIOS_DIR
    from ocbf_traffic.scenario.config import load_scenario
    from ocbf_traffic.scenario.networks import strip_header

    sc = load_scenario("city")  # relative to the scenario file's folder
    assert Path(sc.network) == (NETWORKS_DIR / "city" / "city.net.xml").resolve()
    assert Path(sc.demand.routes) == (SCENARIOS_DIR / "routes" / "city.rou.xml").resolve()
    fresh = junctions["city"].net_file.read_text()
    assert strip_header(fresh) == strip_header(Path(sc.network).read_text())
    monkeypatch.chdir(tmp_path)  # a --set value: relative to the current folder
    (tmp_path / "n.net.xml").write_text(fresh)
    assert load_scenario("city", ["network=n.net.xml"]).network == str(tmp_path / "n.net.xml")
