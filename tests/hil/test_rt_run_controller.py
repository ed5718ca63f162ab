"""`hdfra-rt run --bus SPEC --config FILE`: the deployed controller in the real-time loop
against the plant simulator (a thread here: python-can's virtual bus is in-process)."""
from __future__ import annotations

import uuid

from hdfra_rt.cli import main as rt_main
from hdfra_rt.config.controller import DEFAULT_CONTROLLER_FILE
from hdfra_rt.rt.timing_log import read_timing_log
from hil.rig.plant_sim import PlantSimulator
from hil.scenarios import get_scenario


def test_hdfra_rt_run_drives_the_simulated_arm(tmp_path, capsys):
    spec = f"virtual:rt-{uuid.uuid4().hex[:6]}"
    log = tmp_path / "run.htl"
    # the controller's bus must listen before the devices boot: start the plant after
    # the runtime has opened it, from the boot wait (devices boot on the first poll)
    sim = PlantSimulator(spec, scenario=get_scenario("paper-nominal"), mode="realtime", record_frames=False)
    import threading

    def start_plant_soon():
        import time

        time.sleep(0.5)
        sim.start()

    threading.Thread(target=start_plant_soon, daemon=True).start()
    try:
        rc = rt_main(["run", "--bus", spec, "--config", str(DEFAULT_CONTROLLER_FILE), "--duration", "1.0",
                      "--timing-log", str(log), "--progress", "off"])
    finally:
        sim.stop()
        sim.join(10)
    assert rc == 0, capsys.readouterr().err
    header, rec = read_timing_log(str(log))
    # every executed substep is logged (overruns skip periods; no timing claim here)
    # (a record's `skipped` counts the periods missed after it: the last one's lie past the run)
    assert len(rec) > 100 and int(rec["cycle"][-1]) + 1 - len(rec) - int(rec["skipped"][:-1].sum()) == int(rec["cycle"][0])
    truth = sim.ground_truth()
    # the plant answered every SYNC sent: one per substep run, and the SYNCs of the
    # substeps an overrun skipped, sent late (modulo the devices' phase period, 20 on cia)
    import numpy as np

    gaps = (np.diff(rec["cycle"].astype(np.int64)) - 1) % 20
    sent = len(rec) + int(gaps.sum())
    # (the plant may be stopped before it reads the last substep's burst)
    last_burst = 1 + (int(gaps[-1]) if len(gaps) else 0)
    assert -2 <= sent - len(truth["t"]) <= 2 + last_burst, (sent, len(truth["t"]), last_burst)
    assert abs(truth["current_a"]).max() > 0.0        # and the valves were driven (0 after the safe stop)
    # the deployed node ran as its compiled worker: once active and armed, without the GIL
    ws = header["footer"]["worker_substeps"]
    assert ws["nogil"] + ws["python"] == len(rec) and ws["nogil"] > 0.5 * len(rec)
