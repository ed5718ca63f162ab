"""The two-process HIL case on real SocketCAN (inside `python -m hil.vm`): the plant
simulator as its own process (`hdfra-hil plant --bus socketcan:vcan0`), the controller
node in this one, lockstep; candump captures the bus meanwhile. The metrics agree with
the same case over python-can's virtual bus within 10 %, and the capture decodes with
cantools with every counter and CRC valid. No timing assertions: emulated time means
nothing. The packaged configuration's bus profile (cia): the devices are commissioned over
SDO on vcan0 first."""
from __future__ import annotations

import pytest

from hil.harness import run_case
from hil.vm.guest import CandumpCapture, check_capture, iface_of, kernel_bus, out_dir

DURATION = 1.6


def test_two_process_lockstep_hil_over_vcan_matches_virtual():
    spec = kernel_bus()
    iface = iface_of(spec)
    cap_path = out_dir() / "hil_vcan_candump.log"
    with CandumpCapture(cap_path, iface) as cap:
        over_vcan = run_case("cc", "paper-nominal", transport="socketcan", channel=iface, duration_s=DURATION)
    frames = cap.stop()
    over_virtual = run_case("cc", "paper-nominal", transport="virtual", duration_s=DURATION)
    a = over_vcan.summary["metrics"]["rmse_ss_rad"]
    b = over_virtual.summary["metrics"]["rmse_ss_rad"]
    print(f"\nsocketcan (two processes) rmse_ss {a}\nvirtual (threads)         rmse_ss {b}")
    for j, (x, y) in enumerate(zip(a, b)):
        assert abs(x - y) <= 0.10 * y, f"joint {j + 1}: vcan {x:.3e} vs virtual {y:.3e}"
    assert not over_vcan.summary["safety"]["tripped"], over_vcan.summary["safety"]["first"]
    check = check_capture(cap_path)
    print("candump capture:", check.summary())
    print("\n".join(check.decoded_text.splitlines()[:12]))
    assert frames > 1000 and check.ok, check.summary()
