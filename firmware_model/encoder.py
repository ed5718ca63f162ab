"""Joint encoder (CiA 406 style): samples on SYNC, quantises, reports status and alarms.

Pure model ``JointEncoder``: ``sample(angle_rad, t)`` -> (counts, status). The position
is quantised to ``counts_per_rev`` (configurable, default 2^20): ``nearest`` (the preset,
CiA 406 object 0x6003, commissioned so a count is centred on the true angle: error within
+-1/2 count) or ``floor`` (a raw absolute code: error in [0, 1) count). Status (DBC table
EncoderStatus): ALARM when the angle is outside the multi-turn range (+-range_rev, the
position is clamped) or an alarm is injected; WARNING when the speed between two samples
exceeds max_speed_rad_s; else OK. Entering ALARM sends one EMCY (POSITION_OUT_OF_RANGE,
or SENSOR for an injected alarm); leaving it sends ERROR_RESET.

``EncoderNode`` adapts it to EncoderJx (position in bus counts: the DBC scale is
2*pi/2^20 rad per count, so an encoder with another resolution is rescaled to that
grid) and EmcyEncoderJx.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .canopen import CanopenNode, Emcy, NodeConfig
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
        self.emcy_out: list[Emcy] = []
        self.reset()

    def reset(self) -> None:
        self.status = "OK"
        self.alarm_injected = False
        self.counts = 0
        self._last_counts: int | None = None
        self._last_t = 0.0

    @property
    def lsb_rad(self) -> float:
        return TWO_PI / self.cfg.counts_per_rev

    def quantise(self, angle_rad: float) -> int:
        x = angle_rad / TWO_PI * self.cfg.counts_per_rev
        return int(math.floor(x)) if self.cfg.rounding == "floor" else int(round(x))

    def sample(self, angle_rad: float, t: float) -> tuple[int, str]:
        cpr = self.cfg.counts_per_rev
        c = self.quantise(angle_rad)
        lim = int(self.cfg.range_rev * cpr)
        out_of_range = c > lim or c < -lim
        if out_of_range:
            c = lim if c > 0 else -lim
        speed = 0.0
        if self._last_counts is not None and t > self._last_t:
            speed = abs(c - self._last_counts) * TWO_PI / cpr / (t - self._last_t)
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
    def __init__(self, name: str, db, node_id: int, joint: int, config: EncoderConfig | None = None):
        config = config or EncoderConfig()
        super().__init__(name, db, node_id, config)
        self.joint = int(joint)
        self.enc = JointEncoder(config)
        self.msg = name
        self.id_tpdo = self.codec.frame_id(name)
        self.q_pos = signal_quant(db, name, "Position")
        self.bus_counts_per_rev = int(round(TWO_PI / self.q_pos.scale))
        self.status_table = value_table(db, name, "Status")
        for s in ("OK", "WARNING", "ALARM"):
            self.status_table.code(s)

    def reset_application(self, t: float) -> None:
        self.enc.reset()

    def sample(self, angle_rad: float, t: float) -> tuple[int, float]:
        """(status code, position rad as the frame carries it)."""
        c, status = self.enc.sample(angle_rad, t)
        cpr = self.enc.cfg.counts_per_rev
        raw = c if cpr == self.bus_counts_per_rev else int(round(c * self.bus_counts_per_rev / cpr))
        self.emit(self.enc.emcy_out)
        return self.status_table.code(status), self.q_pos.phys(min(max(raw, self.q_pos.raw_lo), self.q_pos.raw_hi))

    def frame(self, values) -> tuple[int, bytes]:
        return (self.id_tpdo, self.codec.encode(self.id_tpdo, values))
