"""Parameter-adaptive control barrier functions (PACBF, the book's Sect. 6.2, eqs. 6.6-6.22).

A HOCBF with constant penalties ``p_i`` (eq. 4.1) can conflict with the control bounds once
it becomes active, all the more when the bounds change over time (6.17). The PACBF makes the
penalties time-varying, ``p_i(t) >= 0``, and lets the QP move them:

    psi_0 = b,   psi_i = psi_{i-1}' + p_i alpha_i(psi_{i-1}),   i = 1..m        (6.6)

- ``p_i``, ``i < m``, is differentiated ``m - i`` times: it is the output of an integrator
  chain of length ``m - i`` driven by ``nu_i`` (the linear, input-output linearised
  auxiliary dynamics (6.9)), whose state is :class:`AuxState`;
- ``p_m`` is not differentiated: it is a decision variable of the QP.

The QP's decision vector is ``w = (u_1..u_q, nu_1..nu_{m-1}, p_m, delta_1..delta_{m-1})``,
``d = q + 2m - 1`` entries as the book counts (``delta_i`` relax the CLFs that stabilise the
penalties). Every constraint is a row ``a . w <= b`` (sign convention of
:mod:`ocbf_traffic.control.barriers`):

- :func:`pacbf_row`: the PACBF constraint ``psi_m >= 0`` (6.12)/(6.14), affine in ``u``,
  ``nu`` and ``p_m``, from the Lie derivatives of ``b`` and the auxiliary state;
- :func:`penalty_bound_rows`: the HOCBFs that keep ``p_min <= p_i <= p_max`` (6.11; the
  upper bound of Remark 6.2);
- :func:`penalty_clf_rows`: the CLFs (6.19)-(6.20) that stabilise ``p_i`` to ``p_i*``;
- :class:`NormalisedCost`: the cost (6.22);
- :class:`PACBF` bundles one configuration, drops the penalties kept constant (Remark 6.1:
  only some class-K functions need a penalty function) and stacks the rows;
- :class:`Profile`: piecewise-linear, Lipschitz (6.17) time-varying bounds, parsed from
  ``"X:VALUE,X:VALUE,..."``; generic in its argument (time, path position).

How the rows are computed: ``psi_{m-1}`` is a polynomial in the derivatives of ``b`` and of
the ``p_i``; its time derivative is affine in the highest ones, ``b^(m) = L_f^m b +
L_g L_f^{m-1} b u`` and ``p_i^(m-i) = nu_i``. :class:`_Jet` carries truncated Taylor
coefficients whose entries are affine in ``w``, so the recursion (6.6) is written as it
reads: ``psi = psi.d() + p_i * psi.compose(alpha_i)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ocbf_traffic.control.barriers import ClassK, hocbf_row_linear
from ocbf_traffic.scenario.profile import Profile

FloatArray = NDArray[np.float64]

__all__ = [
    "PACBF",
    "AuxState",
    "NormalisedCost",
    "Profile",
    "Rows",
    "WRow",
    "desired_feedback_gains",
    "pacbf_row",
    "penalty_bound_rows",
    "penalty_clf_rows",
]


# --- the auxiliary dynamics (6.8)-(6.9) -----------------------------------------------------


@dataclass(frozen=True)
class AuxState:
    """The auxiliary state ``Pi`` of (6.8)-(6.10): for ``i = 1..m-1`` the chain
    ``chains[i-1] = (p_i, p_i', ..., p_i^(m-i-1))`` with ``p_i^(m-i) = nu_i`` (pi_{i,j} of the
    book, linear dynamics). ``p_m`` has no state (a decision variable)."""

    chains: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        m = len(self.chains) + 1
        for i, chain in enumerate(self.chains, start=1):
            if len(chain) != m - i:
                raise ValueError(f"chain of p_{i} must hold m - i = {m - i} values, got {chain}")

    @classmethod
    def at_rest(cls, p: Sequence[float]) -> AuxState:
        """``p_i(0) = p[i-1]`` (``i = 1..m-1``) with every derivative 0; ``m = len(p) + 1``."""
        m = len(p) + 1
        return cls(tuple((float(pi),) + (0.0,) * (m - i - 1) for i, pi in enumerate(p, 1)))

    @property
    def m(self) -> int:
        return len(self.chains) + 1

    @property
    def p(self) -> tuple[float, ...]:
        """``(p_1, ..., p_{m-1})``."""
        return tuple(c[0] for c in self.chains)

    def step(self, nu: Sequence[float], dt: float) -> AuxState:
        """The state ``dt`` later with ``nu`` held (exact: the chains are integrators, so each
        entry is the Taylor polynomial of the entries above it, ending with ``nu_i``)."""
        out = []
        for chain, n in zip(self.chains, nu, strict=True):
            full = chain + (float(n),)
            out.append(tuple(
                sum(full[j + k] * dt**k / math.factorial(k) for k in range(len(full) - j))
                for j in range(len(chain))
            ))
        return AuxState(tuple(out))


# --- truncated Taylor series affine in the decision vector ----------------------------------


def _affine_product(x: FloatArray, y: FloatArray) -> FloatArray:
    """``(x0 + x.w)(y0 + y.w)`` without the ``w w`` term, which (6.6) never produces: the
    unknowns ``b^(m)``, ``nu_i`` only enter through the highest derivatives, multiplied by
    known values. Raises if both factors depend on ``w``."""
    if np.any(x[1:]) and np.any(y[1:]):
        raise ValueError("product of two entries that depend on the decision vector")
    out = x[0] * y
    out[1:] += y[0] * x[1:]
    return out


class _Jet:
    """Taylor coefficients ``c[k] = f^(k)(t) / k!``, ``k = 0..order``, of a signal whose
    entries are affine in ``w``: ``c`` has shape ``(order + 1, 1 + n)``, column 0 the constant
    part and column ``1 + j`` the coefficient of ``w_j``."""

    __slots__ = ("c",)

    def __init__(self, c: FloatArray) -> None:
        self.c = c

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    def d(self) -> _Jet:
        """The time derivative (one order less)."""
        k = np.arange(1, self.order + 1, dtype=float)[:, None]
        return _Jet(k * self.c[1:])

    def __add__(self, other: _Jet) -> _Jet:
        r = min(self.order, other.order)
        return _Jet(self.c[: r + 1] + other.c[: r + 1])

    def __mul__(self, other: _Jet) -> _Jet:
        r = min(self.order, other.order)
        out = np.zeros((r + 1, self.c.shape[1]))
        for k in range(r + 1):
            for j in range(k + 1):
                out[k] += _affine_product(self.c[j], other.c[k - j])
        return _Jet(out)

    def compose(self, alpha: ClassK) -> _Jet:
        """``alpha(f(t))`` by its Taylor series around ``f(t)`` (Faa di Bruno, truncated)."""
        if np.any(self.c[0, 1:]):
            raise ValueError("alpha of a value that depends on the decision vector")
        h0 = float(self.c[0, 0])
        delta = _Jet(self.c.copy())
        delta.c[0] = 0.0
        out = np.zeros_like(self.c)
        power = np.zeros_like(self.c)
        power[0, 0] = 1.0  # delta^0
        for k, dk in enumerate(_class_k_derivatives(alpha, h0, self.order)):
            if k > 0:
                power = (_Jet(power) * delta).c
            out += dk / math.factorial(k) * power
        return _Jet(out)


def _class_k_derivatives(alpha: ClassK, h: float, order: int) -> list[float]:
    """``alpha^(k)(h)``, ``k = 0..order``, of ``alpha(h) = p sign(h) |h|^q``:
    ``p q (q-1)...(q-k+1) sign(h)^(k+1) |h|^(q-k)``."""
    q, out = alpha.power, []
    for k in range(order + 1):
        falling = math.prod(q - j for j in range(k))
        if falling == 0.0:
            out.append(0.0)
            continue
        if h == 0.0 and q - k < 0:
            raise ValueError(f"alpha(h) = p |h|^{q:g} is not {k} times differentiable at h = 0")
        # sign(h)^(k+1): sign(h) for even k, 1 for odd k (the limit at h = 0 where continuous)
        odd = (math.copysign(1.0, h) if h != 0.0 else 0.0) if k % 2 == 0 else 1.0
        mag = abs(h) ** (q - k) if q != k else 1.0
        out.append(alpha.p * falling * odd * mag)
    return out


# --- the rows over w ------------------------------------------------------------------------


class WRow(NamedTuple):
    """One row ``a . w <= b`` over the full decision vector ``w`` (:func:`pacbf_row`)."""

    a: FloatArray
    b: float
    psi: tuple[float, ...]  #: ``psi_0 = b(x), ..., psi_{m-1}``: ``x`` in ``C_1..C_m`` iff all >= 0


class Rows(NamedTuple):
    """Stacked rows ``A w <= B``."""

    A: FloatArray
    B: FloatArray


def _layout(q: int, m: int) -> tuple[int, int, int]:
    """Start of ``nu``, index of ``p_m``, start of ``delta`` in ``w`` (length ``q + 2m - 1``)."""
    return q, q + m - 1, q + m


def pacbf_row(
    lf: Sequence[float], lglf: ArrayLike, aux: AuxState, alphas: Sequence[ClassK] | None = None,
) -> WRow:
    """The PACBF constraint ``psi_m = psi_{m-1}' + p_m alpha_m(psi_{m-1}) >= 0`` (6.12)/(6.14)
    as a row over ``w = (u, nu_1..nu_{m-1}, p_m, delta_1..delta_{m-1})``.

    ``lf = [b, L_f b, ..., L_f^m b]`` (``m + 1`` values at the current state), ``lglf =
    L_g L_f^{m-1} b`` (``q`` values, one per control), ``aux`` the penalties' state
    (``aux.m == m``), ``alphas = [alpha_1..alpha_m]`` (default ``alpha_i(h) = h``;
    ``alpha_i`` must be ``m - i`` times differentiable). For ``m = 2`` and linear ``alpha``:

        L_f^2 b + L_g L_f b u + nu_1 alpha_1(b) + p_1 alpha_1'(b) L_f b + p_2 psi_1 >= 0.
    """
    m = len(lf) - 1
    g = np.atleast_1d(np.asarray(lglf, dtype=float))
    q = g.shape[0]
    if aux.m != m:
        raise ValueError(f"aux holds penalties for m = {aux.m}, the Lie derivatives m = {m}")
    alphas = list(alphas) if alphas is not None else [ClassK.linear(1.0)] * m
    if len(alphas) != m:
        raise ValueError(f"need m = {m} class-K functions, got {len(alphas)}")
    i_nu, i_pm, _ = _layout(q, m)
    n = q + 2 * m - 1
    # b and its derivatives; only b^(m) depends on w (through u).
    c = np.zeros((m + 1, 1 + n))
    c[:, 0] = [lf[k] / math.factorial(k) for k in range(m + 1)]
    c[m, 1 : 1 + q] = g / math.factorial(m)
    psi = _Jet(c)
    values = [float(lf[0])]
    for i in range(1, m):
        r = m - i  # p_i is differentiated r times; p_i^(r) = nu_i
        cp = np.zeros((r + 1, 1 + n))
        cp[:r, 0] = [aux.chains[i - 1][k] / math.factorial(k) for k in range(r)]
        cp[r, 1 + i_nu + i - 1] = 1.0 / math.factorial(r)
        psi = psi.d() + _Jet(cp) * psi.compose(alphas[i - 1])  # (6.6)
        values.append(float(psi.c[0, 0]))
    # psi_m = psi_{m-1}' + p_m alpha_m(psi_{m-1}), with p_m the decision variable w[i_pm].
    top = psi.d().c[0].copy()
    top[1 + i_pm] += _class_k_derivatives(alphas[m - 1], values[-1], 0)[0]
    return WRow(a=-top[1:], b=float(top[0]), psi=tuple(values))


def penalty_bound_rows(
    aux: AuxState, q: int, p_min: Sequence[float], p_max: Sequence[float], k: float = 1.0,
) -> Rows:
    """The HOCBFs (6.11) on ``p_i - p_min[i-1] >= 0`` and on ``p_max[i-1] - p_i >= 0``
    (Remark 6.2), ``i = 1..m-1``, relative degree ``m - i`` in ``nu_i``, linear class-K
    functions with gain ``k`` at every order (``r = 1``: ``nu_i + k (p_i - p_min) >= 0``).
    Rows over ``w`` (``q`` controls); ``p_max`` may be ``inf`` (no row)."""
    m = aux.m
    i_nu, _, _ = _layout(q, m)
    n = q + 2 * m - 1
    A, B = [], []
    for i, chain in enumerate(aux.chains, start=1):
        r = m - i
        for sign, bound in ((1.0, p_min[i - 1]), (-1.0, p_max[i - 1])):
            if not math.isfinite(bound):
                continue
            # h = sign (p_i - bound): h^(j) = sign p_i^(j), h^(r) = sign nu_i.
            lf = [sign * (chain[0] - bound)] + [sign * c for c in chain[1:]] + [0.0]
            row = hocbf_row_linear(lf, sign, [k] * r)
            a = np.zeros(n)
            a[i_nu + i - 1] = float(row.a)
            A.append(a)
            B.append(float(row.b))
    return Rows(np.array(A).reshape(-1, n), np.array(B))


def desired_feedback_gains(r: int, lam: float) -> tuple[float, ...]:
    """Gains ``k_1..k_{r-1}`` of (6.19) for a chain of length ``r``: the closed loop
    ``p^(r-1) + k_{r-1} p^(r-2) + ... + k_1 (p - p*) = 0`` gets all its poles at ``-lam``."""
    coeffs = np.poly([-lam] * (r - 1))  # s^(r-1) + c_1 s^(r-2) + ... + c_{r-1}
    return tuple(float(coeffs[r - j]) for j in range(1, r))


def penalty_clf_rows(
    aux: AuxState, q: int, p_star: Sequence[float], eps: float = 1.0, lam: float = 1.0,
) -> Rows:
    """The CLFs (6.19)-(6.20) that stabilise ``p_i`` to ``p_star[i-1]``, ``i = 1..m-1``.

    Chain length ``r = m - i``. ``r = 1``: ``V = (p_i - p*)^2``, ``V' = 2 (p_i - p*) nu_i``.
    ``r >= 2``: the top state ``s = p_i^(r-1)`` should follow ``s_hat = -k_1 (p_i - p*) -
    k_2 p_i' - ... - k_{r-1} p_i^(r-2)`` (gains from :func:`desired_feedback_gains`), with
    ``V = (s - s_hat)^2``, ``V' = 2 (s - s_hat)(nu_i - s_hat')``. Each is relaxed by
    ``delta_i``: ``V' + eps V <= delta_i``. Rows over ``w``.
    """
    m = aux.m
    i_nu, _, i_delta = _layout(q, m)
    n = q + 2 * m - 1
    A, B = np.zeros((m - 1, n)), np.zeros(m - 1)
    for i, chain in enumerate(aux.chains, start=1):
        r = m - i
        err = np.array(chain, dtype=float)
        err[0] -= p_star[i - 1]  # (p - p*, p', ..., p^(r-1))
        if r == 1:
            e, drift = err[0], 0.0
        else:
            kk = np.array(desired_feedback_gains(r, lam))
            e = err[r - 1] + kk @ err[: r - 1]  # s - s_hat
            drift = -(kk @ err[1:r])  # s_hat' (known: it stops at p^(r-1) = s)
        A[i - 1, i_nu + i - 1] = 2.0 * e
        A[i - 1, i_delta + i - 1] = -1.0
        B[i - 1] = 2.0 * e * drift - eps * e * e
    return Rows(A, B)


# --- the cost (6.22) ------------------------------------------------------------------------


@dataclass(frozen=True)
class NormalisedCost:
    """The normalised cost (6.22), a convex combination of terms scaled to about 1 at their
    largest acceptable values:

        c0 C(u)/u_lim + sum_i W_i nu_i^2/nu_max_i^2 + sum_i P_i delta_i^2/delta_max_i^2
                      + Q (p_m - p_m*)^2 / p_m_max^2,     c0 + sum W + sum P + Q = 1.

    Only the ratios matter to the minimiser; :meth:`relative` builds the combination from
    the weight of each term relative to ``C(u)`` (what a QP is written with), and
    :meth:`weights` gives back the coefficients of ``C(u)``, ``nu_i^2``, ``delta_i^2`` and
    ``(p_m - p_m*)^2``.
    """

    c0: float
    W: tuple[float, ...]
    P: tuple[float, ...]
    Q: float
    u_lim: float
    nu_max: tuple[float, ...]
    delta_max: tuple[float, ...]
    p_m_max: float

    def __post_init__(self) -> None:
        terms = (self.c0, *self.W, *self.P, self.Q)
        if not all(math.isfinite(t) and t >= 0 for t in terms) or self.c0 <= 0:
            raise ValueError(f"weights must be finite, >= 0 and c0 > 0, got {terms}")
        if abs(sum(terms) - 1.0) > 1e-9:
            raise ValueError(f"weights of (6.22) must sum to 1, got {sum(terms)!r}")
        scales = (self.u_lim, *self.nu_max, *self.delta_max, self.p_m_max)
        if not all(math.isfinite(s) and s > 0 for s in scales):
            raise ValueError(f"normalising maxima must be finite and > 0, got {scales}")
        if not len(self.W) == len(self.nu_max) == len(self.P) == len(self.delta_max):
            raise ValueError("need one W, nu_max, P, delta_max per adaptive penalty")

    @classmethod
    def relative(
        cls, u_lim: float, w_nu: Sequence[float], w_delta: Sequence[float], w_p_m: float = 0.0,
        nu_max: Sequence[float] | None = None, delta_max: Sequence[float] | None = None,
        p_m_max: float = 1.0,
    ) -> NormalisedCost:
        """The combination whose ``nu_i^2``, ``delta_i^2``, ``(p_m - p_m*)^2`` coefficients
        are ``w_nu[i]``, ``w_delta[i]``, ``w_p_m`` times that of ``C(u)``."""
        nu_max = tuple(nu_max) if nu_max is not None else (1.0,) * len(w_nu)
        delta_max = tuple(delta_max) if delta_max is not None else (1.0,) * len(w_delta)
        raw_W = [w * s * s / u_lim for w, s in zip(w_nu, nu_max, strict=True)]
        raw_P = [w * s * s / u_lim for w, s in zip(w_delta, delta_max, strict=True)]
        raw_Q = w_p_m * p_m_max * p_m_max / u_lim
        total = 1.0 + sum(raw_W) + sum(raw_P) + raw_Q
        return cls(1.0 / total, tuple(x / total for x in raw_W), tuple(x / total for x in raw_P),
                   raw_Q / total, u_lim, nu_max, delta_max, p_m_max)

    def weights(self) -> tuple[float, tuple[float, ...], tuple[float, ...], float]:
        """Coefficients of ``C(u)``, ``nu_i^2``, ``delta_i^2`` and ``(p_m - p_m*)^2``."""
        return (
            self.c0 / self.u_lim,
            tuple(w / s**2 for w, s in zip(self.W, self.nu_max, strict=True)),
            tuple(p / s**2 for p, s in zip(self.P, self.delta_max, strict=True)),
            self.Q / self.p_m_max**2,
        )


# --- one configuration ----------------------------------------------------------------------


@dataclass(frozen=True)
class PACBF:
    """A PACBF of relative degree ``m`` for ``q`` controls, with its penalty settings.

    ``p_star``: the targets ``p_i*`` (``m`` values; a penalty kept constant has this value).
    ``adaptive``: which penalties vary (default all); a constant ``p_i``, ``i < m``, has no
    ``nu_i``/``delta_i`` (its chain must stay at rest), a constant ``p_m`` no column.
    ``p_min``/``p_max``: bounds on every ``p_i`` (Remark 6.2; default 0 and 10: an upper
    bound keeps ``p_i alpha_i(psi_{i-1})`` going to 0 with ``psi_{i-1}``, so a sampled
    controller does not overshoot; ``p_m``'s bounds are box bounds of the QP).
    ``k_bound``: gain of the HOCBFs on the bounds; ``eps``, ``lam``: the CLFs (6.19)-(6.20).
    """

    m: int
    p_star: tuple[float, ...]
    q: int = 1
    adaptive: tuple[bool, ...] | None = None
    alphas: tuple[ClassK, ...] | None = None
    p_min: float = 0.0
    p_max: float = 10.0
    k_bound: float = 1.0
    eps: float = 1.0
    lam: float = 1.0
    keep: NDArray[np.int64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.m < 1 or self.q < 1:
            raise ValueError(f"need m >= 1 and q >= 1, got m = {self.m}, q = {self.q}")
        if len(self.p_star) != self.m:
            raise ValueError(f"need m = {self.m} targets p_i*, got {self.p_star}")
        if not 0.0 <= self.p_min < self.p_max:
            raise ValueError(f"need 0 <= p_min < p_max, got {self.p_min}, {self.p_max}")
        if not all(self.p_min <= p <= self.p_max for p in self.p_star):
            raise ValueError(f"targets p_i* must lie in [p_min, p_max], got {self.p_star}")
        adaptive = self.adaptive if self.adaptive is not None else (True,) * self.m
        if len(adaptive) != self.m:
            raise ValueError(f"need m = {self.m} adaptive flags, got {adaptive}")
        object.__setattr__(self, "adaptive", tuple(adaptive))
        i_nu, i_pm, i_delta = _layout(self.q, self.m)
        cols = list(range(self.q))
        cols += [i_nu + i for i in range(self.m - 1) if adaptive[i]]
        cols += [i_pm] if adaptive[-1] else []
        cols += [i_delta + i for i in range(self.m - 1) if adaptive[i]]
        object.__setattr__(self, "keep", np.array(cols, dtype=np.int64))

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the QP's decision variables (the columns of :meth:`rows`)."""
        full = ([f"u{j + 1}" for j in range(self.q)]
                + [f"nu{i}" for i in range(1, self.m)] + [f"p{self.m}"]
                + [f"delta{i}" for i in range(1, self.m)])
        return tuple(full[j] for j in self.keep)

    def aux0(self, p0: Sequence[float] | None = None) -> AuxState:
        """Initial auxiliary state: ``p_i(0) = p0[i-1]`` (default ``p_i*``), at rest."""
        return AuxState.at_rest(p0 if p0 is not None else self.p_star[: self.m - 1])

    def rows(self, lf: Sequence[float], lglf: ArrayLike, aux: AuxState) -> tuple[Rows, WRow]:
        """Every row of the QP over the kept columns: the PACBF row first, then the penalty
        bounds and CLFs of the adaptive penalties. Also returns the full PACBF row."""
        pac = pacbf_row(lf, lglf, aux, self.alphas)
        n = self.q + 2 * self.m - 1
        fixed_b = pac.b
        a = pac.a.copy()
        _, i_pm, _ = _layout(self.q, self.m)
        if not self.adaptive[-1]:  # constant p_m: its term moves to the right-hand side
            fixed_b -= a[i_pm] * self.p_star[-1]
            a[i_pm] = 0.0
        ad = [i for i in range(self.m - 1) if self.adaptive[i]]
        lo = [self.p_min if i in ad else -math.inf for i in range(self.m - 1)]
        hi = [self.p_max if i in ad else math.inf for i in range(self.m - 1)]
        bounds = penalty_bound_rows(aux, self.q, lo, hi, self.k_bound)
        clf = penalty_clf_rows(aux, self.q, self.p_star, self.eps, self.lam)
        A = np.vstack([a.reshape(1, n), bounds.A, clf.A[ad]])
        B = np.concatenate([[fixed_b], bounds.B, clf.B[ad]])
        return Rows(A[:, self.keep], B), pac

    def full_nu(self, x: Sequence[float]) -> tuple[float, ...]:
        """``(nu_1..nu_{m-1})`` from a solution over the kept columns (0 where constant)."""
        i_nu, _, _ = _layout(self.q, self.m)
        full = np.zeros(self.q + 2 * self.m - 1)
        full[self.keep] = np.asarray(x, dtype=float)
        return tuple(float(v) for v in full[i_nu : i_nu + self.m - 1])

    def p_m(self, x: Sequence[float]) -> float:
        """``p_m`` of a solution over the kept columns (``p_star[-1]`` if constant)."""
        if not self.adaptive[-1]:
            return float(self.p_star[-1])
        _, i_pm, _ = _layout(self.q, self.m)
        return float(np.asarray(x, dtype=float)[int(np.flatnonzero(self.keep == i_pm)[0])])

    def index(self, name: str) -> int:
        """Column of the decision variable ``name`` (see :attr:`names`)."""
        return self.names.index(name)
