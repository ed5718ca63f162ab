"""Real SocketCAN for the test suite: ``vcan0`` inside a qemu guest (issue 8).

The development and CI machines run a kernel without CAN. ``python -m hil.vm -- COMMAND``
boots Debian's kernel (``linux-image-amd64``) under qemu with software emulation
(``-accel tcg`` through virtme-ng's ``--disable-kvm``), sharing the host's own root
filesystem read-only (the project tree as a throw-away writable overlay), loads
``can``, ``can-raw``, ``can-dev``, ``vcan``, brings up ``vcan0`` and ``vcan1``, and runs
COMMAND there with the project's own Python. Its output is streamed live; the runner
exits with COMMAND's exit code. See ``docs/vcan.md``.

Two halves:

* :mod:`hil.vm.runner` -- the host side (``python -m hil.vm``): pre-flight checks of
  kernel image, modules, qemu, virtme-ng and busybox; the guest script; the hard
  timeout around the guest.
* :mod:`hil.vm.guest` -- helpers for code that runs *inside* (or on any machine with
  kernel CAN): which bus to use, a ``candump -L`` capture of the bus, the check of a
  capture against the DBC (cantools decode + the project's codec: every frame known,
  every alive counter and CRC valid), and :func:`hil.vm.guest.run_processes`, which runs
  the plant simulator and the controller as two separate processes over the bus.

Environment set by the runner inside the guest (the contract with ``tests/vcan``):

``HDFRA_IN_VM=1``, ``HDFRA_TEST_BUS=socketcan:vcan0``, ``HDFRA_TEST_BUS2=socketcan:vcan1``,
``HDFRA_VM_OUT`` (a directory shared read-write with the host; its host path is printed).
"""
from __future__ import annotations

from .guest import (BUS2_ENV, BUS_ENV, IN_VM_ENV, OUT_ENV, CandumpCapture, CaptureCheck,
                    ProcessResult, check_capture, cantools_decode, in_guest, kernel_bus,
                    out_dir, read_candump_log, run_processes)

__all__ = [
    "BUS_ENV", "BUS2_ENV", "IN_VM_ENV", "OUT_ENV", "CandumpCapture", "CaptureCheck",
    "ProcessResult", "check_capture", "cantools_decode", "in_guest", "kernel_bus", "out_dir",
    "read_candump_log", "run_processes",
]
