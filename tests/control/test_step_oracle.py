"""The controller's compiled step against the numpy oracle of tests/oracles.py, on steps
recorded from real high-demand SUMO runs; the planner's ok flag."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.sim.traffic import PathTable
from tests.oracles import ocbf_rows_np, ocbf_step_np

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics


def test_the_planner_flags_what_unconstrained_rejects():
    """The coordinator relies on plan's ok flag to ask unconstrained for the message."""
    from ocbf_traffic.control.optimal import plan

    for L, v0, beta in (([1.0], [0.0], 0.0), ([0.0], [1.0], 1.0), ([np.nan], [1.0], 1.0),
                        ([1.0], [-1.0], 1.0), ([1.0], [1.0], -1.0)):
        assert not plan(np.array(L), np.array(v0), beta)[-1]


#: The rows are the same IEEE-rounded operations in the same order in numpy and in the
#: compiled loop (no ``**`` but squares and reciprocals, which numpy computes exactly), so
#: they agree to the last bit unless a compiler fuses a multiply-add (then by an ulp of the
#: operands, at most a few per row: a few 1e-13 for the metres and m/s here).
ROW_ATOL = 1e-12


def _recorded_steps(scenario: str, scale: float, tmp_path, monkeypatch, every: int = 5):
    """Run a real high-demand scenario and keep the arguments of every ``every``-th call of
    the controller's step kernel (queues, merges, curves and infeasible steps)."""
    from ocbf_traffic.control import controller
    from ocbf_traffic.control.barriers import StepVehicles
    from ocbf_traffic.scenario.config import load_scenario

    calls, real = [], controller.ocbf_step

    def copy(a):  # an array or a named tuple of arrays (the step's tables), copied
        if isinstance(a, tuple):
            return type(a)(*(np.array(f, copy=True) for f in a))
        return np.array(a, copy=True) if isinstance(a, np.ndarray) else a

    def spy(*args):
        out = real(*args)
        if not len(args[1].pos):  # a step without CAVs (the oracle takes none)
            return out
        if len(calls) < 10_000 and (spy.n % every == 0):
            calls.append(([copy(a) for a in args], out))
        spy.n += 1
        return out

    def control_step(t, veh, cav, leader, gap, rows_i, rows_f, c):
        """The compiled control_step's composition in Python, with ocbf_step spied on."""
        rows = controller.conflict_rows(rows_i, rows_f)
        cavs, pairs, ok_ref = controller.step_inputs(t, veh, cav, leader, gap, rows, c)
        sol, margins, bits, p_top, groups, ok_qp = spy(veh, cavs, rows, pairs, c.limits,
                                                       c.params, c.weights)
        block, ints = controller.step_columns(len(veh.x), cavs, margins, veh.v, sol.u, sol.s,
                                              sol.status, bits)
        if ok_ref and ok_qp:
            controller.tally_step(cav, veh.veh, sol.status, groups, p_top, margins.capped,
                                  c.params, c.counts)
        return sol.u, block, ints, ok_ref, ok_qp

    def coordinate_control(t, x, v, a, path, veh, lane, rc, c):
        """The compiled coordinate_control's composition in Python, with the above."""
        from ocbf_traffic.control import coordinator

        idx, ne, nx, nc, rows_i, rows_f, gap = coordinator.relations(t, x, v, path, veh,
                                                                     lane, rc)
        if ne:
            e = idx[:ne]
            assert coordinator.store_plans(t, veh[e], x[e], v[e], c.exit_m[path[e]], c.beta,
                                           c.ref, True)
        k = ne + nx
        u, block, ints, ok_ref, ok_qp = control_step(
            t, StepVehicles(x, v, a, path, veh), idx[k:k + nc], idx[k + nc:], gap, rows_i, rows_f,
            c)
        return idx, ne, nx, nc, u, block, ints, True, ok_ref, ok_qp, 0.5

    spy.n = 0
    monkeypatch.setattr(controller, "coordinate_control", coordinate_control)
    sc = load_scenario(scenario, [f"demand.scale={scale}"], controller="ocbf", duration=25.0,
                       seed=3)
    run(sc, tmp_path)
    return calls


def _at_cap(args, rows) -> np.ndarray:
    """Per CAV of a recorded step: a lateral row's bound within :data:`ROW_ATOL` (scaled by
    the row's coefficient) of the braking cap, or the yield stop's barrier, which decides
    whether the cap applies, within it of 0."""
    from ocbf_traffic.control.barriers import ROW_PARAMS, YIELD_MARGIN_M

    veh, cavs, _, pairs, _, params = args[:6]
    A, B = rows[0], rows[1]
    k_speed, v_min, m_lat, dt = (params[ROW_PARAMS.index(n)]
                                 for n in ("k_speed", "v_min", "m_lat", "dt"))
    v = veh.v[cavs.pos]
    floor = np.maximum(cavs.u_lo, -k_speed * (v - v_min))
    lat = slice(1, 1 + 2 * int(m_lat))
    tol = ROW_ATOL * (1.0 + np.abs(A[:, lat]) * (1.0 + np.abs(floor[:, None])))
    near = (np.abs(B[:, lat] - A[:, lat] * floor[:, None]) <= tol).any(axis=1)
    pos_of = {int(p): i for i, p in enumerate(cavs.pos.tolist())}
    for q, r in enumerate(args[2].veh[pairs.row].tolist()):
        i = pos_of[r]
        h = (pairs.area[q] - YIELD_MARGIN_M - dt * v[i]
             - v[i] * v[i] / (2.0 * abs(cavs.u_stop[i])))
        near[i] |= abs(h) <= ROW_ATOL * (1.0 + abs(pairs.area[q]))
    return near


@pytest.mark.parametrize("scenario,scale", [("intersection", 20.0), ("roundabout", 4.0),
                                            ("merging", 11.0)])
def test_compiled_step_matches_the_numpy_oracle_on_real_steps(scenario: str, scale: float,
                                                              tmp_path, monkeypatch):
    """Per recorded step: the rows of ocbf_rows against the numpy formulation (to
    :data:`ROW_ATOL`), and ocbf_step's control, status and active bits against the
    numpy CLF and the batch solver on those rows, and against piqp (to its 1e-6)."""
    from ocbf_traffic.control.barriers import ocbf_rows
    from ocbf_traffic.control.qp import QPStatus

    calls = _recorded_steps(scenario, scale, tmp_path, monkeypatch)
    # CAVs were controlled (every 5th step with CAVs: 297-306 CAV-steps in the roundabout's;
    # the warm-up's one-CAV call no longer passes the spy, which shifts the sample)
    assert sum(len(args[1].pos) for args, _ in calls) > 250
    lateral = 0
    for args, (sol, _, bits, _, groups, ok) in calls:
        assert ok
        got, want = ocbf_rows(*args[:6]), ocbf_rows_np(*args[:6])
        # the braking cap's two tests can go either way by an ulp where a CAV is at them:
        # there its lateral bounds and its flag are not compared
        edge = _at_cap(args, got)
        lat = slice(1, 1 + 2 * int(args[5][11]))
        for k, (g, w) in enumerate(zip(got[:-1], want[:-1], strict=True)):
            if k == 1:
                g, w = g.copy(), w.copy()
                g[edge, lat] = w[edge, lat] = 0.0
            np.testing.assert_allclose(g, w, rtol=0, atol=ROW_ATOL)
        np.testing.assert_array_equal(got[-1] | edge, want[-1] | edge)  # where it bound
        ref = ocbf_step_np(*args)
        np.testing.assert_array_equal(sol.status, ref[2])
        np.testing.assert_allclose(sol.u, ref[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sol.s, ref[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(bits, ref[3])
        np.testing.assert_array_equal(groups, ref[7])
        lateral += len(args[3].row)  # lateral rows in this step
        pq = ocbf_step_np(*args, "piqp")
        both = (sol.status == QPStatus.SOLVED) & (pq[2] == QPStatus.SOLVED)
        np.testing.assert_allclose(sol.u[both], pq[0][both], rtol=0, atol=1e-6)
    assert lateral > 0


def test_the_warm_up_control_args_have_a_controllers_types():
    """controller.warm_up loads the step's kernels with a ControlArgs of one vehicle: its
    fields (arrays and the named tuples that group them) have the types of a real
    controller's, so the warm-up loads the signatures the runs use, on both QP paths."""
    import numba

    from ocbf_traffic.control import controller
    from ocbf_traffic.cosim.runner import demand_of, geometry_of, make_controller

    for name, extra in (("intersection", []), ("merging-wet", ["ocbf.qp_solver=piqp"])):
        sc = load_scenario(name, extra, controller="ocbf", duration=10.0, seed=1)
        geom = geometry_of(sc)
        table = PathTable.from_geometry(geom, diverge_clear_m=sc.vehicle.length_m + 2.0)
        ctl = make_controller(sc, geom, table, demand_of(sc, geom))
        assert numba.typeof(ctl._control) == numba.typeof(controller._warm_control_args())
