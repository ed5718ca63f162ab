"""`hdfra-hil plant --bus virtual:... --mode lockstep` answers each SYNC with every
expected frame (checked against the DBC with cantools). On the virtual bus the command
must share the test's process, so it runs in a thread via ``hil.cli.main``."""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from .conftest import check_answers, expected_ids, wait_boot_up


def run_cli_thread(argv):
    from hil.cli import main

    out = {}

    def target():
        out["rc"] = main(argv)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, out


def test_plant_command_answers_sync_with_every_expected_frame(bus_spec, controller_factory, cantools_db, tmp_path):
    from hdfra_rt.can.schedule import default_schedule

    truth = tmp_path / "truth.npz"
    summary = tmp_path / "summary.json"
    ctl = controller_factory(bus_spec)              # on a virtual bus: listen before the boot-up
    th, out = run_cli_thread(["plant", "--bus", bus_spec, "--bus-profile", "hdfra-e2e", "--mode", "lockstep",
                              "--scenario", "paper-nominal",
                              "--seed", "3", "--sync-timeout", "0.5", "--truth", str(truth),
                              "--json", str(summary), "--quiet"])
    assert len(wait_boot_up(ctl, cantools_db)) == 10
    ctl.nmt("START")
    ctl.control_words(("DEVICE_MODE_ACTIVE",) * 3)
    sched = default_schedule(profile="hdfra-e2e")
    n_sync = 45                                     # covers encoders (k=1,11,..) and valve status (k=3,23,43)
    for n in range(n_sync):
        frames = ctl.sync((0.002, 0.0, -0.001), expected=len(expected_ids(sched, cantools_db, n)))
        check_answers(frames, n, sched, cantools_db, ctl.rx)
    th.join(20.0)                                   # exits on the SYNC timeout
    assert not th.is_alive() and out["rc"] == 0
    s = json.loads(summary.read_text())
    assert s["end_reason"] == "sync timeout" and s["syncs"] == n_sync
    assert s["valve_states"] == ["DEVICE_MODE_ACTIVE"] * 3
    z = np.load(truth)
    assert z["t"].shape == (n_sync,)
    assert json.loads(str(z["meta_json"]))["scenario"] == "paper-nominal"


def test_plant_command_duration_in_lockstep(bus_spec, controller_factory, cantools_db, tmp_path):
    ctl = controller_factory(bus_spec)
    th, out = run_cli_thread(["plant", "--bus", bus_spec, "--bus-profile", "hdfra-e2e", "--duration", "0.02", "--quiet",
                              "--truth", str(tmp_path / "t.npz")])
    wait_boot_up(ctl, cantools_db)
    ctl.nmt("START")
    for n in range(25):
        ctl.send("Sync", [n % 240 + 1])
    th.join(20.0)
    assert out["rc"] == 0
    assert np.load(tmp_path / "t.npz")["t"].shape == (20,)


@pytest.mark.parametrize("argv, text", [
    (["--bus", "virtual:x", "--substeps", "0"], "--substeps"),
    (["--bus", "nonsense"], "bus spec"),
    (["--bus", "virtual:x", "--scenario", "no-such"], "scenario"),
    (["--bus", "virtual:x", "--major-period-ms", "3"], "multiple"),
])
def test_plant_command_reports_bad_options_in_one_line(argv, text, capsys):
    from hil.cli import main

    assert main(["plant", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and text in err[0]


def test_plant_command_in_cia_commissioned_answers_sync_with_the_scheduled_tpdos(bus_spec, tmp_path):
    """`--bus-profile cia --config FILE --commissioned`: node ids and SYNC counter from the
    configuration's [bus] table, process data from the first SYNC after NMT START."""
    import cantools

    from hdfra_rt.can.bus import open_bus
    from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE

    cfg = tmp_path / "controller.toml"
    cfg.write_text(DEFAULT_CONTROLLER_FILE.read_text() + "\n[bus.node_id]\nEncoderJ2 = 0x25\n")
    ctl = open_bus(bus_spec)
    try:
        th, out = run_cli_thread(["plant", "--bus", bus_spec, "--bus-profile", "cia", "--config", str(cfg),
                                  "--commissioned", "--sync-timeout", "0.5", "--quiet"])
        boot = [ctl.bus.recv(5.0) for _ in range(10)]
        assert sorted(m.arbitration_id for m in boot) == sorted(
            [0x710, 0x711, 0x712, 0x720, 0x725, 0x722, 0x730, 0x731, 0x732, 0x740])
        assert all(bytes(m.data) == b"\x00" for m in boot)          # 1-byte boot-up
        ctl.send_frame(0x000, bytes((1, 0)))                        # NMT START, all nodes
        got = []
        for k in range(12):
            ctl.send_frame(0x080, bytes((k % 240 + 1,)))            # SYNC with counter (bus default 240)
            frames = []
            while True:
                m = ctl.bus.recv(0.05)
                if m is None:
                    break
                frames.append(m.arbitration_id)
            got.append(frames)
        th.join(20.0)
        assert out["rc"] == 0
    finally:
        ctl.shutdown()
    assert got[0] == [0x1B0, 0x1B1, 0x1B2]
    assert got[1] == [0x1C0, 0x1A0, 0x1A5, 0x1A2]                  # EncoderJ2 moved to node 0x25
    assert got[3] == [0x1C0, 0x190, 0x191, 0x192]
    assert got[2] == got[4] == [0x1B0, 0x1B1, 0x1B2]


def test_plant_command_rejects_an_unknown_bus_profile_in_one_line(capsys):
    from hil.cli import main

    assert main(["plant", "--bus", "virtual:x", "--bus-profile", "canopen-fd"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "canopen-fd" in err[0] and "cia" in err[0]
