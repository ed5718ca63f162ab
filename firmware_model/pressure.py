"""Pressure transducers of one actuator (ports A and B): range, resolution, seeded noise.

Pure model ``PressureTransducer``: ``sample(pa, pb, t)`` -> (pa, pb, status). Each port:
``round((p + sigma*n) / resolution) * resolution`` with n standard normal from the node's
seeded generator (``signals.node_rng(seed, node_id)``: reproducible per seed, independent
per node), clamped to [range_min_pa, range_max_pa]. Status (DBC table SensorStatus):
FAULT if injected, OVER_RANGE if a port's reading had to be clamped, else OK, with its
EMCY (``analog.TwoChannelSensor``). Sampled on SYNC (when the node's process data are due).

``PressureNode`` adapts it to a bus profile (roles ``pressure.a``, ``pressure.b``,
``pressure.status``):

* ``cia`` (CiA 404-style analogue inputs, TPDO1 mapped from 0x1A00): process values
  0x7130 sub 1/2 (INT16) in the unit 0x6131 (bar, CiA 303-2) with 0x6132 decimal digits
  (2: 0.01 bar = 1 kPa): the model's resolution is that unit. The status goes out as EMCY
  and in the AI status 0x6150 sub 1/2 (bit 0 not valid, bit 1 positive overload, bit 2
  negative overload);
* ``hdfra-e2e``: PressureJx carries the status and both pressures at the DBC's 500 Pa.
"""
from __future__ import annotations

from dataclasses import dataclass

from .analog import AnalogInputs, TwoChannelSensor
from .canopen import CanopenNode, NodeConfig
from .signals import GaussianNoise


@dataclass(frozen=True)
class PressureConfig(NodeConfig):
    range_min_pa: float = 0.0          # [0 Pa]
    range_max_pa: float = 32e6         # [32 MPa] (the DBC range)
    resolution_pa: float = 500.0       # [500 Pa] (the DBC LSB)
    noise_sigma_pa: float = 2000.0     # [2 kPa] white, per sample and port

    def __post_init__(self):
        if not self.range_max_pa > self.range_min_pa:
            raise ValueError("range_max_pa must exceed range_min_pa")
        if not self.resolution_pa > 0 or self.noise_sigma_pa < 0:
            raise ValueError("resolution_pa must be > 0 and noise_sigma_pa >= 0")


class PressureTransducer(TwoChannelSensor):
    def __init__(self, config: PressureConfig | None = None, noise: GaussianNoise | None = None):
        self.cfg = config or PressureConfig()
        self.resolution_pa = float(self.cfg.resolution_pa)     # the PV unit in cia
        self.noise = noise
        super().__init__()

    def _one(self, p: float) -> tuple[float, bool]:
        cfg = self.cfg
        if self.noise is not None and cfg.noise_sigma_pa > 0:
            p = p + cfg.noise_sigma_pa * self.noise.next()
        v = round(p / self.resolution_pa) * self.resolution_pa
        if v < cfg.range_min_pa:
            return cfg.range_min_pa, True
        if v > cfg.range_max_pa:
            return cfg.range_max_pa, True
        return v, False

    def sample(self, pa: float, pb: float, t: float) -> tuple[float, float, str]:
        return self._pair(pa, pb, t)


class PressureNode(AnalogInputs, CanopenNode):
    """Adapter of the transducer pair of one actuator (PressureJ1..J3) to a bus profile."""

    kind = "pressure"
    roles = ("pressure.a", "pressure.b", "pressure.status")
    si_of_unit = {0x4E: 1e5}           # CiA 303-2 unit code -> SI value: bar -> Pa

    def __init__(self, name: str, profile, node_id: int, joint: int, config: PressureConfig | None = None,
                 noise: GaussianNoise | None = None, *, eds=None):
        config = config or PressureConfig()
        self.joint = int(joint)
        self.dev = PressureTransducer(config, noise)
        super().__init__(name, profile, node_id, config, eds=eds)
        if not self.mapped:
            self.q_a, self.q_b = self.quants

    def set_resolution(self, lsb: float) -> None:
        self.dev.resolution_pa = lsb

    def range_of(self) -> tuple[float, float]:
        return self.dev.cfg.range_min_pa, self.dev.cfg.range_max_pa

    def sample(self, pa: float, pb: float, t: float):
        """Sample on SYNC. hdfra-e2e: (status code, pressure A, pressure B) as the frame
        carries them; cia: (process value 1, process value 2) in 0x7130 units."""
        a, b, status = self.dev.sample(pa, pb, t)
        self.emit(self.dev.emcy_out)
        return self.values_of(a, b, status)
