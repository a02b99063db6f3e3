"""The controller's compiled step against the numpy oracle of tests/oracles.py, on steps
recorded from real high-demand SUMO runs; the planner's ok flag."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario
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

    calls, real = [], controller.ocbf_step

    def spy(*args):
        out = real(*args)
        if not len(args[4]):  # a step without CAVs (the oracle takes none)
            return out
        if len(calls) < 10_000 and (spy.n % every == 0):
            calls.append(([np.array(a, copy=True) if isinstance(a, np.ndarray) else a
                           for a in args], out))
        spy.n += 1
        return out

    def control_step(t, x_all, v_all, a_all, path_all, veh_all, cav, leader, gap, rows_i,
                     rows_f, exit_m, tol, beta, ref, replans, sigma, sigma_pred, max_sigma,
                     relax_params, cp_geom, relax, segs, params, weights, umin, infeasible,
                     tally, p_top_max):
        """The compiled control_step's composition in Python, with ocbf_step spied on."""
        rows_veh, rows_slot, pred, rows_L, rows_d = (rows_i[0], rows_i[1], rows_i[4],
                                                     rows_f[0], rows_f[1])
        (u_ref, v_ref, x_ref, ok_ref, ri, pj, sig, stop_at, u_lo, u_stop,
         v) = controller.step_inputs(
            t, x_all, v_all, a_all, path_all, veh_all, cav, rows_veh, rows_slot, rows_d,
            rows_L, rows_f[2], rows_i[2], pred, exit_m, tol, beta, ref, replans,
            sigma, sigma_pred, max_sigma, relax_params, cp_geom, relax, umin[0], umin[1],
            params[7])
        u, s, status, bits, re_h, lat_h, v_lim, p_top, groups, ok_qp = spy(
            x_all, v_all, a_all, path_all, cav, leader, gap, rows_veh, rows_slot, rows_d,
            rows_L, ri, pj, sig, stop_at, segs[0], segs[1], segs[2], params, u_stop, u_lo,
            u_ref, v_ref, weights)
        block, ints = controller.step_columns(
            len(x_all), cav, u_ref, u, v_ref, x_ref, s, re_h, lat_h, v_lim, v, status, bits)
        if ok_ref and ok_qp:
            controller.tally_step(cav, veh_all, status, groups, p_top, params, infeasible,
                                  tally, p_top_max)
        return u, block, ints, ok_ref, ok_qp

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
            t, x, v, a, path, veh, idx[k:k + nc], idx[k + nc:], gap, rows_i, rows_f,
            *(getattr(c, f) for f in controller.CONTROL_ARGS))
        return idx, ne, nx, nc, u, block, ints, True, ok_ref, ok_qp, 0.5

    spy.n = 0
    monkeypatch.setattr(controller, "coordinate_control", coordinate_control)
    sc = load_scenario(scenario, [f"demand.scale={scale}"], controller="ocbf", duration=25.0,
                       seed=3)
    run(sc, tmp_path)
    return calls


@pytest.mark.parametrize("scenario,scale", [
    pytest.param("intersection", 20.0, marks=pytest.mark.slow), ("roundabout", 4.0),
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
    assert sum(len(args[4]) for args, _ in calls) > 250
    lateral = 0
    for args, (u, s, status, bits, *_, groups, ok) in calls:
        assert ok
        got, want = ocbf_rows(*args[:20]), ocbf_rows_np(*args[:20])
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=0, atol=ROW_ATOL)
        ref = ocbf_step_np(*args)
        np.testing.assert_array_equal(status, ref[2])
        np.testing.assert_allclose(u, ref[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s, ref[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(bits, ref[3])
        np.testing.assert_array_equal(groups, ref[7])
        lateral += len(args[11])  # lateral rows in this step
        pq = ocbf_step_np(*args, "piqp")
        both = (status == QPStatus.SOLVED) & (pq[2] == QPStatus.SOLVED)
        np.testing.assert_allclose(u[both], pq[0][both], rtol=0, atol=1e-6)
    assert lateral > 0
