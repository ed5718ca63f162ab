"""The paper's comparison (section 5, Table 5) on the packaged plant and controllers,
over `direct` (10 s, seed 0): the bars the product promises (docs/control.md, Results).

* CC tracks within 5e-4 rad (RMSE over t >= 1 s) on every joint, in both conditions;
* CC is better than ADRC and PID on RMSE_ss and IATER_ss on every joint;
* with disturbances, CC moves its valves at most 60 % as much as PID (IAOCD_ss);
* CC's observer estimates the SRS lumped disturbance to within 10 % of its RMS, and it is
  the measured torque in the observer's prediction that gets joints 2-3 there.
"""
from __future__ import annotations

import pytest

from hdfra_rt.config.controller import load_controller_config
from hil.harness import run_case

DURATION = 10.0
SCENARIOS = ("paper-nominal", "paper-disturbed")


@pytest.fixture(scope="module")
def runs():
    return {(c, s): run_case(c, s, transport="direct", duration_s=DURATION).summary
            for c in ("cc", "adrc", "pid") for s in SCENARIOS}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_cc_tracks_within_5e_4_rad(runs, scenario):
    rmse = runs["cc", scenario]["metrics"]["rmse_ss_rad"]
    assert max(rmse) <= 5e-4, rmse


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("baseline", ("adrc", "pid"))
@pytest.mark.parametrize("metric", ("rmse_ss_rad", "iater_ss"))
def test_cc_beats_the_baselines_on_every_joint(runs, scenario, baseline, metric):
    cc, other = runs["cc", scenario]["metrics"][metric], runs[baseline, scenario]["metrics"][metric]
    assert all(a < b for a, b in zip(cc, other)), (cc, other)


def test_cc_moves_the_valves_less_than_pid_under_disturbances(runs):
    cc = runs["cc", "paper-disturbed"]["metrics"]["iaocd_ss"]
    pid = runs["pid", "paper-disturbed"]["metrics"]["iaocd_ss"]
    assert all(a <= 0.6 * b for a, b in zip(cc, pid)), (cc, pid)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_observer_estimates_the_lumped_disturbance_within_ten_percent(runs, scenario):
    ratio = runs["cc", scenario]["observer"]["disturbance_error_ratio"]
    assert max(ratio) <= 0.1, ratio


def test_without_the_measured_torque_joints_2_3_observers_lag():
    # the same CC with the torque reference as the observer's input on every joint: the
    # torque loop's deficit (1-2 Hz) is then estimated, 45 ms late (docs/control.md, 3)
    cfg = load_controller_config(overrides={"beso.measured_torque_weight": [0.0, 0.0, 0.0]})
    ratio = run_case("cc", "paper-nominal", transport="direct", duration_s=DURATION,
                     ctrl_cfg=cfg).summary["observer"]["disturbance_error_ratio"]
    assert min(ratio[1:]) > 0.2, ratio
