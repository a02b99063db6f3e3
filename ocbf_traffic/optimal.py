"""Unconstrained time-and-energy optimal control of the double integrator (brief, Sect. 3).

Each CAV minimises ``J = beta*(tf - t0) + int 1/2 u^2 dt`` over a distance ``L`` from speed
``v0``, with ``x' = v, v' = u``. Pontryagin gives a linear control ``u = a*t + b``; with free
terminal speed (``u(tf) = 0``) and free terminal time (``H = 0``) the travel time ``tau``
solves the quartic ``2 beta tau^4 - 3 v0^2 tau^2 + 12 v0 L tau - 9 L^2 = 0``.

Everything is vectorised: one call handles every vehicle that enters in a step. Times are
measured from the vehicle's entry (``t = 0`` at ``x = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "Trajectory",
    "beta_from_alpha",
    "fixed_time",
    "unconstrained",
]


def _check(name: str, value: FloatArray, *, lower: float, strict: bool) -> None:
    """Raise ``ValueError`` naming the first bad element of ``value``."""
    bad = ~np.isfinite(value) | ((value <= lower) if strict else (value < lower))
    if np.any(bad):
        idx = np.argwhere(bad)[0]
        where = f" at index {tuple(int(i) for i in idx)}" if value.ndim else ""
        rel = ">" if strict else ">="
        raise ValueError(
            f"{name} must be finite and {rel} {lower:g}, got {value[tuple(idx)]!r}{where}"
        )


@dataclass(frozen=True)
class Trajectory:
    """Linear-control trajectories ``u(t) = a t + b`` on ``[0, tf]``, one per vehicle.

    After ``tf`` the reference holds the terminal speed (``u = 0``, ``v = v_final``, ``x``
    continues linearly). All fields are arrays of the broadcast input shape (0-d for scalars).
    """

    a: FloatArray
    b: FloatArray
    v0: FloatArray
    tf: FloatArray
    v_final: FloatArray
    x_final: FloatArray
    beta: FloatArray
    cost: FloatArray

    def _t(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        t = np.asarray(t, dtype=float)
        if np.any(t < 0) or not np.all(np.isfinite(t)):
            raise ValueError("t must be finite and >= 0 (time since entry)")
        # tc: time clipped to the control interval; the rest is cruising at v_final.
        return t, np.minimum(t, self.tf)

    def u(self, t: ArrayLike) -> FloatArray:
        """Acceleration at time ``t`` since entry (0 after ``tf``)."""
        t, tc = self._t(t)
        return np.where(t <= self.tf, self.a * tc + self.b, 0.0)

    def v(self, t: ArrayLike) -> FloatArray:
        """Speed at time ``t`` since entry."""
        _, tc = self._t(t)
        return self.v0 + self.b * tc + 0.5 * self.a * tc**2

    def x(self, t: ArrayLike) -> FloatArray:
        """Distance travelled at time ``t`` since entry."""
        t, tc = self._t(t)
        x_c = self.v0 * tc + 0.5 * self.b * tc**2 + self.a * tc**3 / 6.0
        return x_c + self.v_final * (t - tc)


def _solve_s(kappa: FloatArray) -> FloatArray:
    """Root in (0, 1] of ``g(s) = 2 kappa s^4 - 3 s^2 + 12 s - 9`` (``s = tau v0 / L``).

    ``g(0) = -9 < 0 <= 2 kappa = g(1)`` and ``g'(s) = 8 kappa s^3 - 6 s + 12 > 0`` on [0, 1],
    so the root is unique there: safeguarded Newton (bisection when a step leaves the
    bracket) converges for every ``kappa >= 0``.
    """
    # Good start: 1 - kappa/3 for small kappa, (4.5/kappa)^(1/4) for large kappa.
    with np.errstate(divide="ignore"):
        s = np.minimum(1.0 - np.minimum(kappa, 1.0) / 3.0, (4.5 / kappa) ** 0.25)
    return _solve_s_numpy(kappa, s)


#: Newton iterations cap and relative step tolerance of the root finder. Each element stops
#: when its Newton step is below the tolerance (about 5-8 iterations); the step is taken
#: before the bracket test, so round-off at the root never throws it back to a bisection.
_MAX_ITER = 100
_TOL = 1e-15


def _solve_s_numpy(kappa: FloatArray, s: FloatArray) -> FloatArray:
    """The vectorised safeguarded Newton iteration of :func:`_solve_s` from start ``s``."""
    shape = np.shape(kappa)
    kappa = np.ravel(kappa)
    s = np.array(s, dtype=float).ravel()
    lo = np.zeros_like(kappa)
    hi = np.ones_like(kappa)
    live = np.arange(kappa.shape[0])  # elements still iterating
    for _ in range(_MAX_ITER):
        if live.size == 0:
            break
        si, k = s[live], kappa[live]
        s2 = si * si
        g = ((2.0 * k * s2 - 3.0) * si + 12.0) * si - 9.0
        dg = (8.0 * k * s2 - 6.0) * si + 12.0
        with np.errstate(invalid="ignore", divide="ignore"):
            step = g / dg
        done = (g == 0) | ((step <= _TOL * si) & (-step <= _TOL * si))
        conv = done & (g != 0)
        s[live[conv]] = si[conv] - step[conv]
        go = ~done
        live, si, g, step = live[go], si[go], g[go], step[go]
        lo[live] = np.where(g < 0, si, lo[live])
        hi[live] = np.where(g < 0, hi[live], si)
        s_new = si - step
        out = (s_new <= lo[live]) | (s_new >= hi[live])
        s[live] = np.where(out, 0.5 * (lo[live] + hi[live]), s_new)
    return s.reshape(shape)


def unconstrained(L: ArrayLike, v0: ArrayLike, beta: ArrayLike) -> Trajectory:
    """Time-and-energy optimal trajectory over distance ``L`` from speed ``v0``.

    Free terminal time and speed; ``L``, ``v0``, ``beta`` broadcast (arrays of entering
    vehicles). Returns a :class:`Trajectory` with ``tf`` (travel time), ``v_final``,
    ``cost = beta tf + int 1/2 u^2 dt`` and ``u/v/x(t)``.

    Raises ``ValueError`` for non-finite input, ``L <= 0``, ``v0 < 0``, ``beta < 0``, or
    ``v0 = beta = 0`` (no finite travel time).
    """
    L, v0, beta = np.broadcast_arrays(*(np.asarray(z, dtype=float) for z in (L, v0, beta)))
    _check("L", L, lower=0.0, strict=True)
    _check("v0", v0, lower=0.0, strict=False)
    _check("beta", beta, lower=0.0, strict=False)
    both_zero = (v0 == 0) & (beta == 0)
    if np.any(both_zero):
        idx = tuple(int(i) for i in np.argwhere(both_zero)[0])
        raise ValueError(
            f"v0 = 0 and beta = 0 together give no finite travel time (at index {idx}); "
            "need v0 > 0 or beta > 0"
        )
    # Scaled quartic: tau = s L / v0, kappa = beta L^2 / v0^4 (kappa = 0 is pure cruising).
    # For huge kappa (v0 ~ 0) the v0 = 0 closed form tau = (9 L^2 / (2 beta))^(1/4) is the
    # better start; Newton on the unscaled quartic then polishes both branches.
    with np.errstate(over="ignore", divide="ignore"):
        kappa = np.where(v0 > 0, beta * L**2 / np.where(v0 > 0, v0, 1.0) ** 4, np.inf)
    scaled = kappa <= 1e12
    s = _solve_s(np.where(scaled, kappa, 0.0))
    with np.errstate(divide="ignore"):
        tau_big = (9.0 * L**2 / (2.0 * beta)) ** 0.25
        tau = np.where(scaled, s * L / np.where(scaled, v0, 1.0), tau_big)
    for _ in range(6):
        f = ((2 * beta * tau**2 - 3 * v0**2) * tau + 12 * v0 * L) * tau - 9 * L**2
        df = (8 * beta * tau**2 - 6 * v0**2) * tau + 12 * v0 * L
        tau = tau - np.where(df > 0, f / np.where(df > 0, df, 1.0), 0.0)
    v_final = 0.5 * (v0 + np.sqrt(v0**2 + 2.0 * beta * tau**2))
    b = beta * tau / v_final  # u(0)
    a = -beta / v_final  # u decays linearly to 0 at tf
    cost = beta * tau + beta**2 * tau**3 / (6.0 * v_final**2)
    return Trajectory(a=a, b=b, v0=v0, tf=tau, v_final=v_final, x_final=L, beta=beta, cost=cost)


def fixed_time(
    L: ArrayLike,
    v0: ArrayLike,
    tf: ArrayLike,
    v_final: ArrayLike | None = None,
    beta: ArrayLike = 0.0,
) -> Trajectory:
    """Energy-optimal trajectory reaching ``L`` at a fixed time ``tf`` (e.g. set by a sequencer).

    With ``v_final=None`` the terminal speed is free (``u(tf) = 0``); otherwise it is fixed.
    The conditions are linear in the coefficients of ``u = a t + b``. ``beta`` only enters
    the reported ``cost = beta tf + int 1/2 u^2 dt`` (the time is not a decision here).
    """
    L, v0, tf, beta = np.broadcast_arrays(
        *(np.asarray(z, dtype=float) for z in (L, v0, tf, beta))
    )
    _check("L", L, lower=0.0, strict=True)
    _check("v0", v0, lower=0.0, strict=False)
    _check("tf", tf, lower=0.0, strict=True)
    _check("beta", beta, lower=0.0, strict=False)
    rem = L - v0 * tf  # distance to make up relative to cruising
    if v_final is None:
        # x(tf) = L and a tf + b = 0:  b tf^2 / 3 = rem.
        b = 3.0 * rem / tf**2
        a = -b / tf
    else:
        vf = np.broadcast_to(np.asarray(v_final, dtype=float), L.shape)
        _check("v_final", vf, lower=0.0, strict=False)
        dv = vf - v0
        # a tf^2/2 + b tf = dv ; a tf^3/6 + b tf^2/2 = rem  (solved in closed form)
        a = 12.0 * (dv * tf / 2.0 - rem) / tf**3
        b = (dv - 0.5 * a * tf**2) / tf
    vf_out = v0 + b * tf + 0.5 * a * tf**2
    energy = 0.5 * (a**2 * tf**3 / 3.0 + a * b * tf**2 + b**2 * tf)
    return Trajectory(
        a=a, b=b, v0=v0, tf=tf, v_final=vf_out, x_final=L, beta=beta, cost=beta * tf + energy
    )


def beta_from_alpha(alpha: ArrayLike, u_min: float, u_max: float) -> FloatArray | float:
    """Weight ``beta = alpha max(u_max^2, u_min^2) / (2 (1 - alpha))`` of the travel time.

    ``alpha`` in [0, 1) trades time (alpha -> 1) against energy (alpha = 0).
    """
    a = np.asarray(alpha, dtype=float)
    bad = ~np.isfinite(a) | (a < 0) | (a >= 1)
    if np.any(bad):
        raise ValueError(f"alpha must be in [0, 1), got {a[bad].ravel()[0]!r}")
    for name, val in (("u_min", u_min), ("u_max", u_max)):
        if not np.isfinite(val):
            raise ValueError(f"{name} must be finite, got {val!r}")
    out = a * max(u_max**2, u_min**2) / (2.0 * (1.0 - a))
    return float(out) if out.ndim == 0 else out
