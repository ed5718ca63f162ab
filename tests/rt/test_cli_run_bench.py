"""`hdfra-rt run` and `hdfra-rt bench` (no timing assertions: figures only exist)."""
from __future__ import annotations

import json
import sys
import types

import pytest

from hdfra_rt.cli import main
from hdfra_rt.commands import bench as bench_cmd
from hdfra_rt.bench.loop import parse_cyclictest_histogram, run_loop_bench
from hdfra_rt.rt.timing_log import read_timing_log

can = pytest.importorskip("can")


def test_run_with_no_devices_on_the_bus_is_a_clear_error(tmp_path, capsys):
    """The controller worker boots the devices first: with nobody on the bus, one line
    naming the silent nodes and exit code 2 (the deployed unit waits for late nodes with
    --boot-timeout 0; a finite wait that runs out is a fault to fix), no traceback."""
    import os

    from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE

    os.environ["HDFRA_BOOT_TIMEOUT_S"] = "0.3"
    try:
        rc = main(["run", "--bus", "virtual:hdfra-t-run0", "--config", str(DEFAULT_CONTROLLER_FILE),
                   "--duration", "0.1", "--progress", "off"])
    finally:
        del os.environ["HDFRA_BOOT_TIMEOUT_S"]
    err = capsys.readouterr().err
    assert rc == 2 and "never appeared within" in err and "ValveJ1" in err
    lines = err.splitlines()
    # the error, and before it the warning that no site safety file was given
    assert [ln for ln in lines if not ln.startswith("warning:")] == [lines[-1]] and lines[-1].startswith("error: ")
    assert any(ln.startswith("warning: no --safety") for ln in lines)


def test_run_with_controller_hook(tmp_path, capsys, monkeypatch):
    made = {}

    class Worker:
        def __init__(self, bus, config, schedule):
            self.bus, self.config, self.schedule = bus, config, schedule
            self.n = 0
            self.stopped = False

        def io_and_step(self, sub, major, t):
            self.bus.send(can.Message(arbitration_id=0x80, is_extended_id=False, data=[]))
            self.n += 1
            return (1, 0, 0)

        def safe_stop(self):
            self.stopped = True
            self.bus.send(can.Message(arbitration_id=0x000, is_extended_id=False, data=[2, 0]))

        def progress_fields(self):
            return {"nodes": "OPERATIONAL x3"}

    def make_controller_worker(bus, config, schedule):
        made["w"] = Worker(bus, config, schedule)
        return made["w"]

    mod = types.ModuleType("hdfra_rt.controller_worker")
    mod.make_controller_worker = make_controller_worker
    monkeypatch.setitem(sys.modules, "hdfra_rt.controller_worker", mod)
    cfg = tmp_path / "c.toml"
    cfg.write_text("")
    log = tmp_path / "run.htl"
    rc = main(["run", "--bus", "virtual:hdfra-t-run1", "--config", str(cfg), "--duration", "0.3",
               "--timing-log", str(log), "--substeps", "5", "--major-period-ms", "10", "--spin-us", "50",
               "--progress", "on"])
    err = capsys.readouterr().err
    assert rc == 0, err
    w = made["w"]
    assert w.stopped and w.config == str(cfg) and w.schedule.substep_ns == 2_000_000
    header, rec = read_timing_log(str(log))
    assert len(rec) == w.n and header["footer"]["stop_reason"] == "done"
    assert header["bus"] == "virtual:hdfra-t-run1" and header["schedule"]["substeps"] == 5
    assert "stopped: done" in err


def test_run_synthetic_worker_and_bad_options(tmp_path, capsys):
    log = tmp_path / "s.htl"
    assert main(["run", "--bus", "virtual:hdfra-t-run2", "--worker", "synthetic", "--duration", "0.2",
                 "--timing-log", str(log), "--progress", "off"]) == 0
    _, rec = read_timing_log(str(log))
    assert len(rec) > 0 and (rec["frames_sent"] == 1).all()
    assert main(["run", "--bus", "nocolon", "--worker", "synthetic"]) == 2
    assert main(["run", "--bus", "virtual:x", "--worker", "synthetic", "--rt-priority", "0"]) == 2
    assert main(["run", "--bus", "virtual:x", "--worker", "synthetic", "--substeps", "3"]) == 2
    assert main(["run", "--bus", "virtual:x", "--worker", "synthetic", "--spin-us", "5000"]) == 2


def test_bench_missing_sections_do_not_fail_the_others(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(bench_cmd.SECTIONS, "codec", ("hdfra_rt.no_such_bench_module", "run"))
    js = tmp_path / "b.json"
    rc = main(["bench", "--section", "codec", "--section", "loop", "--cycles", "300", "--rt-priority", "0",
               "--no-cyclictest", "--no-mlock", "--json", str(js)])
    assert rc == 0
    d = json.loads(js.read_text())
    assert set(d) == {"codec", "loop"} and "error" in d["codec"]
    loop = d["loop"]
    for k in ("wake_latency_us", "compute_us"):
        assert set(loop[k]) == {"p50", "p99", "p999", "max"}
    assert isinstance(loop["overruns"], int) and loop["cycles"] == 300
    assert loop["cyclictest_p99_us"] is None and loop["p99_ratio"] is None
    assert "[loop]" in capsys.readouterr().out


def test_bench_section_failure_is_reported(monkeypatch):
    mod = types.ModuleType("hdfra_rt_fake_bench")

    def boom(quick=False):
        raise RuntimeError("nope")

    mod.run = boom
    monkeypatch.setitem(sys.modules, "hdfra_rt_fake_bench", mod)
    monkeypatch.setitem(bench_cmd.SECTIONS, "core", ("hdfra_rt_fake_bench", "run"))
    args = types.SimpleNamespace(quick=True, debug=False)
    assert bench_cmd.run_section("core", args) == {"error": "RuntimeError: nope"}


def test_loop_bench_with_plugged_worker_factory():
    calls = []

    def factory(schedule, bus, plant):
        class W:
            def io_and_step(self, sub, major, t):
                calls.append(t)

        return W()

    r = run_loop_bench(cycles=50, priority=None, spin_us=50, worker_factory=factory, cyclictest=False,
                       mlock=False)
    assert len(calls) == 50 and r["cycles"] == 50


CYCLICTEST_OUT = """# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000010
000002 000080
000003 000009
000099 000001
# Total: 000000100
# Min Latencies: 00001
# Avg Latencies: 00002
# Max Latencies: 00099
# Histogram Overflows: 00000
# Histogram Overflow at cycle number:
# Thread 0:
"""


def test_parse_cyclictest_histogram():
    r = parse_cyclictest_histogram(CYCLICTEST_OUT)
    assert r["samples"] == 100 and r["p50"] == 2.0 and r["p99"] == 3.0 and r["p999"] == 99.0
    assert r["max"] == 99.0 and r["min"] == 1
    with pytest.raises(ValueError):
        parse_cyclictest_histogram("nothing")


def test_a_section_gets_only_the_options_it_accepts():
    from hdfra_rt.bench.sections import call_accepted, flatten

    assert call_accepted(lambda quick=False: {"quick": quick}, quick=True, cycles=5) == {"quick": True}
    assert call_accepted(lambda **kw: kw, quick=True, cycles=5) == {"quick": True, "cycles": 5}
    assert flatten({"loop": {"median": {"p99": 1.0}}, "n": 2}) == [("loop.median.p99", 1.0), ("n", 2)]
