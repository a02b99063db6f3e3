"""The bench's longer-approach network variants: built like the committed nets, same ids and
junction, longer approaches only, and a CZ that holds more vehicles than the committed one."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd
import pytest
import sumolib

from ocbf_traffic.errors import UserError
from ocbf_traffic.paths import NETWORKS_DIR
from ocbf_traffic.scenario import networks
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.study import bench


@pytest.fixture(scope="module")
def variants(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("variants")
    return bench.build_variants(list(bench.SCENARIOS), root, log=lambda *_: None)


def load_scenario_geometry(name: str):
    from ocbf_traffic.cosim.runner import geometry_of

    return geometry_of(load_scenario(name))


def _lanes(path: Path) -> dict[str, float]:
    net = sumolib.net.readNet(str(path), withInternal=True)
    return {ln.getID(): ln.getLength() for e in net.getEdges(withInternal=True)
            for ln in e.getLanes()}


def _ids(path: Path) -> tuple[set[str], set[str]]:
    net = sumolib.net.readNet(str(path), withInternal=True)
    return ({e.getID() for e in net.getEdges(withInternal=True)},
            {n.getID() for n in net.getNodes()})


def test_default_plain_xml_is_byte_identical(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("mpx", NETWORKS_DIR / "make_plain_xml.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name in networks.NETWORK_NAMES:
        mod.write(name, tmp_path / name)  # default approach: the committed sources
        for kind in ("nod", "edg", "con"):
            got = (tmp_path / name / f"{name}.{kind}.xml").read_bytes()
            assert got == (NETWORKS_DIR / name / f"{name}.{kind}.xml").read_bytes(), (name, kind)


@pytest.mark.parametrize("name", bench.SCENARIOS)
def test_variant_has_same_ids_and_only_longer_approaches(variants: dict[str, Path],
                                                         name: str) -> None:
    committed = NETWORKS_DIR / name / f"{name}.net.xml"
    path = variants[name]
    assert path.parent.name == name and path.exists()
    assert sorted(p.name for p in path.parent.iterdir()) == sorted(
        f"{name}.{k}.xml" for k in ("nod", "edg", "con", "net"))  # no temporary files
    assert _ids(path) == _ids(committed)
    old, new = _lanes(committed), _lanes(path)
    assert set(old) == set(new)
    entry_edges = {p.entry_edge for p in load_scenario_geometry(name).paths.values()}
    approach = bench.VARIANTS[name].approach_m
    for lane, length in new.items():
        if lane.rsplit("_", 1)[0] in entry_edges:
            assert length == pytest.approx(approach, abs=0.02), lane
            assert length > old[lane] + 1000.0, lane
        else:  # junction, internal lanes, ring and exits unchanged
            assert length == pytest.approx(old[lane], abs=1e-9), lane


@pytest.mark.parametrize("name", bench.SCENARIOS)
def test_variant_keeps_the_scenario_upstream_margin(name: str) -> None:
    v = bench.VARIANTS[name]
    default = load_scenario(name)
    margin = networks.default_approach_m(name) - default.cz.length_m
    assert v.approach_m - v.cz_length_m == pytest.approx(margin, abs=1e-9)
    sc = load_scenario(name, [f"cz.length_m={v.cz_length_m!r}"])  # within the allowed range
    assert sc.cz.length_m == v.cz_length_m > 5 * default.cz.length_m


def test_merging_variant_keeps_merge_geometry(variants: dict[str, Path]) -> None:
    """Committed: stop line at L = 384.64 m, merge point 400 m from the CZ entry, 65.36 m of
    lane upstream of the entry. Variant: the same offsets around a 2000 m CZ."""
    from ocbf_traffic.sim.geometry import load_geometry

    v = bench.VARIANTS["merging"]
    ref = load_geometry(NETWORKS_DIR / "merging" / "merging.net.xml", ["M"], 384.64, 50.0)
    var = load_geometry(variants["merging"], ["M"], v.cz_length_m, 50.0)
    (ref_cp,), (var_cp,) = ref.conflict_partners.values(), var.conflict_partners.values()
    for (p0, x0), (p1, x1) in zip(ref_cp, var_cp, strict=True):
        assert p0 == p1 and x1 - v.cz_length_m == pytest.approx(x0 - 384.64, abs=1e-6)
    for name, p in var.paths.items():
        assert p.entry_pos_m == pytest.approx(ref.paths[name].entry_pos_m, abs=0.02)
        assert p.entry_pos_m > 50.0  # room upstream of the CZ entry


def test_variant_rejects_bad_approach(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="approach length"):
        networks.build_variant("merging", 10.0, tmp_path)
    with pytest.raises(UserError, match="unknown network"):
        networks.build_variant("nope", 1000.0, tmp_path)


def test_levels_use_the_variant_only_where_the_committed_net_is_full() -> None:
    lv = {(x.scenario, x.target): x for x in bench.levels(list(bench.SCENARIOS),
                                                           list(bench.TARGETS))}
    assert all(lv[(s, 0)].scale == 1.0 and not lv[(s, 0)].variant for s in bench.SCENARIOS)
    for (scen, target), x in lv.items():
        if target == 0:  # the default demand
            continue
        committed = bench.SCALES[scen].get(target)
        assert x.variant == (committed is None)
        assert x.scale == (committed if committed is not None
                           else bench.LONG_SCALES[scen].get(target))
    assert {t for (s, t), x in lv.items() if x.variant} >= {100}
    # both arms of a level get the same network and CZ overrides
    net = Path("/x/merging.net.xml")
    assert bench.variant_overrides("merging", net) == [
        f"network={net.resolve()}", "cz.length_m=2000.0"]
    assert bench.variant_overrides("merging", None) == []


def _counts(out: Path) -> pd.Series:
    steps = pd.read_parquet(out / "steps.parquet", columns=["time_s"])
    return steps.groupby("time_s").size()


def test_short_ocbf_run_on_variant_holds_more_than_committed(variants: dict[str, Path],
                                                             tmp_path: Path) -> None:
    """Intersection at demand.scale 20 for 40 s: both CZs fill from empty at the rate the
    entry headways allow (within 20 s they hold the same); by 40 s the committed 300 m CZ is
    full and the 2000 m one holds far more."""
    from ocbf_traffic.cosim.runner import run

    v = bench.VARIANTS["intersection"]
    counts = {}
    for tag, extra in (("committed", []),
                       ("variant", bench.variant_overrides("intersection",
                                                           variants["intersection"]))):
        sc = load_scenario("intersection", ["demand.scale=20", *extra], controller="ocbf",
                           duration=40.0, seed=1)
        assert sc.cz.length_m == (v.cz_length_m if extra else 300.0)
        s = run(sc, tmp_path / tag, progress=False)
        assert s["status"] == "completed" and s["collisions"] == 0, tag
        c = _counts(tmp_path / tag)
        assert int(c.sum()) == s["vehicle_steps"]  # steps.parquet rows: vehicles in the CZ
        counts[tag] = c
    assert counts["variant"].iloc[-1] > 100 > counts["committed"].max()
    assert counts["variant"].iloc[-1] > 1.3 * counts["committed"].max()
