"""The compiled direct loop (hil.transports.direct_loop) against the Python device models.

The Python path (DeviceSet + CompiledPlant.step + Controller.step_arrays) is the
reference: with the same seed the compiled loop draws the same noise and must give the
same trajectory, currents, diagnostics and controller status, bit for bit, with and
without TPDO loss and with non-default device configs. Where it cannot run a case it
says why, and run_direct takes the Python path explicitly. It models the hdfra-e2e
devices (COMPILED_BUS_PROFILE); on cia the Python path runs, named as the reason.
"""
import numpy as np
import pytest

from hdfra_rt.config.controller import load_controller_config

from firmware_model.encoder import EncoderConfig
from firmware_model.pressure import PressureConfig
from firmware_model.strain import StrainConfig
from firmware_model.valve import ValveConfig
from hdfra_rt.errors import UserError
from hil.rig.devices import DeviceConfigs
from hil.scenarios import get_scenario
from hil.transports.direct import COMPILED_BUS_PROFILE, compiled_config, run_direct

DURATION_S = 1.3
CFG = compiled_config()
FIELDS = ("gamma", "current", "diag", "x3_true", "modal", "d_acc", "status")


def _both(controller, scenario="paper-nominal", seed=0, **kw):
    out = {}
    for engine in ("python", "compiled"):
        out[engine] = run_direct(controller, get_scenario(scenario, seed), ctrl_cfg=CFG, duration_s=DURATION_S,
                                 engine=engine, **kw)
    return out["python"], out["compiled"]


def _assert_identical(ref, got):
    assert got.summary["engine"] == {"name": "compiled", "fallback_reason": None}
    assert ref.summary["engine"]["name"] == "python"
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f)
    assert got.summary["metrics"] == ref.summary["metrics"]
    assert got.summary["controller_status_bits"] == ref.summary["controller_status_bits"]


@pytest.mark.parametrize("controller,scenario,seed", [
    ("cc", "paper-nominal", 0), ("adrc", "paper-disturbed", 3), ("pid", "paper-disturbed", 1)])
def test_compiled_loop_equals_the_python_device_models_bit_for_bit(controller, scenario, seed):
    ref, got = _both(controller, scenario, seed)
    _assert_identical(ref, got)
    # the run did something: the arm moved and the controller was active from substep 1
    assert np.ptp(got.gamma[:, 0]) > 0.05
    assert np.any(got.diag[1] != 0) and not np.any(got.diag[0])


def test_tpdo_loss_is_the_same_on_both_paths_and_changes_the_run():
    faults = ["drop:0.05", "drop:EncoderJ2@0.5s+0.3s,p=0.5"]
    ref, got = _both("cc", faults=faults)
    _assert_identical(ref, got)
    assert got.summary["faults"] == ref.summary["faults"]
    total, targeted = (f["affected"] for f in got.summary["faults"])
    # 5 % of about 3 TPDOs per substep over 1300 substeps; EncoderJ2 at 100 Hz for 0.3 s
    assert 120 < total < 280
    assert 5 <= targeted <= 30
    clean = run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=CFG, duration_s=DURATION_S)
    assert not np.array_equal(clean.gamma, got.gamma)


def test_non_default_device_configs_are_followed_identically():
    configs = DeviceConfigs(valve=ValveConfig(current_time_constant_s=2e-3),
                            encoder=EncoderConfig(counts_per_rev=2**16, rounding="floor"),
                            pressure=PressureConfig(noise_sigma_pa=20e3),
                            strain=StrainConfig(noise_sigma=2e-7))
    ref, got = _both("cc", "paper-disturbed", 2, device_configs=configs)
    _assert_identical(ref, got)
    default = run_direct("cc", get_scenario("paper-disturbed", 2), ctrl_cfg=CFG, duration_s=DURATION_S)
    assert not np.array_equal(default.gamma, got.gamma)


def test_a_device_level_fault_falls_back_to_the_python_path_and_says_why():
    res = run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=CFG, duration_s=DURATION_S,
                     faults=["sensor-stuck:pressure-J1@0.5s"])
    assert res.summary["engine"]["name"] == "python"
    assert "sensor-stuck" in res.summary["engine"]["fallback_reason"]
    assert res.summary["faults"][0]["onset_s"] == pytest.approx(0.5)
    with pytest.raises(UserError, match="compiled direct loop cannot run this case.*sensor-stuck"):
        run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=CFG, duration_s=DURATION_S, engine="compiled",
                   faults=["sensor-stuck:pressure-J1@0.5s"])


def test_another_plant_class_is_refused_by_name():
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet
    from hil.transports.direct_loop import unsupported_reason
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.core.controllers import make_controller

    class OtherPlant:
        pass

    cfg = compiled_config()
    devices = DeviceSet(bus=cfg.bus)
    devices.boot(0.0, start_operational=True)
    ctrl = make_controller("cc", cfg)
    assert unsupported_reason(devices, Plant().sim, ctrl) is None
    assert "OtherPlant" in unsupported_reason(devices, OtherPlant(), ctrl)
    assert "not booted" in unsupported_reason(DeviceSet(bus=cfg.bus), Plant().sim, ctrl)


def test_on_the_cia_profile_the_python_device_models_run_and_the_result_says_why():
    cia = load_controller_config(None, {"bus.profile": "cia"})
    res = run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=cia, duration_s=DURATION_S)
    assert res.summary["engine"]["name"] == "python"
    assert "bus profile cia" in res.summary["engine"]["fallback_reason"]
    with pytest.raises(UserError, match="cannot run this case: bus profile cia"):
        run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=cia, duration_s=0.3, engine="compiled")
    assert COMPILED_BUS_PROFILE == CFG.bus.profile_name == "hdfra-e2e"


def test_frame_faults_other_than_drop_need_a_bus_transport():
    with pytest.raises(UserError, match="crc needs a bus transport"):
        run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=CFG, duration_s=DURATION_S, faults=["crc:0.1"])


def test_disturbance_table_equals_the_per_step_disturbance():
    s = get_scenario("paper-disturbed", 5)
    n, h = 1500, 1e-3
    table = s.disturbance_table(n, h)
    steps = np.array([np.concatenate(s.disturbance(k * h, k)) for k in range(n)])
    np.testing.assert_array_equal(table, steps)
    assert not get_scenario("paper-nominal").disturbance_table(10, h).any()


def test_bench_reports_the_direct_wall_time_and_the_parity_it_measured():
    from hil.bench.rig import run_direct_bench, run_direct_parity

    d = run_direct_bench(quick=True)
    assert d["engine"] == "compiled" and d["wall_10s_s"] > 0 and d["meets_target"] == (d["wall_10s_s"] <= 0.3)
    assert d["plant_only_10s_s"] > 0 and d["loop_cpu_10s_s"] > 0
    p = run_direct_parity(1.1, cases=(("pid", "paper-disturbed"),))
    assert p["cases"][0]["bit_identical"] and p["max_rel_diff"] == 0.0 and p["within_tolerance"]
