"""The controller's CANopen heartbeat between commissioning and the loop's first substep.

NMT START arms the valves' heartbeat consumer (300 ms by default), and setting up the
real-time loop after it (imports, the timing log's header, gc.freeze, the start delay)
takes about 0.5 s on a loaded machine: without this bridge the valves went
FAULT_DISABLED with EMCY HEARTBEAT_TIMEOUT before the first substep (measured, on the
firmware models and on independent canopen devices). A CANopen heartbeat producer runs
on its own timer; this thread is that timer until the loop's heartbeat takes over, and
it stops by itself once the loop has run a substep.
"""
from __future__ import annotations

import os
import threading


class HeartbeatBridge(threading.Thread):
    """``node``: a ControllerNode (``send_heartbeat``, ``substeps_run``). ``rt``: run
    SCHED_FIFO 1 where permitted (beside a real-time loop's set-up, which runs SCHED_FIFO
    in the main thread: as an ordinary thread this timer went 310 ms without the CPU,
    measured; a thread that wakes every 50 ms for one frame costs nothing otherwise)."""

    def __init__(self, node, period_s: float = 0.05, rt: bool = True):
        super().__init__(name="hdfra-heartbeat-bridge", daemon=True)
        self.node = node
        self.period_s = period_s
        self.rt = rt
        self.sent = 0
        self._halt = threading.Event()

    def run(self) -> None:
        if self.rt:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            except (OSError, AttributeError):
                pass                      # not permitted: an ordinary thread still helps
        while not self._halt.wait(self.period_s):
            if getattr(self.node, "substeps_run", 0) > 0:
                return                    # the loop sends the heartbeat from here on
            beat = getattr(self.node, "bridge_heartbeat", None)
            if beat is None:
                self.node.send_heartbeat()
            elif not beat():              # the loop began meanwhile: never two senders at once
                return
            self.sent += 1

    def stop(self) -> None:
        self._halt.set()


def start_heartbeat_bridge(node, period_s: float = 0.05, rt: bool = True) -> HeartbeatBridge:
    """Send one heartbeat now and keep sending until the loop's first substep."""
    node.send_heartbeat()
    bridge = HeartbeatBridge(node, period_s, rt=rt)
    bridge.start()
    return bridge
