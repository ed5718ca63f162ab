"""Strain-gauge node and the strain-to-modal reconstruction on the plant's own modes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.signals import GaussianNoise, node_rng
from firmware_model.strain import StrainConfig, StrainGauges, gauge_matrix, reconstruction_matrix

LSB = 1e-7
SIGMA = 2e-8


@pytest.fixture(scope="module")
def G(plant_params):
    from hdfra_rt.core.beam import ModalShapes

    shapes = ModalShapes.pinned_free(plant_params["arm.link3_length_m"])
    pos = np.asarray(StrainConfig().gauge_positions_m)
    return gauge_matrix(shapes.phi_dd(pos), plant_params["arm.link3_half_depth_m"])


def test_devices_and_controller_agree_on_the_gauges(G, plant_params):
    """The controller's reconstruction matrix (its config) inverts the plant's gauge
    matrix: same gauge positions, same half depth, same mode shapes."""
    from hdfra_rt.config.controller import load_controller_config, strain_to_modal_matrix

    cfg = load_controller_config()
    assert tuple(cfg["nominal.gauge_positions_m"]) == StrainConfig().gauge_positions_m
    assert cfg["nominal.link3_half_depth_m"] == plant_params["arm.link3_half_depth_m"]
    np.testing.assert_allclose(strain_to_modal_matrix(cfg) @ G, np.eye(2), atol=1e-12)


def test_condition_number_of_the_default_gauges(G):
    assert np.linalg.cond(G) == pytest.approx(2.321, abs=1e-3)     # docs/hil.md


def test_reconstruction_is_exact_without_measurement_error(G):
    dev = StrainGauges(G, StrainConfig(noise_sigma=0.0, resolution=1e-15, range_strain=1.0))
    M = reconstruction_matrix(G)
    rng = np.random.default_rng(1)
    for p in rng.uniform(-5e-3, 5e-3, (200, 2)):
        e1, e2, _ = dev.sample(p[0], p[1], 0.0)
        np.testing.assert_allclose(M @ [e1, e2], p, rtol=0, atol=1e-13)


def test_reconstruction_error_with_quantisation_and_noise(G):
    """Error = G^-1 (quantisation + noise): its rms matches the prediction
    sqrt(sigma^2 + LSB^2/12) * ||row of G^-1||, and it never exceeds
    ||G^-1||_inf (LSB/2 + 5 sigma)."""
    M = reconstruction_matrix(G)
    dev = StrainGauges(G, StrainConfig(), GaussianNoise(node_rng(0, 0x40)))
    rng = np.random.default_rng(2)
    P = rng.uniform(-2e-3, 2e-3, (20000, 2))
    err = np.array([M @ dev.sample(p[0], p[1], 0.0)[:2] - p for p in P])
    rms = np.sqrt((err**2).mean(axis=0))
    predicted = math.sqrt(SIGMA**2 + LSB**2 / 12) * np.sqrt((M**2).sum(axis=1))
    np.testing.assert_allclose(rms, predicted, rtol=0.05)
    assert np.abs(err).max() <= np.linalg.norm(M, np.inf) * (LSB / 2 + 5 * SIGMA)
    assert rms[0] < 1e-6 and rms[1] < 5e-7                          # docs/hil.md figure


def test_reconstruction_on_a_plant_run(plant_params):
    """The strain node on the moving plant (valve current pulses excite both modes):
    the reconstructed modal coordinates track the plant's true ones within the bound."""
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet, PlantTruth

    plant = Plant(plant_params)
    rest = plant.reset((0.0, 0.3, 0.2))
    ds = DeviceSet(plant_params, profile="hdfra-e2e", seed=5)
    ds.boot(0.0, start_operational=True, initial_current_a=rest.hold_current_a)
    M = reconstruction_matrix(ds.gauge_matrix)
    bound = np.linalg.norm(M, np.inf) * (LSB / 2 + 5 * SIGMA)
    truth = PlantTruth()
    dt = 1e-3
    errs, amps = [], []
    for k in range(600):
        t = k * dt
        res = ds.sync(k, truth.read(plant.sim), t, emit_frames=False)
        if "StrainL3" in res.fresh:
            p_hat = M @ res.measured.strain
            errs.append(p_hat - truth.q[3:5])
            amps.append(np.abs(truth.q[3:5]))
        plant.sim.step(ds.advance(dt), dt)
        pulse = 0.02 if (k // 50) % 2 == 0 else -0.02
        ds.set_setpoints(rest.hold_current_a + np.array([0.0, pulse, -pulse]), t)
    errs = np.array(errs)
    assert len(errs) == 300                                           # every odd SYNC
    assert np.max(np.abs(errs)) <= bound
    assert np.max(np.array(amps)[:, 0]) > 50 * bound                 # the modes did move
