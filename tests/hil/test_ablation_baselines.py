"""`hdfra-hil ablation` (each element of the shipped CC off, or in the paper's form, one at a
time) and the fair baselines (hil/paper/baselines.py: ADRC and PID tuned with CC's budget,
limits and search; table5 runs them beside the paper-gain ones, over two windows).
Short cases: the contract, not the figures of docs/control.md."""
from __future__ import annotations

import json
import math

import pytest

from hil.cli import main
from hil.commands import ablation, table5
from hil.paper import baselines as bt


def test_ablation_rows_against_the_shipped_reference(tmp_path):
    path = tmp_path / "abl.json"
    rc = main(["ablation", "--rows", "k_lin_off,ismc_integral_off", "--duration", "1.5", "--no-progress",
               "--json", str(path)])
    assert rc == 0
    doc = json.loads(path.read_text())
    assert doc["reference"] == "shipped"
    names = [r["name"] for r in doc["rows"]]
    assert names == ["shipped", "k_lin_off", "ismc_integral_off"]
    ref = doc["rows"][0]
    assert ref["rmse_ss_ratio"] == 1.0
    for r in doc["rows"]:
        assert len(r["rmse_ss_rad"]) == 3 and len(r["iater_ss"]) == 3 and not r["diverged"]
    # the linear reaching term carries the shipped tracking (issue 16: 2-6 x without it)
    assert doc["rows"][1]["rmse_ss_ratio"] > 1.5


def test_every_issue_element_has_a_row():
    names = {r.name for r in ablation.ROWS}
    assert {"k_lin_off", "measured_torque_off", "dual_bandwidth_off", "reaching_law_off", "sfs_off",
            "sfs_paper_mode1", "smo_feedforward_off", "td_paper", "ismc_integral_off"} <= names


def test_ablation_unknown_row_is_one_line(capsys):
    assert main(["ablation", "--rows", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --rows: unknown row 'nope'")


def test_adrc_gains_put_the_small_signal_loop_where_asked():
    g = bt.adrc_gains(500.0, 1.0)
    # inside fal's linear zone (delta = 0.01): k1 delta^(a1 - 1) = K, k2 delta^(a2 - 1) = 2 zeta sqrt(K)
    assert math.isclose(g["adrc.k1"] * 0.01 ** -0.25, 500.0)
    assert math.isclose(g["adrc.k2"] * 0.01 ** 0.25, 2.0 * math.sqrt(500.0))


@pytest.mark.parametrize("controller", ["adrc", "pid"])
def test_procedure_keeps_the_budget_and_the_limits(controller):
    seen = []

    def fake_run(name, over):
        seen.append(over)
        if over.get("pid.kd_ma_s_rad") == 5.0 or over.get("adrc.k2", 0) > 150:
            return None                                   # a diverging trial scores infinity
        x = sum(float(v) for v in over.values()) * 1e-6
        return {"metrics": {"rmse_ss_rad": [x, 2 * x, x], "iater_ss": [1.0, 1.0, 1.0]}}

    res = bt.tune(controller, fake_run)
    assert len(res["trials"]) == len(seen) <= bt.BUDGET
    assert res["best"] in seen
    assert res["objective_rad"] == min(t["objective_rad"] for t in res["trials"])
    for over in seen:
        assert over.get("adrc.omega0_rad_s", 0.0) <= bt.OBSERVER_LIMIT_RAD_S
        if controller == "adrc":
            assert over["adrc.k1"] * 0.01 ** -0.25 <= bt.STIFFNESS_LIMIT_1_S2 + 1e-9


def test_table5_runs_the_shipped_tuned_gains_beside_the_paper_ones():
    import argparse

    from hil.options import load_configs

    args = argparse.Namespace(config=None, plant=None, set_=[], six_cases=False)
    plant, ctrl = load_configs(args)
    plan = table5.case_plan(plant, ctrl, args)
    assert [(s, c) for s, c, v, _ in plan[:6]] == table5.CASES
    tuned = [cfg for _, c, v, cfg in plan if v == "tuned"]
    gains = bt.load_tuned()
    assert tuned and all(cfg["adrc.k1"] == gains["adrc"]["k1"] and cfg["pid.kp_ma_rad"] == gains["pid"]["kp_ma_rad"]
                         for cfg in tuned)
    rest = {(s, c, v) for s, c, v, _ in plan if s.endswith("-rest")}
    assert {("paper-nominal-rest", c, "paper-gains") for c in ("cc", "adrc", "pid")} <= rest
    assert ("paper-disturbed-rest", "pid", "tuned") in rest


def test_fair_comparison_keeps_both_windows():
    def summary(scen, ctl, variant, x):
        keys = ("rmse_ss_rad", "mae_ss_rad", "iater_ss", "iaocd_ss", "rmse_rad", "mae_rad", "iater", "iaocd")
        return {"scenario": scen, "controller": ctl, "variant": variant, "metrics": {k: [x] * 3 for k in keys}}

    runs = [summary(s, c, "paper-gains", 1.0) for s, c in table5.CASES]
    extra = [summary("paper-nominal", "adrc", "tuned", 2.0), summary("paper-nominal-rest", "cc", "paper-gains", 3.0)]
    doc = table5._fair_comparison(runs, extra)
    settled = doc["windows"]["settled"]["rows"]
    assert len(settled) == 7 and settled[-1]["variant"] == "tuned" and settled[-1]["rmse_ss_rad"] == [2.0] * 3
    full = doc["windows"]["full_from_rest"]["rows"]
    assert full == [{"scenario": "paper-nominal-rest", "controller": "cc", "variant": "paper-gains",
                     "rmse_rad": [3.0] * 3, "mae_rad": [3.0] * 3, "iater": [3.0] * 3, "iaocd": [3.0] * 3}]
    assert doc["tuned_baselines"]["gains"]["adrc"]
    assert "<= 16 runs" in table5._format_fair(doc).splitlines()[0]
