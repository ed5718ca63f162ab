"""The loop schedule: a major cycle divided into an integer number of fast substeps."""
from __future__ import annotations

from dataclasses import asdict, dataclass

from ..errors import UserError


@dataclass(frozen=True)
class Schedule:
    """major_period_ns: the major cycle (10 ms, the paper's sampling time);
    substeps: fast substeps per major cycle (10 -> 1 ms); spin_ns: busy-wait tail
    before each deadline (0 = pure clock_nanosleep)."""

    major_period_ns: int = 10_000_000
    substeps: int = 10
    spin_ns: int = 150_000

    def __post_init__(self) -> None:
        if self.major_period_ns <= 0:
            raise UserError(f"major period must be > 0 ns (got {self.major_period_ns})")
        if self.substeps < 1 or self.substeps > 65535:
            raise UserError(f"substeps must be in 1..65535 (got {self.substeps})")
        if self.major_period_ns % self.substeps:
            raise UserError(
                f"the major period {self.major_period_ns} ns is not an integer number of ns "
                f"per substep for {self.substeps} substeps")
        if self.spin_ns < 0 or self.spin_ns >= self.substep_ns:
            raise UserError(
                f"spin tail {self.spin_ns / 1e3:g} us must be in [0, substep period "
                f"{self.substep_ns / 1e3:g} us)")

    @property
    def substep_ns(self) -> int:
        return self.major_period_ns // self.substeps

    @classmethod
    def from_ms(cls, major_period_ms: float = 10.0, substeps: int = 10,
                spin_us: float = 150.0) -> "Schedule":
        return cls(int(round(major_period_ms * 1e6)), int(substeps), int(round(spin_us * 1e3)))

    def as_dict(self) -> dict:
        d = asdict(self)
        d["substep_ns"] = self.substep_ns
        d["substep_rate_hz"] = 1e9 / self.substep_ns
        return d
