"""The two-process HIL on SocketCAN (`--transport socketcan`, vcan0 in the guest) stops
as `--transport process` does on the host: tests of tests/hil/test_process_transport.py
run again with the plant process on vcan0, in lockstep (the same start and stop code;
an emulated guest needs minutes to start two Pythons, so two of the four cases run here:
a signal to the controller, and the plant killed). No timing assertions."""
from __future__ import annotations

import importlib.util
import signal
from pathlib import Path

from hil.vm.guest import iface_of, kernel_bus

SOURCE = Path(__file__).resolve().parents[1] / "hil" / "test_process_transport.py"
_spec = importlib.util.spec_from_file_location("hdfra_vcan_reuse_process", SOURCE)
host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(host)


class _VcanRun(host._Run):
    transport = ["--transport", "socketcan", "--channel", iface_of(kernel_bus() or "socketcan:vcan0")]
    mode = "lockstep"
    start_timeout_s = 900.0
    # the emulated guest is ~30 times slower: the clean stop (safe state, timing log, the
    # plant saving its ground truth) takes minutes there
    stop_timeout_s = 900.0
    # and its reference for 600 s would exceed the trajectory's evaluation budget (issue 17):
    # 60 s of lockstep is still hours of emulated time
    duration = "60"
    plant_exit_s = 300.0


def test_sigterm_to_the_controller_stops_both_processes_cleanly():
    host.test_a_signal_to_the_controller_stops_both_processes_cleanly(signal.SIGTERM, 143, run_cls=_VcanRun)


def test_killing_the_plant_stops_the_controller_with_one_line():
    host.test_killing_the_plant_stops_the_controller_with_one_line(run_cls=_VcanRun)
