"""What the two-channel analogue input nodes share (pressure pair, strain gauges): the
model's status and EMCY (``TwoChannelSensor``) and the adapter's part (``AnalogInputs``).

``TwoChannelSensor`` is the base of ``PressureTransducer`` and ``StrainGauges``: the
subclass quantises and clamps one reading (``_one(v) -> (value, clamped)``) and ``_pair``
samples both: status FAULT if injected, OVER_RANGE if a reading was clamped, else OK;
entering a non-OK status sends one EMCY (SENSOR for FAULT, SENSOR_OUT_OF_RANGE with the
channel, 1 or 2), back to OK sends ERROR_RESET.

``AnalogInputs`` is mixed into ``PressureNode`` and ``StrainNode`` (before
``CanopenNode``). The subclass names its roles (value 1, value 2, status) and the CiA
303-2 unit codes it can report (``si_of_unit``: unit code -> SI value of the unit), keeps
its model in ``dev`` and implements ``set_resolution(lsb)`` and ``range_of()`` on it.

* profiles with mapped PDOs (``cia``, CiA 404 style): process values 0x7130 sub 1/2
  (INT16) in the unit 0x6131 (byte 3: decimal prefix, signed; byte 2: unit code) with
  0x6132 decimal digits: one bit = 10^prefix x unit x 10^-digits, which is the model's
  resolution. A unit the device cannot report is refused ("value range exceeded").
  AI status 0x6150 sub 1/2: bit 0 not valid (FAULT), bit 1 positive overload, bit 2
  negative overload. TPDO1 from 0x1A00.
* fixed frames (``hdfra-e2e``): the status and both values, quantised as the DBC signals.
"""
from __future__ import annotations

from canopen.sdo import SdoAbortedError

from .canopen import Emcy
from .od import ABORT_RANGE
from .pdo import Tpdo
from .signals import signal_quant, value_table

AI_NOT_VALID, AI_POSITIVE_OVERLOAD, AI_NEGATIVE_OVERLOAD = 1, 2, 4


class TwoChannelSensor:
    def __init__(self):
        self.emcy_out: list[Emcy] = []
        self.reset()

    def reset(self) -> None:
        self.status = "OK"
        self.fault_injected = False

    def _one(self, v: float) -> tuple[float, bool]:
        raise NotImplementedError

    def _pair(self, v1: float, v2: float, t: float) -> tuple[float, float, str]:
        a, over_a = self._one(v1)
        b, over_b = self._one(v2)
        status = "FAULT" if self.fault_injected else ("OVER_RANGE" if over_a or over_b else "OK")
        if status != self.status:
            if status == "OK":
                self.emcy_out.append(Emcy(t, "ERROR_RESET", "NO_ERROR"))
            else:
                self.emcy_out.append(Emcy(t, "SENSOR" if status == "FAULT" else "SENSOR_OUT_OF_RANGE",
                                          "MANUFACTURER", 1 if over_a else 2))
        self.status = status
        return a, b, status

    def set_fault(self, active: bool) -> None:
        self.fault_injected = bool(active)


class AnalogInputs:
    roles: tuple[str, str, str] = ("", "", "")
    si_of_unit: dict[int, float] = {}

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)          # CanopenNode
        self._fixed_frames()

    def reset_application(self, t: float) -> None:
        self.dev.reset()

    # ------------------------------------------------------------------ dictionary
    def setup_dictionary(self) -> None:
        od = self.od
        self.pv = [0, 0]
        self.ai_status = [0, 0]
        for ch in (1, 2):
            od.live(0x7130, ch, lambda i=ch - 1: self.pv[i])
            od.live(0x6150, ch, lambda i=ch - 1: self.ai_status[i])
        od.on_write(0x6131, check=self._check_unit, apply=lambda sub, v: self._resolution_changed((0x6131, sub, v)))
        od.on_write(0x6132, apply=lambda sub, v: self._resolution_changed((0x6132, sub, v)))
        if self.mapped:
            self.tpdo = Tpdo(od, 1, on_change=lambda p: p.restart(self.now))

    def configure_from_dictionary(self) -> None:
        super().configure_from_dictionary()
        self._lsb = self.lsb()
        if self.mapped:
            self.set_resolution(self._lsb)
            self.tpdo.reload()

    def _check_unit(self, sub: int, value) -> None:
        prefix, unit = _prefix(value), (int(value) >> 16) & 0xFF
        if int(value) & 0xFFFF or unit not in self.si_of_unit or not -9 <= prefix <= 9:
            raise SdoAbortedError(ABORT_RANGE)

    def lsb(self, pending=None) -> float:
        """One bit of 0x7130 sub 1 in SI units (channel 2 shares the model's resolution)."""
        def get(index):
            if pending is not None and pending[0] == index and pending[1] == 1:
                return int(pending[2])
            return int(self.od.value(index, 1))

        unit = get(0x6131)
        return 10.0 ** _prefix(unit) * self.si_of_unit[(unit >> 16) & 0xFF] * 10.0 ** -get(0x6132)

    def _resolution_changed(self, pending) -> None:
        self._lsb = self.lsb(pending)
        if self.mapped:
            self.set_resolution(self._lsb)

    # ------------------------------------------------------------------ frames
    def _fixed_frames(self) -> None:
        """The node's message; hdfra-e2e: its slots and quantisation."""
        prof = self.profile
        refs = [prof.role(r) if r.startswith("strain") else prof.role(r, joint=self.joint + 1)
                for r in self.roles]
        if None in refs[:2]:
            raise ValueError(f"profile {prof.name}: {self.name} needs roles {self.roles[0]} and {self.roles[1]}")
        self.msg = refs[0].message
        self.id_tpdo = self.codec.frame_id(self.msg)
        if self.mapped:
            return
        if refs[2] is None:
            raise ValueError(f"profile {prof.name}: fixed {self.msg} frames need role {self.roles[2]}")
        names = self.codec.signal_names(self.msg)
        self._slots = (names.index(refs[2].signal), names.index(refs[0].signal), names.index(refs[1].signal))
        self.quants = tuple(signal_quant(prof.db, r.message, r.signal) for r in refs[:2])
        self.status_table = value_table(prof.db, refs[2].message, refs[2].signal)

    def values_of(self, a: float, b: float, status: str):
        """What the node's frame carries for a sample (see ``sample``)."""
        if not self.mapped:
            q1, q2 = self.quants
            return self.status_table.code(status), q1(a), q2(b)
        lsb = self._lsb
        lo, hi = self.range_of()
        out = []
        for i, v in enumerate((a, b)):
            r = round(v / lsb)
            out.append(-32768 if r < -32768 else (32767 if r > 32767 else int(r)))
            s = 0
            if status == "FAULT":
                s = AI_NOT_VALID
            elif status == "OVER_RANGE":
                s = AI_POSITIVE_OVERLOAD if v >= hi else (AI_NEGATIVE_OVERLOAD if v <= lo else 0)
            self.ai_status[i] = s
        return tuple(out)

    def publish(self, values) -> None:
        """cia: the process values the TPDO carries (the result of ``sample``)."""
        self.pv[0], self.pv[1] = int(values[0]), int(values[1])

    def frame(self, values) -> tuple[int, bytes]:
        """hdfra-e2e: the node's frame of ``sample``'s values."""
        vals = [0.0, 0.0, 0.0]
        for slot, v in zip(self._slots, values):
            vals[slot] = v
        return (self.id_tpdo, self.codec.encode(self.id_tpdo, vals))


def _prefix(unit: int) -> int:
    p = (int(unit) >> 24) & 0xFF
    return p - 256 if p >= 128 else p
