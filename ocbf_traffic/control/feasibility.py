"""Feasibility of CBF-based QPs: the penalty method (Sect. 4.1) and feasibility constraints
(Sect. 4.2), with the book's ACC instance (Examples 4.3/4.4, eq. 4.30-4.35).

The ACC model (4.2): state ``(v, z)``, ``M v' = u - F_r(v)``, ``z' = v_p - v``; safety
``b = z - l0 >= 0`` (relative degree 2) with linear class-K ``p1 b`` and ``p2 psi_1``:

    psi_2 = F_r/M - u/M + (p1 + p2)(v_p - v) + p1 p2 (z - l0) >= 0          (4.5)

It can conflict with the braking bound ``u >= -c_d M g``. The feasibility constraint that
keeps the two compatible reduces to the speed bound (4.35)
``v <= v_p + c_d g (p1 + p2) / (p1 p2)``, imposed as a first-order CBF.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ocbf_traffic.control.barriers import ClassK, Row, hocbf_row

__all__ = [
    "acc_feasibility_row",
    "acc_hocbf_row",
    "acc_hocbf_feasibility_row",
    "acc_speed_bound",
    "penalty_class_k",
    "penalty_method",
]


def penalty_class_k(penalties: Sequence[float], power: float = 1.0) -> list[ClassK]:
    """Class-K functions ``p_i alpha(.)`` of the penalty method, eq. (4.1)."""
    return [ClassK(p=float(p), power=power) for p in penalties]


def penalty_method(
    feasible: Callable[[Sequence[float]], bool],
    initial_ok: Callable[[Sequence[float]], bool],
    p_init: Sequence[float],
    shrink: float = 0.5,
    max_rounds: int = 30,
) -> list[float] | None:
    """The book's search for penalties (Sect. 4.1, after Corollary 4.1).

    ``feasible(p)`` runs the problem from ``t0`` with penalties ``p`` and says whether every
    QP was feasible; ``initial_ok(p)`` says whether ``x(t0)`` lies in ``C_1 ∩ ... ∩ C_m``
    for those penalties. While infeasible, decrease ``p_1`` (it enters every ``psi_i``);
    when that would take ``x(t0)`` out of the sets, decrease ``p_2`` instead, and so on.
    Returns the first feasible penalties found, or ``None`` after ``max_rounds``.
    """
    if not 0 < shrink < 1:
        raise ValueError(f"shrink must be in (0, 1), got {shrink!r}")
    p = [float(x) for x in p_init]
    if not initial_ok(p):
        raise ValueError(f"the initial state is outside the HOCBF sets for penalties {p}")
    for _ in range(max_rounds):
        if feasible(p):
            return p
        for i in range(len(p)):
            trial = list(p)
            trial[i] *= shrink
            if initial_ok(trial):
                p = trial
                break
        else:
            return None
    return None


def acc_speed_bound(v_p: float, c_d: float, g: float, p1: float, p2: float) -> float:
    """Speed bound (4.35): ``v <= v_p + c_d g (p1 + p2) / (p1 p2)``."""
    return v_p + c_d * g * (p1 + p2) / (p1 * p2)


def acc_hocbf_row(
    z: ArrayLike, v: ArrayLike, v_p: float, F_r: ArrayLike, M: float, l0: float,
    p1: float, p2: float,
) -> Row:
    """HOCBF row (4.5)/(4.6) for ``b = z - l0``, composed from its Lie derivatives.

    ``L_f b = v_p - v``, ``L_f^2 b = F_r / M``, ``L_g L_f b = -1/M``: row ``u/M <= ...``.
    """
    v = np.asarray(v, dtype=float)
    lf = [np.asarray(z, dtype=float) - l0, v_p - v, np.asarray(F_r, dtype=float) / M]
    return hocbf_row(lf, -1.0 / M + 0.0 * v, [ClassK.linear(p1), ClassK.linear(p2)])


def acc_hocbf_feasibility_row(
    z: ArrayLike, v: ArrayLike, v_p: float, F_r: ArrayLike, M: float, l0: float,
    p1: float, p2: float, c_d: float, g: float, k: float,
) -> Row:
    """First-order CBF (4.31) on the feasibility constraint (4.30).

    ``b_hf = (p1 + p2)(v_p - v) + p1 p2 (z - l0) + c_d g >= 0`` (the right-hand side of
    (4.6) minus ``-c_d g``, with ``F_r/M >= 0`` dropped); ``b_hf' = -(p1 + p2)(u - F_r)/M
    + p1 p2 (v_p - v)``; with ``alpha(b_hf) = k b_hf`` the row is
    ``(p1 + p2)/M u <= (p1 + p2) F_r/M + p1 p2 (v_p - v) + k b_hf``.
    """
    v = np.asarray(v, dtype=float)
    F_r = np.asarray(F_r, dtype=float)
    s = p1 + p2
    h = s * (v_p - v) + p1 * p2 * (np.asarray(z, dtype=float) - l0) + c_d * g
    return hocbf_row([h, s * F_r / M + p1 * p2 * (v_p - v)], -s / M + 0.0 * v, [ClassK.linear(k)])


def acc_feasibility_row(
    v: ArrayLike, v_p: float, F_r: ArrayLike, M: float, p1: float, p2: float,
    c_d: float, g: float, k: float = 1.0,
) -> Row:
    """The single feasibility constraint (4.34)/(4.35) as a CBF row (``A_fea, b_fea`` of 4.36).

    ``phi = p1 p2 / (p1 + p2) (v_p - v) + c_d g >= 0`` (equivalent to (4.35)),
    ``phi' = -p1 p2 / (p1 + p2) (u - F_r) / M``; with ``alpha(phi) = k phi`` (the book: k = 1)
    the row is ``p1 p2 / (M (p1 + p2)) u <= p1 p2 F_r / (M (p1 + p2)) + k phi``.
    """
    v = np.asarray(v, dtype=float)
    w = p1 * p2 / (p1 + p2)
    phi = w * (v_p - v) + c_d * g
    return hocbf_row(
        [phi, w * np.asarray(F_r, dtype=float) / M], -w / M + 0.0 * v, [ClassK.linear(k)]
    )
