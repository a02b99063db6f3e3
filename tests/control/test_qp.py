"""Batched OCBF QPs: exact solver vs piqp (batched and one at a time) vs scipy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from ocbf_traffic.control.qp import ACTIVE_TOL, QPStatus, fallback_control, solve_ocbf_batch

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics


def ocbf_problem(seed: int, n: int, m: int) -> dict[str, np.ndarray]:
    """Random problems shaped like OCBF steps: rear-end (A = phi > 0), lateral (A = phi x/L,
    possibly 0 at entry), speed limits (A = +-1), padding rows (A = 0, B = inf), CLF rows."""
    rng = np.random.default_rng(seed)
    kind = rng.integers(0, 5, size=(n, m))
    A = np.select(
        [kind == 0, kind == 1, kind == 2, kind == 3],
        [np.full((n, m), 1.8), 1.8 * rng.uniform(0, 1, (n, m)) * (rng.random((n, m)) > 0.1),
         np.ones((n, m)), -np.ones((n, m))],
        0.0,
    )
    B = rng.normal(0.5, 4.0, (n, m))
    B = np.where(kind == 4, np.inf, B)
    e = rng.normal(0, 3, n)  # v - v_ref
    u_ref = rng.uniform(-3, 3, n)
    return dict(
        u_ref=u_ref, A=A, B=B, c_u=2 * e, c_b=2 * e * u_ref - 10 * e**2,
        p_s=rng.uniform(0.05, 2.0, n), u_min=rng.uniform(-6, -1, n), u_max=rng.uniform(1, 4, n),
    )


def objective(u: float, s: float, P: dict, i: int) -> float:
    return 0.5 * (u - P["u_ref"][i]) ** 2 + 0.5 * P["p_s"][i] * s**2


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), m=st.integers(1, 5))
def test_exact_agrees_with_piqp(seed: int, n: int, m: int) -> None:
    P = ocbf_problem(seed, n, m)
    ex = solve_ocbf_batch(**P, method="exact")
    pq = solve_ocbf_batch(**P, method="piqp")
    assert np.array_equal(ex.status, pq.status)
    assert not np.any(pq.status == QPStatus.SOLVER_ERROR)
    ok = ex.status == QPStatus.SOLVED
    assert np.allclose(ex.u[ok], pq.u[ok], atol=1e-6, rtol=0)
    assert np.allclose(ex.s[ok], pq.s[ok], atol=1e-6, rtol=0)
    # solved vehicles satisfy every row and bound; the slack satisfies the CLF row
    assert np.all(ex.violation[ok] <= 1e-9)
    assert np.all((ex.u >= P["u_min"] - 1e-12) & (ex.u <= P["u_max"] + 1e-12))
    assert np.all(P["c_u"] * ex.u - ex.s <= P["c_b"] + 1e-9)
    # fallbacks are flagged and identical between the two methods
    assert np.array_equal(ex.fell_back, ~ok)
    assert np.allclose(ex.u[~ok], pq.u[~ok])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 10))
def test_batched_piqp_agrees_with_one_at_a_time(seed: int, n: int) -> None:
    P = ocbf_problem(seed, n, 3)
    batch = solve_ocbf_batch(**P, method="piqp")
    for i in range(n):
        one = solve_ocbf_batch(
            **{k: (v[i : i + 1] if np.ndim(v) else v) for k, v in P.items()}, method="piqp"
        )
        assert one.status[0] == batch.status[i]
        assert one.u[0] == pytest.approx(batch.u[i], abs=1e-6)
        assert one.s[0] == pytest.approx(batch.s[i], abs=1e-6)


def _slsqp(P: dict):
    """scipy SLSQP on one vehicle's QP in its original (u, s) form."""
    rows = np.isfinite(P["B"][0])
    A, B = P["A"][0][rows], P["B"][0][rows]
    c_u, c_b = P["c_u"][0], P["c_b"][0]
    cons = [
        {"type": "ineq", "fun": lambda z: B - A * z[0],
         "jac": lambda z: np.column_stack([-A, np.zeros_like(A)])},
        {"type": "ineq", "fun": lambda z: np.array([c_b - c_u * z[0] + z[1]]),
         "jac": lambda z: np.array([[-c_u, 1.0]])},
    ]
    u0 = 0.5 * (P["u_min"][0] + P["u_max"][0])
    x0 = np.array([u0, max(0.0, c_u * u0 - c_b) + 1.0])
    return minimize(
        lambda z: objective(z[0], z[1], P, 0), x0, method="SLSQP",
        jac=lambda z: np.array([z[0] - P["u_ref"][0], P["p_s"][0] * z[1]]),
        constraints=cons, bounds=[(P["u_min"][0], P["u_max"][0]), (None, None)],
        options={"ftol": 1e-15, "maxiter": 500},
    )


def _repaired(z: np.ndarray, P: dict) -> tuple[float, float]:
    """A feasible point next to SLSQP's ``z = (u, s)``: ``u`` clipped into the interval
    that the rows and bounds allow, ``s`` the smallest slack the CLF row then needs.
    SLSQP's own point may violate the rows by its working accuracy (here up to 7e-9)."""
    A, B = P["A"][0], P["B"][0]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = B / A
    lo = max(P["u_min"][0], *np.where(A < 0, r, -np.inf))
    hi = min(P["u_max"][0], *np.where(A > 0, r, np.inf))
    u = float(np.clip(z[0], lo, hi))
    return u, max(0.0, P["c_u"][0] * u - P["c_b"][0])


def test_against_scipy_slsqp() -> None:
    """Independent check with scipy (SLSQP) on feasible instances."""
    checked = 0
    for seed in range(40):
        P = ocbf_problem(seed, 1, 3)
        ex = solve_ocbf_batch(**P)
        if ex.status[0] != QPStatus.SOLVED:
            continue
        res = _slsqp(P)
        # status 8 ("positive directional derivative") = no further progress at this ftol
        assert res.status in (0, 8), (seed, res.message)
        assert ex.u[0] == pytest.approx(res.x[0], abs=1e-6)
        assert ex.s[0] == pytest.approx(res.x[1], abs=1e-6)
        # The exact optimum is no worse than any feasible point, here SLSQP's repaired one;
        # the tolerance is only the rounding of the two objective values (a few eps).
        f_ok = objective(*_repaired(res.x, P), P, 0)
        assert objective(ex.u[0], ex.s[0], P, 0) <= f_ok * (1 + 8 * np.finfo(float).eps), seed
        checked += 1
    assert checked >= 10


def test_brute_force_grid_optimality() -> None:
    for seed in range(30):
        P = ocbf_problem(seed, 1, 4)
        ex = solve_ocbf_batch(**P)
        grid = np.linspace(P["u_min"][0], P["u_max"][0], 20001)
        feas = np.all(P["A"][0][None, :] * grid[:, None] <= P["B"][0][None, :], axis=1)
        if ex.status[0] == QPStatus.INFEASIBLE:
            assert not feas.any()
            continue
        s = np.maximum(0, P["c_u"][0] * grid - P["c_b"][0])
        f = 0.5 * (grid - P["u_ref"][0]) ** 2 + 0.5 * P["p_s"][0] * s**2
        assert objective(ex.u[0], ex.s[0], P, 0) <= f[feas].min() + 1e-12


def test_infeasible_flagged_with_documented_fallback() -> None:
    u_min, u_max = -3.0, 2.0
    A = np.array([
        [1.8, 0.0, 0.0],   # u <= -2.5 / 1.8 * ... : needs u <= -4 < u_min  -> infeasible
        [1.0, -1.0, 0.0],  # u <= -1 and u >= 1 -> infeasible, fallback midpoint 0
        [-1.0, 0.0, 0.0],  # u >= 5 > u_max -> infeasible, fallback u_max
        [0.0, 1.0, 0.0],   # A = 0, B < 0: unfixable -> infeasible, reported
        [1.0, 0.0, 0.0],   # feasible
    ])
    B = np.array([
        [-7.2, np.inf, np.inf],
        [-1.0, -1.0, np.inf],
        [-5.0, np.inf, np.inf],
        [-0.5, 3.0, np.inf],
        [1.0, np.inf, np.inf],
    ])
    P = dict(u_ref=np.zeros(5), A=A, B=B, c_u=np.zeros(5), c_b=np.zeros(5), p_s=0.5,
             u_min=u_min, u_max=u_max)
    for method in ("exact", "piqp"):
        r = solve_ocbf_batch(**P, method=method)
        assert list(r.status) == [1, 1, 1, 1, 0], method
        assert list(r.fell_back) == [True, True, True, True, False]
        assert r.n_infeasible == 4
        assert r.u == pytest.approx([u_min, 0.0, u_max, 0.0, 0.0], abs=1e-8)
        assert r.unfixable[3, 0] and r.unfixable.sum() == 1
        assert r.violation[0] == pytest.approx(-3.0 + 4.0)
    # the fallback minimises the largest normalised violation (brute force)
    rng = np.random.default_rng(5)
    for _ in range(50):
        A = rng.normal(size=(1, 4))
        B = rng.normal(size=(1, 4)) * 5
        u = fallback_control(A, B, u_min, u_max, 0.0)[0]
        grid = np.linspace(u_min, u_max, 50001)
        worst = np.max((A * grid[:, None] - B) / np.abs(A), axis=1)
        here = np.max((A[0] * u - B[0]) / np.abs(A[0]))
        # the positive part of the worst violation is minimal (0 when the rows are
        # satisfiable within the bounds)
        assert max(here, 0.0) <= max(worst.min(), 0.0) + 1e-9


def test_active_mask_and_tolerance() -> None:
    # u_ref = 2 pushes into the row u <= 1 (active); u >= -5 stays slack
    r = solve_ocbf_batch(
        [2.0], [[1.0, -1.0, 0.0]], [[1.0, 5.0, np.inf]], [0.0], [0.0], 1.0, -3.0, 3.0
    )
    assert r.u[0] == pytest.approx(1.0)
    assert r.active.tolist() == [[True, False, False]]
    # a row just inside the active tolerance still counts
    r = solve_ocbf_batch([0.0], [[2.0]], [[0.5 * ACTIVE_TOL]], [0.0], [0.0], 1.0, -3.0, 3.0)
    assert r.active[0, 0] and r.u[0] == 0.0
    # CLF: slack takes up the rest, s = max(0, c_u u - c_b)
    r = solve_ocbf_batch([1.0], [[0.0]], [[np.inf]], [2.0], [-1.0], 1.0, -3.0, 3.0)
    u = (1.0 + 1.0 * 2.0 * -1.0) / (1 + 4.0)
    assert r.u[0] == pytest.approx(u) and r.s[0] == pytest.approx(2 * u + 1)


def test_invalid_input() -> None:
    with pytest.raises(ValueError, match="u_min > u_max"):
        solve_ocbf_batch([0.0], [[1.0]], [[1.0]], [0.0], [0.0], 1.0, 3.0, -3.0)
    with pytest.raises(ValueError, match="p_s"):
        solve_ocbf_batch([0.0], [[1.0]], [[1.0]], [0.0], [0.0], 0.0, -3.0, 3.0)
    with pytest.raises(ValueError, match="method"):
        solve_ocbf_batch([0.0], [[1.0]], [[1.0]], [0.0], [0.0], 1.0, -3.0, 3.0, method="osqp")
    with pytest.raises(ValueError, match="B must not"):
        solve_ocbf_batch([0.0], [[1.0]], [[np.nan]], [0.0], [0.0], 1.0, -3.0, 3.0)
