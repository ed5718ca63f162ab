"""Tiny campaign specs for the tests: 3 points x 2 controllers of 1.2 s."""
import pytest

TINY = '''
[sampling]
method = "lhs"
points = 3
seed = 4

[run]
controllers = ["cc", "pid"]
duration_s = 1.2
scenarios = ["paper-nominal", "paper-disturbed"]
trajectories = ["paper", "slow"]
seeds = [0, 1]

[trajectories]
slow = "0.5*(1-cos(0.8*t)); 0.4*sin(0.6*t); 0.2*sin(0.9*t)"

[[parameter]]
name = "bulk_modulus"
key = "plant.bulk_modulus"
low = 5.0e8
high = 9.0e8

[[parameter]]
key = "devices.pressure.noise_sigma_pa"
distribution = "loguniform"
low = 1.0e3
high = 1.0e4

[[parameter]]
key = "faults.drop"
distribution = "list"
values = [0.0, 0.03]

[[parameter]]
name = "friction_scale"
keys = ["plant.motor.viscous_friction_nms_rad", "plant.cylinder2.viscous_friction_ns_m",
        "plant.cylinder3.viscous_friction_ns_m"]
relative = true
distribution = "normal"
mean = 1.0
std = 0.3
low = 0.3
high = 2.0
'''

TINY_TUNE = '''
[tune]
sweep = "tiny.toml"
controller = "cc"
train_points = 2
holdout_points = 2
trials = 2
seed = 1
duration_s = 1.2

[[gain]]
key = "controller.srs.k_linear_1_s2"
distribution = "loguniform"
low = 150.0
high = 700.0

[[gain]]
name = "lambda1_scale"
key = "controller.fhs.lambda1"
relative = true
low = 0.6
high = 1.6
'''


@pytest.fixture(scope="session")
def tiny_spec_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("spec")
    (d / "tiny.toml").write_text(TINY)
    (d / "tiny_tune.toml").write_text(TINY_TUNE)
    return d / "tiny.toml"


@pytest.fixture(scope="session")
def tiny_spec(tiny_spec_path):
    from hil.campaigns.spec import load_sweep_spec

    return load_sweep_spec(str(tiny_spec_path))


@pytest.fixture(scope="session")
def in_process_sweep(tiny_spec, tmp_path_factory):
    """The tiny sweep on one in-process worker: (summary, results table, folder)."""
    import pandas as pd

    from hil.campaigns.sweep import run_sweep

    out = tmp_path_factory.mktemp("sweep_inproc")
    summary = run_sweep(tiny_spec, str(out), workers=0, progress=False, plots=True)
    return summary, pd.read_parquet(out / "results.parquet"), out
