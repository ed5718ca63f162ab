"""Mechanics of the generated arm model: mass matrix, gravity, Coriolis terms."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from .helpers import random_pose

angles = st.tuples(st.floats(-np.pi, np.pi), st.floats(-1.4, 1.4), st.floats(-1.4, 1.4),
                   st.floats(-0.1, 0.1), st.floats(-0.1, 0.1))


@settings(max_examples=200, deadline=None)
@given(angles)
def test_mass_matrix_symmetric_positive_definite(plant, q):
    D = plant.mass_matrix(np.array(q))
    assert np.all(np.isfinite(D))
    np.testing.assert_allclose(D, D.T, rtol=0, atol=1e-12 * np.abs(D).max())
    eig = np.linalg.eigvalsh(D)
    assert eig.min() > 0.0
    np.linalg.cholesky(D)  # raises if not SPD


def test_mass_matrix_at_home(plant, params):
    """Vertical pose: yaw decouples; D11 = turntable + column + m2 R1^2 only."""
    D = plant.mass_matrix(np.zeros(5))
    v = params.values
    r1, r2 = v["arm.link1_top_radius_m"], v["arm.link1_bottom_radius_m"]
    column = v["arm.link1_density_kg_m"] * v["arm.link1_length_m"] * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0
    d11 = v["arm.turntable_inertia_kgm2"] + column + v["arm.actuator2_mass_kg"] * r1 * r1
    assert abs(D[0, 0] - d11) < 1e-9
    assert abs(D[0, 0] - 153.56) < 1e-6
    np.testing.assert_allclose(D[0, 1:], 0.0, atol=1e-12)
    # link 2 rod + m3 + link 3 + payload about the shoulder
    L2, L3, w2, w3, m3, G = 2.5, 6.0, 20.0, 40.0, 8.0, 10.0
    d22 = w2 * L2**3 / 3 + m3 * L2**2 + w3 * (L3 * L2**2 + L2 * L3**2 + L3**3 / 3) + G * (L2 + L3) ** 2
    assert abs(D[1, 1] - d22) < 1e-6 * d22
    assert abs(D[1, 1] - 8856.67) < 0.01


def test_yaw_inertia_varies_with_reach(plant):
    d_home = plant.mass_matrix(np.zeros(5))[0, 0]
    d_out = plant.mass_matrix(np.array([0.0, 0.8, 0.0, 0.0, 0.0]))[0, 0]
    assert d_out / d_home > 20.0


def test_gravity_is_gradient_of_potential(plant):
    """bias(q, 0) = dV/dq (gravity + modal stiffness), central differences of energy()."""
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = random_pose(rng)
        g = plant.bias(q, np.zeros(5))
        grad = np.zeros(5)
        eps = 1e-6
        for i in range(5):
            yp, ym = np.zeros(19), np.zeros(19)
            yp[:5], ym[:5] = q, q
            yp[i] += eps
            ym[i] -= eps
            grad[i] = (plant.energy(yp)[1] - plant.energy(ym)[1]) / (2 * eps)
        np.testing.assert_allclose(g, grad, rtol=1e-7, atol=1e-4)


def test_kinetic_energy_is_quadratic_form(plant):
    rng = np.random.default_rng(3)
    for _ in range(30):
        y = np.zeros(19)
        y[:5] = random_pose(rng)
        y[5:10] = rng.normal(size=5)
        T = plant.energy(y)[0]
        D = plant.mass_matrix(y[:5])
        assert abs(T - 0.5 * y[5:10] @ D @ y[5:10]) < 1e-10 * max(1.0, T)


def test_coriolis_terms_are_energy_consistent(plant):
    """qd . (h(q, qd) - h(q, 0)) = 1/2 qd^T Ddot qd (passivity of the Lagrangian form)."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        q = random_pose(rng)
        qd = rng.normal(size=5)
        c = plant.bias(q, qd) - plant.bias(q, np.zeros(5))
        eps = 1e-6
        Ddot = (plant.mass_matrix(q + eps * qd) - plant.mass_matrix(q - eps * qd)) / (2 * eps)
        lhs, rhs = qd @ c, 0.5 * qd @ Ddot @ qd
        assert abs(lhs - rhs) < 1e-6 * max(1.0, abs(rhs), np.abs(c).max())
