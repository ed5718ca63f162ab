"""Outputs are checked before the work and nothing finished is lost (table5 keeps every
finished case; `hdfra-hil run --timing-log`); the boot wait of `hdfra-rt run`
(--boot-timeout: a limit, or 0 = as long as it takes, with a status line)."""
from __future__ import annotations

import json
import os
import threading
import time
import uuid

import pytest

from hdfra_rt.cli_outputs import check_outputs, expand_time_pattern
from hdfra_rt.errors import UserError

from .conftest import run_cli


def test_check_outputs_creates_missing_folders_and_leaves_existing_files_alone(tmp_path):
    existing = tmp_path / "r.json"
    existing.write_text("keep")
    before = existing.stat().st_mtime_ns
    check_outputs({"--json": str(existing), "--capture": str(tmp_path / "a" / "b" / "c.log")},
                  {"--out": str(tmp_path / "plots")})
    assert existing.read_text() == "keep" and existing.stat().st_mtime_ns == before
    assert (tmp_path / "a" / "b").is_dir() and not (tmp_path / "a" / "b" / "c.log").exists()
    assert (tmp_path / "plots").is_dir() and os.listdir(tmp_path / "plots") == []


@pytest.mark.parametrize("files, dirs, inputs, needle", [
    ({"--json": "{t}/x", "--plot": "{t}/x"}, {}, {}, "--json and --plot name the same file"),
    ({"--json": "{t}/log.htl"}, {}, {"LOG": "{t}/log.htl"}, "would overwrite the input LOG"),
    ({"--json": "{t}/f/x.json"}, {}, {}, "is not a folder"),
    ({}, {"--out": "{t}/f"}, {}, "is a file, expected a folder"),
    ({"--timing-log": "-"}, {}, {}, "needs a file name"),
])
def test_check_outputs_refuses(tmp_path, files, dirs, inputs, needle):
    (tmp_path / "f").write_text("a file")
    fmt = lambda d: {k: v.format(t=tmp_path) for k, v in d.items()}  # noqa: E731
    with pytest.raises(UserError, match=needle):
        check_outputs(fmt(files), fmt(dirs), inputs=fmt(inputs))


def test_time_pattern_gives_one_log_per_start():
    assert expand_time_pattern("/x/run.htl") == "/x/run.htl"
    name = expand_time_pattern("/x/timing-%Y%m%d-%H%M%S.htl")
    assert name.startswith("/x/timing-20") and "%" not in name
    assert expand_time_pattern("a%%b") == "a%b"


def test_a_stopped_table5_keeps_every_finished_case(tmp_path, capsys, monkeypatch):
    """Stopped (Ctrl-C) while its second case runs: the finished case is on disk, JSON
    and plots, and the --json file holds it, marked incomplete."""
    import hil.commands.table5 as table5

    real = table5.run_case
    calls = []

    def run_case(ctl, scen, **kw):
        calls.append((ctl, scen))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(ctl, scen, **kw)

    monkeypatch.setattr(table5, "run_case", run_case)
    out = tmp_path / "t5"
    rc, _o, err = run_cli("hdfra-hil", ["table5", "--duration", "1.1", "--out", str(out), "--json",
                                        str(tmp_path / "t5.json"), "--no-progress"], capsys)
    assert rc == 130, err
    case = json.loads((out / "case_cc_paper-nominal.json").read_text())
    assert case["controller"] == "cc" and len(case["metrics"]["rmse_ss_rad"]) == 3
    assert not (out / "case_adrc_paper-nominal.json").exists()
    assert (out / "tracking_paper-nominal.png").read_bytes()[:4] == b"\x89PNG"
    doc = json.loads((tmp_path / "t5.json").read_text())
    assert doc["complete"] is False and [r["controller"] for r in doc["runs"]] == ["cc"]


def test_hil_run_keeps_the_controller_loops_timing_log(tmp_path, capsys):
    from hdfra_rt.rt.timing_log import read_timing_log

    log, js = tmp_path / "logs" / "run.htl", tmp_path / "run.json"
    rc, _o, err = run_cli("hdfra-hil", ["run", "--transport", "virtual", "--duration", "1.1", "--timing-log", str(log),
                                        "--json", str(js), "--no-progress"], capsys)
    assert rc == 0, err
    header, rec = read_timing_log(str(log))
    assert header["integrity"]["corrupt_records"] == 0 and len(rec) == 1100
    assert json.loads(js.read_text())["timing"]["log"] == str(log)


def _worker(spec, **boot):
    from hdfra_rt.can.bus import open_bus
    from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE
    from hdfra_rt.controller_worker import make_controller_worker
    from hdfra_rt.rt.schedule import Schedule

    bus = open_bus(spec)
    try:
        return bus, make_controller_worker(bus, str(DEFAULT_CONTROLLER_FILE), Schedule(), **boot)
    except BaseException:
        bus.shutdown()
        raise


@pytest.fixture(autouse=True)
def short_reference(monkeypatch):
    """The worker tabulates its reference for HDFRA_REFERENCE_S (an hour by default)."""
    monkeypatch.setenv("HDFRA_REFERENCE_S", "5")


def test_a_boot_timeout_names_the_silent_nodes_with_status_lines_meanwhile():
    from hdfra_rt.commissioning.sdo import CommissioningError

    lines = []
    with pytest.raises(CommissioningError, match="never appeared within 0.35 s") as exc:
        _worker(f"virtual:boot-{uuid.uuid4().hex[:6]}", boot_timeout_s=0.35, boot_status_every_s=0.1,
                boot_status=lines.append)
    # exit 2 (the unit waits instead: --boot-timeout 0), naming every silent node; status lines meanwhile
    assert exc.value.exit_code == 2 and "ValveJ1 (0x10)" in str(exc.value) and "StrainL3 (0x40)" in str(exc.value)
    assert lines and all("waiting for 10 of 10 nodes" in ln and "EncoderJ2" in ln for ln in lines), lines


def test_boot_timeout_zero_waits_for_nodes_that_power_up_late():
    from hil.rig.plant_sim import PlantSimulator
    from hil.scenarios import get_scenario

    spec = f"virtual:late-{uuid.uuid4().hex[:6]}"
    sim = PlantSimulator(spec, scenario=get_scenario("paper-nominal"), mode="realtime", record_frames=False)
    lines = []

    def power_up_late():       # well after the worker is built and waits (~1 s)
        time.sleep(3.0)
        sim.start()

    threading.Thread(target=power_up_late, daemon=True).start()
    bus = None
    try:
        t0 = time.perf_counter()
        bus, node = _worker(spec, boot_timeout_s=0, boot_status_every_s=0.2, boot_status=lines.append)
        waited = time.perf_counter() - t0
        node.safe_stop()
    finally:
        sim.stop()
        sim.join(10)
        if bus is not None:
            bus.shutdown()
    assert waited >= 3.0 and len(lines) >= 3
    assert "waiting for 10 of 10 nodes" in lines[0], lines      # every device node was missing at first
