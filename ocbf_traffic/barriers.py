"""Control barrier and control Lyapunov function rows, vectorised over vehicles.

Every constraint becomes a row ``a * u <= b`` in the scalar control ``u`` (one row per
vehicle, arrays of shape ``(n,)``), ready for :mod:`ocbf_traffic.qp`.

- :func:`hocbf_row` composes the HOCBF condition of Def. 3.3 / eq. (3.8) for relative degree
  ``m = 1`` or ``2`` from the Lie derivatives a constraint supplies, with class-K functions
  ``p_i * alpha_i`` (penalty factors ``p_i`` of eq. (4.1)). Linear class-K functions also
  work for any ``m`` (:func:`hocbf_row_linear`).
- :func:`clf_row` / :func:`clf_row_generic` give the relaxed CLF row of eq. (2.20)/(2.21).
- The traffic constraints of the brief (Sect. 4, 5) are small functions whose code reads
  like the math: :func:`rear_end_row`, :func:`lateral_row`, :func:`speed_max_row`,
  :func:`speed_min_row`, :func:`curve_speed_row`.

Sign convention: the book writes a CBF condition ``L_f b + L_g b u + alpha(b) >= 0``; here it
is ``(-L_g b) u <= L_f b + alpha(b)``, i.e. ``a = -L_g b`` and ``b_row = L_f b + alpha(b)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "ClassK",
    "ClfRow",
    "Row",
    "clf_row",
    "clf_row_generic",
    "curve_speed_row",
    "hocbf_row",
    "hocbf_row_linear",
    "lateral_entry_relaxation",
    "lateral_feasibility_row",
    "lateral_row",
    "rear_end_row",
    "speed_max_row",
    "stopping_row",
    "speed_min_row",
]


class Row(NamedTuple):
    """One CBF row per vehicle: ``a * u <= b``; ``h`` is the barrier value (the margin)."""

    a: FloatArray
    b: FloatArray
    h: FloatArray


class ClfRow(NamedTuple):
    """Relaxed CLF row per vehicle: ``a_u * u + a_s * s <= b``; ``V`` is the CLF value."""

    a_u: FloatArray
    a_s: FloatArray
    b: FloatArray
    V: FloatArray


def _arr(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=float)


@dataclass(frozen=True)
class ClassK:
    """Extended class-K function ``alpha(h) = p * sign(h) |h|^power`` (``p`` = penalty, eq. 4.1).

    ``power = 1`` is the linear function ``p h``; ``power = 2`` with ``h >= 0`` is the book's
    quadratic ``p h^2`` (Example 3.2). The odd extension keeps it strictly increasing for
    ``h < 0`` (after an inter-sampling violation).
    """

    p: float = 1.0
    power: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.p) and self.p > 0):
            raise ValueError(f"class-K penalty p must be finite and > 0, got {self.p!r}")
        if not (np.isfinite(self.power) and self.power >= 1):
            raise ValueError(f"class-K power must be finite and >= 1, got {self.power!r}")

    @classmethod
    def linear(cls, p: float = 1.0) -> ClassK:
        """``alpha(h) = p h``."""
        return cls(p=p, power=1.0)

    def __call__(self, h: ArrayLike) -> FloatArray:
        h = _arr(h)
        if self.power == 1.0:
            return self.p * h
        return self.p * np.sign(h) * np.abs(h) ** self.power

    def derivative(self, h: ArrayLike) -> FloatArray:
        """``d alpha / dh`` (needed for the chain rule in ``O(b)`` of eq. 3.8)."""
        h = _arr(h)
        if self.power == 1.0:
            return np.full_like(h, self.p)
        return self.p * self.power * np.abs(h) ** (self.power - 1.0)


def hocbf_row(
    lf: Sequence[ArrayLike], lglf: ArrayLike, alphas: Sequence[ClassK]
) -> Row:
    """HOCBF row (eq. 3.8) of a time-invariant constraint ``b(x) >= 0`` of relative degree m.

    ``lf = [b, L_f b, ..., L_f^m b]`` (length ``m + 1``), ``lglf = L_g L_f^{m-1} b`` and
    ``alphas = [alpha_1, ..., alpha_m]`` (penalties included). With ``psi_0 = b`` and
    ``psi_i = psi_{i-1}' + alpha_i(psi_{i-1})`` the condition ``psi_m >= 0`` reads

        L_f^m b + L_g L_f^{m-1} b u + O(b) + alpha_m(psi_{m-1}) >= 0,

    implemented for ``m = 1`` and ``m = 2`` with any :class:`ClassK` (for ``m = 2``,
    ``O(b) = alpha_1'(b) L_f b``). Returns ``Row(a, b, h)`` with ``h = b(x)``.
    """
    m = len(alphas)
    if len(lf) != m + 1:
        raise ValueError(f"need m + 1 = {m + 1} Lie derivatives [b, L_f b, ...], got {len(lf)}")
    b0 = _arr(lf[0])
    g = _arr(lglf)
    if m == 1:
        rhs = _arr(lf[1]) + alphas[0](b0)
    elif m == 2:
        psi1 = _arr(lf[1]) + alphas[0](b0)
        rhs = _arr(lf[2]) + alphas[0].derivative(b0) * _arr(lf[1]) + alphas[1](psi1)
    elif all(k.power == 1.0 for k in alphas):
        return hocbf_row_linear(lf, g, [k.p for k in alphas])
    else:
        raise ValueError(f"nonlinear class-K functions are implemented for m <= 2, got m = {m}")
    return Row(a=-g, b=rhs, h=b0)


def hocbf_row_linear(lf: Sequence[ArrayLike], lglf: ArrayLike, gains: Sequence[float]) -> Row:
    """HOCBF row for linear class-K functions ``alpha_i(h) = k_i h``, any relative degree m.

    Then ``psi_m = prod_i (d/dt + k_i) b = sum_j e_{m-j}(k) b^{(j)}`` with ``e_r`` the
    elementary symmetric polynomials of the gains (the exponential CBF of Remark 3.3), and
    ``b^{(m)} = L_f^m b + L_g L_f^{m-1} b u``.
    """
    m = len(gains)
    if len(lf) != m + 1:
        raise ValueError(f"need m + 1 = {m + 1} Lie derivatives [b, L_f b, ...], got {len(lf)}")
    # Coefficients of prod (s + k_i): e[r] multiplies s^(m - r).
    e = np.array([1.0])
    for k in gains:
        if not (np.isfinite(k) and k > 0):
            raise ValueError(f"class-K gain must be finite and > 0, got {k!r}")
        e = np.convolve(e, [1.0, k])
    rhs = sum(e[m - j] * _arr(lf[j]) for j in range(m + 1))
    return Row(a=-_arr(lglf), b=np.asarray(rhs, dtype=float), h=_arr(lf[0]))


def clf_row_generic(V: ArrayLike, lfv: ArrayLike, lgv: ArrayLike, eps: float) -> ClfRow:
    """Relaxed CLF row of eq. (2.20): ``L_f V + L_g V u + eps V <= s``.

    As a row in ``(u, s)``: ``L_g V * u - s <= -L_f V - eps V``.
    """
    V = _arr(V)
    return ClfRow(a_u=_arr(lgv) + 0.0 * V, a_s=np.full_like(V, -1.0), b=-_arr(lfv) - eps * V, V=V)


def clf_row(v: ArrayLike, v_ref: ArrayLike, u_ref: ArrayLike, eps: float) -> ClfRow:
    """Speed-tracking CLF ``V = (v - v_ref)^2`` with ``v_ref' = u_ref`` (brief, Sect. 5).

    ``V' = 2 (v - v_ref)(u - u_ref)``; the row ``2 (v - v_ref)(u - u_ref) + eps V <= s`` is
    returned as ``a_u u + a_s s <= b`` with ``a_u = 2 (v - v_ref)``, ``a_s = -1``.
    """
    e = _arr(v) - _arr(v_ref)
    V = e**2
    return clf_row_generic(V, lfv=-2.0 * e * _arr(u_ref), lgv=2.0 * e, eps=eps)


# --- the traffic constraints (brief, Sect. 4); all relative degree 1 in u, linear class K ---


def rear_end_row(
    gap: ArrayLike, v: ArrayLike, v_leader: ArrayLike, phi: float, delta: float, k: ArrayLike
) -> Row:
    """Rear-end safety ``b = gap - phi v - delta >= 0`` (gap = x_leader - x, front to front).

    ``b' = v_leader - v - phi u``, so ``b' + k b >= 0`` is ``phi u <= v_leader - v + k b``.
    """
    v = _arr(v)
    b_re = _arr(gap) - phi * v - delta
    return Row(a=np.full_like(b_re, phi), b=_arr(v_leader) - v + _arr(k) * b_re, h=b_re)


def stopping_row(
    gap: ArrayLike, v: ArrayLike, v_leader: ArrayLike, a_leader: ArrayLike, u_brake: float,
    delta: float, phi_s: float, k: ArrayLike
) -> Row:
    """Rear-end safety that stays feasible under bounded braking (the rear-end constraint's
    feasibility constraint, in the spirit of the book's Sect. 4.2).

    ``b = gap - delta - phi_s v - (v^2 - v_l^2) / (2 |u_brake|) >= 0``: if the leader brakes
    as hard as it can, the follower braking as hard after ``phi_s`` still stops behind it.
    With the plain rear-end CBF alone a leader braking at ``u_min`` can leave the follower
    no admissible control (measured: merging at 1500 veh/h). ``b' = v_l - v - phi_s u -
    (v u - v_l a_l)/|u_brake|``, so the row is
    ``(phi_s + v/|u_brake|) u <= v_l - v + v_l a_l / |u_brake| + k b``; at ``u = u_brake``
    and ``a_l >= u_brake`` it holds whenever ``b >= -phi_s |u_brake| / k``, so the set is
    compatible with the control bounds.
    """
    v, v_l = _arr(v), _arr(v_leader)
    ub = abs(float(u_brake))
    h = _arr(gap) - delta - phi_s * v - (v**2 - v_l**2) / (2.0 * ub)
    a = phi_s + v / ub  # (gap = inf without a leader: no 0 * inf here)
    return Row(a=a, b=v_l - v + v_l * _arr(a_leader) / ub + _arr(k) * h, h=h)


def lateral_row(
    d_i: ArrayLike,
    d_j: ArrayLike,
    x_i: ArrayLike,
    L_ik: ArrayLike,
    v_i: ArrayLike,
    v_j: ArrayLike,
    phi: float,
    delta: float,
    k: ArrayLike,
    scale_delta: bool = True,
    sigma: ArrayLike = 0.0,
) -> Row:
    """Lateral safety at conflict point k against conflict predecessor j.

    ``d_i = L_ik - x_i`` and ``d_j = L_jk - x_j`` are the distances to the conflict point
    (``d_j < 0`` once j has passed it). With ``Phi(x) = phi x / L_ik``, ``w = 1 - x_i/L_ik``:

        b = d_i - d_j - Phi(x_i) v_i - delta [* x_i / L_ik if scale_delta] + sigma w  >= 0
        b' = D - (phi x_i / L_ik) u,   D = v_j - v_i - (phi v_i^2 [+ delta v_i] + sigma v_i)/L_ik

    so the row is ``(phi x_i / L_ik) u <= D + k b``. At ``x_i = 0`` the coefficient on ``u``
    vanishes (``L_g b = 0``). ``sigma >= 0`` is the entry relaxation: it lowers the
    requirement near the CZ entry and vanishes at the CP (``w = 0``), where ``b`` is the
    plain terminal safe-merging constraint ``d_j <= -(phi v_i + delta)``.
    """
    x_i, L_ik, v_i, sigma = _arr(x_i), _arr(L_ik), _arr(v_i), _arr(sigma)
    Phi = phi * x_i / L_ik
    delta_term = delta * x_i / L_ik if scale_delta else delta + 0.0 * x_i
    h = _arr(d_i) - _arr(d_j) - Phi * v_i - delta_term + sigma * (1.0 - x_i / L_ik)
    rhs = _lateral_drift(v_i, v_j, L_ik, phi, delta, scale_delta, sigma) + _arr(k) * h
    return Row(a=Phi + 0.0 * h, b=rhs, h=h)


def _lateral_drift(v_i, v_j, L_ik, phi, delta, scale_delta, sigma) -> FloatArray:
    """``D``: the part of ``b'`` of :func:`lateral_row` that does not depend on ``u``."""
    dv = delta * v_i if scale_delta else 0.0 * v_i
    return _arr(v_j) - v_i - (phi * v_i**2 + dv + sigma * v_i) / L_ik


def lateral_feasibility_row(
    d_i: ArrayLike,
    d_j: ArrayLike,
    x_i: ArrayLike,
    L_ik: ArrayLike,
    v_i: ArrayLike,
    v_j: ArrayLike,
    a_j: ArrayLike,
    phi: float,
    delta: float,
    k: ArrayLike,
    k_f: ArrayLike,
    scale_delta: bool = True,
    sigma: ArrayLike = 0.0,
) -> Row:
    """Feasibility constraint of the lateral CBF (the idea of the book's Sect. 4.2).

    The lateral row ``(phi x/L) u <= psi`` with ``psi = D + k b`` has almost no authority near
    the CZ entry; as long as ``psi >= 0`` it is satisfied by every ``u <= 0``, so it stays
    compatible with the control bounds. ``psi`` has a full-authority derivative (``D``
    contains ``-v_i``), so ``psi >= 0`` is enforced as a CBF of its own:

        psi' = a_j - c u + k D,   c = 1 + (2 phi v_i [+ delta] + sigma)/L + k phi x_i/L
        row:  c u <= a_j + k D + k_f psi

    ``a_j`` is the predecessor's acceleration (measured, as in the V2V setting). The row's
    ``h`` is ``psi``.
    """
    x_i, L_ik, v_i, sigma = _arr(x_i), _arr(L_ik), _arr(v_i), _arr(sigma)
    lat = lateral_row(d_i, d_j, x_i, L_ik, v_i, v_j, phi, delta, k, scale_delta, sigma)
    D = _lateral_drift(v_i, v_j, L_ik, phi, delta, scale_delta, sigma)
    psi = lat.b  # D + k b
    dl = delta if scale_delta else 0.0
    c = 1.0 + (2.0 * phi * v_i + dl + sigma) / L_ik + _arr(k) * phi * x_i / L_ik
    return Row(a=c, b=_arr(a_j) + _arr(k) * D + _arr(k_f) * psi, h=psi)


def lateral_entry_relaxation(
    d_i: ArrayLike,
    d_j: ArrayLike,
    x_i: ArrayLike,
    L_ik: ArrayLike,
    v_i: ArrayLike,
    v_j: ArrayLike,
    a_j: ArrayLike,
    phi: float,
    delta: float,
    k: float,
    k_f: float,
    u_entry: float,
    scale_delta: bool = True,
) -> FloatArray:
    """Smallest ``sigma >= 0`` that puts a CAV inside both lateral safe sets when the pair forms.

    A CAV that enters faster than a predecessor just ahead of it starts outside the set
    ``psi >= 0``: no admissible control can satisfy the rows then. ``sigma`` relaxes ``b``
    by ``sigma (1 - x/L)`` (nothing at the CP) just enough that ``psi >= 0`` and that the
    feasibility row is met with braking ``u_entry <= 0``. Both conditions are linear in
    ``sigma``; where relaxing cannot help (close to the CP) the result is 0.
    """
    x_i, L_ik, v_i = _arr(x_i), _arr(L_ik), _arr(v_i)
    b0 = lateral_row(d_i, d_j, x_i, L_ik, v_i, v_j, phi, delta, k, scale_delta).h
    D0 = _lateral_drift(v_i, v_j, L_ik, phi, delta, scale_delta, 0.0)
    w = 1.0 - x_i / L_ik
    dl = delta if scale_delta else 0.0
    c0 = 1.0 + (2.0 * phi * v_i + dl) / L_ik + k * phi * x_i / L_ik
    # psi(sigma) = D0 + k b0 + sigma (k w - v/L) >= 0
    den1 = k * w - v_i / L_ik
    need1 = -(D0 + k * b0)
    # a_j + k D + k_f psi >= c u_entry, with D = D0 - sigma v/L, c = c0 + sigma/L
    den2 = k_f * (k * w - v_i / L_ik) - k * v_i / L_ik - u_entry / L_ik
    need2 = c0 * u_entry - _arr(a_j) - k * D0 - k_f * (D0 + k * b0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = np.where(den1 > 0, need1 / den1, 0.0)
        s2 = np.where(den2 > 0, need2 / den2, 0.0)
    return np.maximum(0.0, np.maximum(s1, s2))


def speed_max_row(v: ArrayLike, v_max: ArrayLike, k: ArrayLike) -> Row:
    """``b = v_max - v >= 0``: ``b' = -u``, row ``u <= k b``."""
    h = _arr(v_max) - _arr(v)
    return Row(a=np.ones_like(h), b=_arr(k) * h, h=h)


def speed_min_row(v: ArrayLike, v_min: ArrayLike, k: ArrayLike) -> Row:
    """``b = v - v_min >= 0``: ``b' = u``, row ``-u <= k b``."""
    h = _arr(v) - _arr(v_min)
    return Row(a=-np.ones_like(h), b=_arr(k) * h, h=h)


def curve_speed_row(
    v: ArrayLike, v_lim: ArrayLike, d_to_turn: ArrayLike, a_c: float, k: ArrayLike
) -> Row:
    """Comfort speed before and on a turn: ``b = v_lim^2 - v^2 + 2 a_c d_to_turn >= 0``.

    Before the curve ``d_to_turn > 0`` shrinks at rate ``v``: ``b' = -2 v u - 2 a_c v`` and
    the row is ``2 v u <= -2 a_c v + k b`` (at most ``a_c`` of braking is then needed to
    arrive at ``v_lim``). On the curve ``d_to_turn = 0`` stays 0, the ``a_c`` term drops and
    the row is the plain speed limit ``2 v u <= k b``.
    """
    v, d = _arr(v), _arr(d_to_turn)
    h = _arr(v_lim) ** 2 - v**2 + 2.0 * a_c * d
    approaching = d > 0
    rhs = np.where(approaching, -2.0 * a_c * v, 0.0) + _arr(k) * h
    return Row(a=2.0 * v + 0.0 * h, b=rhs, h=h)
