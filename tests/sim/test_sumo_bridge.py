"""The C++ bridge of the SUMO session (sim/sumo_bridge.cpp): the same values as libsumo's
Python getters, the same runs, and libsumo's getters when it cannot be built (real SUMO)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.errors import SumoError
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.sim import session
from ocbf_traffic.sim.session import SumoSession


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and np.array_equal(a.view(np.int64), b.view(np.int64))


LANES = ["Nin_0", "Nin_1", "Sin_2", "Eout_0"]  # lane codes 0-3, any other lane 4


def _session(tmp_path: Path, **over: str) -> tuple[SumoSession, object]:
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.demand import generate, write_routes

    sc = load_scenario("intersection", [f"{k}={v}" for k, v in over.items()])
    geom = geometry_of(sc)
    demand = generate(sc, geom)
    routes = write_routes(sc, geom, demand, tmp_path / "r.rou.xml",
                          np.ones(len(demand.vehicles), bool))
    ids = list(demand.vehicles["veh_id"])
    return SumoSession(geom.net_file, routes, sc.dt, 1, v_max=sc.vehicle.v_max,
                       vehicle_ids=ids[::-1], lane_ids=LANES), demand


def test_the_bridge_reads_what_libsumos_getters_read(tmp_path: Path) -> None:
    """Ids, lanes, lane positions, speeds, accelerations and fuel, bit for bit, at steps
    with dozens of vehicles, and the vehicles' and lanes' codes; buffers too small for a
    step are grown and the step read."""
    sim, demand = _session(tmp_path, **{"demand.scale": "3"})
    ids_back = list(demand.vehicles["veh_id"])[::-1]
    with sim:
        assert sim.exchange == "bridge"
        g, bridge = sim._get, sim._bridge
        bridge._grow(2)  # far too small: the buffers grow on the first read
        seen = departed = arrived = coded = 0
        for k in range(600):
            sim.advance()
            if k % 5:
                continue
            st = sim.read()
            ids = list(sim._s.vehicle.getIDList())
            assert st.ids == ids
            assert st.time == sim._s.simulation.getTime()
            assert st.departed == list(sim._s.simulation.getDepartedIDList())
            assert st.arrived == list(sim._s.simulation.getArrivedIDList())
            departed += len(st.departed)
            arrived += len(st.arrived)
            assert st.lane == [g.lane(i) for i in ids]
            assert st.veh.tolist() == [ids_back.index(i) for i in ids]
            assert st.lane_code.tolist() == [LANES.index(ln) if ln in LANES else 4
                                             for ln in st.lane]
            coded += int(np.count_nonzero(st.lane_code < 4))
            for got, getter in ((st.lane_pos, g.lane_pos), (st.speed, g.speed),
                                (st.accel, g.accel)):
                assert _same_bits(got, np.array([getter(i) for i in ids], float))
            assert _same_bits(sim.fuel(ids[::2]), np.array([g.fuel(i) for i in ids[::2]]))
            seen = max(seen, len(ids))
        assert seen > 30 and bridge._cap >= seen and departed and arrived and coded
        with pytest.raises(SumoError, match="no-such-vehicle"):
            sim.fuel(["no-such-vehicle"])
        with pytest.raises(SumoError, match="no-such-vehicle"):
            sim.apply(["no-such-vehicle"], np.zeros(1), np.zeros(1))


@pytest.mark.parametrize("bridge", ["1", "0"])
def test_a_commanded_speed_is_the_same_through_either_exchange(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, bridge: str) -> None:
    """``v + u*dt``, 0 at or below 0 and when braking to below HOLD_V: what the vehicle
    drives after the step (speed mode 32 takes the command as it is)."""
    monkeypatch.setenv("OCBF_SUMO_BRIDGE", bridge)
    sim, demand = _session(tmp_path)
    with sim:
        assert (sim.exchange == "bridge") == (bridge == "1")
        vid = demand.vehicles["veh_id"].iat[0]
        while vid not in sim.read().ids:
            sim.advance()
        sim.take_control([vid])
        for v_now, u in ((8.0, -2.5), (3.0, 0.7), (0.5, -6.0), (session.HOLD_V + 0.04, -0.5),
                         (0.0, 0.25), (1e-9, -1e-9), (12.34567, 1.2345)):
            sim.apply([vid], np.array([v_now]), np.array([u]))
            sim.advance()
            st = sim.read()
            want = v_now + u * sim.dt
            want = 0.0 if want <= 0.0 or (want < session.HOLD_V and u < 0.0) else want
            assert st.speed[st.ids.index(vid)] == want


@pytest.mark.parametrize("bridge", ["1", "0"])
def test_a_vehicle_not_indexed_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        bridge: str) -> None:
    """A vehicle in SUMO that is not among the session's vehicle ids: a KeyError naming it,
    through either exchange."""
    monkeypatch.setenv("OCBF_SUMO_BRIDGE", bridge)
    sim, demand = _session(tmp_path)
    sim._vid.pop(first := demand.vehicles["veh_id"].iat[0])
    with sim:
        if sim._bridge is not None:
            sim._bridge.index(list(sim._vid), LANES)
        with pytest.raises(KeyError, match=first):
            for _ in range(100):
                sim.advance()
                sim.read()


def test_a_session_without_an_index_codes_nothing(tmp_path: Path) -> None:
    """The bridge's index belongs to the session that set it: the next session without
    one (other vehicles, on another network) reads its vehicles and codes none (seen once:
    a KeyError for a vehicle of the second session not in the first one's index)."""
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.demand import explicit, write_routes

    sim, _ = _session(tmp_path)
    with sim:
        sim.advance()
    sc = load_scenario("merging")
    geom = geometry_of(sc)
    demand = explicit(geom, [(sorted(geom.paths)[0], 0.5, 5.0)])
    routes = write_routes(sc, geom, demand, tmp_path / "m.rou.xml", np.ones(1, bool))
    with SumoSession(geom.net_file, routes, sc.dt, 1, v_max=sc.vehicle.v_max) as sim:
        assert sim.exchange == "bridge"
        for _ in range(20):
            sim.advance()
            st = sim.read()
        assert st.ids == [demand.vehicles["veh_id"].iat[0]]
        assert st.veh is None and st.lane_code is None


@pytest.mark.slow
def test_a_run_is_the_same_through_every_exchange(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """An OCBF run with CAVs and HDVs, read and commanded through the bridge, through
    libsumo's Python getters and through TraCI: the same steps and vehicles; run.json says
    which."""
    sc = load_scenario("intersection", ["duration=40", "demand.cav_share=0.5",
                                        "demand.scale=1.6"])
    frames = {}
    for how, bridge, backend in (("bridge", "1", "libsumo"),
                                 ("swig (OCBF_SUMO_BRIDGE=0)", "0", "libsumo"),
                                 ("traci", "1", "traci")):
        monkeypatch.setenv("OCBF_SUMO_BRIDGE", bridge)
        out = tmp_path / backend / bridge
        run(sc, out, backend=backend)
        meta = json.loads((out / "run.json").read_text())
        assert meta["state_exchange"] == how
        frames[how] = [pd.read_parquet(out / f"{n}.parquet") for n in ("steps", "vehicles")]
    first, *others = frames.values()
    assert len(first[1]) > 15 and set(first[1]["vehicle_class"]) == {"cav", "hdv"}
    for other in others:
        for a, b in zip(first, other, strict=True):
            pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_without_a_compiler_the_getters_are_used(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture) -> None:
    """No C++ compiler: one line saying so, and the session reads through libsumo's
    getters (the same results)."""
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    # other flags: a library of its own, not the one built already
    monkeypatch.setattr(session, "_BRIDGE_FLAGS", (*session._BRIDGE_FLAGS, "-DOCBF_TEST"))
    bridge, how = session._Bridge.load()
    assert bridge is None
    assert how == "swig (no C++ compiler (/nonexistent/c++))"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/nonexistent/c++" in err[0] and "same results" in err[0]
