"""Parameters of the paper's own plant (`--plant paper`): schema, loading, and the
coefficients of eq. 15 derived from Table 3 through eq. 14.

The mechanics are the rigid-flexible Lagrange dynamics of hdfra_rt/core/derive.py (eq. 7),
with the same `arm.*` keys as the physical plant; the hydraulics are the paper's linear
torque model, per joint, exactly as eq. 15 prints it:

    u_j' + A u_j + B gamma_j' = C I_j,
    A = 4 vartheta (omega + tau) / upsilon,   B = 4 vartheta V_h^2 / upsilon,
    C = 4 vartheta V_h sigma_1 G_e / upsilon, sigma_1 = phi g_a sqrt(2 (P_1 - P_3) / rho).

Every reading of a printed number is listed in docs/model.md ("The paper's plant").
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hdfra_rt.config.schema import Field, Schema, ValidatedConfig, load_toml
from hdfra_rt.errors import ConfigError

from .params import ALIASES, PLANT_SCHEMA, PlantParams

PAPER_PLANT_FILE = Path(__file__).with_name("paper_plant.toml")
HYDRAULIC_MODEL = "eq15"


def _pos(key, default, unit, doc, hi=None):
    return Field(key, "float", default, unit, doc, lo=0.0, lo_open=True, hi=hi)


def _nonneg(key, default, unit, doc, hi=None):
    return Field(key, "float", default, unit, doc, lo=0.0, hi=hi)


def _arm_fields() -> list[Field]:
    """The physical plant's arm fields; Table 3 has no turntable, so 0 is allowed."""
    out = []
    for f in PLANT_SCHEMA.fields:
        if not f.key.startswith("arm."):
            continue
        if f.key == "arm.turntable_inertia_kgm2":
            f = _nonneg(f.key, 0.0, f.unit, f.doc)
        out.append(f)
    return out


PAPER_PLANT_SCHEMA = Schema(
    "paper plant",
    [
        *_arm_fields(),
        Field("hydraulics.model", "str", HYDRAULIC_MODEL, "", "hydraulic model: eq15 (the paper's linear torque model)",
              choices=(HYDRAULIC_MODEL,)),
        _pos("hydraulics.bulk_modulus_pa", 7e8, "Pa", "vartheta", hi=1e10),
        _pos("hydraulics.equivalent_volume_m3", 0.002, "m^3", "upsilon"),
        _nonneg("hydraulics.flow_pressure_coefficient_m3_pa_s", 4e-13, "m^3/(Pa s)", "omega"),
        _nonneg("hydraulics.leakage_coefficient_m3_pa_s", 5e-13, "m^3/(Pa s)", "tau"),
        _pos("hydraulics.motor_displacement_m3_rad", 0.2, "m^3/rad", "V_h (printed 0.2 'm^2')"),
        Field("hydraulics.orifice_coefficient", "float", 0.8, "1", "phi", lo=0.0, lo_open=True, hi=1.0),
        _pos("hydraulics.valve_area_gradient_m", 0.04, "m", "g_a"),
        _pos("hydraulics.supply_pressure_pa", 7e6, "Pa", "P_1", hi=1e8),
        _nonneg("hydraulics.load_pressure_pa", 5e6, "Pa", "P_3, nominal load pressure in sigma_1"),
        _pos("hydraulics.oil_density_kg_m3", 870.0, "kg/m^3", "rho (printed as varpi)"),
        _pos("hydraulics.valve_gain_m_per_a", 0.08, "m/A", "G_e = 8 cm/A"),
        Field("integrator.step_s", "float", 2.5e-6, "s", "fixed RK4 step", lo=1e-7, hi=1e-3),
    ],
    rules=[
        ("hydraulics.load_pressure_pa",
         lambda v: None if v["hydraulics.load_pressure_pa"] < v["hydraulics.supply_pressure_pa"]
         else "load pressure P_3 must be below the supply pressure P_1 (sigma_1 takes sqrt(P_1 - P_3))"),
        ("arm.link1_bottom_radius_m",
         lambda v: None if v["arm.link1_bottom_radius_m"] >= v["arm.link1_top_radius_m"]
         else "bottom radius R_2 must be at least the top radius R_1"),
    ],
)


@dataclass(frozen=True)
class PaperPlantParams(ValidatedConfig):
    """Validated parameters of the paper's plant and the eq. 15 coefficients."""

    kind = "paper"

    # the same arm keys, so the same mechanics as the physical plant's
    arm_vector = PlantParams.arm_vector
    modal_damping = PlantParams.modal_damping

    def sigma1(self) -> float:
        """Valve flow gain per metre of spool (m^2/s): the orifice equation at the
        nominal load pressure, phi g_a sqrt(2 (P_1 - P_3) / rho)."""
        v = self.values
        return (v["hydraulics.orifice_coefficient"] * v["hydraulics.valve_area_gradient_m"]
                * math.sqrt(2.0 * (v["hydraulics.supply_pressure_pa"] - v["hydraulics.load_pressure_pa"])
                            / v["hydraulics.oil_density_kg_m3"]))

    def eq15(self) -> dict[str, float]:
        """A (1/s), B (N m/rad), C (N m/(A s)) of eq. 15, from eq. 14's formulas."""
        v = self.values
        four_beta_v = 4.0 * v["hydraulics.bulk_modulus_pa"] / v["hydraulics.equivalent_volume_m3"]
        vh = v["hydraulics.motor_displacement_m3_rad"]
        return {
            "A": four_beta_v * (v["hydraulics.flow_pressure_coefficient_m3_pa_s"]
                                + v["hydraulics.leakage_coefficient_m3_pa_s"]),
            "B": four_beta_v * vh * vh,
            "C": four_beta_v * vh * self.sigma1() * v["hydraulics.valve_gain_m_per_a"],
        }

    def eq15_table(self) -> np.ndarray:
        """(3 joints, [A, B, C, V_h]): eq. 15 is the same for every joint."""
        c = self.eq15()
        row = [c["A"], c["B"], c["C"], self["hydraulics.motor_displacement_m3_rad"]]
        return np.array([row, row, row], dtype=float)

    def mid_pressure_pa(self) -> float:
        """The chamber pressures reported beside the torque are P_1/2 +- P_L/2 (eq. 13's
        load pressure P_L = u / V_h between them)."""
        return 0.5 * self["hydraulics.supply_pressure_pa"]


def is_paper_plant_file(raw: Mapping[str, Any]) -> bool:
    """A flat plant TOML that selects the paper's hydraulic model."""
    return raw.get("hydraulics.model") == HYDRAULIC_MODEL


def load_paper_plant_params(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None,
                            raw: Mapping[str, Any] | None = None) -> PaperPlantParams:
    """Load and validate a paper-plant file (default: the packaged paper_plant.toml)."""
    path = Path(path) if path else PAPER_PLANT_FILE
    raw = raw if raw is not None else load_toml(str(path))
    values = PAPER_PLANT_SCHEMA.validate(raw, str(path))
    if overrides:
        extra = {_resolve(k): val for k, val in overrides.items()}
        values = PAPER_PLANT_SCHEMA.validate({**values, **extra}, "--set")
    missing = [f.key for f in PAPER_PLANT_SCHEMA.fields if f.key not in raw]
    if missing and path != PAPER_PLANT_FILE:
        raise ConfigError(str(path), missing[0], "missing key (every plant parameter must be given)")
    return PaperPlantParams(values, str(path))


def _resolve(key: str) -> str:
    if key.startswith("plant."):
        key = key[len("plant."):]
    return ALIASES.get(key, key)
