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
