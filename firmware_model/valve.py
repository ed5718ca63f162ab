"""Valve amplifier (CiA 408 style): device state machine, setpoint watchdog, current loop.

Pure model ``ValveAmplifier`` (no bus): inputs are control words and setpoints (with the
node time of reception), fault events, and the SYNC; outputs are the state (a name of the
DBC StatusWord table, plus INIT), the coil current delivered to the valve, and EMCY
records. ``ValveNode`` is the adapter to the DBC frames (ValveSetpoints,
ValveControlWords, EStop in; ValveStatusJx, EmcyValveJx, heartbeat out).

States and transitions (one row per transition; ``cw`` = control word received)::

    NOT_READY       --power on (first tick)-------------------> INIT
    INIT            --self-test done (init_time_s)-------------> DISABLED (FAULT_DISABLED if a
                                                                  fault cause is already present)
    DISABLED        --cw HOLD----------------------------------> HOLD
    DISABLED        --cw DEVICE_MODE_ACTIVE--------------------> HOLD -> DEVICE_MODE_ACTIVE
    HOLD            --cw DEVICE_MODE_ACTIVE--------------------> DEVICE_MODE_ACTIVE
    HOLD            --cw DISABLED / OFF------------------------> DISABLED
    DEVICE_MODE_ACTIVE --cw HOLD-------------------------------> HOLD
    DEVICE_MODE_ACTIVE --cw DISABLED / OFF---------------------> DISABLED
    HOLD, DEVICE_MODE_ACTIVE --NMT leaves OPERATIONAL ("lost enable")--> DISABLED
    DEVICE_MODE_ACTIVE --setpoint watchdog-------------------> watchdog_reaction
                                                                  (FAULT_DISABLED or FAULT_HOLD)
    DISABLED, HOLD, DEVICE_MODE_ACTIVE --heartbeat timeout---> heartbeat_reaction
    any but NOT_READY/INIT --E-stop ACTIVE / device fault----> FAULT_DISABLED
    FAULT_HOLD      --cw DISABLED / OFF / a FAULT_DISABLED fault--> FAULT_DISABLED
    FAULT_HOLD, FAULT_DISABLED --cw RESET_FAULT, no cause left--> DISABLED (EMCY ERROR_RESET)

Every fault sends one EMCY when it occurs (watchdog RPDO_TIMEOUT, heartbeat
HEARTBEAT_TIMEOUT, E-stop ESTOP_RECEIVED, device fault: its code). Causes that persist
(E-stop still active, controller heartbeat still missing) block RESET_FAULT.

Output current by state:

* DEVICE_MODE_ACTIVE: the latched setpoint, clamped to +-current_limit_a, through the
  first-order current loop (time constant current_time_constant_s);
* HOLD, FAULT_HOLD: hold_current_a through the current loop;
* NOT_READY, INIT, DISABLED, FAULT_DISABLED: the output stage is off: fail_safe_current_a
  at once (default 0 A: the spool springs to its centre, the fail-safe position).

Timing: control words and E-stop act on reception (asynchronous RPDO / safety frame);
setpoints are synchronous: one received after SYNC k is latched at SYNC k+1. The watchdog
trips at the first SYNC (or timer poll) at which no setpoint has been latched for
setpoint_watchdog_s (counted from the last latch, or from entering DEVICE_MODE_ACTIVE).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from .canopen import EPS_S, CanopenNode, Emcy, NodeConfig, Transition
from .signals import signal_quant, value_table

STATES = ("NOT_READY", "INIT", "DISABLED", "HOLD", "DEVICE_MODE_ACTIVE", "FAULT_HOLD", "FAULT_DISABLED")
CONTROL_WORDS = ("OFF", "DISABLED", "HOLD", "DEVICE_MODE_ACTIVE", "RESET_FAULT")
FAULT_STATES = ("FAULT_HOLD", "FAULT_DISABLED")
#: the output stage is off (fail-safe current, no current loop) in these states
OUTPUT_OFF = ("NOT_READY", "INIT", "DISABLED", "FAULT_DISABLED")
#: fault causes that only RESET_FAULT clears (the others clear when their source does)
LATCHED_CAUSES = ("watchdog", "device")


@dataclass(frozen=True)
class ValveConfig(NodeConfig):
    """Valve amplifier parameters (defaults in brackets)."""

    current_limit_a: float = 0.1               # [0.1 A] setpoint clamp (the DBC range)
    current_time_constant_s: float = 1e-3      # [1 ms] first-order current loop
    setpoint_watchdog_s: float = 0.020         # [20 ms] no setpoint for this long -> fault; 0 = off
    watchdog_reaction: str = "FAULT_DISABLED"  # or "FAULT_HOLD"
    heartbeat_reaction: str = "FAULT_DISABLED"  # reaction to a controller heartbeat timeout
    hold_current_a: float = 0.0                # [0 A] current in HOLD / FAULT_HOLD
    fail_safe_current_a: float = 0.0           # [0 A] output-stage-off current: spool centre
    init_time_s: float = 0.0                   # [0] self-test time in INIT
    heartbeat_consumer_timeout_s: float = 0.3  # [300 ms] of the controller's heartbeat (100 ms)

    def __post_init__(self):
        for r in (self.watchdog_reaction, self.heartbeat_reaction):
            if r not in FAULT_STATES:
                raise ValueError(f"fault reaction {r!r}: expected one of {FAULT_STATES}")
        if not self.current_time_constant_s > 0:
            raise ValueError("current_time_constant_s must be > 0")
        if not self.current_limit_a > 0:
            raise ValueError("current_limit_a must be > 0")


class ValveAmplifier:
    """Pure CiA 408-style amplifier model. See the module docstring for the transitions."""

    def __init__(self, config: ValveConfig | None = None):
        self.cfg = config or ValveConfig()
        self.transitions: deque[Transition] = deque(maxlen=128)
        self.emcy_out: list[Emcy] = []
        self.power_on(0.0)

    # ------------------------------------------------------------------ state
    def power_on(self, t: float) -> None:
        """Power-up or NMT RESET_NODE: NOT_READY, every setpoint and fault forgotten."""
        self.state = "NOT_READY"
        self.t_init = t
        self.setpoint_a = 0.0           # latched (effective) setpoint
        self.pending_a: float | None = None
        self.last_setpoint_t = t
        self.current_a = self.cfg.fail_safe_current_a   # actual coil current
        self.command_a = self.cfg.fail_safe_current_a   # current-loop target
        self.causes: set[str] = set()
        self.limited = 0                # latched setpoints clamped by current_limit_a
        self.watchdog_trips = 0

    def _go(self, new: str, cause: str, t: float) -> None:
        if new != self.state:
            self.transitions.append(Transition(t, self.state, new, cause))
            if new == "DEVICE_MODE_ACTIVE":
                self.last_setpoint_t = t        # the watchdog starts on enabling
            self.state = new
        self._update_command()

    def start_active(self, t: float, current_a: float | None = None) -> None:
        """Direct mode: already booted and enabled (DEVICE_MODE_ACTIVE), with an optional
        bumpless initial current (actual, latched setpoint and target)."""
        self.state = "DEVICE_MODE_ACTIVE"
        self.last_setpoint_t = t
        if current_a is not None:
            self.current_a = self.setpoint_a = float(current_a)
        self._update_command()

    @property
    def active(self) -> bool:
        return self.state == "DEVICE_MODE_ACTIVE"

    # ------------------------------------------------------------------ inputs
    def control_word(self, cw: str, t: float) -> None:
        """A control word (a ControlWord table name) received at node time ``t``."""
        s = self.state
        if s in ("NOT_READY", "INIT"):
            return
        if cw in ("DISABLED", "OFF"):
            if s in ("HOLD", "DEVICE_MODE_ACTIVE"):
                self._go("DISABLED", f"cw {cw}", t)
            elif s == "FAULT_HOLD":
                self._go("FAULT_DISABLED", f"cw {cw}", t)
        elif cw == "HOLD":
            if s in ("DISABLED", "DEVICE_MODE_ACTIVE"):
                self._go("HOLD", "cw HOLD", t)
        elif cw == "DEVICE_MODE_ACTIVE":
            if s == "DISABLED":
                self._go("HOLD", "cw DEVICE_MODE_ACTIVE", t)
                s = self.state
            if s == "HOLD":
                self._go("DEVICE_MODE_ACTIVE", "cw DEVICE_MODE_ACTIVE", t)
        elif cw == "RESET_FAULT":
            if s in FAULT_STATES:
                persistent = self.causes.difference(LATCHED_CAUSES)
                if not persistent:
                    self.causes.clear()
                    self._go("DISABLED", "cw RESET_FAULT", t)
                    self.emcy_out.append(Emcy(t, "ERROR_RESET", "NO_ERROR"))

    def receive_setpoint(self, current_a: float, t: float) -> None:
        """A valid setpoint received (latched at the next ``sync``)."""
        self.pending_a = float(current_a)

    def sync(self, t: float) -> None:
        """SYNC at node time ``t``: latch the setpoint received since the last SYNC, run
        the timers (INIT progress, watchdog) and update the current-loop target."""
        if self.pending_a is not None:
            self.setpoint_a = self.pending_a
            self.pending_a = None
            self.last_setpoint_t = t
            if abs(self.setpoint_a) > self.cfg.current_limit_a:
                self.limited += 1
        self.tick(t)

    def tick(self, t: float) -> None:
        """Timers only (also called between SYNCs in realtime mode)."""
        s = self.state
        if s == "NOT_READY":
            self.t_init = t
            self._go("INIT", "power on", t)
        elif s == "INIT":
            if t - self.t_init + EPS_S >= self.cfg.init_time_s:
                if self.causes:
                    self._go("FAULT_DISABLED", "self-test done, fault present", t)
                else:
                    self._go("DISABLED", "self-test done", t)
        elif s == "DEVICE_MODE_ACTIVE" and self.cfg.setpoint_watchdog_s > 0:
            idle = t - self.last_setpoint_t
            if idle + EPS_S >= self.cfg.setpoint_watchdog_s:
                self.watchdog_trips += 1
                self._fault("watchdog", self.cfg.watchdog_reaction, t,
                            Emcy(t, "RPDO_TIMEOUT", "COMMUNICATION", 1, int(round(idle * 1e3))))
        self._update_command()

    # ------------------------------------------------------------------ faults
    def _fault(self, cause: str, reaction: str, t: float, emcy: Emcy) -> None:
        new_cause = cause not in self.causes
        self.causes.add(cause)
        s = self.state
        if s in ("NOT_READY", "INIT"):
            pass                                   # entered at the end of INIT
        elif s == "FAULT_DISABLED":
            pass
        elif s == "FAULT_HOLD":
            if reaction == "FAULT_DISABLED":
                self._go("FAULT_DISABLED", cause, t)
        else:
            self._go(reaction, cause, t)
        if new_cause:
            self.emcy_out.append(emcy)

    def estop(self, active: bool, t: float, reason: int = 0) -> None:
        if active:
            self._fault("estop", "FAULT_DISABLED", t, Emcy(t, "ESTOP_RECEIVED", "MANUFACTURER", int(reason)))
        else:
            self.causes.discard("estop")

    def heartbeat_lost(self, t: float) -> None:
        self._fault("heartbeat", self.cfg.heartbeat_reaction, t, Emcy(t, "HEARTBEAT_TIMEOUT", "COMMUNICATION"))

    def heartbeat_back(self, t: float) -> None:
        self.causes.discard("heartbeat")

    def device_fault(self, code: str, t: float, register: str = "GENERIC") -> None:
        """Fault injection: an internal fault (EMCY ``code``) -> FAULT_DISABLED."""
        self._fault("device", "FAULT_DISABLED", t, Emcy(t, code, register))

    def lost_enable(self, t: float) -> None:
        """NMT left OPERATIONAL: no more PDOs, so an enabled valve disables itself."""
        if self.state in ("HOLD", "DEVICE_MODE_ACTIVE"):
            self._go("DISABLED", "NMT not operational", t)

    # ------------------------------------------------------------------ output
    def _update_command(self) -> None:
        s = self.state
        lim = self.cfg.current_limit_a
        if s == "DEVICE_MODE_ACTIVE":
            c = self.setpoint_a
            self.command_a = lim if c > lim else (-lim if c < -lim else c)
        elif s in ("HOLD", "FAULT_HOLD"):
            self.command_a = self.cfg.hold_current_a
        else:
            self.command_a = self.cfg.fail_safe_current_a
            self.current_a = self.command_a        # output stage off: no loop

    def advance(self, dt: float) -> float:
        """Advance the current loop by ``dt``; returns the mean current over the interval
        (what a zero-order-hold plant step must use to deliver the same charge)."""
        c = self.command_a
        if self.state in OUTPUT_OFF:
            self.current_a = c
            return c
        i0 = self.current_a
        tau = self.cfg.current_time_constant_s
        a = math.exp(-dt / tau)
        self.current_a = c + (i0 - c) * a
        return c + (i0 - c) * (1.0 - a) * tau / dt


class ValveNode(CanopenNode):
    """Adapter of one amplifier (ValveJ1..J3, joint index ``joint`` 0..2) to the DBC."""

    def __init__(self, name: str, db, node_id: int, joint: int, config: ValveConfig | None = None,
                 spool_max_m: float = 0.002):
        config = config or ValveConfig()
        super().__init__(name, db, node_id, config)
        self.joint = int(joint)
        self.amp = ValveAmplifier(config)
        self.spool_max_m = float(spool_max_m)
        self.msg_status = f"ValveStatus{name[len('Valve'):]}"
        self.id_status = self.codec.frame_id(self.msg_status)
        self.id_setpoints = self.codec.frame_id("ValveSetpoints")
        self.id_control = self.codec.frame_id("ValveControlWords")
        sp = self.codec.signal_names("ValveSetpoints")
        cw = self.codec.signal_names("ValveControlWords")
        jn = f"J{self.joint + 1}"
        self.i_setpoint = sp.index(f"Current{jn}")
        self.i_control = cw.index(f"ControlWord{jn}")
        self.control_words = value_table(db, "ValveControlWords", f"ControlWord{jn}")
        self.status_words = value_table(db, self.msg_status, "StatusWord")
        for s in STATES:
            if s != "INIT":
                self.status_words.code(s)
        for c in CONTROL_WORDS:
            self.control_words.code(c)
        self.q_current = signal_quant(db, self.msg_status, "ActualCurrent")
        self.q_spool = signal_quant(db, self.msg_status, "SpoolPosition")
        self.estop_reasons = value_table(db, "EStop", "Reason")
        import numpy as np

        self._buf = np.zeros(len(sp) if len(sp) > len(cw) else len(cw))
        self.unknown_control_words = 0

    def status_code(self) -> int:
        s = self.amp.state
        # the DBC table has no INIT word: INIT reports NOT_READY (no status bit set)
        return self.status_words.code("NOT_READY" if s == "INIT" else s)

    # ------------------------------------------------------------------ CANopen hooks
    def reset_application(self, t: float) -> None:
        # power-on self-test: NOT_READY -> INIT -> DISABLED (at once with init_time_s = 0,
        # else INIT ends at a later SYNC / tick)
        self.amp.power_on(t)
        self.amp.tick(t)
        self.amp.tick(t)

    def on_nmt_state(self, t: float) -> None:
        if not self.nmt.pdo_enabled:
            self.amp.lost_enable(t)
        self.emit(self.amp.emcy_out)

    def on_heartbeat_lost(self, t: float) -> None:
        self.amp.heartbeat_lost(t)
        self.emit(self.amp.emcy_out)

    def on_heartbeat_back(self, t: float) -> None:
        self.amp.heartbeat_back(t)

    def on_estop_frame(self, frame_id: int, data: bytes, t: float) -> None:
        d = self.codec.decode(frame_id, data)
        if d.status:
            self.rejected_frames += 1
            return
        self.amp.estop(int(d.values["Active"]) == 1, t, int(d.values["Reason"]))
        self.emit(self.amp.emcy_out)

    def on_pdo(self, frame_id: int, data: bytes, t: float) -> None:
        if frame_id == self.id_setpoints:
            if self.codec.decode_values(frame_id, data, self._buf) == 0:
                self.amp.receive_setpoint(self._buf[self.i_setpoint], t)
            else:
                self.rejected_frames += 1
        elif frame_id == self.id_control:
            if self.codec.decode_values(frame_id, data, self._buf) == 0:
                name = self.control_words.name(int(self._buf[self.i_control]))
                if name is None:
                    self.unknown_control_words += 1
                else:
                    self.amp.control_word(name, t)
                    self.emit(self.amp.emcy_out)
            else:
                self.rejected_frames += 1

    # ------------------------------------------------------------------ SYNC
    def sync(self, t: float) -> None:
        self.amp.sync(t)
        self.emit(self.amp.emcy_out)

    def tick(self, t: float) -> None:
        self.amp.tick(t)
        self.emit(self.amp.emcy_out)

    def status_values(self, spool_m: float) -> tuple[int, float, float]:
        """(status word, actual current A, spool fraction), quantised as the frame."""
        return (self.status_code(), self.q_current(self.amp.current_a), self.q_spool(spool_m / self.spool_max_m))

    def frame(self, values) -> tuple[int, bytes]:
        return (self.id_status, self.codec.encode(self.id_status, values))
