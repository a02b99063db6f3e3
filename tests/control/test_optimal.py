"""Unconstrained optimal control: against a direct transcription and its own conditions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from ocbf_traffic.control.optimal import beta_from_alpha, fixed_time, unconstrained

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(16)


def _direct(L: float, v0: float, beta: float, tf_guess: float) -> tuple[float, float]:
    """Direct transcription: decision variables tf and a cubic u(t) = sum c_k (t/tf)^k.

    Minimise beta tf + int 1/2 u^2 (Gauss-Legendre) subject to x(tf) = L, x(tf) computed by
    quadrature of v. No use of the quartic, Pontryagin or H = 0: the family contains
    non-linear controls, so a better non-linear optimum would show up as a lower cost.
    """

    def parts(z: np.ndarray) -> tuple[float, float, float]:
        tf, c = z[0], z[1:]
        s = 0.5 * (GL_NODES + 1.0)  # nodes on [0, 1]
        w = 0.5 * GL_WEIGHTS
        u = np.polyval(c[::-1], s)
        # v(s tf) = v0 + tf * int_0^s u; closed form of the polynomial integral
        ci = np.concatenate([[0.0], c / np.arange(1, c.size + 1)])
        v = v0 + tf * np.polyval(ci[::-1], s)
        x_end = tf * np.sum(w * v)
        energy = tf * np.sum(w * 0.5 * u**2)
        return tf, x_end, energy

    def cost(z: np.ndarray) -> float:
        tf, _, energy = parts(z)
        return beta * tf + energy

    cons = [{"type": "eq", "fun": lambda z: (parts(z)[1] - L) / L}]
    z0 = np.array([tf_guess * 1.1, 0.5, 0.0, 0.0, 0.0])
    res = minimize(
        cost, z0, method="SLSQP", constraints=cons, bounds=[(1e-3, None)] + [(None, None)] * 4,
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success, res.message
    return float(res.x[0]), float(res.fun)


def test_reference_point() -> None:
    r = unconstrained(400.0, 20.0, 1.0)
    assert r.tf == pytest.approx(16.870, abs=1e-3)
    assert r.v_final == pytest.approx(25.57, abs=1e-2)


@pytest.mark.parametrize("L", [50.0, 400.0, 2000.0])
@pytest.mark.parametrize("v0", [0.0, 5.0, 20.0])
@pytest.mark.parametrize("beta", [0.1, 1.0, 5.0])
def test_matches_direct_transcription(L: float, v0: float, beta: float) -> None:
    r = unconstrained(L, v0, beta)
    tf_num, cost_num = _direct(L, v0, beta, float(r.tf))
    assert float(r.tf) == pytest.approx(tf_num, rel=1e-3)
    assert float(r.cost) == pytest.approx(cost_num, rel=1e-3)
    # the closed form is the optimum: the transcription cannot do better
    assert float(r.cost) <= cost_num * (1 + 1e-9)


@settings(max_examples=200, deadline=None)
@given(
    L=st.floats(1.0, 5000.0),
    v0=st.floats(0.0, 40.0),
    beta=st.floats(1e-4, 20.0),
)
def test_boundary_and_optimality_conditions(L: float, v0: float, beta: float) -> None:
    r = unconstrained(L, v0, beta)
    tf = float(r.tf)
    assert 0 < tf
    if v0 > 0:
        assert tf < L / v0 * (1 + 1e-12)
    assert float(r.x(tf)) == pytest.approx(L, rel=1e-9)
    assert float(r.v(0.0)) == pytest.approx(v0, abs=1e-12)
    assert abs(float(r.u(tf))) <= 1e-12 * max(1.0, abs(float(r.b)))
    assert float(r.v(tf)) == pytest.approx(float(r.v_final), rel=1e-12)
    # free terminal time: H = beta - b^2/2 + a c = 0 (c = v0)
    H = beta - 0.5 * float(r.b) ** 2 + float(r.a) * v0
    assert abs(H) <= 1e-9 * max(beta, 0.5 * float(r.b) ** 2)
    # quartic residual, scaled by its largest term
    q = 2 * beta * tf**4 - 3 * v0**2 * tf**2 + 12 * v0 * L * tf - 9 * L**2
    assert abs(q) <= 1e-9 * max(9 * L**2, 2 * beta * tf**4)
    # reported cost = beta tf + numerically integrated 1/2 u^2
    t = 0.5 * tf * (GL_NODES + 1)
    energy = 0.5 * tf * np.sum(GL_WEIGHTS * 0.5 * r.u(t) ** 2)
    assert float(r.cost) == pytest.approx(beta * tf + energy, rel=1e-10)


def test_edge_cases() -> None:
    cruise = unconstrained(400.0, 20.0, 0.0)
    assert float(cruise.tf) == pytest.approx(20.0, rel=1e-14)
    assert float(cruise.v_final) == 20.0 and float(cruise.u(3.0)) == 0.0
    tiny = unconstrained(400.0, 20.0, 1e-12)
    assert float(tiny.tf) == pytest.approx(20.0, rel=1e-9)
    # v0 = 0: 2 beta tau^4 = 9 L^2
    start = unconstrained(100.0, 0.0, 2.0)
    assert float(start.tf) == pytest.approx((9 * 100.0**2 / 4.0) ** 0.25, rel=1e-14)
    nearly = unconstrained(100.0, 1e-9, 2.0)
    assert float(nearly.tf) == pytest.approx(float(start.tf), rel=1e-6)
    # long and short distances stay accurate
    for L in (0.01, 1e6):
        r = unconstrained(L, 15.0, 0.5)
        assert float(r.x(r.tf)) == pytest.approx(L, rel=1e-10)


def test_vectorised_matches_scalar_and_after_tf() -> None:
    rng = np.random.default_rng(3)
    L = rng.uniform(10, 1000, 50)
    v0 = rng.uniform(0, 30, 50)
    beta = rng.uniform(0.01, 5, 50)
    r = unconstrained(L, v0, beta)
    assert r.tf.shape == (50,)
    for i in range(0, 50, 7):
        ri = unconstrained(L[i], v0[i], beta[i])
        assert float(ri.tf) == pytest.approx(r.tf[i], rel=1e-13)
        assert float(ri.cost) == pytest.approx(r.cost[i], rel=1e-13)
    # elementwise evaluation with t of the same shape, and broadcast (n, k) times
    t = r.tf + 5.0
    assert np.allclose(r.u(t), 0.0)
    assert np.allclose(r.v(t), r.v_final)
    assert np.allclose(r.x(t), L + 5.0 * r.v_final)
    grid = np.linspace(0, 1, 11)[None, :] * r.tf[:, None]
    rb = unconstrained(L[:, None], v0[:, None], beta[:, None])
    assert rb.x(grid).shape == (50, 11)
    assert np.allclose(rb.x(grid)[:, -1], L)
    # u decays linearly: a t + b, positive before tf for v0 < v_final
    assert np.all(np.diff(rb.u(grid), axis=1) <= 0)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((0.0, 10.0, 1.0), "L"),
        ((-5.0, 10.0, 1.0), "L"),
        ((100.0, -1.0, 1.0), "v0"),
        ((100.0, 10.0, -0.1), "beta"),
        ((np.nan, 10.0, 1.0), "L"),
        ((100.0, np.inf, 1.0), "v0"),
        ((100.0, 0.0, 0.0), "v0 = 0 and beta = 0"),
    ],
)
def test_invalid_input(args: tuple[float, float, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        unconstrained(*args)


def test_invalid_array_element_named() -> None:
    with pytest.raises(ValueError, match=r"v0 .*-2\.0.*index \(1,\)"):
        unconstrained([100.0, 100.0], [10.0, -2.0], 1.0)


def test_beta_from_alpha() -> None:
    assert beta_from_alpha(0.2, -3.0, 2.0) == pytest.approx(0.2 * 9 / (2 * 0.8))
    assert beta_from_alpha(0.0, -3.0, 3.0) == 0.0
    for bad in (1.0, -0.1, np.nan):
        with pytest.raises(ValueError, match="alpha"):
            beta_from_alpha(bad, -3.0, 3.0)


def test_fixed_time_variants() -> None:
    free = unconstrained(400.0, 12.0, 0.8)
    same = fixed_time(400.0, 12.0, free.tf, beta=0.8)  # free speed, the optimal tf
    assert float(same.a) == pytest.approx(float(free.a), rel=1e-10)
    assert float(same.b) == pytest.approx(float(free.b), rel=1e-10)
    assert float(same.cost) == pytest.approx(float(free.cost), rel=1e-10)
    # fixing tf elsewhere costs more (tf is optimal)
    for tf in (0.9 * float(free.tf), 1.1 * float(free.tf)):
        assert float(fixed_time(400.0, 12.0, tf, beta=0.8).cost) > float(free.cost)
    fixed = fixed_time([300.0, 300.0], [10.0, 15.0], [25.0, 18.0], v_final=[14.0, 17.0])
    assert np.allclose(fixed.x(fixed.tf), 300.0, rtol=1e-12)
    assert np.allclose(fixed.v(fixed.tf), [14.0, 17.0], rtol=1e-12)
    assert np.allclose(fixed.v(0.0), [10.0, 15.0])
    # energy-optimal with fixed ends: adding a correction that keeps x(tf) and v(tf)
    # (shifted Legendre P2: int p = 0 and int (1 - s) p = 0 on [0, 1]) costs more
    t = 0.5 * 25.0 * (GL_NODES + 1)
    u0 = fixed.a[0] * t + fixed.b[0]
    base = 0.5 * 25.0 * np.sum(GL_WEIGHTS * 0.5 * u0**2)
    s = t / 25.0
    pert = 6 * s**2 - 6 * s + 1
    worse = 0.5 * 25.0 * np.sum(GL_WEIGHTS * 0.5 * (u0 + 0.3 * pert) ** 2)
    assert worse > base
