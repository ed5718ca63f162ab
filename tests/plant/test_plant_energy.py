"""Energy conservation of the fixed-step integrator with the actuators removed.

E_scale is the kinetic energy at the start (the potential energy has an arbitrary
datum). RK4 at the default 2e-4 s step loses ~4e-4 of it in 5 s (its numerical damping of
the 118 Hz second bending mode, h*w = 0.15, about 5 % of that mode's 1 % structural
damping); the 1e-6 target is met at 5e-5 s (4.4e-7, error ~ h^4), which this test uses
via integrator.step_s.
"""
from __future__ import annotations

import numpy as np
import pytest

from hil.plant.integrator import CompiledPlant
from hil.plant.params import load_plant_params

Y0_Q = [0.3, 0.6, -0.4, 0.01, -0.002]         # pose + modal amplitudes (m)
Y0_QD = [0.5, -0.3, 0.8, 0.5, 0.3]             # joint rates (rad/s) and modal rates (m/s)


def energy_drift(step_s: float, duration_s: float = 5.0) -> tuple[float, float]:
    params = load_plant_params(overrides={"integrator.step_s": step_s})
    plant = CompiledPlant(params, actuators_on=False)
    y = np.zeros(19)
    y[:5], y[5:10] = Y0_Q, Y0_QD
    y[13:19] = 1e7   # chambers (irrelevant with the actuators removed)
    plant.set_state(y)
    k0, v0 = plant.energy()
    worst = 0.0
    for _ in range(int(round(duration_s / 1e-3))):
        plant.step(np.zeros(3), 1e-3)
        k, v = plant.energy()
        worst = max(worst, abs(k + v - k0 - v0))
    return worst / k0, k0


def test_energy_drift_below_1e6_over_5s():
    drift, k0 = energy_drift(5e-5)
    assert k0 > 100.0   # a non-trivial start: several hundred J of motion
    assert drift < 1e-6, f"relative energy drift {drift:.3e} at h = 5e-5 s"


def test_energy_drift_at_default_step_is_small_and_dissipative():
    drift, _ = energy_drift(2e-4)
    # documented figure ~4.5e-4 (docs/model.md); guards against a regression of RK4/the model
    assert drift < 1e-3, f"relative energy drift {drift:.3e} at the default step"


@pytest.mark.parametrize("h", [1e-4])
def test_energy_error_converges_like_rk4(h):
    d1, _ = energy_drift(h, 1.0)
    d2, _ = energy_drift(h / 2, 1.0)
    assert d1 / d2 > 10.0   # RK4: ~2^4..2^5 per halving
