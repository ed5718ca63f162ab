"""Static equilibrium: rest_state() holds still with its hold currents."""
from __future__ import annotations

import numpy as np
import pytest

from hil.plant.integrator import CompiledPlant
from hil.plant.model import rest_state


@pytest.mark.parametrize("gamma", [(0.0, 0.0, 0.0), (0.0, 0.5, 0.3), (0.6, -0.5, 0.0), (-1.0, 0.8, -0.3)])
def test_rest_state_holds_still_for_1s(params, gamma):
    plant = CompiledPlant(params)
    rest = rest_state(params, gamma, plant)
    np.testing.assert_allclose(rest.y[:3], gamma)
    plant.set_state(rest.y)
    drift = 0.0
    for _ in range(1000):
        plant.step(rest.hold_current_a, 1e-3)
        drift = max(drift, np.abs(plant.q - rest.y[:5]).max())
    assert drift < 1e-9, f"drift {drift:.3e} rad over 1 s at gamma={gamma}"
    # the rest state is a true fixed point of the model
    assert np.abs(plant.derivative(rest.y, rest.hold_current_a)[5:10]).max() < 1e-9


def test_rest_state_balances_gravity(params):
    plant = CompiledPlant(params)
    rest = rest_state(params, (0.0, 0.5, 0.3), plant)
    out = plant.actuator_outputs(rest.y)
    np.testing.assert_allclose(out["torque_nm"], rest.static_torque_nm, rtol=1e-9, atol=1e-6)
    assert rest.static_torque_nm[1] < -1000.0     # leaning forward: gravity pulls joint 2 down
    assert np.all(np.abs(rest.hold_current_a) < 1e-3)


def test_actuator_outputs_geometry(params):
    """Moment arm and piston position against the mounting triangle (law of cosines)."""
    from hil.plant.info import actuator_geometry

    plant = CompiledPlant(params)
    for gamma in ([0.0, 0.0, 0.0], [0.3, 0.7, -0.4]):
        rest = rest_state(params, gamma, plant)
        out = plant.actuator_outputs(rest.y)
        geo = actuator_geometry(params, gamma)
        np.testing.assert_allclose(out["moment_arm"], [g["moment_arm"] for g in geo], rtol=1e-12)
        np.testing.assert_allclose(out["piston_m"][1:], [g["piston_m"] for g in geo[1:]], rtol=1e-12)
        assert out["piston_m"][0] == 0.0
    # numerical d(length)/d(gamma) equals the moment arm
    a, b, chi0 = 1.0, 0.2, params["cylinder2.mount_angle_at_zero_rad"]
    length = lambda g: np.sqrt(a * a + b * b - 2 * a * b * np.cos(chi0 + g))  # noqa: E731
    eps = 1e-6
    assert abs((length(0.2 + eps) - length(0.2 - eps)) / (2 * eps)
               - actuator_geometry(params, [0, 0.2, 0])[1]["moment_arm"]) < 1e-9
