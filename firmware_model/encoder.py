"""Joint encoder (CiA 406 style): samples on SYNC, quantises, reports status and alarms.

Pure model ``JointEncoder``: ``sample(angle_rad, t)`` -> (counts, status). The position
is quantised to ``counts_per_rev`` (configurable, default 2^20): ``nearest`` (the preset,
CiA 406 object 0x6003, commissioned so a count is centred on the true angle: error within
+-1/2 count) or ``floor`` (a raw absolute code: error in [0, 1) count). Status (DBC table
EncoderStatus): ALARM when the angle is outside the multi-turn range (+-range_rev, the
position is clamped) or an alarm is injected; WARNING when the speed between two samples
exceeds max_speed_rad_s; else OK. Entering ALARM sends one EMCY (POSITION_OUT_OF_RANGE,
or SENSOR for an injected alarm); leaving it sends ERROR_RESET.

``EncoderNode`` adapts it to a bus profile (roles ``encoder.position``, ``encoder.status``):

* ``cia`` (CiA 406, TPDO1 mapped from 0x1A00): position value 0x6004 (UNSIGNED32 counts
  at the resolution 0x6001, wrapping at 2^32) = ``preset offset + direction * counts``,
  direction from 0x6000 bit 0 (code sequence: 1 = counting down), the offset set by a
  write of the preset 0x6003 (the current position becomes the preset; kept across NMT
  resets, as an encoder keeps it in non-volatile memory). Status goes out as EMCY and in
  the alarms 0x6503 / warnings 0x6505 objects (bit 0: position error / speed above the
  limit); speed 0x6030 sub 1 in 0.1 rpm. The scaling bit of 0x6000 is not modelled:
  0x6001 always applies;
* ``hdfra-e2e``: EncoderJx carries the status and the position in the DBC's rad grid
  (2*pi/2^20 per count, so an encoder with another resolution is rescaled to that grid).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from canopen.sdo import SdoAbortedError

from .canopen import CanopenNode, Emcy, NodeConfig
from .od import ABORT_DEVICE_STATE
from .pdo import Tpdo
from .signals import signal_quant, value_table

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EncoderConfig(NodeConfig):
    counts_per_rev: int = 2**20        # [2^20] resolution
    rounding: str = "nearest"          # "nearest" | "floor"
    range_rev: float = 4.0             # [+-4 rev] multi-turn range (the DBC's)
    max_speed_rad_s: float = 6.0       # [6 rad/s] WARNING above

    def __post_init__(self):
        if int(self.counts_per_rev) != self.counts_per_rev or self.counts_per_rev < 4:
            raise ValueError("counts_per_rev must be an integer >= 4")
        if self.rounding not in ("nearest", "floor"):
            raise ValueError("rounding must be 'nearest' or 'floor'")


class JointEncoder:
    """Pure encoder model."""

    def __init__(self, config: EncoderConfig | None = None):
        self.cfg = config or EncoderConfig()
        self.counts_per_rev = int(self.cfg.counts_per_rev)     # 0x6001 may change it
        self.emcy_out: list[Emcy] = []
        self.reset()

    def reset(self) -> None:
        self.status = "OK"
        self.alarm_injected = False
        self.counts = 0
        self.speed_rad_s = 0.0
        self._last_counts: int | None = None
        self._last_t = 0.0

    @property
    def lsb_rad(self) -> float:
        return TWO_PI / self.counts_per_rev

    def quantise(self, angle_rad: float) -> int:
        x = angle_rad / TWO_PI * self.counts_per_rev
        return int(math.floor(x)) if self.cfg.rounding == "floor" else int(round(x))

    def clamped(self, angle_rad: float) -> tuple[int, bool]:
        """(counts clamped to the multi-turn range, whether it was clamped)."""
        c = self.quantise(angle_rad)
        lim = int(self.cfg.range_rev * self.counts_per_rev)
        if c > lim or c < -lim:
            return (lim if c > 0 else -lim), True
        return c, False

    def sample(self, angle_rad: float, t: float) -> tuple[int, str]:
        cpr = self.counts_per_rev
        c, out_of_range = self.clamped(angle_rad)
        speed = 0.0
        if self._last_counts is not None and t > self._last_t:
            speed = abs(c - self._last_counts) * TWO_PI / cpr / (t - self._last_t)
            self.speed_rad_s = (c - self._last_counts) * TWO_PI / cpr / (t - self._last_t)
        self._last_counts, self._last_t = c, t
        if out_of_range or self.alarm_injected:
            status = "ALARM"
        elif speed > self.cfg.max_speed_rad_s:
            status = "WARNING"
        else:
            status = "OK"
        if status == "ALARM" and self.status != "ALARM":
            self.emcy_out.append(Emcy(t, "POSITION_OUT_OF_RANGE" if out_of_range else "SENSOR", "MANUFACTURER"))
        elif status != "ALARM" and self.status == "ALARM":
            self.emcy_out.append(Emcy(t, "ERROR_RESET", "NO_ERROR"))
        self.status = status
        self.counts = c
        return c, status

    def set_alarm(self, active: bool) -> None:
        """Fault injection: force ALARM (as a failed code disc would)."""
        self.alarm_injected = bool(active)


class EncoderNode(CanopenNode):
    """Adapter of one encoder (EncoderJ1..J3, joint index ``joint`` 0..2) to a bus profile."""

    kind = "encoder"
    retained = (0x6003,)               # the preset lives in non-volatile memory

    def __init__(self, name: str, profile, node_id: int, joint: int, config: EncoderConfig | None = None,
                 *, eds=None):
        from hdfra_rt.can.profile import load_profile

        config = config or EncoderConfig()
        prof = load_profile(profile)
        self.joint = int(joint)
        self.enc = JointEncoder(config)
        self.direction = 1                 # 0x6000 bit 0
        self.offset_counts = 0             # from the preset 0x6003
        self._angle = 0.0                  # joint angle now (observed), or read from _truth
        self._truth = None
        self.position_value = 0            # 0x6004 as last sent
        super().__init__(name, prof, node_id, config, eds=eds)
        pos = prof.require("encoder.position", joint=self.joint + 1)
        self.msg = pos.message
        self.id_tpdo = self.codec.frame_id(pos.message)
        if self.mapped:
            return
        status = prof.require("encoder.status", joint=self.joint + 1)
        names = self.codec.signal_names(pos.message)
        self._slots = (names.index(status.signal), names.index(pos.signal))
        self.q_pos = signal_quant(prof.db, pos.message, pos.signal)
        self.bus_counts_per_rev = int(round(TWO_PI / self.q_pos.scale))
        self.status_table = value_table(prof.db, status.message, status.signal)
        for s in ("OK", "WARNING", "ALARM"):
            self.status_table.code(s)

    # ------------------------------------------------------------------ dictionary
    def setup_dictionary(self) -> None:
        od = self.od
        od.live(0x6004, 0, lambda: self.position_of(self.enc.clamped(self.angle_now)[0]))
        od.pdo_source(0x6004, 0, lambda: self.position_value)
        od.live(0x6030, 1, self._speed_raw)
        od.live(0x6503, 0, lambda: 1 if self.enc.status == "ALARM" else 0)
        od.live(0x6505, 0, lambda: 1 if self.enc.status == "WARNING" else 0)
        od.on_write(0x6001, check=self._not_operational,
                    apply=lambda sub, v: setattr(self.enc, "counts_per_rev", int(v)))
        od.on_write(0x6000, apply=lambda sub, v: setattr(self, "direction", -1 if int(v) & 1 else 1))
        od.on_write(0x6003, apply=lambda sub, v: self._preset(int(v)))
        if self.mapped:
            self.tpdo = Tpdo(od, 1, on_change=lambda p: p.restart(self.now))

    def store_configuration(self) -> None:
        super().store_configuration()
        self.od.store(0x6001, 0, int(self.cfg.counts_per_rev))

    def configure_from_dictionary(self) -> None:
        super().configure_from_dictionary()
        self.enc.counts_per_rev = int(self.od.value(0x6001, 0))
        self.direction = -1 if int(self.od.value(0x6000, 0)) & 1 else 1
        if self.mapped:
            self.tpdo.reload()

    def _not_operational(self, sub: int, value) -> None:
        if self.nmt.state == "OPERATIONAL":
            raise SdoAbortedError(ABORT_DEVICE_STATE)    # resolution: only outside OPERATIONAL

    def _preset(self, preset: int) -> None:
        c = self.enc.clamped(self.angle_now)[0]
        self.offset_counts = (preset - self.direction * c) & 0xFFFFFFFF

    def position_of(self, counts: int) -> int:
        """0x6004 for model counts: offset + direction * counts, wrapping at 2^32."""
        return (self.offset_counts + self.direction * counts) & 0xFFFFFFFF

    def _speed_raw(self) -> int:
        r = round(self.enc.speed_rad_s * 60.0 / TWO_PI * 10.0)
        return -32768 if r < -32768 else (32767 if r > 32767 else int(r))

    # ------------------------------------------------------------------ application
    def reset_application(self, t: float) -> None:
        self.enc.reset()

    @property
    def angle_now(self) -> float:
        """The joint angle now (what an SDO read of 0x6004 measures between samples)."""
        t = self._truth
        return self._angle if t is None else float(t.q[self.joint])

    def observe(self, angle_rad: float) -> None:
        self._truth = None
        self._angle = float(angle_rad)

    def watch(self, truth) -> None:
        """Read the angle from a plant state object (``q``) updated in place."""
        self._truth = truth

    def sample(self, angle_rad: float, t: float):
        """Sample on SYNC. hdfra-e2e: (status code, position rad as the frame carries it);
        cia: (position value 0x6004,)."""
        if self._truth is None:
            self._angle = angle_rad
        c, status = self.enc.sample(angle_rad, t)
        self.emit(self.enc.emcy_out)
        if self.mapped:
            return (self.position_of(c),)
        cpr = self.enc.counts_per_rev
        raw = c if cpr == self.bus_counts_per_rev else int(round(c * self.bus_counts_per_rev / cpr))
        return self.status_table.code(status), self.q_pos.phys(min(max(raw, self.q_pos.raw_lo), self.q_pos.raw_hi))

    def publish(self, values) -> None:
        """cia: the process value the TPDO carries (the result of ``sample``)."""
        self.position_value = int(values[0])

    def frame(self, values) -> tuple[int, bytes]:
        """hdfra-e2e: the EncoderJx frame of ``sample``'s values."""
        vals = [0.0, 0.0]
        for slot, v in zip(self._slots, values):
            vals[slot] = v
        return (self.id_tpdo, self.codec.encode(self.id_tpdo, vals))
