"""Valve amplifier (CiA 408 style): device state machine, setpoint watchdog, current loop.

Pure model ``ValveAmplifier`` (no bus): inputs are control words and setpoints (with the
node time of reception), fault events, and the SYNC; outputs are the state (a name of the
DBC StatusWord table, plus INIT), the coil current delivered to the valve, and EMCY
records. ``ValveNode`` is the adapter to the bus profile's frames, found by role:

* profile ``cia`` (CiA 408, process data mapped by CiA 301 PDOs): RPDO1 (0x1600: control
  word 0x6040 + setpoint 0x6300 sub 1) in; TPDO1 (0x1A00: status word 0x6041 + actual value
  0x6301 sub 1) out, on the SYNC rules of 0x1800. The control word drives the state machine
  (level-triggered: evaluated on every RPDO, at the next SYNC for a synchronous RPDO); the
  setpoint is a fraction of full stroke (16384 = 100 %) times the coil current at 100 %
  (0x2000, uA) = the coil current command; the RPDO deadline (0x1400 sub 5, ms) is the
  setpoint watchdog. No E-stop frame: the E-stop arrives as control word DISABLED and NMT.
* profile ``hdfra-e2e`` (this project's E2E firmware): ValveSetpoints (coil current, A),
  ValveControlWords, EStop in; ValveStatusJx (status word, actual current, spool) out.

Both: EmcyValveJx, heartbeat, NMT, SDO (object dictionary ``firmware_model/eds/valve.eds``).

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

from canopen.sdo import SdoAbortedError

from .canopen import EPS_S, CanopenNode, Emcy, NodeConfig, Transition
from .od import ABORT_DEVICE_STATE
from .pdo import Rpdo, Tpdo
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
        self.watchdog_override_s: float | None = None   # the RPDO deadline (0x1400 sub 5), if it rules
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

    @property
    def watchdog_s(self) -> float:
        """Setpoint watchdog time (0 = off)."""
        o = self.watchdog_override_s
        return self.cfg.setpoint_watchdog_s if o is None else o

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
        elif s == "DEVICE_MODE_ACTIVE" and self.watchdog_s > 0:
            idle = t - self.last_setpoint_t
            if idle + EPS_S >= self.watchdog_s:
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
    """Adapter of one amplifier (ValveJ1..J3, joint index ``joint`` 0..2) to a bus profile
    (a ``BusProfile`` or its name). See the module docstring."""

    kind = "valve"

    def __init__(self, name: str, profile, node_id: int, joint: int, config: ValveConfig | None = None,
                 spool_max_m: float = 0.002, *, eds=None):
        import numpy as np
        from hdfra_rt.can.profile import load_profile

        config = config or ValveConfig()
        prof = load_profile(profile)
        self.joint = int(joint)
        self.amp = ValveAmplifier(config)
        self.spool_max_m = float(spool_max_m)
        self._spool = 0.0                        # spool position now (actual value), or from _truth
        self._truth = None
        self.full_scale_a = 0.0                  # coil current of a 100 % setpoint (0x2000)
        self.last_control_word = 0
        self.last_setpoint_raw = 0
        self._rpdo_pending: bytes | None = None
        self._rpdo_short = False
        self.unknown_control_words = 0
        jn = joint + 1
        sw = prof.require("valve.status_word", joint=jn)
        cw = prof.require("valve.control_word", joint=jn)
        sp = prof.require("valve.setpoint", joint=jn)
        self.msg_status = sw.message
        self.status_words = value_table(prof.db, sw.message, sw.signal)
        self.control_words = value_table(prof.db, cw.message, cw.signal)
        for st in STATES:
            if st != "INIT":
                self.status_words.code(st)
        for c in CONTROL_WORDS:
            self.control_words.code(c)
        super().__init__(name, prof, node_id, config, eds=eds)
        codec = self.codec
        self.id_status = codec.frame_id(sw.message)
        if self.mapped:
            return
        # the E2E firmware's fixed frames
        self.id_setpoints = codec.frame_id(sp.message)
        self.id_control = codec.frame_id(cw.message)
        self.i_setpoint = codec.signal_names(sp.message).index(sp.signal)
        self.i_control = codec.signal_names(cw.message).index(cw.signal)
        status_sigs = codec.signal_names(sw.message)
        cur = prof.require("valve.actual_current", joint=jn)
        spool = prof.require("valve.spool_position", joint=jn)
        self._status_slots = tuple(status_sigs.index(r.signal) for r in (sw, cur, spool))
        self.q_current = signal_quant(prof.db, cur.message, cur.signal)
        self.q_spool = signal_quant(prof.db, spool.message, spool.signal)
        estop = prof.role("estop.active")
        if estop is not None:
            reason = prof.require("estop.reason")
            self.estop_signals = (estop.signal, reason.signal)
            self.estop_reasons = value_table(prof.db, reason.message, reason.signal)
        self._buf = np.zeros(max(len(codec.signal_names(sp.message)), len(codec.signal_names(cw.message))))

    def status_code(self) -> int:
        s = self.amp.state
        # the DBC table has no INIT word: INIT reports NOT_READY (no status bit set)
        return self.status_words.code("NOT_READY" if s == "INIT" else s)

    # ------------------------------------------------------------------ dictionary
    def setup_dictionary(self) -> None:
        od = self.od
        od.live(0x6041, 0, self.status_code)
        od.live(0x6301, 1, self.actual_value_raw)
        od.live(0x6040, 0, lambda: self.last_control_word)
        od.live(0x6300, 1, lambda: self.last_setpoint_raw)
        od.on_write(0x6040, apply=lambda sub, v: self._control_word(int(v), self.now))
        od.on_write(0x6300, apply=lambda sub, v: sub == 1 and self._setpoint(int(v), self.now))
        od.on_write(0x2000, check=self._output_off, apply=lambda sub, v: setattr(self, "full_scale_a", int(v) * 1e-6))
        od.on_write(0x6042, check=self._output_off)
        od.on_write(0x6043, check=self._output_off)
        if self.mapped:
            self.rpdo = Rpdo(od, 1, on_change=self._pdo_changed)
            self.tpdo = Tpdo(od, 1, on_change=self._pdo_changed)

    def store_configuration(self) -> None:
        super().store_configuration()
        if self.mapped:
            self.od.store(0x1400, 5, int(round(self.cfg.setpoint_watchdog_s * 1000)))

    def configure_from_dictionary(self) -> None:
        super().configure_from_dictionary()
        self.full_scale_a = int(self.od.value(0x2000, 0)) * 1e-6
        if self.mapped:
            self.rpdo.reload()
            self.tpdo.reload()
            self.amp.watchdog_override_s = self.rpdo.deadline_s

    def _output_off(self, sub: int, value) -> None:
        if self.amp.state not in OUTPUT_OFF:
            raise SdoAbortedError(ABORT_DEVICE_STATE)    # only with the output stage off

    def _pdo_changed(self, pdo) -> None:
        if pdo is getattr(self, "rpdo", None):
            self.amp.watchdog_override_s = pdo.deadline_s
            self._rpdo_pending = None
            self.rx_changed()
        else:
            pdo.restart(self.now)

    def pdo_rx_ids(self) -> set[int]:
        return {self.rpdo.cob_id} if self.mapped else set()

    @property
    def spool_now_m(self) -> float:
        t = self._truth
        return self._spool if t is None else float(t.spool_m[self.joint])

    @spool_now_m.setter
    def spool_now_m(self, value: float) -> None:
        self._truth = None
        self._spool = float(value)

    def watch(self, truth) -> None:
        """Read the spool position from a plant state object (``spool_m``) updated in place."""
        self._truth = truth

    def actual_value_raw(self) -> int:
        """0x6301 sub 1: spool position, fraction of full stroke x 16384 (INT16)."""
        r = round(self.spool_now_m / self.spool_max_m * 16384.0)
        return -32768 if r < -32768 else (32767 if r > 32767 else int(r))

    # ------------------------------------------------------------------ CANopen hooks
    def reset_application(self, t: float) -> None:
        # power-on self-test: NOT_READY -> INIT -> DISABLED (at once with init_time_s = 0,
        # else INIT ends at a later SYNC / tick)
        self.amp.power_on(t)
        self.amp.tick(t)
        self.amp.tick(t)
        self.last_control_word = 0
        self.last_setpoint_raw = 0
        self._rpdo_pending = None

    def on_nmt_state(self, t: float) -> None:
        if not self.nmt.pdo_enabled:
            self.amp.lost_enable(t)
            self._rpdo_pending = None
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
        self.amp.estop(int(d.values[self.estop_signals[0]]) == 1, t, int(d.values[self.estop_signals[1]]))
        self.emit(self.amp.emcy_out)

    def on_pdo(self, frame_id: int, data: bytes, t: float) -> None:
        if self.mapped:
            if frame_id == self.rpdo.cob_id and self.rpdo.valid:
                if self.rpdo.synchronous:
                    self._rpdo_pending = bytes(data)          # applied at the next SYNC
                else:
                    self._apply_rpdo(bytes(data), t)
            return
        if frame_id == self.id_setpoints:
            if self.codec.decode_values(frame_id, data, self._buf) == 0:
                self.amp.receive_setpoint(self._buf[self.i_setpoint], t)
            else:
                self.rejected_frames += 1
        elif frame_id == self.id_control:
            if self.codec.decode_values(frame_id, data, self._buf) == 0:
                self._control_word(int(self._buf[self.i_control]), t)
            else:
                self.rejected_frames += 1

    def _apply_rpdo(self, data: bytes, t: float) -> None:
        fields = self.rpdo.unpack(data)
        if fields is None:
            self.rejected_frames += 1
            if not self._rpdo_short:          # CiA 301: not processed, one EMCY per episode
                self._rpdo_short = True
                self.emcy(Emcy(t, "PDO_LENGTH_ERROR", "COMMUNICATION", 0, len(data)))
            return
        self._rpdo_short = False
        for index, sub, raw in fields:
            if index == 0x6040:
                self._control_word(raw, t)
            elif index == 0x6300 and sub == 1:
                self._setpoint(raw, t)
            else:
                self.od.store(index, sub, raw)

    def _control_word(self, code: int, t: float) -> None:
        self.last_control_word = code
        name = self.control_words.name(code)
        if name is None:
            self.unknown_control_words += 1
        else:
            self.amp.control_word(name, t)
            self.emit(self.amp.emcy_out)

    def _setpoint(self, raw: int, t: float) -> None:
        """0x6300 sub 1 received: fraction raw/16384 of the coil current at 100 %."""
        self.last_setpoint_raw = raw
        self.amp.receive_setpoint(raw / 16384.0 * self.full_scale_a, t)

    # ------------------------------------------------------------------ SYNC
    def sync(self, t: float) -> None:
        self.now = t
        if self._rpdo_pending is not None:
            data, self._rpdo_pending = self._rpdo_pending, None
            self._apply_rpdo(data, t)
        self.amp.sync(t)
        self.emit(self.amp.emcy_out)

    def tick(self, t: float) -> None:
        self.amp.tick(t)
        self.emit(self.amp.emcy_out)

    def status_values(self, spool_m: float) -> tuple[int, float, float]:
        """hdfra-e2e: (status word, actual current A, spool fraction), quantised as the frame."""
        return (self.status_code(), self.q_current(self.amp.current_a), self.q_spool(spool_m / self.spool_max_m))

    def frame(self, values) -> tuple[int, bytes]:
        """hdfra-e2e: the ValveStatus frame of ``status_values``."""
        vals = [0.0] * len(self._status_slots)
        for slot, v in zip(self._status_slots, values):
            vals[slot] = v
        return (self.id_status, self.codec.encode(self.id_status, vals))

