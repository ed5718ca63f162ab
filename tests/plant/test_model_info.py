"""`hdfra-hil model-info`: frequencies, time scales, torques, integrator step."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hil.cli import main


@pytest.fixture(scope="module")
def info(tmp_path_factory):
    path = tmp_path_factory.mktemp("mi") / "info.json"
    assert main(["model-info", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_required_keys(info):
    assert len(info["modes_hz"]) == 2 and len(info["hydraulic_hz"]) == 3
    assert info["integrator_step_s"] == 2e-4
    for key in ("rigid_hz", "flexible_hz", "timescale_note", "modes_hz_no_payload", "euler_bernoulli_hz",
                "hydraulic_hz_second_pose", "linearised_home", "torques", "integrator", "separation"):
        assert key in info
    assert "BELOW" in info["timescale_note"] and "1 ms" in info["timescale_note"]
    np.testing.assert_allclose(info["rigid_hz"], np.array([2.0, 1.5, 1.2]) / (2 * math.pi))
    assert info["flexible_hz"] == info["modes_hz"]


def test_modes(info):
    np.testing.assert_allclose(info["modes_hz_no_payload"], [34.08, 110.45], rtol=0.01)
    np.testing.assert_allclose(info["euler_bernoulli_hz"]["clamped_free"], [7.77, 48.71], atol=0.01)
    assert info["modes_hz"][0] < info["modes_hz_no_payload"][0]    # 10 kg at the tip


def test_hydraulic_frequencies(info, params):
    beta, dm, v = params["hydraulics.bulk_modulus_pa"], params["motor.displacement_m3_rad"], params["motor.chamber_volume_m3"]
    d11 = info["hydraulic_inertia_kgm2"][0]
    assert abs(d11 - 153.56) < 1e-6
    f_motor = math.sqrt(beta * dm * dm * 2.0 / v / d11) / (2 * math.pi)
    assert abs(info["hydraulic_hz"][0] - f_motor) < 1e-9
    # joint 1 is decoupled at home: the linearised plant has this mode (all couplings in)
    osc = [m["hz"] for m in info["linearised_home"]["oscillatory"]]
    assert min(abs(f - f_motor) for f in osc) < 0.01 * f_motor
    # joint 1's inertia grows ~30x with the reach: its hydraulic frequency drops
    assert info["hydraulic_inertia_second_pose_kgm2"][0] > 20 * d11
    assert info["hydraulic_hz_second_pose"][0] < info["hydraulic_hz"][0] / 4
    # open loop: joints 2-3 hydraulics below the first bending mode (reported honestly)
    assert info["hydraulic_hz"][1] < info["modes_hz"][0] and info["hydraulic_hz"][2] < info["modes_hz"][0]
    assert info["separation"]["ordering_holds_open_loop"] is False
    assert info["separation"]["flexible_above_rigid"] is True


def test_linearised_spectrum(info):
    lin = info["linearised_home"]
    assert 700 < lin["fastest_abs_rad_s"] < 800          # coupled 2nd bending mode ~118 Hz
    osc = sorted(m["hz"] for m in lin["oscillatory"])
    assert len(osc) == 5
    assert 2.5 < osc[0] < 4.0 and 110 < osc[-1] < 125
    assert all(m["damping_ratio"] > 0 for m in lin["oscillatory"])
    assert sum(1 for r in lin["real_rad_s"] if abs(r + 500.0) < 1e-6 * 500) == 3   # spools, 2 ms lag
    assert lin["max_real_part"] < 0.05     # only the slow drift of the upright joints


def test_integrator(info):
    ig = info["integrator"]
    assert ig["steps_per_substep"] == pytest.approx(5.0)
    assert ig["h_lambda_max"] < 0.2 < ig["rk4_stability_limit_imag"]


def test_torques(info):
    tq = info["torques"]
    np.testing.assert_allclose(tq["peak_demand_nm"], [23.5e3, 44.9e3, 24.9e3], rtol=0.03)
    np.testing.assert_allclose(tq["capacity_home_nm"]["positive"][0], 2e-3 * (28e6 - 0.3e6))
    assert all(m > 1.0 for m in tq["min_margin"])
    p2 = tq["required_pressure_pa"][1]
    assert 18e6 < p2 < 20e6 < tq["supply_pressure_pa"]          # "19 MPa at stall on joint 2"
    assert all(s < c for s, c in zip(tq["peak_speed_rad_s"], tq["speed_capacity_rad_s"]))


def test_set_options(tmp_path):
    path = tmp_path / "i.json"
    assert main(["model-info", "--set", "plant.payload_mass=0", "--set", "integrator.step_s=1e-4",
                 "--json", str(path)]) == 0
    d = json.loads(path.read_text())
    np.testing.assert_allclose(d["modes_hz"], [34.08, 110.45], rtol=0.01)
    assert d["integrator_step_s"] == 1e-4 and d["integrator"]["steps_per_substep"] == pytest.approx(10.0)


def test_text_table(capsys):
    assert main(["model-info"]) == 0
    out = capsys.readouterr().out
    for text in ("bending modes", "hydraulic natural frequency", "time scales", "joint torques", "integrator"):
        assert text in out


def test_json_to_stdout(capsys):
    assert main(["model-info", "--json", "-"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["modes_hz"]) == 2
