"""The two-process HIL on SocketCAN (`--transport socketcan`, vcan0 in the guest) starts
and stops as `--transport process` does on the host: the tests of
tests/hil/test_process_transport.py run again with the plant process on vcan0. No
timing assertions (an emulated guest needs tens of seconds to start Python)."""
from __future__ import annotations

import importlib.util
import signal
from pathlib import Path

import pytest

from hil.vm.guest import iface_of, kernel_bus

SOURCE = Path(__file__).resolve().parents[1] / "hil" / "test_process_transport.py"
_spec = importlib.util.spec_from_file_location("hdfra_vcan_reuse_process", SOURCE)
host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(host)


class _VcanRun(host._Run):
    transport = ["--transport", "socketcan", "--channel", iface_of(kernel_bus() or "socketcan:vcan0")]
    start_timeout_s = 600.0


@pytest.mark.parametrize("signo, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_controller_stops_both_processes_cleanly(signo, code):
    host.test_a_signal_to_the_controller_stops_both_processes_cleanly(signo, code, run_cls=_VcanRun)


def test_killing_the_plant_stops_the_controller_with_one_line():
    host.test_killing_the_plant_stops_the_controller_with_one_line(run_cls=_VcanRun)


def test_killing_the_controller_ends_the_plant():
    host.test_killing_the_controller_ends_the_plant(run_cls=_VcanRun)
