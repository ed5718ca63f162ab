"""`hdfra-hil tune` on a tiny spec: a controller TOML that `hdfra-hil run --config`
accepts, and a report of shipped against tuned gains on training and held-out cases."""
import json

import pandas as pd

from hil.cli import main


def test_tune_writes_a_config_run_accepts_and_a_held_out_report(tiny_spec_path, tmp_path, capsys):
    spec = tiny_spec_path.parent / "tiny_tune.toml"
    out = tmp_path / "tune"
    assert main(["tune", str(spec), "--out", str(out), "--workers", "0", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "holdout, tuned" in printed and "holdout, shipped" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["trials"] == 2 and report["shipped_was_trial_0"]
    assert report["train_cases"] == 2 and report["holdout_cases"] == 2
    for s in ("train", "holdout"):
        for c in ("shipped", "tuned"):
            assert report[s][c]["cases"] == 2 and len(report[s][c]["rmse_ss_rad_p95"]) == 3
    # the best of two trials, one of them the shipped gains, is no worse on training
    assert report["train"]["tuned"]["objective"] <= report["train"]["shipped"]["objective"]
    trials = pd.read_parquet(out / "trials.parquet")
    assert list(trials["trial"]) == [0, 1] and trials.loc[0, "k_linear_1_s2"] == 350.0
    cases = pd.read_parquet(out / "cases.parquet")
    assert set(cases["set"]) == {"train", "holdout"}
    # training and held-out arms differ
    train_arms = set(cases.loc[cases["set"] == "train", "bulk_modulus"])
    assert not train_arms & set(cases.loc[cases["set"] == "holdout", "bulk_modulus"])

    toml = out / "tuned_controller.toml"
    tuned = report["gains"]["k_linear_1_s2"]["tuned"]
    assert f"k_linear_1_s2 = {tuned!r}   # tuned" in toml.read_text()
    result = tmp_path / "run.json"
    assert main(["run", "--config", str(toml), "--duration", "1.2", "--no-progress", "--json", str(result)]) == 0
    assert json.loads(result.read_text())["metrics"]["rmse_ss_rad"][0] > 0
