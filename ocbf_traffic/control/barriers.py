"""Control barrier and control Lyapunov function rows.

Every constraint becomes a row ``a * u <= b`` in the scalar control ``u``, ready for
:mod:`ocbf_traffic.control.qp`.

- :func:`hocbf_row` composes the HOCBF condition of Def. 3.3 / eq. (3.8) for relative degree
  ``m = 1`` or ``2`` from the Lie derivatives a constraint supplies, with class-K functions
  ``p_i * alpha_i`` (penalty factors ``p_i`` of eq. (4.1)), over arrays of states. Linear
  class-K functions also work for any ``m`` (:func:`hocbf_row_linear`). The ACC case study
  (:mod:`ocbf_traffic.control.feasibility`) is written with them.
- The traffic constraints of the brief (Sect. 4, 5) are small scalar functions whose code
  reads like the math, each returning its row ``(a, b)`` and its barrier value ``h``:
  :func:`rear_end`, :func:`stopping`, :func:`lateral`, :func:`lateral_feasibility`,
  :func:`speed_max`, :func:`speed_min`, :func:`curve_speed`, the CLF :func:`clf`, and the
  entry relaxation :func:`entry_relaxation`. They are compiled (numba) and called once per
  vehicle and row by :func:`ocbf_rows`, which assembles one step's rows for every CAV: a
  numpy call costs about 1 µs whatever its size, and one step made about 150 of them.

Sign convention: the book writes a CBF condition ``L_f b + L_g b u + alpha(b) >= 0``; here it
is ``(-L_g b) u <= L_f b + alpha(b)``, i.e. ``a = -L_g b`` and ``b_row = L_f b + alpha(b)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "ROW_PARAMS",
    "YIELD_MARGIN_M",
    "CAVs",
    "ClassK",
    "ConflictRows",
    "LateralCBF",
    "LateralPairs",
    "RowMargins",
    "Row",
    "SpeedLimits",
    "StepVehicles",
    "braking_cap",
    "clf",
    "curve_speed",
    "entry_relaxation",
    "hocbf_row",
    "hocbf_row_linear",
    "lateral",
    "lateral_feasibility",
    "ocbf_rows",
    "ocbf_rows_h",
    "rear_end",
    "speed_max",
    "speed_min",
    "stopping",
    "yield_stop",
]


class Row(NamedTuple):
    """One CBF row per vehicle: ``a * u <= b``; ``h`` is the barrier value (the margin)."""

    a: FloatArray
    b: FloatArray
    h: FloatArray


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


# --- the traffic constraints (brief, Sect. 4-5): relative degree 1 in u, linear class K ---
# Each returns ``(a, b, h)``: the row ``a u <= b`` and the barrier value ``h`` (the margin).


@njit(cache=True)
def rear_end(gap, v, v_l, phi, delta, k):
    """Rear-end safety ``h = gap - phi v - delta >= 0`` (gap = x_leader - x, front to front;
    the book's Example 2.2). ``h' = v_l - v - phi u``, so ``h' + k h >= 0`` is the row
    ``phi u <= v_l - v + k h``."""
    h = gap - phi * v - delta
    return phi, v_l - v + k * h, h


@njit(cache=True)
def stopping(gap, v, v_l, a_l, u_brake, delta, phi_s, k):
    """Rear-end safety that stays feasible under bounded braking (the rear-end constraint's
    feasibility constraint, in the spirit of the book's Sect. 4.2).

    ``h = gap - delta - phi_s v - (v^2 - v_l^2) / (2 |u_brake|) >= 0``: if the leader brakes
    as hard as it can, the follower braking as hard after ``phi_s`` still stops behind it.
    With the plain rear-end CBF alone a leader braking at ``u_min`` can leave the follower
    no admissible control. ``h' = v_l - v - phi_s u -
    (v u - v_l a_l)/|u_brake|``, so the row is
    ``(phi_s + v/|u_brake|) u <= v_l - v + v_l a_l / |u_brake| + k h``; at ``u = u_brake``
    and ``a_l >= u_brake`` it holds whenever ``h >= -phi_s |u_brake| / k``, so the set is
    compatible with the control bounds.
    """
    ub = abs(u_brake)
    h = gap - delta - phi_s * v - (v * v - v_l * v_l) / (2.0 * ub)
    return phi_s + v / ub, v_l - v + v_l * a_l / ub + k * h, h


@njit(cache=True)
def lateral(d_i, d_j, x_i, L, v_i, v_j, sigma, phi, delta, k, scale_delta):
    """Lateral safety at conflict point k against conflict predecessor j (brief, Sect. 4).

    ``d_i = L - x_i`` and ``d_j`` are the distances to the CP (``d_j < 0`` once j has passed
    it). With ``Phi(x) = phi x / L`` and ``w = 1 - x_i / L``:

        h = d_i - d_j - Phi(x_i) v_i - delta [* x_i / L if scale_delta] + sigma w  >= 0
        h' = D - (phi x_i / L) u,   D = v_j - v_i - (phi v_i^2 [+ delta v_i] + sigma v_i) / L

    so the row is ``(phi x_i / L) u <= D + k h``. At ``x_i = 0`` the coefficient on ``u``
    vanishes (``L_g h = 0``). ``sigma >= 0`` is the entry relaxation: it lowers the
    requirement near the CZ entry and vanishes at the CP (``w = 0``), where ``h`` is the
    plain terminal safe-merging constraint ``d_j <= -(phi v_i + delta)``. Returns
    ``(a, b, h, D)``.
    """
    Phi = phi * x_i / L
    delta_term = delta * x_i / L if scale_delta else delta
    h = d_i - d_j - Phi * v_i - delta_term + sigma * (1.0 - x_i / L)
    dv = delta * v_i if scale_delta else 0.0 * v_i
    D = v_j - v_i - (phi * (v_i * v_i) + dv + sigma * v_i) / L
    return Phi + 0.0 * h, D + k * h, h, D


@njit(cache=True)
def lateral_feasibility(psi, D, x_i, L, v_i, a_j, sigma, phi, delta, k, k_f, scale_delta):
    """Feasibility constraint of the lateral CBF (the idea of the book's Sect. 4.2).

    The lateral row ``(phi x/L) u <= psi`` with ``psi = D + k h`` (:func:`lateral`'s ``b``)
    has almost no authority near the CZ entry; as long as ``psi >= 0`` it is satisfied by
    every ``u <= 0``, so it stays compatible with the control bounds. ``psi`` has a
    full-authority derivative (``D`` contains ``-v_i``), so ``psi >= 0`` is a CBF of its own:

        psi' = a_j - c u + k D,   c = 1 + (2 phi v_i [+ delta] + sigma) / L + k phi x_i / L
        row:  c u <= a_j + k D + k_f psi

    ``a_j`` is the predecessor's acceleration (measured, as in the V2V setting). Returns
    ``(a, b, h)`` with ``h = psi``.
    """
    dl = delta if scale_delta else 0.0
    c = 1.0 + (2.0 * phi * v_i + dl + sigma) / L + k * phi * x_i / L
    return c, a_j + k * D + k_f * psi, psi


class LateralCBF(NamedTuple):
    """The design constants of the lateral CBF and its feasibility constraint
    (:func:`lateral`, :func:`lateral_feasibility`)."""

    phi: float          #: the reaction time of the safe distance, s
    delta: float        #: the standstill distance, m
    k: float            #: the lateral CBF's class-K gain, 1/s
    k_f: float          #: the feasibility constraint's class-K gain, 1/s
    scale_delta: bool   #: ``delta`` scaled by ``x_i / L`` along the approach


@njit(cache=True)
def entry_relaxation(d_i, d_j, x_i, L, v_i, v_j, a_j, cbf, u_entry):
    """Smallest ``sigma >= 0`` that puts a CAV inside both lateral safe sets when the pair
    forms (``cbf``: :class:`LateralCBF`).

    A CAV that enters faster than a predecessor just ahead of it starts outside the set
    ``psi >= 0``: no admissible control can satisfy the rows then. ``sigma`` relaxes ``h``
    by ``sigma (1 - x/L)`` (nothing at the CP) just enough that ``psi >= 0`` and that the
    feasibility row is met with braking ``u_entry <= 0``. Both conditions are linear in
    ``sigma``; where relaxing cannot help (close to the CP) the result is 0.
    """
    phi, delta, k, k_f, scale_delta = cbf.phi, cbf.delta, cbf.k, cbf.k_f, cbf.scale_delta
    _, _, b0, D0 = lateral(d_i, d_j, x_i, L, v_i, v_j, 0.0, phi, delta, k, scale_delta)
    w = 1.0 - x_i / L
    dl = delta if scale_delta else 0.0
    c0 = 1.0 + (2.0 * phi * v_i + dl) / L + k * phi * x_i / L
    # psi(sigma) = D0 + k b0 + sigma (k w - v/L) >= 0
    den1 = k * w - v_i / L
    need1 = -(D0 + k * b0)
    # a_j + k D + k_f psi >= c u_entry, with D = D0 - sigma v/L, c = c0 + sigma/L
    den2 = k_f * (k * w - v_i / L) - k * v_i / L - u_entry / L
    need2 = c0 * u_entry - a_j - k * D0 - k_f * (D0 + k * b0)
    s1 = need1 / den1 if den1 > 0 else 0.0
    s2 = need2 / den2 if den2 > 0 else 0.0
    return max(0.0, max(s1, s2))


#: How far before a conflict area a CAV that yields is to be able to stop (m): the
#: inter-sampling overshoot (u dt^2 / 2, 1.5 cm at 3 m/s^2 and 0.1 s) with room to spare.
YIELD_MARGIN_M = 0.5


@njit(cache=True)
def yield_stop(d, v, u_brake, dt, k):
    """The CAV can stop before a conflict area ``d`` m ahead (its edge: the CP's distance
    less the crossing's clearance) that its conflict predecessor has not cleared yet: the
    stopping row (:func:`stopping`) against a vehicle standing there, with
    :data:`YIELD_MARGIN_M` and one step ``dt`` of reaction (the QP's own: the row keeps a
    coefficient on ``u`` at standstill, where it limits the start to ``u <= k h / dt``;
    without one a CAV standing at the line would start and be stopped on alternate steps,
    creeping).

    ``h = d - YIELD_MARGIN_M - dt v - v^2 / (2 |u_brake|)``; the row
    ``(dt + v/|u_brake|) u <= -v + k h`` is met by ``u = u_brake`` wherever ``h >= 0``. The
    relaxed lateral constraint alone lets a CAV whose pair formed late creep on towards the
    point, beside a vehicle standing in the junction."""
    return stopping(d, v, 0.0, 0.0, u_brake, YIELD_MARGIN_M, dt, k)


@njit(cache=True)
def speed_max(v, v_max, k):
    """``h = v_max - v >= 0``: ``h' = -u``, row ``u <= k h``."""
    h = v_max - v
    return 1.0, k * h, h


@njit(cache=True)
def speed_min(v, v_min, k):
    """``h = v - v_min >= 0``: ``h' = u``, row ``-u <= k h``."""
    h = v - v_min
    return -1.0, k * h, h


@njit(cache=True)
def curve_speed(v, v_lim, d_to_turn, a_c, k):
    """Comfort speed before and on a turn: ``h = v_lim^2 - v^2 + 2 a_c d_to_turn >= 0``.

    Before the curve ``d_to_turn > 0`` shrinks at rate ``v``: ``h' = -2 v u - 2 a_c v`` and
    the row is ``2 v u <= -2 a_c v + k h`` (at most ``a_c`` of braking is then needed to
    arrive at ``v_lim``). On the curve ``d_to_turn = 0`` stays 0, the ``a_c`` term drops and
    the row is the plain speed limit ``2 v u <= k h``.
    """
    h = v_lim * v_lim - v * v + 2.0 * a_c * d_to_turn
    rhs = (-2.0 * a_c * v if d_to_turn > 0 else 0.0) + k * h
    return 2.0 * v + 0.0 * h, rhs, h


@njit(cache=True)
def clf(v, v_ref, u_ref, eps):
    """Relaxed speed-tracking CLF ``V = (v - v_ref)^2`` with ``v_ref' = u_ref`` (eq. 2.20,
    brief Sect. 5): ``V' = 2 (v - v_ref)(u - u_ref)``, and ``V' + eps V <= s`` is the row
    ``a_u u - s <= b`` with ``a_u = 2 (v - v_ref)``, ``b = 2 (v - v_ref) u_ref - eps V``.
    Returns ``(a_u, b, V)``."""
    e = v - v_ref
    V = e * e
    lfv = -2.0 * e * u_ref
    return 2.0 * e + 0.0 * V, -lfv - eps * V, V


# --- one step's rows for every CAV -----------------------------------------------------------

_INF = math.inf

#: Layout of the parameter vector of :func:`ocbf_rows` (one array: numba's dispatcher
#: costs about 0.5 µs per argument). The stopping row's braking is not among them: it is
#: per CAV (:attr:`CAVs.u_stop`, from the ``vehicle.u_min`` profile).
ROW_PARAMS = ("phi", "delta", "k", "k_speed", "k_feas", "scale_delta", "feasibility",
              "phi_s", "comfort_decel", "v_max", "v_min", "m_lat", "dt")

# The tables a step's kernels share. Named tuples are built inside the compiled code, where
# passing one costs what passing its arrays does; from Python each costs a few µs to type,
# so the kernels called from Python take arrays and StructRefs (ocbf_traffic.kernel_args).


class StepVehicles(NamedTuple):
    """The step's vehicles, one entry per position in the step arrays (``n_all``)."""

    x: FloatArray   #: position on the own path from the CZ entry, m
    v: FloatArray   #: speed, m/s
    a: FloatArray   #: acceleration over the last step, m/s^2
    path: IntArray  #: path code
    veh: IntArray   #: demand index


class CAVs(NamedTuple):
    """The CAVs whose QPs the step solves, one entry per QP (``n``)."""

    pos: IntArray       #: position in the step arrays
    leader: IntArray    #: the rear-end leader's position in the step arrays, -1: none
    gap: FloatArray     #: the gap to the leader, front to front, m
    u_ref: FloatArray   #: the reference control, m/s^2
    v_ref: FloatArray   #: the reference speed, m/s
    x_ref: FloatArray   #: the reference position, m
    u_lo: FloatArray    #: the braking limit here (the lower control bound), m/s^2
    u_stop: FloatArray  #: the braking the stopping row counts on, m/s^2


class ConflictRows(NamedTuple):
    """The step's (vehicle, CP) rows (``m``), one per CP on a located vehicle's path."""

    veh: IntArray   #: the vehicle's position in the step arrays
    slot: IntArray  #: the CP's slot on the vehicle's path
    cp: IntArray    #: the CP's code
    pred: IntArray  #: the conflict predecessor's row, -1: none
    L: FloatArray   #: the CP's distance from the CZ entry on the vehicle's path, m
    d: FloatArray   #: the distance still to go to the CP (< 0 once passed), m
    J: FloatArray   #: where the vehicle's path enters the CP's junction, m


class LateralPairs(NamedTuple):
    """The active lateral pairs (``p``): a CAV's row whose CP is still ahead, with its
    conflict predecessor's row."""

    row: IntArray        #: the CAV's row
    pred: IntArray       #: the predecessor's row
    sigma: FloatArray    #: the pair's entry relaxation, m
    stop_at: FloatArray  #: how far ahead the CAV must be able to stop for it, m (inf: not)
    area: FloatArray     #: how far ahead the point's area begins (bodies touch), m


class SpeedLimits(NamedTuple):
    """The speed-limit segments of every path (``(n_paths, k)``, padded with segments that
    start at inf)."""

    start: FloatArray  #: where the segment starts on the path, m
    end: FloatArray    #: where it ends, m
    v: FloatArray      #: its speed limit, m/s


class RowMargins(NamedTuple):
    """Per CAV (``n``) the margins of its rows, as the step columns record them."""

    rear_end: FloatArray  #: the rear-end barrier value, m (NaN: no leader)
    lateral: FloatArray   #: the smallest plain lateral barrier value, m (inf: no pair)
    v_lim: FloatArray     #: the speed limit where the CAV is, m/s
    capped: BoolArray     #: a lateral row was capped at the hardest braking (braking_cap)


@njit(cache=True)
def ocbf_rows(veh, cavs, rows, pairs, limits, params):
    """:func:`ocbf_rows_h` without the barrier values ``H``: ``(A, B, re_h, lat_h, v_lim,
    capped)`` (the fields of its margins)."""
    A, B, _, m = ocbf_rows_h(veh, cavs, rows, pairs, limits, params)
    return A, B, m.rear_end, m.lateral, m.v_lim, m.capped


@njit(cache=True)
def ocbf_rows_h(veh, cavs, rows, pairs, limits, params):
    """The OCBF rows of the CAVs as the controller's ``(A, B)`` block, plus margins.

    ``veh``: the step's vehicles (:class:`StepVehicles`); ``cavs``: the CAVs (:class:`CAVs`:
    their leaders, gaps and the braking their stopping rows count on); ``rows``: the CP
    rows (:class:`ConflictRows`); ``pairs``: the active lateral pairs
    (:class:`LateralPairs`: their entry relaxation, and where the CAV must be able to stop
    for them, :func:`yield_stop`; the stopping column takes the lowest bound of these and
    the leader's); ``limits``: :class:`SpeedLimits`; ``params``: :data:`ROW_PARAMS`.
    Columns: rear-end | lateral slots | feasibility slots | speed max, speed min, comfort,
    stopping. Returns ``(A, B, H, margins)``: ``H`` the barrier value in the rear-end,
    lateral and lateral feasibility columns (the ``b`` of their ``k b`` term, relaxation
    included, and ``psi``; 0 elsewhere: what a PACBF adapts), ``margins`` the
    :class:`RowMargins`.
    """
    n = cavs.pos.shape[0]
    c0 = 1 + 2 * int(params[11])
    A = np.zeros((n, c0 + 4))
    B = np.full((n, c0 + 4), _INF)
    H = np.zeros((n, c0 + 4))
    re_h = _rear_end_rows(veh, cavs, params, A, B, H)
    v_lim = _speed_rows(veh, cavs, limits, params, A, B)
    lat_h, capped = _lateral_rows(veh, cavs, rows, pairs, params, A, B, H)
    return A, B, H, RowMargins(re_h, lat_h, v_lim, capped)


@njit(cache=True)
def _rear_end_rows(veh, cavs, params, A, B, H):
    """The rear-end and stopping columns of the CAVs with a leader (:func:`rear_end`,
    :func:`stopping`), in place; returns the rear-end margins (NaN without a leader)."""
    phi, delta, k, phi_s = params[0], params[1], params[2], params[7]
    n = cavs.pos.shape[0]
    c0 = 1 + 2 * int(params[11])
    re_h = np.full(n, np.nan)
    for i in range(n):
        vi = veh.v[cavs.pos[i]]
        li = cavs.leader[i]
        if li >= 0:
            vl = veh.v[li]
            A[i, 0], B[i, 0], re_h[i] = rear_end(cavs.gap[i], vi, vl, phi, delta, k)
            H[i, 0] = re_h[i]
            A[i, c0 + 3], B[i, c0 + 3], _ = stopping(cavs.gap[i], vi, vl, veh.a[li],
                                                     cavs.u_stop[i], delta, phi_s, k)
    return re_h


@njit(cache=True)
def _speed_rows(veh, cavs, limits, params, A, B):
    """The speed-limit columns (:func:`speed_max`, :func:`speed_min`) and the comfort column
    (:func:`curve_speed`, the most binding slower segment ahead), in place; returns the
    speed limit where each CAV is."""
    k_speed, comfort_decel, v_max, v_min = params[3], params[8], params[9], params[10]
    seg_s, seg_e, seg_v = limits.start, limits.end, limits.v
    n = cavs.pos.shape[0]
    c0 = 1 + 2 * int(params[11])
    n_seg = seg_s.shape[1]
    v_lim_out = np.empty(n)
    for i in range(n):
        vi = veh.v[cavs.pos[i]]
        # Speed limit of the current segment (the smallest that applies), v_max elsewhere.
        p = veh.path[cavs.pos[i]]
        xi = veh.x[cavs.pos[i]]
        v_lim = _INF
        for j in range(n_seg):
            if seg_s[p, j] <= xi + 1e-9 and xi < seg_e[p, j] and seg_v[p, j] < v_lim:
                v_lim = seg_v[p, j]
        if not math.isfinite(v_lim):
            v_lim = v_max
        v_lim_out[i] = v_lim
        A[i, c0], B[i, c0], _ = speed_max(vi, v_lim, k_speed)
        A[i, c0 + 1], B[i, c0 + 1], _ = speed_min(vi, v_min, k_speed)
        # Comfort row for the most binding slower segment ahead (first minimum).
        best = _INF
        jb = -1
        for j in range(n_seg):
            if seg_s[p, j] > xi and seg_v[p, j] < v_lim:
                _, _, hj = curve_speed(vi, seg_v[p, j], seg_s[p, j] - xi, comfort_decel, k_speed)
                if hj < best:
                    best = hj
                    jb = j
        if jb >= 0 and math.isfinite(best):
            A[i, c0 + 2], B[i, c0 + 2], _ = curve_speed(vi, seg_v[p, jb], seg_s[p, jb] - xi,
                                                        comfort_decel, k_speed)
    return v_lim_out


@njit(cache=True)
def _lateral_rows(veh, cavs, rows, pairs, params, A, B, H):
    """The lateral and lateral feasibility columns of every active pair (:func:`lateral`,
    :func:`lateral_feasibility`, each capped by :func:`braking_cap` where the CAV can stop
    before the point's area) and its yield stop in the stopping column where that bound is
    lower (:func:`yield_stop`), in place; returns each CAV's smallest plain lateral margin
    (inf without a pair) and where a row was capped."""
    phi, delta, k, k_speed, k_feas = params[0], params[1], params[2], params[3], params[4]
    scale_delta, feasibility = params[5] != 0.0, params[6] != 0.0
    v_min, m_lat, dt = params[10], int(params[11]), params[12]
    n = cavs.pos.shape[0]
    c0 = 1 + 2 * m_lat
    lat_h = np.full(n, _INF)
    capped = np.zeros(n, dtype=np.bool_)
    pos_of = np.full(veh.x.shape[0], -1, dtype=np.int64)
    for i in range(n):
        pos_of[cavs.pos[i]] = i
    x_all, v_all, a_all = veh.x, veh.v, veh.a
    rows_veh, rows_d, rows_L = rows.veh, rows.d, rows.L
    for r in range(pairs.row.shape[0]):
        rr, rj = pairs.row[r], pairs.pred[r]
        i, col = pos_of[rows_veh[rr]], 1 + rows.slot[rr]
        x_i, L, v_i = x_all[rows_veh[rr]], rows_L[rr], v_all[rows_veh[rr]]
        sg = pairs.sigma[r]
        a, b, h, D = lateral(rows_d[rr], rows_d[rj], x_i, L, v_i, v_all[rows_veh[rj]], sg,
                             phi, delta, k, scale_delta)
        A[i, col] = a
        B[i, col] = b
        H[i, col] = h
        plain = h - sg * (1.0 - L ** -1 * x_i)  # the margin without relaxation
        if plain < lat_h[i]:
            lat_h[i] = plain
        if feasibility:
            A[i, col + m_lat], B[i, col + m_lat], H[i, col + m_lat] = lateral_feasibility(
                b, D, x_i, L, v_i, a_all[rows_veh[rj]], sg, phi, delta, k, k_feas, scale_delta)
        if yield_stop(pairs.area[r], v_i, cavs.u_stop[i], dt, k)[2] >= 0.0:
            u_floor = max(cavs.u_lo[i], -k_speed * (v_i - v_min))  # speed_min's bound
            B[i, col], was = braking_cap(A[i, col], B[i, col], u_floor)
            capped[i] = capped[i] or was
            if feasibility:
                cf = col + m_lat
                B[i, cf], was = braking_cap(A[i, cf], B[i, cf], u_floor)
                capped[i] = capped[i] or was
        stop_at = pairs.stop_at[r]
        if math.isfinite(stop_at):  # the stopping column: the nearest obstacle
            a, b, _ = yield_stop(stop_at, v_i, cavs.u_stop[i], dt, k)
            if _bound(a, b) < _bound(A[i, c0 + 3], B[i, c0 + 3]):
                A[i, c0 + 3], B[i, c0 + 3] = a, b
    return lat_h, capped


@njit(cache=True)
def braking_cap(a, b, u_floor):
    """The lateral row ``a u <= b`` of a CAV that can still stop before the point's area,
    its bound raised to the hardest braking ``u_floor`` where it asks for more: ``(b',
    capped)``.

    Rule: a lateral row never asks such a CAV for more braking than it has. Its barrier is
    the car-following proxy of a terminal condition at the point; far from the point, with
    a predecessor that crawls in a queue of its own or stands, it can ask for braking beyond
    the control bounds (or, at a stand, for a negative speed) while the point is a stop and
    a wait away. No control meets it then and the QP was infeasible; capped, the CAV brakes
    as hard as it may with its other rows kept, and it reaches no point of the area while
    the cap binds (it can stop before it: :func:`yield_stop`'s ``h >= 0`` at its stopping
    braking, whose margin covers the speed floor's ``v / k_speed`` below about 2 m/s). A
    QP that was feasible is unchanged (``u_floor`` is the lowest admissible control), and
    a CAV that can no longer stop before the area keeps the plain rows (infeasible)."""
    if b < a * u_floor:
        return a * u_floor, True
    return b, False


@njit(cache=True)
def _bound(a, b):
    """The upper bound on ``u`` of the row ``a u <= b`` (``a >= 0``)."""
    if a > 0.0:
        return b / a
    return _INF if b >= 0.0 else -_INF

