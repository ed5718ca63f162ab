"""Synthetic nominal CAN traffic for the supervisor tests: the hdfra-e2e profile's device
frames (E2E-protected, encoded by a compiled Codec), decoded by the controller's
ControllerCodec into a Measurement, then one supervisor check per 1 ms substep. These
tests pin the supervisor on the E2E contract (its counters, CRC and E-stop frame); the
cia profile's own cases are in test_supervisor_cia.py.

Signals follow the paper's trajectory scale (J1 sin(2t), J2 0.8 sin(1.5t), J3
0.3 sin(1.2t)), pressures 8..14 MPa with 2 kPa noise, strains at 1e-4, valves
DEVICE_MODE_ACTIVE. Faults are hooks: ``frame_hooks`` (k, t, frames) -> frames and
``signal_hooks`` (k, t, sig) -> None editing the signal dict before encoding.
"""
from __future__ import annotations

import math
import random

from hdfra_rt.can.codec import Codec, CommandBuffer, ControllerCodec, MeasurementBuffer
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.safety.supervisor import SAFETY_TRIPPED, Supervisor

DT = 0.001
JOINTS = ("J1", "J2", "J3")
NODES = ("ValveJ1", "ValveJ2", "ValveJ3", "EncoderJ1", "EncoderJ2", "EncoderJ3",
         "PressureJ1", "PressureJ2", "PressureJ3", "StrainL3")
BUS = load_controller_config().bus


def profile():
    return load_profile("hdfra-e2e")


def db():
    return profile().db


def frame_sender(frame_id: int) -> str:
    return db().get_message_by_frame_id(frame_id).senders[0]


class Traffic:
    def __init__(self, config=None, *, seed: int = 0, drop: float = 0.0, arm_at: float = 0.05,
                 current_limit_a=None, amplitude=(1.0, 0.8, 0.3), freq=(2.0, 1.5, 1.2)):
        self.tx = Codec(profile())
        self.rx = ControllerCodec(profile(), bus=BUS)
        self.sup = Supervisor(config, codec=self.rx, current_limit_a=current_limit_a)
        self.meas = MeasurementBuffer()
        self.cmd = CommandBuffer()
        self.rng = random.Random(seed)
        self.noise = random.Random(seed + 1)
        self.drop = float(drop)
        self.arm_at = arm_at
        self.amplitude = amplitude
        self.freq = freq
        self.frame_hooks = []
        self.signal_hooks = []
        self.demand = None            # t -> (pos[3], rate[3], t_demand): the controller's demand
        self.ctrl_status = 0
        self.sync_late = None         # k -> how late this substep's oldest SYNC went out (catch-up)
        self.k = 0
        self.t_trip = None
        self.states = []
        self.armed = False
        self.arm_result = None
        self.ids = {n: self.tx.frame_id(n) for n in
                    [f"Encoder{j}" for j in JOINTS] + [f"Pressure{j}" for j in JOINTS] + ["StrainL3"]
                    + [f"ValveStatus{j}" for j in JOINTS] + [f"Heartbeat{n}" for n in NODES]
                    + [f"Emcy{n}" for n in NODES]}

    # ------------------------------------------------------------------ signals
    def signals(self, t: float) -> dict:
        a, w = self.amplitude, self.freq
        q = [a[j] * math.sin(w[j] * t) for j in range(3)]
        pa = [11e6 + 3e6 * math.sin(w[j] * t) + self.noise.gauss(0, 2000) for j in range(3)]
        pb = [11e6 - 3e6 * math.sin(w[j] * t) + self.noise.gauss(0, 2000) for j in range(3)]
        strain = [1e-4 * math.sin(2 * t) + 2e-5 * math.sin(2 * math.pi * 34 * t), -5e-5 * math.sin(2 * t)]
        return {"q": q, "pa": pa, "pb": pb, "strain": strain, "enc_status": [0, 0, 0],
                "pres_status": [0, 0, 0], "strain_status": 0, "valve_status": [15, 15, 15],
                "current": [0.01 * math.sin(w[j] * t) for j in range(3)], "nmt": {n: 5 for n in NODES},
                "emcy": []}

    def frames(self, k: int, t: float, sig: dict) -> list:
        enc = self.tx.encode
        out = []
        for node, code in sig["emcy"]:
            out.append((self.ids[f"Emcy{node}"], enc(f"Emcy{node}", (code, 1, 0, 0))))
        if k % 2 == 0:
            for j, jn in enumerate(JOINTS):
                pa = min(max(sig["pa"][j], 0.0), 32e6)
                pb = min(max(sig["pb"][j], 0.0), 32e6)
                out.append((self.ids[f"Pressure{jn}"], enc(f"Pressure{jn}", (sig["pres_status"][j], pa, pb))))
        else:
            out.append((self.ids["StrainL3"], enc("StrainL3", (sig["strain_status"], *sig["strain"]))))
        if k % 10 == 1:
            for j, jn in enumerate(JOINTS):
                out.append((self.ids[f"Encoder{jn}"], enc(f"Encoder{jn}", (sig["enc_status"][j], sig["q"][j]))))
        if k % 20 == 3:
            for j, jn in enumerate(JOINTS):
                out.append((self.ids[f"ValveStatus{jn}"], enc(f"ValveStatus{jn}", (
                    sig["valve_status"][j], sig["current"][j], 0.1))))
        for i, n in enumerate(NODES):
            if k % 100 == (7 * i) % 100:
                out.append((self.ids[f"Heartbeat{n}"], enc(f"Heartbeat{n}", (sig["nmt"][n],))))
        return out

    # ------------------------------------------------------------------ run
    def step(self) -> int:
        k = self.k
        t = k * DT
        sig = self.signals(t)
        for h in self.signal_hooks:
            h(k, t, sig)
        frames = self.frames(k, t, sig)
        if self.drop:
            frames = [f for f in frames if self.rng.random() >= self.drop]
        for h in self.frame_hooks:
            frames = h(k, t, frames)
        self.meas.clear_fresh()
        for fid, data in frames:
            if not self.sup.on_frame_py(fid, data, t):
                self.rx.decode_to(self.meas, fid, data)
        self.cmd.set(sig["current"], (7, 7, 7))
        if self.demand is not None:
            self.sup.set_demand_py(*self.demand(t))
        st = self.sup.check_py(t, k, self.meas, self.cmd, self.ctrl_status,
                               sync_late_substeps=self.sync_late(k) if self.sync_late else 0)
        if not self.armed and t >= self.arm_at - 1e-12:
            self.arm_result = self.sup.arm(t)
            self.armed = self.arm_result[0]
        if st == SAFETY_TRIPPED and self.t_trip is None:
            self.t_trip = t
        self.states.append(st)
        self.k += 1
        return st

    def run(self, t_end: float, stop_on_trip: bool = False):
        n = int(round(t_end / DT))
        while self.k < n:
            st = self.step()
            if stop_on_trip and st == SAFETY_TRIPPED:
                break
        return self

    @property
    def t(self) -> float:
        return (self.k - 1) * DT

    # ------------------------------------------------------------------ fault helpers
    def silence(self, names, onset: float, end: float = math.inf):
        """Drop every frame whose DBC sender (node) or message name is in ``names``."""
        names = set(names)
        ids = {fid for n, fid in self.ids.items() if n in names}

        def hook(k, t, frames):
            if onset - 1e-12 <= t < end:
                return [f for f in frames if f[0] not in ids and frame_sender(f[0]) not in names]
            return frames
        self.frame_hooks.append(hook)

    def at(self, onset: float, fn, end: float = math.inf):
        """Signal hook ``fn(sig)`` applied for onset <= t < end."""
        def hook(k, t, sig):
            if onset - 1e-12 <= t < end:
                fn(sig)
        self.signal_hooks.append(hook)


def trajectory_demand(tr: Traffic, srs_substep: int = 1):
    """The demand a controller would send for the synthetic trajectory: its position and
    rate at the latest SRS substep (as hdfra_rt.node does with the TD's output)."""
    def demand(t):
        k = int(round(t / DT))
        t_d = max(k - (k - srs_substep) % 10, 0) * DT
        a, w = tr.amplitude, tr.freq
        return ([a[j] * math.sin(w[j] * t_d) for j in range(3)],
                [a[j] * w[j] * math.cos(w[j] * t_d) for j in range(3)], t_d)
    return demand


def trip_delay(tr: Traffic, onset: float):
    """Detection delay (s) after onset, None if it did not trip."""
    return None if tr.t_trip is None else tr.t_trip - onset
