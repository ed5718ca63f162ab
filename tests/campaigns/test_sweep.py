"""`hdfra-hil sweep` on a tiny spec: the same rows on a 2-worker LocalCluster as on one
in-process worker; a worker killed mid-sweep costs nothing; an interrupted sweep resumes
without redoing finished cases; every row can be run again from its columns."""
import json
import os
import signal

import pandas as pd
import pytest

from hil.campaigns.runner import RUN_FACTS, run_row
from hil.campaigns.sampling import INPUT_KEYS
from hil.campaigns.sweep import run_sweep
from hil.cli import main


def _outcome(df):
    return df.drop(columns=list(RUN_FACTS)).reset_index(drop=True)


def test_in_process_sweep_writes_a_table_pandas_reads_and_a_summary(in_process_sweep):
    summary, df, out = in_process_sweep
    assert len(df) == 6 and list(df["case"]) == list(range(6))
    assert set(df["status"]) == {"ok"}
    assert (df["rmse_ss_rad_j1"] > 0).all() and (df["engine"] == "compiled").all()
    # frame loss was drawn for some points and then dropped frames
    assert ((df["frame_loss"] > 0) == (df["dropped_frames"] > 0)).all()
    assert summary["complete"] and summary["finished"] == 6
    cc, pid = summary["by_controller"]["cc"], summary["by_controller"]["pid"]
    assert cc["failure_rate"] == 0.0 and len(cc["rmse_ss_rad"]["p95"]) == 3
    assert pid["failure_rate"] == 1.0 and pid["failures_by_criterion"] == {"tracking": 3}
    assert summary["paired"]["cc_better_than_pid"] == 1.0
    assert set(summary["sensitivity"]["cc"]) == {"bulk_modulus", "noise_sigma_pa", "frame_loss", "friction_scale"}
    assert json.loads((out / "summary.json").read_text())["finished"] == 6
    assert sorted(os.listdir(out / "plots")) == ["failure_rate.png", "rmse_ss.png", "rmse_vs_params.png",
                                                "sensitivity.png"]


def test_two_worker_cluster_gives_the_rows_of_the_in_process_worker(in_process_sweep, tiny_spec, tmp_path):
    _, ref, _ = in_process_sweep
    summary = run_sweep(tiny_spec, str(tmp_path), workers=2, progress=False, plots=False)
    df = pd.read_parquet(tmp_path / "results.parquet")
    pd.testing.assert_frame_equal(_outcome(df), _outcome(ref))
    assert summary["run"]["cluster"]["workers"] == 2
    assert df["worker_pid"].nunique() == 2 and os.getpid() not in set(df["worker_pid"])


def test_a_killed_worker_loses_nothing_and_a_resumed_sweep_redoes_no_finished_case(in_process_sweep, tiny_spec,
                                                                                    tmp_path):
    _, ref, _ = in_process_sweep
    seen = []

    def on_result(row, client):
        seen.append(row["case"])
        if len(seen) == 1:
            # SIGKILL one worker process while the other cases are queued or running
            pids = sorted(client.run(os.getpid).values())
            os.kill(pids[-1], signal.SIGKILL)
        if len(seen) == 4:
            raise KeyboardInterrupt       # the operator stops the sweep

    with pytest.raises(KeyboardInterrupt):
        run_sweep(tiny_spec, str(tmp_path), workers=2, progress=False, plots=False, on_result=on_result)
    files = sorted((tmp_path / "cases").glob("case_*.parquet"))
    assert len(files) == 4 == len(set(seen))
    stamps = {f.name: f.stat().st_mtime_ns for f in files}
    partial = json.loads((tmp_path / "summary.json").read_text())
    assert partial["finished"] == 4 and not partial["complete"] and partial["run"]["interrupted"]

    summary = run_sweep(tiny_spec, str(tmp_path), workers=0, progress=False, plots=False)
    assert summary["run"]["cases_skipped"] == 4 and summary["run"]["cases_run"] == 2
    assert summary["complete"] and not summary["run"]["lost"]
    assert {f.name: f.stat().st_mtime_ns for f in files} == stamps        # not rewritten
    df = pd.read_parquet(tmp_path / "results.parquet")
    pd.testing.assert_frame_equal(_outcome(df), _outcome(ref))


def test_every_row_runs_again_from_its_columns(in_process_sweep):
    _, ref, _ = in_process_sweep
    row = ref.iloc[5]
    again = run_row({k: row[k] for k in (*INPUT_KEYS, "case")})
    for col in ("rmse_ss_rad_j1", "rmse_ss_rad_j3", "iaocd_ss_j2", "failure", "dropped_frames", "longest_saturation_s"):
        assert again[col] == row[col], col


def test_a_folder_of_another_spec_is_refused_not_mixed(in_process_sweep, tiny_spec_path, tmp_path, capsys):
    _, _, out = in_process_sweep
    other = tmp_path / "other.toml"
    other.write_text(tiny_spec_path.read_text().replace("seed = 4", "seed = 5", 1))
    assert main(["sweep", str(other), "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out") and "holds another sweep" in err and err.count("\n") == 1


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "file not found" in err and err.count("\n") == 1
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"), "--workers", "-1"]) == 2
    assert "--workers -1" in capsys.readouterr().err
