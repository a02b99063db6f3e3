"""PACBF rows (book Sect. 6.2): Example 6.2 by hand, finite differences along the augmented
dynamics for m = 1, 2, 3, the penalties' HOCBFs and CLFs in closed loop, the cost (6.22), and
the piecewise-linear bound profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocbf_traffic.control.adaptive import (
    PACBF,
    AuxState,
    NormalisedCost,
    Profile,
    desired_feedback_gains,
    pacbf_row,
    penalty_bound_rows,
    penalty_clf_rows,
)
from ocbf_traffic.control.barriers import ClassK
from ocbf_traffic.errors import UserError

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

RNG = np.random.default_rng(62)
# Table 4.1
M, VP, L0 = 1650.0, 13.89, 10.0


def fr(v: float) -> float:
    return 0.1 * np.sign(v) + 5.0 * v + 0.25 * v * v


# --- Example 6.2 -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(20))
def test_m2_row_is_the_books_constraint_6_15(seed: int) -> None:
    """(6.15) with the ACC's resistance, written out by hand, over w = (u, nu1, p2, delta1):

    F_r/M - u/M + (z - l0) nu1 + p1 (v_p - v) + p2 (v_p - v + p1 (z - l0)) >= 0."""
    rng = np.random.default_rng(seed)
    z, v, p1 = rng.uniform(10.5, 120), rng.uniform(0, 30), rng.uniform(0.05, 5)
    b, F = z - L0, fr(v)
    row = pacbf_row([b, VP - v, F / M], -1.0 / M, AuxState.at_rest([p1]))
    hand_a = [1.0 / M, -b, -(VP - v + p1 * b), 0.0]
    hand_b = F / M + p1 * (VP - v)
    np.testing.assert_allclose(row.a, hand_a, rtol=1e-14, atol=1e-14)
    assert row.b == pytest.approx(hand_b, rel=1e-13, abs=1e-13)
    assert row.psi == pytest.approx((b, VP - v + p1 * b), rel=1e-14)
    # Example 6.2 keeps p2 = 1 constant: its term moves to the right-hand side.
    pac = PACBF(m=2, p_star=(1.0, 1.0), adaptive=(True, False))
    rows, _ = pac.rows([b, VP - v, F / M], -1.0 / M, AuxState.at_rest([p1]))
    assert pac.names == ("u1", "nu1", "delta1")
    np.testing.assert_allclose(rows.A[0], [1.0 / M, -b, 0.0], rtol=1e-14)
    assert rows.B[0] == pytest.approx(hand_b + (VP - v + p1 * b), rel=1e-13)


def test_m2_row_reduces_to_the_hocbf_with_nu_zero() -> None:
    """With nu1 = 0 and p2 fixed the PACBF row is the constant-penalty HOCBF row (4.5)."""
    from ocbf_traffic.control.feasibility import acc_hocbf_row

    for _ in range(20):
        z, v, p1, p2 = RNG.uniform(11, 100), RNG.uniform(0, 30), RNG.uniform(0.1, 4), 1.7
        F = fr(v)
        pac = PACBF(m=2, p_star=(p1, p2), adaptive=(True, False))
        rows, _ = pac.rows([z - L0, VP - v, F / M], -1.0 / M, pac.aux0())
        h = acc_hocbf_row(z, v, VP, F, M, L0, p1, p2)
        assert rows.A[0, 0] == pytest.approx(float(h.a), rel=1e-13)
        assert rows.B[0] == pytest.approx(float(h.b), rel=1e-12)


# --- finite differences along the augmented dynamics (6.10) ---------------------------------
# System: a chain of integrators with a nonlinear last row, x_j' = x_{j+1}, x_m' = f(x) + g(x) u,
# b = x_1 - c: b^(k) = x_{k+1}, L_f^m b = f, L_g L_f^{m-1} b = g.


def f_drift(x: np.ndarray) -> float:
    return -math.sin(x[0]) - 0.3 * x[-1] ** 3 + 0.2 * x[0] * x[-1]


def g_gain(x: np.ndarray) -> float:
    return 1.0 + 0.5 * math.cos(x[0])


C = 0.3


def psi_by_hand(m: int, x: np.ndarray, pi: list[np.ndarray], al: list[ClassK]) -> list[float]:
    """psi_0..psi_{m-1} of (6.6) written out for m <= 3 (pi[i-1] = chain of p_i)."""
    b = x[0] - C
    if m == 1:
        return [b]
    if m == 2:
        return [b, x[1] + pi[0][0] * float(al[0](b))]
    p1, p1d = pi[0]
    p2 = pi[1][0]
    psi1 = x[1] + p1 * float(al[0](b))
    dpsi1 = x[2] + p1d * float(al[0](b)) + p1 * float(al[0].derivative(b)) * x[1]
    return [b, psi1, dpsi1 + p2 * float(al[1](psi1))]


def augmented_rhs(m: int, u: float, nu: list[float]):
    def rhs(y: np.ndarray) -> np.ndarray:
        x, rest = y[:m], y[m:]
        dx = np.append(x[1:], f_drift(x) + g_gain(x) * u)
        dpi, k = [], 0
        for i in range(1, m):
            chain = rest[k : k + m - i]
            dpi.extend(list(chain[1:]) + [nu[i - 1]])
            k += m - i
        return np.concatenate([dx, dpi])

    return rhs


def rk4(rhs, y: np.ndarray, h: float, n: int = 4) -> np.ndarray:
    dt = h / n
    for _ in range(n):
        k1 = rhs(y)
        k2 = rhs(y + dt / 2 * k1)
        k3 = rhs(y + dt / 2 * k2)
        k4 = rhs(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def split(m: int, y: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    x, pi, k = y[:m], [], m
    for i in range(1, m):
        pi.append(y[k : k + m - i])
        k += m - i
    return x, pi


ALPHAS = {
    "linear": lambda m: [ClassK.linear(1.0)] * m,
    "mixed": lambda m: [ClassK(p=0.7, power=3.0), ClassK(p=1.3, power=2.0),
                        ClassK(p=2.0, power=1.0)][-m:],
}


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("kind", ["linear", "mixed"])
@pytest.mark.parametrize("seed", range(6))
def test_row_is_the_derivative_of_psi_along_the_augmented_dynamics(m: int, kind: str,
                                                                   seed: int) -> None:
    """-a.w + b = d/dt psi_{m-1} + p_m alpha_m(psi_{m-1}), by central differences of the
    hand-written psi_{m-1} along a simulated step of (x, Pi) with (u, nu) held."""
    rng = np.random.default_rng(100 * m + seed)
    al = ALPHAS[kind](m)
    x = np.concatenate([[C + rng.uniform(0.2, 2.0)], rng.uniform(-1.0, 1.0, m - 1)])
    pi = [rng.uniform(-0.5, 0.5, m - i) for i in range(1, m)]
    for chain in pi:
        chain[0] = rng.uniform(0.2, 3.0)  # p_i > 0
    u, nu, p_m = rng.uniform(-2, 2), list(rng.uniform(-1, 1, m - 1)), rng.uniform(0.2, 3)
    aux = AuxState(tuple(tuple(float(c) for c in chain) for chain in pi))
    lf = [x[0] - C] + list(x[1:]) + [f_drift(x)]
    row = pacbf_row(lf, g_gain(x), aux, al)
    w = np.concatenate([[u], nu, [p_m], np.zeros(m - 1)])
    assert row.a.shape == (1 + 2 * m - 1,)  # d = q + 2m - 1 decision variables
    psi = psi_by_hand(m, x, pi, al)
    assert row.psi == pytest.approx(psi, rel=1e-12, abs=1e-12)
    y0 = np.concatenate([x] + pi) if pi else x.copy()
    rhs = augmented_rhs(m, u, nu)
    h = 1e-4
    fwd, bwd = rk4(rhs, y0, h), rk4(rhs, y0, -h)
    top = [psi_by_hand(m, *split(m, y), al)[-1] for y in (fwd, bwd)]
    dpsi = (top[0] - top[1]) / (2 * h)
    expected = dpsi + p_m * float(al[-1](psi[-1]))
    assert row.b - row.a @ w == pytest.approx(expected, rel=1e-6, abs=1e-7)


def test_nu_enters_with_alpha_of_the_lower_psi() -> None:
    """m = 3, linear alpha: nu_1 multiplies b (p_1'' enters psi_2' through p_1 b) and nu_2
    multiplies psi_1 (Remark 6.1: u is relaxed by nu)."""
    aux = AuxState(((0.8, 0.1), (1.2,)))
    lf = [2.0, -0.5, 0.25, 0.1]
    row = pacbf_row(lf, 1.0, aux)
    psi1 = -0.5 + 0.8 * 2.0
    assert row.a[1] == pytest.approx(-2.0) and row.a[2] == pytest.approx(-psi1)
    assert row.a[0] == pytest.approx(-1.0)


def test_row_rejects_mismatched_inputs() -> None:
    with pytest.raises(ValueError, match="m = 3"):
        pacbf_row([1.0, 0.0, 0.0], 1.0, AuxState(((1.0, 0.0), (1.0,))))
    with pytest.raises(ValueError, match="class-K"):
        pacbf_row([1.0, 0.0, 0.0], 1.0, AuxState.at_rest([1.0]), [ClassK.linear()])
    with pytest.raises(ValueError, match="differentiable"):
        pacbf_row([0.0, 1.0, 0.0, 0.0], 1.0, AuxState(((1.0, 0.0), (1.0,))),
                  [ClassK(1.0, 1.5)] * 3)


# --- the auxiliary dynamics and the penalties' own constraints ------------------------------


def test_aux_step_is_the_exact_integrator_chain() -> None:
    aux = AuxState(((0.8, 0.1, -0.2), (1.2, 0.3), (0.5,)))
    nu, dt = [0.7, -0.4, 0.2], 0.37
    out = aux.step(nu, dt)
    p1, d1, dd1 = aux.chains[0]
    assert out.chains[0] == pytest.approx((p1 + d1 * dt + dd1 * dt**2 / 2 + nu[0] * dt**3 / 6,
                                           d1 + dd1 * dt + nu[0] * dt**2 / 2, dd1 + nu[0] * dt))
    assert out.chains[1] == pytest.approx((1.2 + 0.3 * dt + nu[1] * dt**2 / 2, 0.3 + nu[1] * dt))
    assert out.chains[2] == pytest.approx((0.5 + nu[2] * dt,))
    assert out.m == 4 and out.p == pytest.approx((out.chains[0][0], out.chains[1][0], 0.5 + 0.074))
    with pytest.raises(ValueError, match="chain of p_1"):
        AuxState(((1.0,), (1.0,)))


@pytest.mark.parametrize("m", [2, pytest.param(3, marks=pytest.mark.slow)])  # m = 3: ~2 s
def test_penalty_hocbfs_keep_p_within_bounds(m: int) -> None:
    """Driving nu_1 to the most negative value its HOCBF allows (then the most positive),
    p_1 approaches p_min (p_max) but never crosses it (6.11, Remark 6.2)."""
    p_min, p_max, dt = 0.2, 3.0, 1e-3
    for direction in (-1.0, 1.0):
        aux = AuxState(((1.5,) + (0.0,) * (m - 2),) + tuple(((1.0,) + (0.0,) * (m - i - 1))
                                                            for i in range(2, m)))
        lowest, highest = math.inf, -math.inf
        for _ in range(8000):
            rows = penalty_bound_rows(aux, 1, [p_min] * (m - 1), [p_max] * (m - 1), k=2.0)
            col = rows.A[:, 1]
            lo = max(rows.B[j] / col[j] for j in range(len(col)) if col[j] < 0)
            hi = min(rows.B[j] / col[j] for j in range(len(col)) if col[j] > 0)
            assert lo <= hi + 1e-12  # the two bounds are always compatible
            nu = [hi if direction > 0 else lo] + [0.0] * (m - 2)
            aux = aux.step(nu, dt)
            lowest, highest = min(lowest, aux.p[0]), max(highest, aux.p[0])
        assert lowest >= p_min - 1e-6 and highest <= p_max + 1e-6
        # and it gets there: the bound is approached, not kept far away
        assert (aux.p[0] - p_min < 0.01) if direction < 0 else (p_max - aux.p[0] < 0.01)


@pytest.mark.parametrize("m", [2, 3, pytest.param(4, marks=pytest.mark.slow)])  # m = 4: ~1.4 s
def test_penalty_clfs_drive_p_to_target(m: int) -> None:
    """nu_i on the CLF row (6.20) with delta_i = 0 drives every chain to p_i* (6.19)."""
    p_star = [0.5, 2.0, 1.0][: m - 1]
    aux = AuxState(tuple((3.0,) + (0.4,) * (m - i - 1) for i in range(1, m)))
    q, dt = 1, 1e-3
    for _ in range(20000):
        rows = penalty_clf_rows(aux, q, p_star, eps=1.0, lam=1.5)
        nu = []
        for i in range(m - 1):
            a = rows.A[i, q + i]
            nu.append(rows.B[i] / a if a != 0 else 0.0)  # the CLF row as an equality
        aux = aux.step(nu, dt)
    assert aux.p == pytest.approx(tuple(p_star), abs=1e-3)


def test_desired_feedback_gains_put_the_poles_at_minus_lambda() -> None:
    assert desired_feedback_gains(2, 1.5) == pytest.approx((1.5,))
    assert desired_feedback_gains(3, 2.0) == pytest.approx((4.0, 4.0))  # s^2 + 4 s + 4
    k = desired_feedback_gains(4, 0.5)  # s^3 + k3 s^2 + k2 s + k1 = (s + 0.5)^3
    np.testing.assert_allclose(np.roots([1.0, k[2], k[1], k[0]]), [-0.5] * 3, atol=1e-4)


# --- configuration and cost -----------------------------------------------------------------


def test_pacbf_layout_and_constant_penalties() -> None:
    full = PACBF(m=3, p_star=(1.0, 1.0, 1.0), q=2)
    assert full.names == ("u1", "u2", "nu1", "nu2", "p3", "delta1", "delta2")
    assert len(full.names) == 2 + 2 * 3 - 1
    part = PACBF(m=3, p_star=(1.0, 2.0, 0.5), adaptive=(False, True, False))
    assert part.names == ("u1", "nu2", "delta2")
    aux = part.aux0()
    rows, row = part.rows([1.0, 0.5, 0.2, 0.1], 1.0, aux)
    assert rows.A.shape == (1 + 2 + 1, 3)  # PACBF, p2's two bounds, p2's CLF
    assert rows.B[0] == pytest.approx(row.b - row.a[3] * 0.5)  # p3 = 0.5 moved right
    assert part.full_nu([0.3, 0.7, 0.0]) == (0.0, 0.7) and part.p_m([0.3, 0.7, 0.0]) == 0.5
    with pytest.raises(ValueError, match="targets"):
        PACBF(m=2, p_star=(1.0, 20.0))


def test_normalised_cost_is_a_convex_combination_with_the_asked_ratios() -> None:
    cost = NormalisedCost.relative(u_lim=16.0, w_nu=[1e6, 10.0], w_delta=[1e7, 1.0],
                                   w_p_m=5.0, nu_max=[0.5, 2.0], p_m_max=3.0)
    terms = (cost.c0, *cost.W, *cost.P, cost.Q)
    assert sum(terms) == pytest.approx(1.0, abs=1e-12) and min(terms) > 0
    w_c, w_nu, w_d, w_q = cost.weights()
    assert np.array(w_nu) / w_c == pytest.approx([1e6, 10.0])
    assert np.array(w_d) / w_c == pytest.approx([1e7, 1.0])
    assert w_q / w_c == pytest.approx(5.0)
    with pytest.raises(ValueError, match="sum to 1"):
        NormalisedCost(0.5, (0.1,), (0.1,), 0.1, 1.0, (1.0,), (1.0,), 1.0)


# --- time-varying bounds (6.17) -------------------------------------------------------------


def test_profile_is_piecewise_linear_and_constant_beyond_the_ends() -> None:
    prof = Profile.parse("12:0.4, 13:0.25, 20:0.3", "--cd-profile", lo=0.0, hi=1.0)
    assert prof(0.0) == 0.4 and prof(12.0) == 0.4 and prof(100.0) == 0.3
    assert prof(12.5) == pytest.approx(0.325) and isinstance(prof(12.5), float)
    xs = np.array([[0.0, 12.2], [13.0, 16.5]])
    np.testing.assert_allclose(prof(xs), [[0.4, 0.37], [0.25, 0.275]])
    assert prof.lipschitz == pytest.approx(0.15)
    assert str(prof) == "12:0.4,13:0.25,20:0.3"
    assert Profile.parse(str(prof), "x") == prof
    const = Profile.parse("0.4", "--cd-profile")
    assert const(-5.0) == 0.4 and const(1e6) == 0.4 and const.lipschitz == 0.0
    assert Profile.constant(0.4) == const
    # along a path position, any sign
    brake = Profile.parse("-50:-6,0:-3", "vehicle.u_min", hi=0.0, hi_open=True)
    assert brake(-25.0) == pytest.approx(-4.5)
    with pytest.raises(UserError, match=r"value 0 is out of range; allowed: .* VALUE < 0,"):
        Profile.parse("-50:-6,0:0", "vehicle.u_min", hi=0.0, hi_open=True)


@pytest.mark.parametrize("text,bad", [
    ("12:0.4,11:0.3", "breakpoint 11 does not follow 12"),
    ("12:0.4,12:0.3", "breakpoint 12 does not follow 12"),
    ("12:abc", "value 'abc' is not a finite number"),
    ("x:0.4", "breakpoint 'x' is not a finite number"),
    ("0:0.4,1:nan", "value 'nan' is not a finite number"),
    ("0:0.4,0.3", "'0.3' is not 'X:VALUE'"),
    ("0:0.4,13:0", "value 0 is out of range"),
    ("1.5", "value 1.5 is out of range"),
    ("", "value '' is not a finite number"),
])
def test_profile_parser_names_the_bad_value_and_what_is_allowed(text: str, bad: str) -> None:
    with pytest.raises(UserError) as err:
        Profile.parse(text, "--cd-profile", lo=0.0, hi=1.0)
    msg = str(err.value)
    assert msg.startswith(f"--cd-profile {text!r}: ") and bad in msg
    assert "allowed: 'X:VALUE,X:VALUE,...' with X increasing and 0 < VALUE <= 1" in msg
    assert "\n" not in msg


# --- closed loop, m = 3 ---------------------------------------------------------------------


def test_m3_closed_loop_with_piqp_is_feasible_and_safe() -> None:
    """A jerk-controlled follower (z' = v_p - v, v' = a, a' = u, |u| <= j_max(t)) with
    b = z - l0 (relative degree 3): PACBF with adaptive p1, p2 and constant p3, every row of
    the core in one piqp QP per step. Feasible throughout, b >= 0 up to the sampling effect,
    the penalties move and stay within their bounds."""
    import piqp

    pac = PACBF(m=3, p_star=(1.0, 1.0, 1.0), adaptive=(True, True, False), p_max=20.0)
    weight = {"u1": 1.0, "nu1": 1e4, "nu2": 1e4, "delta1": 1e3, "delta2": 1e3}
    Pd = np.asfortranarray(np.diag([2.0 * weight[nm] for nm in pac.names]))
    j_max = Profile.parse("5:3,6:1", "j_max")
    z, v, a, vp, l0, dt = 40.0, 15.0, 0.0, 10.0, 5.0, 0.02
    aux, b_min, p_seen = pac.aux0(), math.inf, []
    for k in range(1000):
        rows, _ = pac.rows([z - l0, vp - v, -a, 0.0], -1.0, aux)
        c = np.zeros(len(pac.names))
        c[0] = -2.0 * (2.0 - a)  # u_ref = 2 - a: would accelerate into the leader
        lo, hi = np.full(c.shape, -np.inf), np.full(c.shape, np.inf)
        lo[0], hi[0] = -j_max(k * dt), j_max(k * dt)
        solver = piqp.DenseSolver()
        solver.settings.eps_abs, solver.settings.eps_rel = 1e-10, 1e-14
        solver.setup(Pd, c, None, None, np.asfortranarray(rows.A), np.full(rows.B.shape, -np.inf),
                     rows.B, lo, hi)
        assert solver.solve() == piqp.PIQP_SOLVED, f"step {k}"
        x = np.asarray(solver.result.x)
        u = x[0]
        assert (rows.A @ x <= rows.B + 1e-7 * (1 + np.abs(rows.B))).all()
        z += (vp - v) * dt - a * dt**2 / 2 - u * dt**3 / 6  # exact under constant jerk
        v += a * dt + u * dt**2 / 2
        a += u * dt
        aux = aux.step(pac.full_nu(x), dt)
        b_min = min(b_min, z - l0)
        p_seen.append(aux.p)
    p_seen = np.array(p_seen)
    assert b_min >= -1e-4
    assert p_seen.min() >= -1e-9 and p_seen.max() <= 20.0 and p_seen.max() > 1.1
    assert v == pytest.approx(vp, abs=0.05)
