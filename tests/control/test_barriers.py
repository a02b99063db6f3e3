"""CBF/HOCBF/CLF rows: the book's hand-derived constraints and finite-difference Lie derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.control import barriers
from ocbf_traffic.control.barriers import ClassK, Row, hocbf_row, hocbf_row_linear
from ocbf_traffic.control.feasibility import (
    acc_feasibility_row,
    acc_hocbf_feasibility_row,
    acc_hocbf_row,
    acc_speed_bound,
)

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

RNG = np.random.default_rng(11)


def _rows(fn):
    """The compiled scalar row ``fn`` over arrays: ``Row(a, b, h)`` (extra outputs dropped)."""
    vec = np.vectorize(fn)

    def call(*args) -> Row:
        a, b, h, *_ = vec(*args)
        return Row(np.asarray(a, float), np.asarray(b, float), np.asarray(h, float))

    return call


rear_end_row = _rows(barriers.rear_end)
speed_max_row = _rows(barriers.speed_max)
speed_min_row = _rows(barriers.speed_min)
curve_speed_row = _rows(barriers.curve_speed)


def lateral_row(d_i, d_j, x_i, L, v_i, v_j, phi, delta, k, scale_delta=True, sigma=0.0) -> Row:
    return _rows(barriers.lateral)(d_i, d_j, x_i, L, v_i, v_j, sigma, phi, delta, k,
                                   scale_delta)


def lateral_feasibility_row(d_i, d_j, x_i, L, v_i, v_j, a_j, phi, delta, k, k_f,
                            scale_delta=True, sigma=0.0) -> Row:
    _, psi, _, D = np.vectorize(barriers.lateral)(d_i, d_j, x_i, L, v_i, v_j, sigma, phi,
                                                  delta, k, scale_delta)
    return _rows(barriers.lateral_feasibility)(psi, D, x_i, L, v_i, a_j, sigma, phi, delta, k,
                                               k_f, scale_delta)


def stopping_row(gap, v, v_l, a_l, u_brake, delta, phi_s, k) -> Row:
    return _rows(barriers.stopping)(gap, v, v_l, a_l, u_brake, delta, phi_s, k)
N = 64
# Table 4.1
M, G, F0, F1, F2, L0, VP, CD = 1650.0, 9.81, 0.1, 5.0, 0.25, 10.0, 13.89, 0.4


def fr(v: np.ndarray) -> np.ndarray:
    return F0 * np.sign(v) + F1 * v + F2 * v**2


def test_eq_3_10_quadratic_class_k() -> None:
    """Example 3.2: ACC with z' = v_p - v, v' = u, b = z - delta, alpha_1 = b^2, alpha_2 = psi^2."""
    z = RNG.uniform(20, 100, N)
    v = RNG.uniform(5, 20, N)
    vp, delta = 13.89, 10.0
    b = z - delta
    lfb = vp - v
    keep = lfb + b**2 >= 0  # the book's initial condition psi_1 >= 0 (extreme cases excluded)
    row = hocbf_row([b, lfb, 0.0 * v], -1.0 + 0 * v, [ClassK(1.0, 2.0), ClassK(1.0, 2.0)])
    # (3.10): L_f^2 b + L_g L_f b u + 2 b L_f b + (L_f b)^2 + 2 b^2 L_f b + b^4 >= 0, L_g L_f b = -1
    rhs_book = 0.0 + 2 * b * lfb + lfb**2 + 2 * b**2 * lfb + b**4
    assert np.allclose(row.a, 1.0)
    assert np.allclose(row.b[keep], rhs_book[keep], rtol=1e-13)
    assert np.array_equal(row.h, b)


def test_eq_4_5_and_4_6() -> None:
    z = RNG.uniform(10, 120, N)
    v = RNG.uniform(0.5, 30, N)
    p1, p2 = 0.7, 1.9
    row = acc_hocbf_row(z, v, VP, fr(v), M, L0, p1, p2)
    # (4.6): u/M <= F_r/M + (p1 + p2)(v_p - v) + p1 p2 (z - l0)
    assert np.allclose(row.a, 1.0 / M)
    assert np.allclose(row.b, fr(v) / M + (p1 + p2) * (VP - v) + p1 * p2 * (z - L0), rtol=1e-13)
    # (4.5) as psi_2(u) >= 0 for a sample u
    u = RNG.uniform(-CD * M * G, 0.4 * M * G, N)
    psi2 = (fr(v) / M - u / M + p1 * (VP - v) + p2 * (VP - v) + p1 * p2 * (z - L0))
    assert np.allclose(row.b - row.a * u, psi2, rtol=1e-10, atol=1e-12)


def test_eq_4_31_and_4_36_feasibility_rows() -> None:
    z = RNG.uniform(10, 120, N)
    v = RNG.uniform(0.5, 30, N)
    p1, p2, k = 1.3, 0.6, 2.5
    row = acc_hocbf_feasibility_row(z, v, VP, fr(v), M, L0, p1, p2, CD, G, k)
    s = p1 + p2
    # (4.31), divided through by (p1 + p2) as the book writes it
    rhs_431 = (fr(v) / M + p1 * p2 / s * (VP - v) + k * (VP - v)
               + k * p1 * p2 / s * (z - L0) + k * CD * G / s)
    assert np.allclose(row.a / s, 1.0 / M)
    assert np.allclose(row.b / s, rhs_431, rtol=1e-13)
    # A_fea, b_fea of (4.36)
    fea = acc_feasibility_row(v, VP, fr(v), M, p1, p2, CD, G)
    assert np.allclose(fea.a, p1 * p2 / (M * s))
    assert np.allclose(fea.b, p1 * p2 * fr(v) / (M * s) + p1 * p2 / s * (VP - v) + CD * G)
    # phi >= 0  <=>  v <= the speed bound (4.35)
    bound = acc_speed_bound(VP, CD, G, p1, p2)
    assert np.array_equal(fea.h >= 0, v <= bound)
    assert acc_speed_bound(13.89, 0.4, 9.81, 1.0, 1.0) == pytest.approx(21.74, abs=5e-3)
    assert acc_speed_bound(13.89, 0.4, 9.81, 0.5, 1.0) == pytest.approx(25.66, abs=5e-3)


def _rk4(f, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _ddt(fun, f, x: np.ndarray, u: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Central difference of fun(x(t)) along the flow of x' = f(x, u) at t = 0."""
    return (fun(_rk4(f, x, u, h)) - fun(_rk4(f, x, u, -h))) / (2 * h)


@pytest.mark.parametrize("alphas", [
    [ClassK.linear(0.8), ClassK.linear(1.7)],
    [ClassK(0.3, 2.0), ClassK(1.2, 1.0)],
    [ClassK(0.5, 3.0), ClassK(0.2, 2.0)],
])
def test_hocbf_composition_equals_finite_differences(alphas: list[ClassK]) -> None:
    """Nonlinear system with state-dependent g: x1' = x2, x2' = -sin x1 + (1 + x1^2/10) u.

    b = 1 - x1^2 has relative degree 2. psi_1 = d/dt b + alpha_1(b) and
    psi_2 = d/dt psi_1 + alpha_2(psi_1) by finite differences along the flow must equal
    b_row - a u of the composed HOCBF row.
    """

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.stack([x[1], -np.sin(x[0]) + (1 + x[0] ** 2 / 10) * u])

    x = np.stack([RNG.uniform(-0.9, 0.9, N), RNG.uniform(-1, 1, N)])
    u = RNG.uniform(-2, 2, N)

    def b(x: np.ndarray) -> np.ndarray:
        return 1 - x[0] ** 2

    def psi1(x: np.ndarray) -> np.ndarray:
        return _ddt(b, f, x, u, 1e-5) + alphas[0](b(x))

    psi2_fd = _ddt(psi1, f, x, u, 1e-3) + alphas[1](psi1(x))
    x1, x2 = x
    lf = [b(x), -2 * x1 * x2, -2 * x2**2 + 2 * x1 * np.sin(x1)]
    lglf = -2 * x1 * (1 + x1**2 / 10)
    row = hocbf_row(lf, lglf, alphas)
    assert np.allclose(row.b - row.a * u, psi2_fd, rtol=1e-5, atol=1e-5)


def test_linear_any_order_matches_composition() -> None:
    lf = [RNG.normal(size=N) for _ in range(3)]
    g = RNG.normal(size=N)
    r2 = hocbf_row(lf, g, [ClassK.linear(0.4), ClassK.linear(2.0)])
    r2l = hocbf_row_linear(lf, g, [0.4, 2.0])
    assert np.allclose(r2.b, r2l.b) and np.allclose(r2.a, r2l.a)
    # m = 3: (d/dt + k1)(d/dt + k2)(d/dt + k3) b
    lf3 = [RNG.normal(size=N) for _ in range(4)]
    k = [0.5, 1.0, 3.0]
    r3 = hocbf_row(lf3, g, [ClassK.linear(x) for x in k])
    e1, e2, e3 = sum(k), k[0] * k[1] + k[0] * k[2] + k[1] * k[2], k[0] * k[1] * k[2]
    assert np.allclose(r3.b, lf3[3] + e1 * lf3[2] + e2 * lf3[1] + e3 * lf3[0])
    with pytest.raises(ValueError, match="m <= 2"):
        hocbf_row(lf3, g, [ClassK(1, 2), ClassK(1, 2), ClassK(1, 2)])
    with pytest.raises(ValueError, match="penalty p"):
        ClassK(0.0)


def _check_row_by_fd(row, hfun, f, x, u, k) -> None:
    """a u <= b must be exactly  h' + k h >= 0  (i.e. b - a u = h' + k h)."""
    hdot = _ddt(hfun, f, x, u, 1e-5)
    assert np.allclose(row.b - row.a * u, hdot + k * hfun(x), rtol=1e-6, atol=1e-6)
    assert np.allclose(row.h, hfun(x))


def test_traffic_rows_by_finite_differences() -> None:
    phi, delta, k = 1.8, 7.5, 0.9
    # state: x_i, v_i, x_l, v_l (the other vehicle cruises); u acts on i
    x = np.stack([RNG.uniform(1, 300, N), RNG.uniform(2, 20, N),
                  RNG.uniform(20, 400, N), RNG.uniform(0, 20, N)])
    u = RNG.uniform(-3, 3, N)

    def f(s: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.stack([s[1], u, s[3], 0 * u])

    row = rear_end_row(x[2] - x[0], x[1], x[3], phi, delta, k)
    _check_row_by_fd(row, lambda s: s[2] - s[0] - phi * s[1] - delta, f, x, u, k)

    L_ik, L_jk = 350.0, 420.0
    for scale in (True, False):
        def h_lat(s: np.ndarray, scale: bool = scale) -> np.ndarray:
            d = delta * s[0] / L_ik if scale else delta
            return (L_ik - s[0]) - (L_jk - s[2]) - phi * s[0] / L_ik * s[1] - d

        row = lateral_row(L_ik - x[0], L_jk - x[2], x[0], L_ik, x[1], x[3], phi, delta, k,
                          scale_delta=scale)
        _check_row_by_fd(row, h_lat, f, x, u, k)
        assert np.allclose(row.a, phi * x[0] / L_ik)

    _check_row_by_fd(speed_max_row(x[1], 25.0, k), lambda s: 25.0 - s[1], f, x, u, k)
    _check_row_by_fd(speed_min_row(x[1], 1.0, k), lambda s: s[1] - 1.0, f, x, u, k)
    # curve: d_to_turn = 320 - x_i > 0 shrinks at rate v_i
    a_c, v_lim = 1.5, 8.0
    before = x[0] < 320
    row = curve_speed_row(x[1], v_lim, np.maximum(320 - x[0], 0), a_c, k)
    _check_row_by_fd(
        type(row)(row.a[before], row.b[before], row.h[before]),
        lambda s: v_lim**2 - s[1] ** 2 + 2 * a_c * (320 - s[0]),
        f, x[:, before], u[before], k,
    )
    on = curve_speed_row(x[1], v_lim, 0.0 * x[0], a_c, k)  # on the curve: d stays 0
    assert np.allclose(on.b - on.a * u, -2 * x[1] * u + k * (v_lim**2 - x[1] ** 2))


def test_clf_row() -> None:
    v = RNG.uniform(0, 20, N)
    v_ref = RNG.uniform(0, 20, N)
    u_ref = RNG.uniform(-2, 2, N)
    u = RNG.uniform(-3, 3, N)
    eps = 10.0
    a_u, b, V = np.vectorize(barriers.clf)(v, v_ref, u_ref, eps)
    # 2 (v - v_ref)(u - u_ref) + eps V <= s, as the row a_u u - s <= b
    lhs = 2 * (v - v_ref) * (u - u_ref) + eps * (v - v_ref) ** 2
    s = RNG.uniform(-5, 5, N)
    assert np.array_equal(a_u * u - s <= b + 1e-12, lhs <= s + 1e-12)
    assert np.allclose(a_u * u - s - b, lhs - s)
    assert np.allclose(V, (v - v_ref) ** 2)


def test_example_2_2_rear_end() -> None:
    """Example 2.2: v_p - v - 1.8 u + alpha(z - 1.8 v - l0) >= 0 with alpha linear."""
    z, v, vp = 60.0, 15.0, 12.0
    row = rear_end_row(z, v, vp, 1.8, 10.0, 1.0)
    u = -0.7
    assert float(row.b - row.a * u) == pytest.approx(vp - v - 1.8 * u + (z - 1.8 * v - 10.0))


def test_lateral_feasibility_and_stopping_rows_by_finite_differences() -> None:
    """Each row is h' + k h >= 0 of its own h, checked along the double-integrator flow."""
    rng = np.random.default_rng(3)
    phi, delta, k, k_f, L, dt = 1.8, 7.5, 1.0, 0.7, 400.0, 1e-6
    for _ in range(20):
        x_i, v_i, u_i = rng.uniform(1, 300), rng.uniform(2, 20), rng.uniform(-3, 3)
        x_j, v_j, a_j = rng.uniform(1, 300), rng.uniform(2, 20), rng.uniform(-3, 3)
        sigma = rng.uniform(0, 10)

        def psi(xi, vi, xj, vj, sigma=sigma, a_j=a_j):
            return lateral_feasibility_row(L - xi, L - xj, xi, L, vi, vj, a_j, phi, delta, k,
                                           k_f, sigma=sigma).h

        h0 = psi(x_i, v_i, x_j, v_j)
        h1 = psi(x_i + v_i * dt, v_i + u_i * dt, x_j + v_j * dt, v_j + a_j * dt)
        row = lateral_feasibility_row(L - x_i, L - x_j, x_i, L, v_i, v_j, a_j, phi, delta, k,
                                      k_f, sigma=sigma)
        # row: a u <= b  <=>  h' + k_f h >= 0, with h' = (b - k_f h) - a u
        assert (h1 - h0) / dt == pytest.approx(row.b - k_f * row.h - row.a * u_i, rel=1e-4,
                                               abs=1e-4)
        # psi >= 0 makes the weak-authority lateral row satisfiable by every u <= 0.
        lat = lateral_row(L - x_i, L - x_j, x_i, L, v_i, v_j, phi, delta, k, sigma=sigma)
        assert lat.b == pytest.approx(row.h)

        gap = rng.uniform(5, 80)
        s0 = stopping_row(gap, v_i, v_j, a_j, -3.0, delta, 0.1, k)
        s1 = stopping_row(gap + (v_j - v_i) * dt, v_i + u_i * dt, v_j + a_j * dt, a_j, -3.0,
                          delta, 0.1, k)
        assert (s1.h - s0.h) / dt == pytest.approx(s0.b - k * s0.h - s0.a * u_i, rel=1e-4,
                                                   abs=1e-4)
        # Compatible with the bounds: on its safe set, full braking satisfies it whatever
        # the leader does within the same bounds.
        if s0.h >= 0:
            worst = stopping_row(gap, v_i, v_j, -3.0, -3.0, delta, 0.1, k)
            assert worst.a * -3.0 <= worst.b + 1e-9


def _inside(sg, d_i, d_j, x_i, L, v_i, v_j, a_j, phi, delta, k, k_f, u_entry, scale) -> bool:
    """Both lateral safe sets with relaxation ``sg``: psi >= 0 and braking at u_entry
    satisfies the feasibility row."""
    _, psi, _, D = barriers.lateral(d_i, d_j, x_i, L, v_i, v_j, sg, phi, delta, k, scale)
    a, b, _ = barriers.lateral_feasibility(psi, D, x_i, L, v_i, a_j, sg, phi, delta, k, k_f,
                                           scale)
    return psi >= -1e-9 and a * u_entry <= b + 1e-9


def test_entry_relaxation_is_the_smallest_sigma_inside_both_safe_sets() -> None:
    """With sigma = entry_relaxation(...) the lateral feasibility barrier psi is >= 0 and
    the feasibility row admits braking at u_entry; any smaller sigma breaks one of them
    (unless sigma = 0: nothing was relaxed)."""
    rng = np.random.default_rng(8)
    phi, delta, k, k_f, u_entry = 1.8, 7.5, 1.0, 1.0, -1.5
    relaxed = 0
    for _ in range(400):
        L = rng.uniform(100, 400)
        x_i = rng.uniform(0, 0.3 * L)
        v_i, v_j, a_j = rng.uniform(5, 20), rng.uniform(0, 20), rng.uniform(-3, 3)
        d_j = L - x_i - rng.uniform(-20, 40)  # the predecessor a little ahead or behind
        args = (L - x_i, d_j, x_i, L, v_i, v_j, a_j, phi, delta, k, k_f, u_entry, True)
        sigma = barriers.entry_relaxation(*args[:7], barriers.LateralCBF(phi, delta, k, k_f, True),
                                          u_entry)
        assert sigma >= 0

        if sigma > 0:
            relaxed += 1
            assert _inside(sigma, *args)
            assert not _inside(sigma * (1 - 1e-6) - 1e-6, *args)
    assert relaxed > 20
