"""The bus schedule: which frame, at which rate, in which substep. One place, as data.

Frame ids and lengths come from the DBC (by message name); the entries come from the bus
profile's [[schedule]] (can_dbc/<profile>.toml); this module only says when frames are
sent. Used by ``hdfra-rt bus-load`` and by the loop / firmware models:

* ``trigger="loop"``: sent by the controller from its fixed-step loop, in substeps
  ``k`` with ``(k - phase) % period == 0`` (``k`` counts substeps from the start).
* ``trigger="sync"``: a device TPDO sent on SYNC (CANopen transmission type
  ``period``); the device derives ``k`` from the SYNC counter: ``k = counter - 1``
  (the counter runs 1..240, and every period divides 240, so the phase is unambiguous).
* ``trigger="timer"``: the producer's own timer (heartbeats), ``every`` seconds.

Event frames (NMT, EMCY, E-stop, control words on change) are not part of the cyclic
figure; they use the headroom left below 50 %.

Worst-case length of a classic CAN frame with an 11-bit identifier, including the
worst-case stuff bits (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007):

    bits(DLC) = 47 + 8*DLC + floor((34 + 8*DLC - 1) / 4)

(47 = SOF, id, control, CRC, delimiters, ACK, EOF and 3 bits of interframe space; the
34 + 8*DLC bits from SOF to the CRC are subject to stuffing, one stuff bit at most per
4 bits after the first 5.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ConfigError

SYNC_COUNTER_OVERFLOW = 240
DEFAULT_MAJOR_PERIOD_S = 0.010
DEFAULT_SUBSTEPS = 10
BITRATES = {"load_1mbit": 1_000_000, "load_500kbit": 500_000}
LOAD_BUDGET = 0.50
STUFFED_BITS_FORMULA = "47 + 8*DLC + floor((34 + 8*DLC - 1)/4)"


def stuffed_bits(dlc: int) -> int:
    """Worst-case bits on the wire of a classic CAN 2.0A data frame of ``dlc`` bytes."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"DLC {dlc} outside 0..8")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class Entry:
    message: str                 # DBC message name
    trigger: str                 # "loop" | "sync" | "timer"
    every: float                 # loop/sync: count of `unit`; timer: seconds
    unit: str = "substep"        # "substep" | "major" (loop/sync); "s" (timer)
    phase: int = 0               # substep offset within the period (loop/sync)
    note: str = ""


#: frames sent on events only (not in the cyclic load figure)
EVENT_MESSAGES = ("Nmt", "EStop (hdfra-e2e)", "ValveControlWords (hdfra-e2e, on change)", "Emcy* (10 nodes)",
                  "Sdo* (commissioning, before the loop)")


@dataclass
class Schedule:
    """The cyclic schedule of one bus profile (``BusProfile.schedule()`` builds it).

    ``sync_counter``: the SYNC carries a counter. With one, a device TPDO is phased by its
    SYNC start value (0x1800 sub 6 = phase + 1); without one, CiA 301 devices count SYNCs
    from NMT START and send on every period-th, so the phase of a sync entry is
    ``period - 1`` whatever the profile file says (``configured_phase`` keeps that)."""

    entries: tuple[Entry, ...]
    major_period_s: float = DEFAULT_MAJOR_PERIOD_S
    substeps: int = DEFAULT_SUBSTEPS
    db: object = None
    sync_counter: bool = True
    _by_name: dict = field(default_factory=dict, init=False, repr=False)
    configured_phase: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        if not (self.major_period_s > 0 and math.isfinite(self.major_period_s)):
            raise ConfigError("schedule", "major_period_s", f"must be > 0 (got {self.major_period_s})")
        if not isinstance(self.substeps, int) or not 1 <= self.substeps <= 100:
            raise ConfigError("schedule", "substeps", f"must be an integer 1..100 (got {self.substeps})")
        if self.db is None:
            raise ConfigError("schedule", "db", "a schedule needs its profile's database")
        names = {m.name for m in self.db.messages}
        entries = []
        for e in self.entries:
            if e.trigger == "sync" and not self.sync_counter and e.unit in ("substep", "major") \
                    and int(e.every) == e.every and e.every >= 1:
                self.configured_phase[e.message] = e.phase
                e = Entry(e.message, e.trigger, e.every, e.unit, self.period_substeps(e) - 1, e.note)
            entries.append(e)
        self.entries = tuple(entries)
        for e in self.entries:
            key = f"entries.{e.message}"
            if e.message not in names:
                raise ConfigError("schedule", key, "no such message in the DBC")
            if e.message in self._by_name:
                raise ConfigError("schedule", key, "listed twice")
            if e.trigger in ("loop", "sync"):
                if e.unit not in ("substep", "major") or int(e.every) != e.every or e.every < 1:
                    raise ConfigError("schedule", key, "loop/sync entries need an integer count of substeps or majors")
                p = self.period_substeps(e)
                if not 0 <= e.phase < p:
                    raise ConfigError("schedule", key, f"phase {e.phase} outside 0..{p - 1}")
                if e.trigger == "sync" and SYNC_COUNTER_OVERFLOW % p:
                    raise ConfigError("schedule", key, f"period of {p} SYNCs does not divide the SYNC counter overflow {SYNC_COUNTER_OVERFLOW}")
            elif e.trigger == "timer":
                if e.unit != "s" or not e.every > 0:
                    raise ConfigError("schedule", key, "timer entries need a period in seconds")
            else:
                raise ConfigError("schedule", key, f"unknown trigger {e.trigger!r}")
            self._by_name[e.message] = e

    # ------------------------------------------------------------------ facts
    @property
    def substep_s(self) -> float:
        return self.major_period_s / self.substeps

    def entry(self, message: str) -> Entry:
        return self._by_name[message]

    def message(self, name: str):
        return self.db.get_message_by_name(name)

    def period_substeps(self, e: Entry) -> int:
        return int(e.every) * (self.substeps if e.unit == "major" else 1)

    def transmission(self, message: str) -> tuple[int, int | None]:
        """CANopen transmission of a device TPDO: (transmission type = period in SYNCs,
        SYNC start value or None without a SYNC counter)."""
        e = self._by_name[message]
        if e.trigger != "sync":
            raise ValueError(f"{message} is not a SYNC-triggered TPDO")
        return self.period_substeps(e), (e.phase + 1 if self.sync_counter else None)

    def rate_hz(self, e: Entry) -> float:
        if e.trigger == "timer":
            return 1.0 / e.every
        return 1.0 / (self.period_substeps(e) * self.substep_s)

    def is_due(self, message: str, k: int) -> bool:
        """True when a loop/sync message is due in substep ``k`` (0-based substep count;
        on a device ``k = sync_counter - 1``)."""
        e = self._by_name[message]
        if e.trigger == "timer":
            return False
        return (k - e.phase) % self.period_substeps(e) == 0

    def due(self, k: int, trigger: str | None = None, sender: str | None = None) -> list[str]:
        out = []
        for e in self.entries:
            if e.trigger == "timer" or (trigger and e.trigger != trigger):
                continue
            if sender and sender not in self.message(e.message).senders:
                continue
            if self.is_due(e.message, k):
                out.append(e.message)
        return out

    def sync_phase_period(self) -> int:
        """The lcm of the SYNC-triggered TPDO periods (substeps): devices that count SYNCs
        (CiA 301) are back in the schedule's phase after a multiple of it."""
        periods = [self.period_substeps(e) for e in self.entries if e.trigger == "sync"]
        return math.lcm(*periods) if periods else 1

    def hyperperiod_substeps(self) -> int:
        periods = [self.period_substeps(e) for e in self.entries if e.trigger != "timer"]
        return math.lcm(*periods) if periods else 1

    # ------------------------------------------------------------------ load
    def rows(self) -> list[dict]:
        rows = []
        for e in self.entries:
            m = self.message(e.message)
            bits = stuffed_bits(m.length)
            rate = self.rate_hz(e)
            if e.trigger == "timer":
                every = f"every {e.every * 1000:g} ms"
            else:
                every = f"every {int(e.every)} {e.unit}{'s' if e.every != 1 else ''}"
            rows.append({
                "message": e.message, "id": m.frame_id, "sender": ",".join(m.senders),
                "dlc": m.length, "bits": bits, "trigger": e.trigger, "every": every,
                "phase": e.phase if e.trigger != "timer" else None,
                "frames_per_s": rate, "bits_per_s": rate * bits, "note": e.note,
            })
        return rows

    def frames_per_s(self) -> float:
        return sum(r["frames_per_s"] for r in self.rows())

    def bits_per_s(self) -> float:
        return sum(r["bits_per_s"] for r in self.rows())

    def load(self, bitrate: float) -> float:
        return self.bits_per_s() / bitrate

    def substep_bits(self) -> list[int]:
        """Worst-case bits of the loop/sync frames in each substep of one hyperperiod."""
        n = self.hyperperiod_substeps()
        bits = {e.message: stuffed_bits(self.message(e.message).length) for e in self.entries}
        return [sum(bits[name] for name in self.due(k)) for k in range(n)]

    def timer_burst_bits(self) -> int:
        return sum(stuffed_bits(self.message(e.message).length) for e in self.entries if e.trigger == "timer")

    def report(self, extra_bitrate: int | None = None) -> dict:
        per = self.substep_bits()
        peak = max(per)
        out = {
            "major_period_s": self.major_period_s,
            "substeps": self.substeps,
            "substep_s": self.substep_s,
            "stuffed_bits_formula": STUFFED_BITS_FORMULA,
            "frames": self.rows(),
            "frames_per_s": self.frames_per_s(),
            "bits_per_s": self.bits_per_s(),
        }
        for key, rate in BITRATES.items():
            out[key] = self.load(rate)
        if extra_bitrate:
            out["bitrate"] = extra_bitrate
            out["load_at_bitrate"] = self.load(extra_bitrate)
        out["budget"] = LOAD_BUDGET
        out["within_budget_1mbit"] = out["load_1mbit"] <= LOAD_BUDGET
        out["peak_substep"] = {
            "index": per.index(peak), "bits": peak,
            "fraction_of_substep_1mbit": peak / (self.substep_s * 1_000_000),
            "fraction_of_substep_500kbit": peak / (self.substep_s * 500_000),
            "timer_frames_burst_bits": self.timer_burst_bits(),
        }
        out["event_frames"] = list(EVENT_MESSAGES)
        return out


def default_schedule(major_period_s: float = DEFAULT_MAJOR_PERIOD_S,
                     substeps: int = DEFAULT_SUBSTEPS, profile=None) -> Schedule:
    """The schedule of ``profile`` (a ``BusProfile`` or a name; None: the default profile)."""
    from .profile import load_profile

    return load_profile(profile).schedule(major_period_s, substeps)
