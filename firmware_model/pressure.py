"""Pressure transducers of one actuator (ports A and B): range, resolution, seeded noise.

Pure model ``PressureTransducer``: ``sample(pa, pb, t)`` -> (pa, pb, status). Each port:
``round((p + sigma*n) / resolution) * resolution`` with n standard normal from the node's
seeded generator (``signals.node_rng(seed, node_id)``: reproducible per seed, independent
per node), clamped to [range_min_pa, range_max_pa]. Status (DBC table SensorStatus):
FAULT if injected, OVER_RANGE if a port's reading had to be clamped, else OK. Entering a
non-OK status sends one EMCY (SENSOR_OUT_OF_RANGE, SENSOR for FAULT); back to OK sends
ERROR_RESET. Sampled on SYNC (the schedule's PressureJx substeps).
"""
from __future__ import annotations

from dataclasses import dataclass

from .canopen import CanopenNode, Emcy, NodeConfig
from .signals import GaussianNoise, signal_quant, value_table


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


class PressureTransducer:
    def __init__(self, config: PressureConfig | None = None, noise: GaussianNoise | None = None):
        self.cfg = config or PressureConfig()
        self.noise = noise
        self.emcy_out: list[Emcy] = []
        self.reset()

    def reset(self) -> None:
        self.status = "OK"
        self.fault_injected = False

    def _one(self, p: float) -> tuple[float, bool]:
        cfg = self.cfg
        if self.noise is not None and cfg.noise_sigma_pa > 0:
            p = p + cfg.noise_sigma_pa * self.noise.next()
        v = round(p / cfg.resolution_pa) * cfg.resolution_pa
        if v < cfg.range_min_pa:
            return cfg.range_min_pa, True
        if v > cfg.range_max_pa:
            return cfg.range_max_pa, True
        return v, False

    def sample(self, pa: float, pb: float, t: float) -> tuple[float, float, str]:
        a, over_a = self._one(pa)
        b, over_b = self._one(pb)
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


class PressureNode(CanopenNode):
    def __init__(self, name: str, db, node_id: int, joint: int, config: PressureConfig | None = None,
                 noise: GaussianNoise | None = None):
        config = config or PressureConfig()
        super().__init__(name, db, node_id, config)
        self.joint = int(joint)
        self.dev = PressureTransducer(config, noise)
        self.msg = name
        self.id_tpdo = self.codec.frame_id(name)
        self.q_a = signal_quant(db, name, "PressureA")
        self.q_b = signal_quant(db, name, "PressureB")
        self.status_table = value_table(db, name, "Status")

    def reset_application(self, t: float) -> None:
        self.dev.reset()

    def sample(self, pa: float, pb: float, t: float) -> tuple[int, float, float]:
        a, b, status = self.dev.sample(pa, pb, t)
        self.emit(self.dev.emcy_out)
        return self.status_table.code(status), self.q_a(a), self.q_b(b)

    def frame(self, values) -> tuple[int, bytes]:
        return (self.id_tpdo, self.codec.encode(self.id_tpdo, values))
