"""The demand: vehicle classes drawn per vehicle, a demand window, route files expanded by
duarouter."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import load_scenario, scenario_from_dict
from ocbf_traffic.scenario.demand import vehicle_classes
from ocbf_traffic.scenario.junctions import Junction


def test_classes_are_drawn_per_vehicle_and_nested() -> None:
    n = 2000
    draws = {s: vehicle_classes(load_scenario("merging", [f"demand.cav_share={s}"]), n)
             for s in (0.0, 0.25, 0.5, 0.75, 1.0)}
    assert not draws[0.0].any() and draws[1.0].all()
    for lo, hi in ((0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0)):
        assert (draws[hi] | ~draws[lo]).all()  # a CAV at a lower share is one at a higher
    assert abs(draws[0.5].mean() - 0.5) < 0.04
    other = vehicle_classes(load_scenario("merging", ["demand.cav_share=0.5"], seed=2), n)
    assert (other != draws[0.5]).any()  # the seed decides
    with pytest.raises(UserError, match=r"demand.cav_share = 1.5 is not allowed"):
        load_scenario("merging", ["demand.cav_share=1.5"])
    with pytest.raises(UserError, match="hdv.model = 'Wiedemann' is not allowed"):
        load_scenario("merging", ["hdv.model=Wiedemann"])


def test_a_demand_that_ends_early_has_the_same_vehicles() -> None:
    """``demand.end_s``: the departures of a 900 s run whose demand ends at 600 s are those
    of the 600 s run (the drain test compares the same traffic), and a flows scenario takes
    no ``demand.begin_s``."""
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.demand import generate

    short = load_scenario("intersection", ["demand.scale=2"], duration=600.0, seed=2)
    drain = load_scenario("intersection", ["demand.scale=2", "demand.end_s=600"],
                          duration=900.0, seed=2)
    longer = load_scenario("intersection", ["demand.scale=2"], duration=900.0, seed=2)
    g = geometry_of(short)
    a, b, c = (generate(sc, g).vehicles for sc in (short, drain, longer))
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert len(a) > 250 and a["depart_s"].max() < 600.0
    assert c["depart_s"].max() > 800.0  # without the end the demand goes on
    with pytest.raises(UserError, match=r"demand.begin_s = 100 applies to demand.routes only"):
        load_scenario("intersection", ["demand.begin_s=100"])


def test_route_file_kinds_are_expanded_by_duarouter(junctions: dict[str, Junction],
                                                    tmp_path: Path) -> None:
    """Vehicles with routes, trips, flows and route distributions: every vehicle comes out
    with its full route, ids as SUMO names them (flow ``f`` -> ``f.0``, ``f.1`` ...)."""
    from ocbf_traffic.scenario.routes import expand

    j = junctions["city"]
    routes = tmp_path / "kinds.rou.xml"
    routes.write_text("""<routes>
  <route id="r1" edges="A2B2 B2C2 C2D2"/>
  <vehicle id="v" depart="1" route="r1"/>
  <trip id="t" depart="2" from="C0C1" to="C3C4"/>
  <flow id="f" begin="0" end="60" period="20" from="E2D2" to="B2A2"/>
  <routeDistribution id="rd">
    <route id="ra" edges="C4C3 C3C2 C2C1" probability="0.5"/>
    <route id="rb" edges="C4C3 C3C2 C2B2" probability="0.5"/>
  </routeDistribution>
  <flow id="g" begin="0" end="100" period="10" route="rd"/>
</routes>
""")
    sc = scenario_from_dict({"network": str(j.net_file), "duration": 100.0,
                             "cz": {"junctions": ["C2"], "length_m": 300.0},
                             "demand": {"routes": str(routes)}}, "k", "k")
    df = expand(sc, j.net_file).set_index("veh_id")
    assert df.loc["v", "route"] == ("A2B2", "B2C2", "C2D2")
    assert df.loc["t", "route"][0] == "C0C1" and df.loc["t", "route"][-1] == "C3C4"
    assert {f"f.{i}" for i in range(3)} <= set(df.index)
    g = df[df.index.str.startswith("g.")]
    assert len(g) == 10 and set(g["route"]) <= {("C4C3", "C3C2", "C2C1"),
                                                 ("C4C3", "C3C2", "C2B2")}
    assert df["depart_s"].is_monotonic_increasing
