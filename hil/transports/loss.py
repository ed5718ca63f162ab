"""Loss of device TPDOs on the direct transport, where there are no frames to drop.

A ``drop`` fault (``hil.rig.faults`` grammar: ``drop:P``, ``drop:EncoderJ2@2s+0.5s,p=0.3``)
on the bus removes device frames; without a bus the same loss means the controller's
held value of that quantity is not refreshed and its fresh bit stays clear, while the
device still sampled (and drew its noise). This module decides, per TPDO the schedule
sends, whether it reaches the controller: one uniform draw per active fault that
targets the frame, in schedule order, from ``PCG64(SeedSequence([seed, 0x4C05, i]))``
for the i-th drop fault; a frame dropped by one fault is not seen by the next (as in
``FaultInjector``); ``p >= 1`` drops without a draw. The draws are made up front, so the
Python reference path (``hil.transports.direct.run_direct``) and the compiled loop
(``hil.transports.direct_loop``) consume the same numbers.

Only device TPDOs are affected: the direct transport has no heartbeats, EMCYs or
controller frames on a bus (``FaultInjector``'s drop also removes heartbeats and EMCYs,
which the bus transports' safety supervisor watches).
"""
from __future__ import annotations

import numpy as np

#: the device TPDOs the direct transport carries, in slot order (the compiled loop's
#: slot numbers): encoders, pressures, strain, valve status
TPDO_SLOTS = ("EncoderJ1", "EncoderJ2", "EncoderJ3", "PressureJ1", "PressureJ2", "PressureJ3",
              "StrainL3", "ValveStatusJ1", "ValveStatusJ2", "ValveStatusJ3")
SLOT_OF = {name: i for i, name in enumerate(TPDO_SLOTS)}
ALL_SLOTS = (1 << len(TPDO_SLOTS)) - 1
LOSS_STREAM = 0x4C05


class TpdoLoss:
    """The drop faults of a run, with their draws. ``keep(slot, t)`` consumes them."""

    def __init__(self, faults, seed: int, n_draws: int, db=None):
        self.faults = [f for f in faults if f.kind == "drop"]
        self.masks = []
        names = None
        for f in self.faults:
            if not f.frame_ids:
                self.masks.append(ALL_SLOTS)
                continue
            if names is None:
                from hdfra_rt.can.dbc import load_dbc

                db = db or load_dbc()
                names = {m.frame_id: m.name for m in db.messages}
            mask = 0
            for fid in f.frame_ids:
                if names.get(fid) in SLOT_OF:
                    mask |= 1 << SLOT_OF[names[fid]]
            self.masks.append(mask)
        self.onset = np.array([f.onset_s for f in self.faults], dtype=float)
        self.end = np.array([f.end_s for f in self.faults], dtype=float)
        self.p = np.array([f.probability for f in self.faults], dtype=float)
        self.mask = np.array(self.masks, dtype=np.uint32)
        self.uniforms = np.ascontiguousarray(
            [np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), LOSS_STREAM, i])))
             .random(max(1, int(n_draws))) for i in range(len(self.faults))], dtype=float).reshape(
            len(self.faults), max(1, int(n_draws)))
        self.used = np.zeros(len(self.faults), dtype=np.int64)
        self.dropped = np.zeros(len(self.faults), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.faults)

    def keep(self, slot: int, t: float) -> bool:
        for i, f in enumerate(self.faults):
            if not (self.mask[i] >> slot) & 1 or not f.active(t):
                continue
            if self.p[i] >= 1.0:
                self.dropped[i] += 1
                return False
            u = self.uniforms[i, self.used[i]]
            self.used[i] += 1
            if u < self.p[i]:
                self.dropped[i] += 1
                return False
        return True

    def records(self) -> list[dict]:
        """One dict per drop fault: spec, target, frames dropped."""
        return [{"kind": f.kind, "spec": f.spec, "target": f.target, "scheduled_s": f.onset_s,
                 "end_s": None if f.duration_s is None else f.end_s, "affected": int(self.dropped[i]),
                 "scope": "device TPDOs (direct transport)"} for i, f in enumerate(self.faults)]


_DUE_SLOTS: "weakref.WeakKeyDictionary" = None


def due_slots(devices) -> tuple:
    """Per substep of the schedule's hyperperiod, the slots of the device TPDOs due, in
    schedule order (computed once per DeviceSet). A device TPDO outside ``TPDO_SLOTS``
    raises ``KeyError`` naming it."""
    global _DUE_SLOTS
    import weakref

    if _DUE_SLOTS is None:
        _DUE_SLOTS = weakref.WeakKeyDictionary()
    table = _DUE_SLOTS.get(devices)
    if table is None:
        rows = []
        for k in range(devices.hyperperiod):
            row = []
            for name in devices.schedule.due(k, trigger="sync"):
                if name in SLOT_OF:
                    row.append(SLOT_OF[name])
                elif devices._tpdo_owner(name) is not None:
                    raise KeyError(name)
            rows.append(tuple(row))
        table = _DUE_SLOTS[devices] = tuple(rows)
    return table


def tpdo_count(devices, n: int) -> int:
    """Device TPDOs the schedule sends in substeps 0..n-1 (the draws a loss may need)."""
    per = [len(row) for row in due_slots(devices)]
    full, rest = divmod(int(n), len(per))
    return full * sum(per) + sum(per[:rest])
