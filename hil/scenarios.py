"""Scenarios of the paper's section 5 (and a registry for more).

A scenario fixes the desired trajectory, the initial joint angles, the duration and the
injected lumped uncertainties d (SRS, joint acceleration, rad/s^2) and d1 (FHS, actuator
torque rate, N m/s), eq. (72) of the paper:
    d = d1 = [0.001 sin(t) w1, 0.0001 cos(t) w2, 0.0001 cos(t) w3],
w_i white noise of amplitude 1: uniform on [-1, 1], drawn every sampling period (10 ms)
from a seeded generator and held in between.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hdfra_rt.errors import UserError

from hdfra_rt.reference import PAPER_TRAJECTORY  # noqa: E402 - the one definition
PAPER_DURATION_S = 10.0
D_AMPLITUDE = (1e-3, 1e-4, 1e-4)


@dataclass
class Scenario:
    name: str
    trajectory: tuple[str, str, str] = PAPER_TRAJECTORY
    duration_s: float = PAPER_DURATION_S
    gamma0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbed: bool = False
    seed: int = 0
    sample_period_s: float = 0.01
    _noise: np.ndarray | None = field(default=None, repr=False)

    def _draw(self, n: int) -> np.ndarray:
        if self._noise is None or self._noise.shape[0] < n:
            rng = np.random.default_rng(self.seed)
            self._noise = rng.uniform(-1.0, 1.0, size=(max(n, 1), 2, 3))
        return self._noise

    def disturbance(self, t_s: float, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(d_acc[3] rad/s^2, d_torque_rate[3] N m/s) at time t (held per sample)."""
        if not self.disturbed:
            return np.zeros(3), np.zeros(3)
        i = int(math.floor(t_s / self.sample_period_s + 1e-9))
        w = self._draw(int(self.duration_s / self.sample_period_s) + 2)[min(i, self._noise.shape[0] - 1)]
        shape = np.array([math.sin(t_s), math.cos(t_s), math.cos(t_s)]) * np.asarray(D_AMPLITUDE)
        return shape * w[0], shape * w[1]

    def disturbance_table(self, n: int, dt_s: float) -> np.ndarray:
        """(n, 6): ``disturbance(k * dt_s, k)`` for k < n, d_acc in columns 0-2 and
        d_torque_rate in 3-5, bit for bit the per-step values (the same scalar libm sin/cos
        and IEEE products), for loops that take the whole schedule up front."""
        out = np.zeros((n, 6))
        if not self.disturbed or n == 0:
            return out
        t = [k * dt_s for k in range(n)]
        noise = self._draw(int(self.duration_s / self.sample_period_s) + 2)
        idx = np.minimum(np.floor(np.asarray(t) / self.sample_period_s + 1e-9).astype(np.int64),
                         noise.shape[0] - 1)
        w = noise[idx]                                      # (n, 2, 3)
        sin_t = [math.sin(x) for x in t]
        cos_t = [math.cos(x) for x in t]
        shape = np.column_stack([sin_t, cos_t, cos_t]) * np.asarray(D_AMPLITUDE)
        out[:, :3] = shape * w[:, 0]
        out[:, 3:] = shape * w[:, 1]
        return out


def reference_start(trajectory=PAPER_TRAJECTORY) -> tuple[float, float, float]:
    """The desired joint angles at t = 0."""
    from hdfra_rt.reference import reference_table

    return tuple(float(x) for x in reference_table(trajectory, 0.01, 0.01)[0, :, 0])   # row 0: t = 0


def get_scenario(name: str, seed: int = 0) -> Scenario:
    """paper-nominal / paper-disturbed: the arm starts at rest at gamma = 0, as section 5
    prints it (so joint 1 starts 1 rad from cos 0). The -rest variants start the arm at
    rest on the reference, gamma(0) = gamma_d(0) = (1, 0, 0): the start the paper's
    figures imply (errors of 1e-4 rad from t = 0)."""
    on_reference = name.endswith("-rest")
    base = name[:-len("-rest")] if on_reference else name
    if base not in ("paper-nominal", "paper-disturbed"):
        raise UserError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    gamma0 = reference_start() if on_reference else (0.0, 0.0, 0.0)
    return Scenario(name, gamma0=gamma0, disturbed=base == "paper-disturbed", seed=seed)


SCENARIOS = ("paper-nominal", "paper-disturbed", "paper-nominal-rest", "paper-disturbed-rest")
