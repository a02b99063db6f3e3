"""Sensing and actuation noise for the OCBF arm (seeded, optional).

The controller sees positions and speeds with Gaussian errors; the acceleration it commands
is applied with a Gaussian error. The recorder always measures the true state, so margins
and collisions are those of the real traffic.
"""

from __future__ import annotations

import math

import numpy as np

from ocbf_traffic.scenario.config import Noise


class NoiseModel:
    """Draws the errors of one run (its own stream, independent of the demand's)."""

    def __init__(self, cfg: Noise, seed: int):
        self.cfg = cfg
        self.rng = np.random.default_rng([seed, 0x0C8F])
        self.active = cfg.position_std_m > 0 or cfg.speed_std_mps > 0 or cfg.accel_std_mps2 > 0

    def measure(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (x, v): the truth plus independent errors (speeds kept >= 0)."""
        c = self.cfg
        if c.position_std_m > 0:
            x = x + self.rng.normal(0.0, c.position_std_m, len(x))
        if c.speed_std_mps > 0:
            v = np.maximum(v + self.rng.normal(0.0, c.speed_std_mps, len(v)), 0.0)
        return x, v

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """The acceleration actually applied for a commanded ``u``."""
        if self.cfg.accel_std_mps2 > 0:
            return u + self.rng.normal(0.0, self.cfg.accel_std_mps2, len(u))
        return u


def robust_margin(cfg: Noise, phi: float, dt: float) -> float:
    """Extra distance added to delta so the CBFs hold for the true state at ``robust_z`` sigma.

    A gap is the difference of two measured positions (std ``sqrt(2)*pos``) and the headway
    ``phi*v`` carries the speed error (``sqrt(2)*phi*speed`` for the pair); an actuation error
    shifts the next speed by ``dt*accel``, i.e. the headway by ``phi*dt*accel``.
    """
    return cfg.robust_z * math.sqrt(2.0) * (cfg.position_std_m + phi * cfg.speed_std_mps
                                            + phi * dt * cfg.accel_std_mps2)
