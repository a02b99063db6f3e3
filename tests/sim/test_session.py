"""The SUMO session with SUMO's own drivers about (real SUMO through libsumo): what a CAV
is told, and what SUMO's drivers are told about the CAVs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocbf_traffic.scenario.config import load_scenario


def test_a_cav_braking_to_a_crawl_is_told_to_stand(tmp_path: Path) -> None:
    """SUMO's drivers wait for good for a CAV creeping towards the junction, not for one
    standing: a CAV braking to below HOLD_V is told 0; one starting from rest is not held
    back (real SUMO through libsumo)."""
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.demand import explicit, write_routes
    from ocbf_traffic.sim.session import HOLD_V, SumoSession

    sc = load_scenario("merging")
    geom = geometry_of(sc)
    path = sorted(geom.paths)[0]
    demand = explicit(geom, [(path, 0.5, 5.0)])
    routes = write_routes(sc, geom, demand, tmp_path / "r.rou.xml", np.ones(1, bool))
    with SumoSession(geom.net_file, routes, sc.dt, 1, v_max=sc.vehicle.v_max) as sim:
        vid = demand.vehicles["veh_id"].iat[0]
        while vid not in sim.read().ids:
            sim.advance()
        sim.take_control([vid])

        def told(v_now: float, u: float) -> float:
            sim.apply([vid], np.array([v_now]), np.array([u]))
            sim.advance()
            st = sim.read()
            return float(st.speed[st.ids.index(vid)])

        assert told(5.0, -3.0) == pytest.approx(4.7)
        assert told(HOLD_V + 0.01, -0.5) == 0.0      # braking to 0.01 m/s: held at 0
        assert told(0.0, 0.3) == pytest.approx(0.03)  # from rest: not held back


@pytest.mark.parametrize("told", [False, True])
def test_sumos_driver_does_not_wait_for_a_cav_that_waits_for_it(tmp_path: Path,
                                                                told: bool) -> None:
    """An HDV left-turner at its internal stop waits for a CAV standing in the junction on
    the opposing straight (SUMO's right of way), however long the CAV waits for it: the two
    wait for each other (cologne8's `247379907`, share 0.5: 41 stuck). Told that the CAV
    waits for it (``yield_to``: its ``junctionModel.ignoreIDs``), it goes (real SUMO
    through libsumo, the built-in intersection)."""
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.demand import explicit, write_routes
    from ocbf_traffic.sim.session import SumoSession

    sc = load_scenario("intersection")
    geom = geometry_of(sc)
    # the CAV straight from the south, the HDV turning left from the north; they cross on
    # the turn's second internal lane, past its internal stop
    assert "cross::C_12_0|:C_7_0" in {c.cp_id for c in geom.paths["Nin_Eout"].conflict_points}
    # the HDV reaches its internal stop about 9 s after the CAV stopped in the junction
    demand = explicit(geom, [("Sin_Nout", 0.5, 10.0), ("Nin_Eout", 16.0, 10.0)])
    routes = write_routes(sc, geom, demand, tmp_path / "r.rou.xml", np.array([True, False]))
    cav, hdv = demand.vehicles["veh_id"]
    with SumoSession(geom.net_file, routes, sc.dt, 1, v_max=sc.vehicle.v_max) as sim:
        st = sim.read()
        while cav not in st.ids:
            sim.advance()
            st = sim.read()
        sim.take_control([cav])
        waited = 0.0
        for _ in range(int(90.0 / sc.dt)):
            i, j = st.ids.index(cav), (st.ids.index(hdv) if hdv in st.ids else -1)
            # the CAV stops 1 m into its internal lane and stands there
            stop = st.lane[i] == ":C_7_0" and st.lane_pos[i] > 1.0
            v_c = float(st.speed[i])
            sim.apply([cav], np.array([v_c]), np.array([-v_c / sc.dt if stop or v_c == 0.0
                                                        and st.lane[i] == ":C_7_0" else 0.0]))
            if j >= 0 and st.lane[j] == ":C_2_0" and st.speed[j] < 0.1:
                waited += sc.dt  # the HDV at its internal stop
                if told:
                    sim.yield_to([(hdv, cav)])
            if j >= 0 and st.lane[j] in (":C_12_0", "Eout_2"):
                break
            sim.advance()
            st = sim.read()
        else:
            j = -1
    if told:
        assert j >= 0 and waited < 3.0  # it went at once
    else:
        assert j < 0 and waited > 40.0  # still waiting at the end
