"""`hdfra-rt bench --repeat N` and `--compare-python-path`: the JSON contract (no timing
assertions: the figures exist, the targets are judged on the medians)."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("hdfra_rt.can.frameio", reason="compiled frame I/O not built")
from hdfra_rt.cli import main  # noqa: E402
from hdfra_rt.bench.loop import replay_tx_frames, run_loop_bench, summarize_runs  # noqa: E402

CYCLES = 200


def test_repeat_and_compare_report_each_run_the_medians_and_the_ratio():
    r = run_loop_bench(cycles=CYCLES, priority=None, spin_us=50, cyclictest=False, mlock=False, repeat=2,
                       compare_python_path=True)
    assert r["repeat"] == 2 and len(r["runs"]) == 2 and r["path"] == "raw" and r["bus"] == "unixcan"
    for run in r["runs"] + r["python_path"]["runs"]:
        assert run["cycles"] == CYCLES and set(run["compute_us"]) == {"p50", "p99", "p999", "max"}
        fio = run["frame_io"]
        # SYNC + the profile's Command frames per substep (+ the safe stop); the stand-in
        # devices (a thread of their own) answer each SYNC with 3 frames, most drained by the end
        lo, hi = replay_tx_frames(CYCLES)
        assert lo <= fio["tx_frames"] + fio["tx_buffer_full"] + fio["tx_errors"] <= hi
        assert 3 * CYCLES // 2 <= fio["rx_frames"] <= 3 * CYCLES and fio["rx_error_frames"] == 0
    assert [run["path"] for run in r["python_path"]["runs"]] == ["python-can", "python-can"]
    m = r["median"]
    assert m == summarize_runs(r["runs"]) and m["runs"] == 2
    assert set(r["targets_median"]) == {"compute_p999_le_100us", "overruns_le_1_per_10k", "p99_ratio_le_1"}
    assert r["targets_median"]["p99_ratio_le_1"] is None          # no cyclictest here
    expected = round(r["python_path"]["median"]["compute_p999_us"] / m["compute_p999_us"], 3)
    assert r["python_path_p999_ratio"] == expected > 0
    assert r["python_path_drain_p999_ratio"] > 0 and r["python_path_busy_p999_ratio"] > 0
    assert len(r["python_path_p999_ratio_by_run"]) == 2
    pw = r["python_worker"]
    assert len(pw["runs"]) == 2 and all("Python worker" in x["worker"] for x in pw["runs"])
    assert r["python_worker_p999_ratio"] > 0 and r["python_worker_busy_p999_ratio"] > 0
    # the top-level figures are one whole run's: the one with the median compute p99.9
    assert r["compute_us"] == r["runs"][r["median_run"]]["compute_us"]


def test_today_python_worker_runs_on_the_local_transport():
    r = run_loop_bench(cycles=CYCLES, priority=None, spin_us=50, cyclictest=False, mlock=False,
                       worker="python-replay")
    assert r["path"] == "python-can" and r["cycles"] == CYCLES and "Python worker" in r["worker"]


def test_cli_writes_runs_median_and_ratio(tmp_path, capsys):
    js = tmp_path / "b.json"
    rc = main(["bench", "--section", "loop", "--cycles", str(CYCLES), "--rt-priority", "0", "--no-cyclictest",
               "--no-mlock", "--repeat", "2", "--compare-python-path", "--json", str(js)])
    assert rc == 0
    loop = json.loads(js.read_text())["loop"]
    assert len(loop["runs"]) == 2 and loop["median"]["runs"] == 2
    assert isinstance(loop["python_path_p999_ratio"], float)
    out = capsys.readouterr()
    assert "median of 2" in out.out and "same worker / raw" in out.out and "today's Python worker" in out.out
    assert "loop run 2/2" in out.err                           # progress, one line per run


@pytest.mark.parametrize("argv, what", [
    (["--repeat", "0"], "--repeat"),
    (["--compare-python-path", "--bus", "virtual"], "--compare-python-path"),
    (["--bus", "socketcan"], "--bus"),
    (["--bus", "nonsense:x"], "--bus"),
])
def test_bad_loop_options_are_one_line_errors(argv, what, capsys):
    assert main(["bench", "--section", "loop", "--cycles", "10", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and what in err and err.count("\n") == 1
