"""The OCBF arm on real SUMO: a lone CAV follows its analytic reference, constructed
conflicts activate and satisfy the lateral constraint; admission at the entry. Each
scenario against SUMO's default: tests/e2e/test_ocbf.py."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.control.optimal import beta_from_alpha, unconstrained
from ocbf_traffic.cosim.runner import geometry_of, run
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.scenario.demand import explicit

LATERAL_BITS = 2 | 128  # lateral CBF row or its feasibility constraint active

# (scenario, path, entry speed, alpha): references that stay inside the speed and control
# limits (checked below), so OCBF has nothing to do but track.
LONE = [
    ("merging", "ramp_out", 12.0, 0.05),
    ("roundabout", "Nin_Sout", 6.0, 0.0005),
    ("intersection", "Sin_Nout", 10.0, 0.02),
]


def _run(tmp_path, name, vehicles, duration, *sets):
    sc = load_scenario(name, list(sets), controller="ocbf", duration=duration)
    geom = geometry_of(sc)
    run(sc, tmp_path, demand=explicit(geom, vehicles))
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    veh = pd.read_parquet(tmp_path / "vehicles.parquet").set_index("veh_id")
    summ = pd.read_parquet(tmp_path / "summary.parquet").iloc[0]
    return sc, geom, steps, veh, summ


@pytest.mark.parametrize("name, path, v0, alpha", LONE)
def test_lone_cav_follows_the_analytic_reference(tmp_path, name, path, v0, alpha):
    sc = load_scenario(name, [f"ocbf.alpha={alpha}"])
    geom = geometry_of(sc)
    p = geom.paths[path]
    L = p.exit_distance_m
    beta = beta_from_alpha(alpha, sc.vehicle.u_min, sc.vehicle.u_max)
    ref = unconstrained(L, v0, beta)
    # Precondition: the reference is inside every limit along the path.
    limit = min([min(v, sc.vehicle.v_max) for _, _, v in p.speed_limits])
    assert float(ref.v_final) < limit and float(ref.u(0.0)) < sc.vehicle.u_max

    _, _, steps, veh, summ = _run(tmp_path, name, [(path, 1.0, v0)], float(np.ceil(ref.tf)) + 20,
                                  f"ocbf.alpha={alpha}")
    r = veh.iloc[0]
    assert r["ref_travel_time_s"] == pytest.approx(float(ref.tf), rel=1e-9)
    assert abs(r["travel_time_s"] - float(ref.tf)) <= 0.1
    assert r["energy"] == pytest.approx(float(ref.cost - beta * ref.tf), rel=0.01)
    assert summ["infeasible_qp_steps"] == 0 and summ["collisions"] == 0
    # It tracked: the realised speed stays on the reference speed.
    assert np.max(np.abs(steps["speed_mps"] - steps["v_ref"])) < 0.05


def _conflict(tmp_path, name, paths, v):
    """Two CAVs entering together on ``paths`` that share one CP; returns what happened."""
    sc = load_scenario(name)
    geom = geometry_of(sc)
    a, b = (geom.paths[q] for q in paths)
    common = {c.cp_id for c in a.conflict_points} & {c.cp_id for c in b.conflict_points}
    assert len(common) == 1
    cp = common.pop()
    _, _, steps, veh, summ = _run(tmp_path, name, [(paths[0], 1.0, v), (paths[1], 1.0, v)], 60)
    assert summ["collisions"] == 0 and summ["infeasible_qp_steps"] == 0
    dist = {q: next(c.distance_m for c in geom.paths[q].conflict_points if c.cp_id == cp)
            for q in paths}
    # Who crossed second? It is the one that had to give way.
    t_cp = {}
    for q in paths:
        s = steps[steps["path"] == q].sort_values("time_s")
        t_cp[q] = np.interp(dist[q], s["x_m"], s["time_s"])
    first, second = sorted(paths, key=t_cp.get)
    s2 = steps[steps["path"] == second]
    assert (s2["active_constraints"].to_numpy() & LATERAL_BITS).any()
    # At the moment the second reaches the CP, the first is phi*v + delta past it.
    s1 = steps[steps["path"] == first].sort_values("time_s")
    x1 = np.interp(t_cp[second], s1["time_s"], s1["x_m"]) - dist[first]
    s2 = s2.sort_values("time_s")
    v2 = np.interp(t_cp[second], s2["time_s"], s2["speed_mps"])
    o = sc.ocbf
    assert x1 >= o.phi * v2 + o.delta - 0.05
    assert veh.loc[veh["path"] == second, "lateral_margin_at_cp_m"].iloc[0] >= -0.05
    return x1, o.phi * v2 + o.delta


def test_merging_conflict_lateral_constraint_holds(tmp_path):
    _conflict(tmp_path, "merging", ("main_out", "ramp_out"), 15.0)


def test_crossing_conflict_lateral_constraint_holds(tmp_path):
    _conflict(tmp_path, "intersection", ("Nin_Sout", "Ein_Wout"), 12.0)


def test_admission_keeps_a_vehicle_sumo_inserted_over_releasing_a_held_one() -> None:
    """One entry lane, a CAV held outside the network (demand index 0) and one SUMO has
    just inserted at the entry (1). Both have their gap: the inserted one stays and the
    held one waits on (taking the inserted one out to let the held one in handed SUMO's
    queue to the hold one vehicle per step, and nobody entered). A leader 10 m past the
    entry: neither has its gap, both wait, in schedule order."""
    from ocbf_traffic.control.controller import Entries, EntryGap, admission

    entries = Entries(path=np.zeros(3, np.int64), lane=np.zeros(3, np.int64),
                      depart_v=np.full(3, 15.0), offsets=np.zeros((1, 1)),
                      join=np.zeros((1, 1, 1)))

    def check(x_ahead: float | None) -> tuple[list[int], list[int]]:
        xs = [0.0] + ([x_ahead] if x_ahead is not None else [])
        n = len(xs)
        return tuple(a.tolist() for a in admission(
            np.array([0, 1]), np.array([-1, 0]), np.zeros(n, np.int64),
            np.zeros(n, np.int64), np.array(xs), np.full(n, 15.0), entries,
            EntryGap(phi=1.8, delta=7.5, k=1.0, u_min=-3.0)))

    assert check(None) == ([], [])            # inserted one stays, the held one waits
    assert check(10.0) == ([0], [])           # no gap: the inserted one is held too
    assert check(200.0) == ([], [])           # a far leader: as with none
