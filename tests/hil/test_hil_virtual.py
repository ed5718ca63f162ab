"""HIL over CAN (virtual bus): the deployed controller node against the plant simulator.

Specifications, in both bus profiles: the same case over `direct` and over `virtual`
lockstep gives metrics within 10 % (both run the same device models: docs/hil.md); the
devices are commissioned over SDO first; every frame of the capture decodes with
cantools against the profile's DBC and the controller's codec accepts every one (E2E
included in hdfra-e2e); the timing log holds one record per substep; the result object
keeps the run contract.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hdfra_rt.can.codec import Codec
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.rt.timing_log import read_timing_log
from hil.harness import run_case

ROOT = Path(__file__).resolve().parents[2]
DURATION = 4.0          # the settled window (t >= 1 s) must outlast the start transient of the bus path
CONTRACT = {"controller", "scenario", "transport", "mode", "duration_s", "major_period_s", "substeps", "metrics",
            "observer"}
METRIC_KEYS = {"rmse_rad", "mae_rad", "iater", "iaocd", "rmse_ss_rad", "mae_ss_rad", "max_abs_error_ss_rad",
               "iater_ss", "iaocd_ss"}


@pytest.fixture(scope="module", params=["cia", "hdfra-e2e"])
def virtual_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("hil")
    capture = out / "capture.log"
    timing = out / "timing.htl"
    cfg = load_controller_config(overrides={"bus.profile": request.param})
    res = run_case("cc", "paper-nominal", transport="virtual", duration_s=DURATION, capture=str(capture),
                   timing_log=str(timing), ctrl_cfg=cfg)
    return res, capture, timing, cfg


def test_virtual_lockstep_tracks_like_direct(virtual_run):
    """Within 10 % from t = 2 s. The paths agree sample by sample through the start
    transient (2e-2 rad at 0.1 s), but its tail rings on joints 2-3 at a few 1e-4 rad in
    1-2 s with a phase that differs between them (measured on cia, 1-2 s: direct 3.2 / 3.7,
    virtual 2.6 / 2.4e-4; 2-4 s: 1.8 / 2.5 against 1.7 / 2.4e-4)."""
    from hil.metrics import tracking_metrics

    res, _, _, cfg = virtual_run
    direct = run_case("cc", "paper-nominal", transport="direct", duration_s=DURATION, ctrl_cfg=cfg)
    bus = tracking_metrics(res.t, res.gamma, res.gamma_d, res.current, settle_s=2.0)["rmse_ss_rad"]
    ref = tracking_metrics(direct.t, direct.gamma, direct.gamma_d, direct.current, settle_s=2.0)["rmse_ss_rad"]
    for j, (a, b) in enumerate(zip(bus, ref)):
        assert abs(a - b) <= 0.10 * b, f"joint {j + 1}: virtual {a:.3e} vs direct {b:.3e}"
    assert max(bus) < 1e-3


def test_result_contract_over_the_bus(virtual_run):
    res, _, _, cfg = virtual_run
    s = res.summary
    assert CONTRACT <= set(s) and METRIC_KEYS <= set(s["metrics"])
    assert s["transport"] == "virtual" and s["mode"] == "lockstep"
    assert s["bus_profile"] == cfg.bus.profile_name
    # lockstep waits for each SYNC's answers in Python: no substep takes the nogil path
    assert s["timing"]["worker"] == {"nogil_substeps": 0, "python_substeps": s["timing"]["records"]}
    for key in METRIC_KEYS:
        assert len(s["metrics"][key]) == 3 and all(np.isfinite(s["metrics"][key]))
    bus = s["bus"]
    assert bus["frames_rejected"] == 0 and bus["missing_frames"] == 0
    assert bus["frames_received"] > 0 and bus["frames_sent"] > 0
    assert 0 < bus["load_1mbit"] <= 0.5
    assert "disturbance_error_ratio" in s["observer"]


def test_capture_decodes_with_cantools_and_every_frame_is_accepted(virtual_run, tmp_path):
    _, capture, _, cfg = virtual_run
    text = capture.read_text()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) > 1000
    prof = cfg.bus.profile()
    dbc = prof.write_dbc(tmp_path / "bus.dbc")
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", str(dbc)], input=text,
                         capture_output=True, text=True, check=True).stdout
    assert "Unknown frame id" not in out and "decode failed" not in out.lower()
    decoded = [ln for ln in out.splitlines() if ln.startswith("(") and "::" in ln]
    assert len(decoded) == len(lines)
    # the commissioning (SDO) came first, then process data
    ids = [int(ln.split()[2].split("#")[0], 16) for ln in lines]
    first_sync = ids.index(prof.db.get_message_by_name("Sync").frame_id)
    assert any(0x600 <= i < 0x680 for i in ids[:first_sync]) and any(0x580 <= i < 0x600 for i in ids[:first_sync])
    # every device frame passes the controller's checks (E2E in hdfra-e2e) in capture order
    codec = Codec(prof, node="Controller")
    rejected = 0
    for ln in lines:
        frame = ln.split()[2]
        fid, data = frame.split("#")
        fid = int(fid, 16)
        if not codec.consumes(fid):
            continue
        if codec.decode(fid, bytes.fromhex(data)).status != 0:
            rejected += 1
    assert rejected == 0


def test_timing_log_has_one_record_per_substep(virtual_run):
    res, _, timing, _ = virtual_run
    header, rec = read_timing_log(str(timing))
    n = int(round(DURATION / res.summary["major_period_s"] * res.summary["substeps"]))
    assert len(rec) == n
    assert header["schedule"]["substeps"] == res.summary["substeps"]
    assert np.all(np.diff(rec["cycle"]) == 1)
    assert res.summary["timing"]["records"] == n and res.summary["timing"]["clock"] == "simulated"


def test_cli_run_over_virtual_writes_the_contract(tmp_path):
    path = tmp_path / "r.json"
    rc = subprocess.run([sys.executable, "-m", "hil", "run", "--transport", "virtual", "--controller", "pid",
                         "--duration", "1.2", "--json", str(path), "--no-progress"], cwd=ROOT,
                        capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    d = json.loads(path.read_text())
    assert CONTRACT <= set(d) and d["transport"] == "virtual" and "bus" in d and "timing" in d


def test_realtime_run_over_virtual_reports_timing():
    res = run_case("pid", "paper-nominal", transport="virtual", mode="realtime", duration_s=1.5)
    t = res.summary["timing"]
    assert t["clock"] == "monotonic" and t["records"] == 1500
    # once the controller is active and the supervisor armed (50 ms after, on a quiet
    # machine), every substep runs in C without the GIL; the ones before take the Python
    # path. The arm instant is the run's own: over virtual the plant shares the controller's
    # interpreter, and on a loaded machine its late answers keep the supervisor from arming
    # (late_frame persists), for the whole run once in a full CI suite. Unarmed, no substep
    # may leave the GIL.
    w = t["worker"]
    assert w["nogil_substeps"] + w["python_substeps"] == 1500
    arms = [e["t_s"] for e in res.summary["safety"]["events"] if e["kind"] == "arm"]
    if arms:
        assert 0 < w["python_substeps"] <= round(arms[0] / 1e-3) + 1, (w, arms[0])
    else:
        assert w["nogil_substeps"] == 0, (w, res.summary["safety"]["events"][:5])
    assert {"p50", "p99", "p999", "max"} <= set(t["wake_latency_us"])
    assert "overruns" in t


def test_a_real_time_runs_own_timing_log_is_kept_in_ram(tmp_path):
    """Without --timing-log, a real-time run logs into RAM where the machine has it (a VM's
    disk writes stalled its CPUs mid-run); lockstep keeps the temporary folder."""
    import os

    from hil.transports.bus import default_timing_dir

    ram = tmp_path / "shm"
    ram.mkdir()
    assert os.path.dirname(default_timing_dir("realtime", str(ram))) == str(ram)
    assert os.path.dirname(default_timing_dir("lockstep", str(ram))) != str(ram)
    # no RAM folder: the ordinary temporary folder
    assert os.path.isdir(default_timing_dir("realtime", str(tmp_path / "absent")))


def test_a_finished_runs_timing_log_leaves_the_ram_for_the_temporary_folder(tmp_path, monkeypatch):
    """Once the run is over its log moves out of RAM (a campaign of real-time runs would
    otherwise hold ~0.8 MB each until a restart), whole, and the run names the new place;
    a log that cannot move stays where it is."""
    import os
    import tempfile

    from hil.transports.bus import default_timing_dir, settle_timing_log

    ram, disk = tmp_path / "shm", tmp_path / "disk"
    ram.mkdir()
    disk.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(disk))
    log = os.path.join(default_timing_dir("realtime", str(ram)), "run.htl")
    with open(log, "wb") as fh:
        fh.write(b"x" * 1000)
    moved = settle_timing_log(log, str(ram))
    assert os.path.dirname(os.path.dirname(moved)) == str(disk) and open(moved, "rb").read() == b"x" * 1000
    assert os.listdir(ram) == []                              # the RAM folder is gone too
    # a log the caller placed (--timing-log) or outside the RAM folder is left alone
    elsewhere = tmp_path / "mine.htl"
    elsewhere.write_bytes(b"y")
    assert settle_timing_log(str(elsewhere), str(ram)) == str(elsewhere)
    # nowhere to go: it stays
    log2 = os.path.join(default_timing_dir("realtime", str(ram)), "run.htl")
    open(log2, "wb").close()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "absent"))
    assert settle_timing_log(log2, str(ram)) == log2 and os.path.exists(log2)


def test_a_killed_runs_timing_log_leaves_the_ram_at_the_next_real_time_run(tmp_path, monkeypatch, capsys):
    """A run killed outright cannot move its log; the next real-time run does, and says
    where it went. The log of a run still going on (its process alive, or its folder
    written to lately) stays where its writer expects it."""
    import os
    import subprocess
    import sys
    import tempfile
    import time

    from hil.transports.bus import default_timing_dir

    ram, disk = tmp_path / "shm", tmp_path / "disk"
    ram.mkdir()
    disk.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(disk))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)

    def left_by(pid, age_s, suffix, content=b"killed run"):
        folder = ram / f"hdfra-timing-{pid}-{suffix}"
        folder.mkdir()
        (folder / "run.htl").write_bytes(content)
        t = time.time() - age_s
        for p in (folder / "run.htl", folder):
            os.utime(p, (t, t))
        return folder

    killed = left_by(dead_pid, 600, "a1b2c3_x")
    recent = left_by(dead_pid, 1, "d4e5f6_y")        # its writer gone too, but written a second ago
    live = left_by(os.getpid(), 600, "g7h8i9_z")
    foreign = ram / "something-else"
    foreign.mkdir()
    legacy = ram / "hdfra-timing-q1w2e3r4"               # named before the pid was in the name
    legacy.mkdir()
    (legacy / "run.htl").write_bytes(b"older run")
    for p in (legacy / "run.htl", legacy):
        os.utime(p, (time.time() - 600, time.time() - 600))

    mine = default_timing_dir("realtime", str(ram))

    assert not killed.exists() and not legacy.exists()
    moved = {p.read_bytes(): p for p in disk.rglob("run.htl")}
    assert sorted(moved) == [b"killed run", b"older run"]
    err = capsys.readouterr().err
    assert f"process {dead_pid}" in err and str(moved[b"killed run"]) in err and str(moved[b"older run"]) in err
    assert recent.exists() and live.exists() and foreign.exists()
    # the new run's own folder names its writer, so the next run can judge it the same way
    assert os.path.basename(mine).startswith(f"hdfra-timing-{os.getpid()}-")
