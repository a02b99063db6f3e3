"""PACBF in the traffic controller (issue 17, part 4): the exact adaptive QP solver against
piqp on the full ``(u, s, p_1..p_n)`` QP, rows by hand, braking profiles. The real SUMO runs
with ``ocbf.cbf = "pacbf"``: tests/e2e/test_pacbf_traffic.py."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.qp import PACBF_MIN_B, Adaptive, QPStatus, solve_ocbf_batch
from ocbf_traffic.scenario.config import load_scenario
from tests.control.test_qp import ocbf_problem

pytestmark = pytest.mark.numerics


def pacbf_problem(seed: int, n: int, m: int, n_ad: int) -> tuple[dict, Adaptive]:
    """:func:`tests.control.test_qp.ocbf_problem` with barrier values for the first ``n_ad`` rows:
    mostly inside the safe set (0.01-30 m), some on it (kept at p*) or outside it."""
    P = ocbf_problem(seed, n, m)
    rng = np.random.default_rng(seed + 1)
    H = rng.uniform(0.01, 30.0, (n, m))
    kind = rng.random((n, m))
    H = np.where(kind < 0.1, -rng.uniform(0, 5, (n, m)), np.where(kind < 0.15, 0.0, H))
    ad = Adaptive(H=H, n_ad=min(n_ad, m), p_star=1.0, p_max=float(rng.uniform(1.0, 10.0)),
                  w_p=float(10.0 ** rng.uniform(-2, 4)))
    return P, ad


def cost(u: np.ndarray, P: dict, ad: Adaptive) -> np.ndarray:
    """The QP's cost at ``u`` with the slack and the penalties at their best for that ``u``
    (``p_j = p* + (A u - B)/b`` where the row binds, ``b > 0`` or ``b < 0``), what both
    solvers minimise."""
    s = np.maximum(0.0, P["c_u"] * u - P["c_b"])
    out = 0.5 * (u - P["u_ref"]) ** 2 + 0.5 * P["p_s"] * s**2
    A, B, H = P["A"][:, :ad.n_ad], P["B"][:, :ad.n_ad], ad.H[:, :ad.n_ad]
    on = (np.abs(H) > PACBF_MIN_B) & np.isfinite(B)
    r = np.where(on, (A * u[:, None] - np.where(on, B, 0.0)) / np.where(on, np.abs(H), 1.0),
                 0.0)
    return out + 0.5 * ad.w_p * np.sum(np.maximum(0.0, r) ** 2, axis=1)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), m=st.integers(1, 5),
       n_ad=st.integers(0, 5))
def test_exact_adaptive_solver_agrees_with_piqp(seed: int, n: int, m: int, n_ad: int) -> None:
    P, ad = pacbf_problem(seed, n, m, n_ad)
    ex = solve_ocbf_batch(**P, method="exact", adaptive=ad)
    pq = solve_ocbf_batch(**P, method="piqp", adaptive=ad)
    assert np.array_equal(ex.status, pq.status)
    ok = ex.status == QPStatus.SOLVED
    assert np.allclose(ex.u[ok], pq.u[ok], atol=1e-6, rtol=0)
    # the same optimum: the exact cost is never above piqp's (it is the minimiser), up to
    # the rounding of evaluating a cost of that size (costs reach 1e4: relative 1e-12)
    c_ex, c_pq = cost(ex.u, P, ad)[ok], cost(pq.u, P, ad)[ok]
    assert np.all(c_ex <= c_pq + 1e-9 + 1e-12 * np.abs(c_pq))
    assert np.all((ex.p_top >= ad.p_star) & (ex.p_top <= ad.p_max + 1e-12))
    # solved vehicles satisfy every row at its applied penalty (p <= p_max) and the bounds
    assert np.all(ex.violation[ok] <= 1e-9)
    assert np.all((ex.u >= P["u_min"] - 1e-12) & (ex.u <= P["u_max"] + 1e-12))
    # fallbacks are flagged and identical between the two methods
    assert np.array_equal(ex.fell_back, ~ok)
    assert np.allclose(ex.u[~ok], pq.u[~ok])


def test_adaptive_problems_include_infeasible_and_relaxed_ones() -> None:
    """The random problems above exercise what matters: infeasible QPs, rows relaxed up to
    p_max, and QPs that PACBF makes feasible where the constant gain has none."""
    found = {"infeasible": 0, "at_p_max": 0, "rescued": 0}
    for seed in range(200):
        P, ad = pacbf_problem(seed, 10, 4, 2)
        ex = solve_ocbf_batch(**P, adaptive=ad)
        const = solve_ocbf_batch(**P)
        found["infeasible"] += int(np.sum(ex.fell_back))
        found["at_p_max"] += int(np.sum(np.isclose(ex.p_top, ad.p_max) & ~ex.fell_back))
        found["rescued"] += int(np.sum(const.fell_back & ~ex.fell_back))
        # a PACBF QP is never infeasible where the constant-gain one is solvable
        assert not np.any(ex.fell_back & ~const.fell_back)
    assert min(found.values()) > 10, found


def test_one_rear_end_row_by_hand() -> None:
    """b = 10 m, phi = 1.8, constant-gain row 1.8 u <= -18 + 1*10 (u <= -4.44, below
    u_min = -3): with p <= p_max = 3 the row is u <= (-8 + 2*10)/1.8 = 6.67, so feasible;
    u_ref = 0, no CLF: minimise u^2/2 + w_p/2 ((1.8 u + 8)/10)^2 ->
    u = -w_p 1.8 * 8 / (100 + w_p 1.8^2), p = 1 + (1.8 u + 8)/10."""
    w_p = 50.0
    P = dict(u_ref=[0.0], A=[[1.8]], B=[[-8.0]], c_u=[0.0], c_b=[1.0], p_s=1.0, u_min=-3.0,
             u_max=3.0)
    ad = Adaptive(H=[[10.0]], n_ad=1, p_star=1.0, p_max=3.0, w_p=w_p)
    res = solve_ocbf_batch(**P, adaptive=ad)
    u = -w_p * 1.8 * 8.0 / (100.0 + w_p * 1.8**2)
    assert res.status[0] == QPStatus.SOLVED and res.u[0] == pytest.approx(u, abs=1e-12)
    assert res.p_top[0] == pytest.approx(1.0 + (1.8 * u + 8.0) / 10.0, abs=1e-12)
    assert res.active[0, 0]  # the row holds with equality at the applied p
    assert solve_ocbf_batch(**P).status[0] == QPStatus.INFEASIBLE  # constant gain: none
    # outside the safe set a smaller p relaxes the row, down to p = 0 (b' >= 0): with
    # b = -1 that is u <= (-8 + 1)/1.8 = -3.89, still below u_min, infeasible
    out = solve_ocbf_batch(**P, adaptive=ad._replace(H=[[-1.0]]))
    assert out.status[0] == QPStatus.INFEASIBLE and out.p_top[0] == 1.0


def test_outside_the_safe_set_a_smaller_penalty_relaxes_the_row() -> None:
    """b = -2 m (past the boundary), constant-gain row 1.8 u <= -6 (u <= -3.33, below u_min
    = -3): with p in [0, 1] the row is 1.8 u <= -6 + (1 - p) 2, at p = 0 u <= -2.22, so
    feasible; u_ref = 0: minimise u^2/2 + w_p/2 ((1.8 u + 6)/2)^2 -> u = -2.7 w_p / (1 +
    0.81 w_p), inside [-3, -2.22] for w_p = 5, with p = 1 - (1.8 u + 6)/2."""
    w_p = 5.0
    P = dict(u_ref=[0.0], A=[[1.8]], B=[[-6.0]], c_u=[0.0], c_b=[1.0], p_s=1.0, u_min=-3.0,
             u_max=3.0)
    ad = Adaptive(H=[[-2.0]], n_ad=1, p_star=1.0, p_max=3.0, w_p=w_p)
    assert solve_ocbf_batch(**P).status[0] == QPStatus.INFEASIBLE
    for method in ("exact", "piqp"):
        res = solve_ocbf_batch(**P, adaptive=ad, method=method)
        u = -2.7 * w_p / (1.0 + 0.81 * w_p)
        assert res.status[0] == QPStatus.SOLVED
        assert res.u[0] == pytest.approx(u, abs=1e-12 if method == "exact" else 1e-7)
    assert res.p_top[0] == 1.0  # p went down (to 1 - (1.8 u + 6)/2 = 0.41), not up
    assert 0.0 < 1.0 - (1.8 * u + 6.0) / 2.0 < 1.0


def test_a_braking_profile_must_stay_negative() -> None:
    from ocbf_traffic.errors import UserError

    with pytest.raises(UserError) as err:
        load_scenario("merging-wet", ["vehicle.u_min=240:-3,250:0,300:-1"])
    msg = str(err.value)
    assert "vehicle.u_min = '240:-3,250:0,300:-1': value 0 is out of range" in msg
    assert "-15 <= VALUE < 0" in msg and "\n" not in msg
