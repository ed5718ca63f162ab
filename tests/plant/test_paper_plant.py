"""The paper's own plant (`--plant paper`, hil/plant/paper_integrator.pyx): eq. 7's arm with
eq. 15 on every joint, u' + A u + B gamma' = C I, A, B, C from Table 3 through eq. 14.

* the coefficients are eq. 14's formulas on Table 3 (sigma_1 the orifice equation at P_3);
* the compiled derivative is eq. 15 term by term (and d1 of eq. 58 adds to u');
* the integrated torques obey eq. 15 (central differences of the RK4 trajectory);
* arm and oil columns exchange energy without loss when A = 0 and no current flows, and
  lose exactly A u^2 / B when A > 0;
* at rest with the hold currents the arm does not move;
* it loads by name, from a copied file, and refuses incomplete files.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdfra_rt.errors import ConfigError
from hil.plant.model import Plant, paper_rest_state
from hil.plant.paper_integrator import PaperPlant
from hil.plant.params import load_plant_params


@pytest.fixture(scope="module")
def paper():
    return load_plant_params("paper")


def _lossless(**extra):
    over = {"plant.hydraulics.flow_pressure_coefficient_m3_pa_s": 0.0,
            "plant.hydraulics.leakage_coefficient_m3_pa_s": 0.0}
    over.update(extra)
    return load_plant_params("paper", over)


def _moving_state():
    y = np.zeros(13)
    y[:5] = [0.3, 0.6, -0.4, 0.01, -0.002]
    y[5:10] = [0.5, -0.3, 0.8, 0.5, 0.3]
    y[10:13] = [2e3, -5e3, 3e3]
    return y


def test_coefficients_are_eq14_on_table3(paper):
    c = paper.eq15()
    sigma1 = 0.8 * 0.04 * math.sqrt(2.0 * (7e6 - 5e6) / 870.0)
    assert math.isclose(paper.sigma1(), sigma1, rel_tol=1e-15)
    assert math.isclose(c["A"], 4 * 7e8 * (4e-13 + 5e-13) / 0.002, rel_tol=1e-14)      # 1.26 1/s
    assert math.isclose(c["B"], 4 * 7e8 * 0.2 ** 2 / 0.002, rel_tol=1e-14)              # 5.6e10 N m/rad
    assert math.isclose(c["C"], 4 * 7e8 * 0.2 * sigma1 * 0.08 / 0.002, rel_tol=1e-14)   # 4.86e10 N m/(A s)
    sim = PaperPlant(paper)
    for key in ("A", "B", "C"):
        np.testing.assert_array_equal(sim.coefficients[key], [c[key]] * 3)


def test_derivative_is_eq15_term_by_term(paper):
    sim = PaperPlant(paper)
    c = paper.eq15()
    rng = np.random.default_rng(4)
    for _ in range(50):
        y = _moving_state() * rng.uniform(-2.0, 2.0, 13)
        i = rng.uniform(-3.0, 3.0, 3)
        d1 = rng.uniform(-1.0, 1.0, 3)
        sim.set_disturbance(np.zeros(3), d1)
        yd = sim.derivative(y, i)
        expected = -c["A"] * y[10:13] - c["B"] * y[5:8] + c["C"] * i + d1
        np.testing.assert_allclose(yd[10:13], expected, rtol=1e-14, atol=1e-6)
        np.testing.assert_array_equal(yd[:5], y[5:10])


def test_integrated_torques_obey_eq15():
    # central differences of the RK4 trajectory against the right-hand side at the midpoint,
    # at a step small against the ~20 kHz oil column of joint 1 (h w = 0.013)
    paper = load_plant_params("paper", {"integrator.step_s": 1e-7})
    sim = PaperPlant(paper)
    c = paper.eq15()
    y0 = _moving_state()
    sim.set_state(y0)
    i = np.array([0.4, -0.2, 0.1])
    h = sim.h
    states = [sim.get_state()]
    for _ in range(2):
        sim.step(i, h)
        states.append(sim.get_state())
    du = (states[2][10:13] - states[0][10:13]) / (2 * h)
    rhs = -c["A"] * states[1][10:13] - c["B"] * states[1][5:8] + c["C"] * i
    scale = c["B"] * np.max(np.abs(states[1][5:8]))
    assert np.max(np.abs(du - rhs)) < 1e-4 * scale


def test_arm_and_oil_exchange_energy_without_loss():
    sim = PaperPlant(_lossless())
    sim.set_state(_moving_state())

    def energy():
        k, v = sim.energy()
        return k + v + sim.hydraulic_energy()

    e0, k0 = energy(), sim.energy()[0]
    for _ in range(100):
        sim.step([0.0, 0.0, 0.0], 5e-3)
    # RK4 at 5 us damps the ~20 kHz oil column of joint 1 slightly (docs/model.md)
    assert abs(energy() - e0) < 1e-3 * k0


def test_flow_pressure_coefficient_dissipates_a_u2_over_b(paper):
    sim = PaperPlant(load_plant_params("paper", {"plant.hydraulics.flow_pressure_coefficient_m3_pa_s": 4e-10}))
    c = sim.coefficients
    sim.set_state(_moving_state())

    def energy():
        k, v = sim.energy()
        return k + v + sim.hydraulic_energy()

    e0, lost = energy(), 0.0
    dt = 1e-4
    for _ in range(1000):
        u0 = sim.torque
        sim.step([0.0, 0.0, 0.0], dt)
        u1 = sim.torque
        lost += dt * 0.5 * float(np.sum(c["A"] * (u0 ** 2 + u1 ** 2) / c["B"]))
    assert lost > 0.1 * sim.energy()[0]
    assert math.isclose(e0 - energy(), lost, rel_tol=0.02)


@pytest.mark.parametrize("gamma0", [(0.0, 0.0, 0.0), (1.0, 0.3, -0.2)])
def test_rest_state_holds_still(paper, gamma0):
    plant = Plant(paper)
    rest = plant.reset(gamma0)
    assert plant.is_paper
    np.testing.assert_allclose(rest.hold_current_a, paper.eq15()["A"] * rest.static_torque_nm / paper.eq15()["C"])
    q0 = plant.sim.q.copy()
    for _ in range(200):
        plant.sim.step(rest.hold_current_a, 1e-3)
    assert np.max(np.abs(plant.sim.q - q0)) < 1e-9


def test_reported_pressures_carry_the_load_pressure(paper):
    plant = Plant(paper)
    plant.reset((0.0, 0.4, 0.2))
    pa, pb = plant.sim.pressures
    np.testing.assert_allclose((pa - pb) * 0.2, plant.sim.torque, rtol=1e-12)
    np.testing.assert_allclose(0.5 * (pa + pb), 3.5e6)


def test_loads_by_name_from_a_copy_and_with_overrides(tmp_path, paper):
    from hil.plant.paper_params import PAPER_PLANT_FILE

    copy = tmp_path / "mine.toml"
    copy.write_text(PAPER_PLANT_FILE.read_text())
    mine = load_plant_params(copy)
    assert mine.kind == "paper" and dict(mine.values) == dict(paper.values)
    low = load_plant_params("paper", {"plant.bulk_modulus": 3.5e8})
    assert math.isclose(low.eq15()["B"], paper.eq15()["B"] / 2, rel_tol=1e-14)
    rest = paper_rest_state(paper)
    assert rest.y.shape == (13,)


def test_incomplete_paper_file_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[hydraulics]\nmodel = "eq15"\nbulk_modulus_pa = 7e8\n')
    with pytest.raises(ConfigError, match="missing key"):
        load_plant_params(bad)
    with pytest.raises(ConfigError, match="P_3 must be below"):
        load_plant_params("paper", {"plant.hydraulics.load_pressure_pa": 8e6})
