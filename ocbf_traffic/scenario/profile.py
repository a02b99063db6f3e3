"""Piecewise-linear profiles of a bound over time or a path position (book (6.17)).

Kept below the control layer because the scenario configuration parses them
(``vehicle.u_min`` over the path position); :mod:`ocbf_traffic.control.adaptive`
re-exports :class:`Profile` for the PACBF code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ocbf_traffic.errors import UserError

FloatArray = NDArray[np.float64]

__all__ = ["Profile"]


@dataclass(frozen=True)
class Profile:
    """A piecewise-linear function through the breakpoints ``(x[k], y[k])``, constant beyond
    the first and the last one (so Lipschitz, as (6.17) asks of time-varying bounds).

    ``x`` is whatever the bound varies along: time in s, a path position in m. ``profile(x)``
    evaluates at a scalar (returns ``float``) or an array (returns an array).
    """

    x: tuple[float, ...]
    y: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.x) != len(self.y) or not self.x:
            raise ValueError(f"need as many breakpoints as values (>= 1), got {self.x}, {self.y}")
        if not all(math.isfinite(v) for v in self.x + self.y):
            raise ValueError(f"breakpoints and values must be finite, got {self.x}, {self.y}")
        if any(b <= a for a, b in zip(self.x, self.x[1:], strict=False)):
            raise ValueError(f"breakpoints must increase strictly, got {self.x}")

    @classmethod
    def constant(cls, value: float) -> Profile:
        """The constant ``value`` everywhere."""
        return cls((0.0,), (float(value),))

    @classmethod
    def parse(
        cls, text: str, name: str, lo: float | None = None, hi: float | None = None,
        lo_open: bool = True, hi_open: bool = False,
    ) -> Profile:
        """``"X:VALUE,X:VALUE,..."`` (X increasing strictly) or a single ``"VALUE"``.

        Values must lie in ``(lo, hi]`` (either end closed or open by ``lo_open``,
        ``hi_open``; either may be ``None``: unbounded). Raises :class:`UserError` naming
        ``name``, the bad part and what is allowed, in one line.
        """
        low = "" if lo is None else f"{lo:g} {'<' if lo_open else '<='} "
        high = "" if hi is None else f" {'<' if hi_open else '<='} {hi:g}"
        allowed = (f"allowed: 'X:VALUE,X:VALUE,...' with X increasing and {low}VALUE{high}, "
                   "or one VALUE")

        def number(part: str, what: str) -> float:
            try:
                val = float(part)
            except ValueError:
                val = math.nan
            if not math.isfinite(val):
                raise UserError(f"{name} {text!r}: {what} {part.strip()!r} is not a finite "
                                f"number; {allowed}")
            return val

        xs: list[float] = []
        ys: list[float] = []
        parts = text.split(",")
        for part in parts:
            if ":" in part:
                x_text, _, y_text = part.partition(":")
                xs.append(number(x_text, "breakpoint"))
            elif len(parts) == 1:
                y_text = part
                xs.append(0.0)
            else:
                raise UserError(f"{name} {text!r}: {part.strip()!r} is not 'X:VALUE'; {allowed}")
            y = number(y_text, "value")
            too_low = lo is not None and (y <= lo if lo_open else y < lo)
            if too_low or (hi is not None and (y >= hi if hi_open else y > hi)):
                raise UserError(f"{name} {text!r}: value {y:g} is out of range; {allowed}")
            ys.append(y)
            if len(xs) > 1 and xs[-1] <= xs[-2]:
                raise UserError(f"{name} {text!r}: breakpoint {xs[-1]:g} does not follow "
                                f"{xs[-2]:g}; {allowed}")
        return cls(tuple(xs), tuple(ys))

    def __call__(self, x: ArrayLike) -> FloatArray | float:
        out = np.interp(x, self.x, self.y)
        return float(out) if np.ndim(out) == 0 else out

    @property
    def lipschitz(self) -> float:
        """The Lipschitz constant: the steepest slope between breakpoints (0 if constant)."""
        dx, dy = np.diff(self.x), np.diff(self.y)
        return float(np.max(np.abs(dy / dx))) if dx.size else 0.0

    def __str__(self) -> str:
        return ",".join(f"{x:g}:{y:g}" for x, y in zip(self.x, self.y, strict=True))
