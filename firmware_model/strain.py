"""Strain-gauge node of flexible link 3: bending strain at two gauges; reconstruction.

Physics (Euler-Bernoulli, assumed modes): the deflection of link 3 is
``s(l, t) = sum_i phi_i(l) p_i(t)`` (i = 1, 2, the plant's pinned-free shapes), so the
surface strain of a gauge at ``l_g``, a distance ``c`` (half depth) from the neutral axis,
is ``eps_g = c * s''(l_g) = c * sum_i phi_i''(l_g) p_i``. With two gauges:

    eps = G p,    G[g, i] = c * phi_i''(l_g)      (2 x 2, ``gauge_matrix``)
    p   = G^-1 eps                                 (``reconstruction_matrix``)

The reconstruction is exact for a beam that bends only in these two modes (the plant);
its error is the measurement error times G^-1: ``|dp| <= ||G^-1|| |d eps|``, with
``d eps`` the quantisation (1e-7, +-half an LSB) and the gauge noise. docs/hil.md gives
the condition number for the default gauges (0.6 m and 3.0 m) and the measured error.

Pure model ``StrainGauges``: ``sample(p, t)`` -> (eps1, eps2, status); status OVER_RANGE
(clamped) beyond +-range_strain, FAULT if injected. The model takes ``G`` as data, so it
knows no beam theory; ``hil.rig.devices`` builds ``G`` from the plant's own mode shapes.

``StrainNode`` adapts it to a bus profile (roles ``strain.gauge1``, ``strain.gauge2``,
``strain.status``): in ``cia`` as a CiA 404-style analogue input node (0x7130 sub 1/2 in
micro-strain (0x6131) with one decimal digit (0x6132): 0.1 microstrain per bit, the model's
resolution; status as EMCY and AI status 0x6150), in ``hdfra-e2e`` as the StrainL3 frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .analog import AnalogInputs, TwoChannelSensor
from .canopen import CanopenNode, NodeConfig
from .signals import GaussianNoise


@dataclass(frozen=True)
class StrainConfig(NodeConfig):
    gauge_positions_m: tuple[float, float] = (0.6, 3.0)   # along link 3 from joint 3
    noise_sigma: float = 2e-8          # [0.02 microstrain] white, per sample and gauge
    resolution: float = 1e-7           # [0.1 microstrain] (the DBC LSB)
    range_strain: float = 3e-3         # [+-3000 microstrain] (the DBC range)


def gauge_matrix(phi_dd_at_gauges: np.ndarray, half_depth_m: float) -> np.ndarray:
    """G (gauges x modes) from ``phi_dd_at_gauges`` of shape (modes, gauges), i.e.
    ``ModalShapes.phi_dd(positions)``: ``G = c * phi_dd.T``."""
    return float(half_depth_m) * np.asarray(phi_dd_at_gauges, dtype=float).T


def reconstruction_matrix(G: np.ndarray) -> np.ndarray:
    """G^-1: modal coordinates from the two strains."""
    G = np.asarray(G, dtype=float)
    if abs(np.linalg.det(G)) < 1e-12 * max(1.0, np.abs(G).max() ** 2):
        raise ValueError("the gauges cannot separate the two modes (singular gauge matrix)")
    return np.linalg.inv(G)


class StrainGauges(TwoChannelSensor):
    def __init__(self, G: np.ndarray, config: StrainConfig | None = None, noise: GaussianNoise | None = None):
        self.cfg = config or StrainConfig()
        G = np.asarray(G, dtype=float)
        if G.shape != (2, 2):
            raise ValueError("gauge matrix must be 2 x 2")
        self.g = (float(G[0, 0]), float(G[0, 1]), float(G[1, 0]), float(G[1, 1]))
        self.resolution = float(self.cfg.resolution)     # the PV unit in cia
        self.noise = noise
        super().__init__()

    def _one(self, e: float) -> tuple[float, bool]:
        cfg = self.cfg
        if self.noise is not None and cfg.noise_sigma > 0:
            e = e + cfg.noise_sigma * self.noise.next()
        v = round(e / self.resolution) * self.resolution
        if v > cfg.range_strain:
            return cfg.range_strain, True
        if v < -cfg.range_strain:
            return -cfg.range_strain, True
        return v, False

    def true_strain(self, p1: float, p2: float) -> tuple[float, float]:
        g = self.g
        return g[0] * p1 + g[1] * p2, g[2] * p1 + g[3] * p2

    def sample(self, p1: float, p2: float, t: float) -> tuple[float, float, str]:
        e1, e2 = self.true_strain(p1, p2)
        return self._pair(e1, e2, t)


class StrainNode(AnalogInputs, CanopenNode):
    """Adapter of the link-3 strain-gauge node (StrainL3) to a bus profile."""

    kind = "strain"
    roles = ("strain.gauge1", "strain.gauge2", "strain.status")
    si_of_unit = {0x00: 1.0}           # CiA 303-2 unit code -> SI value: dimensionless

    def __init__(self, name: str, profile, node_id: int, G: np.ndarray, config: StrainConfig | None = None,
                 noise: GaussianNoise | None = None, *, eds=None):
        config = config or StrainConfig()
        self.joint = 0
        self.dev = StrainGauges(G, config, noise)
        super().__init__(name, profile, node_id, config, eds=eds)
        if not self.mapped:
            self.q1, self.q2 = self.quants

    def set_resolution(self, lsb: float) -> None:
        self.dev.resolution = lsb

    def range_of(self) -> tuple[float, float]:
        r = self.dev.cfg.range_strain
        return -r, r

    def sample(self, p1: float, p2: float, t: float):
        """Sample on SYNC. hdfra-e2e: (status code, strain 1, strain 2) as the frame carries
        them; cia: (process value 1, process value 2) in 0x7130 units."""
        a, b, status = self.dev.sample(p1, p2, t)
        self.emit(self.dev.emcy_out)
        return self.values_of(a, b, status)
