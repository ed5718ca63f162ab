"""Assumed modes of link 3 and the locked-joint bending frequencies."""
from __future__ import annotations

import numpy as np
import pytest

from hil.plant.info import locked_modes_hz
from hil.plant.integrator import CompiledPlant
from hil.plant.modes import ModalShapes, beam_frequency_hz, clamped_free_roots, pinned_free_roots

from .helpers import random_pose

PINNED_FREE_HZ = np.array([34.08, 110.45])     # Euler-Bernoulli, EI 1e7, 40 kg/m, 6 m
CLAMPED_FREE_HZ = np.array([7.77, 48.71])


def test_roots():
    np.testing.assert_allclose(pinned_free_roots(), [3.926602, 7.068583], atol=2e-6)
    np.testing.assert_allclose(clamped_free_roots(), [1.875104, 4.694091], atol=2e-6)


def test_modal_integrals_match_reference():
    I = ModalShapes.pinned_free(6.0).integrals()
    np.testing.assert_allclose(I["int_phi"], [1.57063, 0.84780], atol=2e-5)
    np.testing.assert_allclose(I["int_l_phi"], [0.0, 0.0], atol=1e-10)     # exactly 0, by parts
    np.testing.assert_allclose(np.diag(I["int_phi_phi"]), [2.99767, 3.00000], atol=2e-5)
    assert abs(I["int_phi_phi"][0, 1]) < 1e-10                              # orthogonal
    np.testing.assert_allclose(I["int_phidd_sq"], [0.549853, 5.77890], rtol=2e-5)
    np.testing.assert_allclose(I["phi_tip"], [-1.41366, 1.41421], atol=2e-5)


def test_euler_bernoulli_values():
    hz = [beam_frequency_hz(r, 1e7, 40.0, 6.0) for r in pinned_free_roots()]
    np.testing.assert_allclose(hz, PINNED_FREE_HZ, atol=0.006)
    hz = [beam_frequency_hz(r, 1e7, 40.0, 6.0) for r in clamped_free_roots()]
    np.testing.assert_allclose(hz, CLAMPED_FREE_HZ, atol=0.006)


def test_locked_modes_match_pinned_free_within_1_percent(params_no_payload):
    """eig(M_pp^-1 K) with payload 0 at random locked poses vs the pinned-free beam."""
    plant = CompiledPlant(params_no_payload)
    exact = params_no_payload.pinned_free_hz()
    rng = np.random.default_rng(5)
    for _ in range(20):
        hz = locked_modes_hz(params_no_payload, random_pose(rng)[:3], plant)
        err = np.abs(hz / exact - 1.0)
        assert err.max() < 0.01, (hz, exact)
        assert np.abs(hz / PINNED_FREE_HZ - 1.0).max() < 0.01
        assert err.max() < 1e-9     # in fact exact: the basis is the pinned-free eigenbasis


def test_payload_lowers_the_modes(params):
    hz = locked_modes_hz(params)
    assert np.all(hz < PINNED_FREE_HZ) and np.all(hz > 0.85 * PINNED_FREE_HZ)
    np.testing.assert_allclose(hz, [31.52, 103.42], atol=0.01)


@pytest.mark.parametrize("ei,rho,length", [(2e7, 40.0, 6.0), (1e7, 25.0, 4.0)])
def test_locked_modes_follow_the_beam_parameters(ei, rho, length):
    from hil.plant.params import load_plant_params

    p = load_plant_params(overrides={"arm.link3_bending_stiffness_nm2": ei, "arm.link3_density_kg_m": rho,
                                     "arm.link3_length_m": length, "plant.payload_mass": 0.0})
    exact = [beam_frequency_hz(r, ei, rho, length) for r in pinned_free_roots()]
    np.testing.assert_allclose(locked_modes_hz(p), exact, rtol=1e-9)
