"""Shared fakes for the runtime tests: a fake bus that records frames and a Python
worker whose compute durations advance a simulated clock."""
from __future__ import annotations

import pytest

from hdfra_rt.rt.loop import StepResult


class FakeBus:
    """Records every frame sent (arbitration id, data bytes)."""

    def __init__(self):
        self.sent: list[tuple[int, bytes]] = []

    def send(self, arb_id: int, data: bytes) -> None:
        self.sent.append((arb_id, bytes(data)))


class SimWorker:
    """A Python cycle worker on a FakeBus: SYNC at each substep, one setpoint frame;
    compute durations (ns) by cycle index advance the simulated clock; optional hooks
    at a given substep count (raise, kill...)."""

    def __init__(self, bus: FakeBus | None = None, compute_ns=None, hook=None):
        self.bus = bus if bus is not None else FakeBus()
        self.compute_ns = compute_ns or (lambda n: 10_000)
        self.hook = hook
        self.calls = 0
        self.safe_stops = 0
        self.clock = None
        self.schedule = None

    def attach(self, clock, schedule):
        self.clock = clock
        self.schedule = schedule

    def io_and_step(self, substep_index, major_index, t_sched_s):
        n = major_index * self.schedule.substeps + substep_index
        self.bus.send(0x080, b"")
        t_drained = self.clock.now_ns()
        if hasattr(self.clock, "advance"):
            self.clock.advance(int(self.compute_ns(n)))
        t_done = self.clock.now_ns()
        self.bus.send(0x201, b"\x01\x00")
        self.calls += 1
        if self.hook is not None:
            self.hook(self, n)
        return StepResult(2, 3, 1, t_drained, t_done)

    def safe_stop(self):
        self.safe_stops += 1
        self.bus.send(0x201, b"\x00\x00")       # zero valve current
        self.bus.send(0x000, b"\x02\x00")       # NMT stop, all nodes


@pytest.fixture
def fake_bus():
    return FakeBus()
