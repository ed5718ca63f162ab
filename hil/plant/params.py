"""Plant parameters: schema (types, bounds, units), TOML loading, derived constants.

The default file is default_plant.toml beside this module (the paper's Table 3, with
every change recorded in docs/model.md). `load_plant_params(path, overrides)` validates
once and returns a frozen PlantParams; `--set plant.KEY=VALUE` overrides go through the
same checks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hdfra_rt.config.ceilings import PHYSICAL, apply_ceilings
from hdfra_rt.config.schema import Field, Schema, ValidatedConfig, load_toml
from hdfra_rt.errors import ConfigError

from .modes import ModalShapes, beam_frequency_hz, pinned_free_roots

DEFAULT_PLANT_FILE = Path(__file__).with_name("default_plant.toml")

# short aliases used by `--set plant.<alias>=...` (the names)
ALIASES = {
    "bulk_modulus": "hydraulics.bulk_modulus_pa",
    "payload_mass": "arm.payload_mass_kg",
    "supply_pressure": "hydraulics.supply_pressure_pa",
}


def _pos(key, default, unit, doc, hi=None):
    return Field(key, "float", default, unit, doc, lo=0.0, lo_open=True, hi=hi)


def _nonneg(key, default, unit, doc, hi=None):
    return Field(key, "float", default, unit, doc, lo=0.0, hi=hi)


def _cylinder_fields(j: str, base: str, rod: str) -> list[Field]:
    return [
        _pos(f"{j}.base_mount_m", 1.0, "m", f"{base}: joint to cylinder base mount"),
        _pos(f"{j}.rod_mount_m", 0.2, "m", f"{rod}: joint to rod-end mount"),
        Field(f"{j}.mount_angle_at_zero_rad", "float", 1.2217, "rad",
              "included angle of the mounting triangle at gamma = 0", lo=0.05, hi=math.pi - 0.05),
        _pos(f"{j}.cap_area_m2", 0.02, "m^2", "cap-side piston area (Omega_2)", hi=1.0),
        _pos(f"{j}.annulus_area_m2", 0.015, "m^2", "rod-side annulus area (Omega_1)", hi=1.0),
        _pos(f"{j}.max_length_m", 1.2, "m", "Upsilon: fully extended pin-to-pin length"),
        _pos(f"{j}.dead_volume_m3", 3e-4, "m^3", "oil volume of each chamber at its end stop"),
        _nonneg(f"{j}.viscous_friction_ns_m", 5e3, "N s/m", "seal friction"),
    ]


PLANT_SCHEMA = Schema(
    "plant",
    apply_ceilings([
        _pos("arm.link1_length_m", 1.8, "m", "iota_1"),
        _pos("arm.link2_length_m", 2.5, "m", "iota_2"),
        _pos("arm.link3_length_m", 6.0, "m", "iota_3"),
        _pos("arm.link1_top_radius_m", 0.2, "m", "R_1"),
        _pos("arm.link1_bottom_radius_m", 0.4, "m", "R_2"),
        _nonneg("arm.actuator2_mass_kg", 5.0, "kg", "m_2"),
        _nonneg("arm.actuator3_mass_kg", 8.0, "kg", "m_3"),
        _pos("arm.link1_density_kg_m", 20.0, "kg/m", "varpi_1"),
        _pos("arm.link2_density_kg_m", 20.0, "kg/m", "varpi_2"),
        _pos("arm.link3_density_kg_m", 40.0, "kg/m", "varpi_3"),
        _pos("arm.link3_bending_stiffness_nm2", 1e7, "N m^2", "kappa (EI)"),
        _nonneg("arm.payload_mass_kg", 10.0, "kg", "G, tip payload", hi=1e4),
        _pos("arm.turntable_inertia_kgm2", 150.0, "kg m^2", "yaw inertia of turntable and motor rotor"),
        _pos("arm.gravity_m_s2", 9.8, "m/s^2", "g", hi=100.0),
        Field("arm.modal_damping_ratio", "float", 0.01, "1", "structural damping ratio of link 3", lo=0.0, hi=0.5),
        _pos("arm.link3_half_depth_m", 0.1, "m", "neutral axis to strain gauge surface"),
        _pos("hydraulics.supply_pressure_pa", 28e6, "Pa", "P_1", hi=1e8),
        _nonneg("hydraulics.return_pressure_pa", 0.3e6, "Pa", "P_2"),
        _pos("hydraulics.bulk_modulus_pa", 7e8, "Pa", "vartheta", hi=1e10),
        _pos("hydraulics.oil_density_kg_m3", 870.0, "kg/m^3", "oil density"),
        Field("hydraulics.orifice_coefficient", "float", 0.8, "1", "phi", lo=0.0, lo_open=True, hi=1.0),
        _pos("hydraulics.valve_area_gradient_m", 0.04, "m", "g_a"),
        _pos("hydraulics.valve_gain_m_per_a", 0.08, "m/A", "G_e"),
        _pos("hydraulics.spool_max_m", 0.002, "m", "spool travel limit"),
        _nonneg("hydraulics.valve_underlap_m", 1e-5, "m", "null underlap"),
        _pos("hydraulics.valve_time_constant_s", 0.002, "s", "spool lag", hi=1.0),
        _pos("hydraulics.laminar_pressure_pa", 1e5, "Pa", "orifice regularisation pressure"),
        _nonneg("hydraulics.leakage_coefficient_m3_pa_s", 5e-13, "m^3/(Pa s)", "tau"),
        _nonneg("hydraulics.pressure_floor_pa", 1e4, "Pa", "cavitation floor"),
        _pos("hydraulics.relief_pressure_pa", 31e6, "Pa", "relief setting"),
        _pos("motor.displacement_m3_rad", 2e-3, "m^3/rad", "V_h"),
        _pos("motor.chamber_volume_m3", 1e-3, "m^3", "oil volume per port"),
        _nonneg("motor.viscous_friction_nms_rad", 200.0, "N m s/rad", "motor + bearing friction"),
        *_cylinder_fields("cylinder2", "theta_11", "theta_21"),
        *_cylinder_fields("cylinder3", "theta_22", "theta_31"),
        Field("integrator.step_s", "float", 2e-4, "s", "fixed RK4 step", lo=1e-6, hi=1e-3),
    ], by_name=PHYSICAL),
    rules=[
        ("hydraulics.supply_pressure_pa",
         lambda v: None if v["hydraulics.supply_pressure_pa"] > v["hydraulics.return_pressure_pa"]
         else "supply pressure must exceed the return pressure"),
        ("hydraulics.relief_pressure_pa",
         lambda v: None if v["hydraulics.relief_pressure_pa"] >= v["hydraulics.supply_pressure_pa"]
         else "relief pressure must be at least the supply pressure"),
        ("arm.link1_bottom_radius_m",
         lambda v: None if v["arm.link1_bottom_radius_m"] >= v["arm.link1_top_radius_m"]
         else "bottom radius R_2 must be at least the top radius R_1"),
        *[
            (f"{j}.max_length_m",
             (lambda j: lambda v: None
              if abs(v[f"{j}.max_length_m"] - v[f"{j}.base_mount_m"] - v[f"{j}.rod_mount_m"]) < 1e-9
              else "must equal base_mount_m + rod_mount_m (the mounting triangle's longest extension)")(j))
            for j in ("cylinder2", "cylinder3")
        ],
    ],
)


@dataclass(frozen=True)
class PlantParams(ValidatedConfig):
    """Validated plant parameters plus the derived constants the compiled plant needs."""

    kind = "physical"            # the valve-controlled plant (PaperPlantParams.kind: "paper")

    # --- mechanics -------------------------------------------------------------------
    @property
    def shapes(self) -> ModalShapes:
        return ModalShapes.pinned_free(self["arm.link3_length_m"])

    def arm_vector(self) -> np.ndarray:
        """The parameter vector of the generated dynamics (hdfra_rt/core/derive.py order),
        computed by the same function as the controller's nominal one."""
        from hdfra_rt.config.controller import arm_parameter_vector

        return arm_parameter_vector(self.values, "arm.")

    def modal_damping(self) -> np.ndarray:
        """Modal viscous coefficients c_i = 2 zeta sqrt(K_i m_i) (N s/m per modal unit)."""
        a = self.arm_vector()
        m = np.array([a[17], a[19]])
        k = np.array([a[22], a[23]])
        return 2.0 * self["arm.modal_damping_ratio"] * np.sqrt(k * m)

    def pinned_free_hz(self) -> np.ndarray:
        v = self.values
        return np.array([beam_frequency_hz(r, v["arm.link3_bending_stiffness_nm2"], v["arm.link3_density_kg_m"],
                                           v["arm.link3_length_m"]) for r in pinned_free_roots()])

    # --- hydraulics ------------------------------------------------------------------
    def actuator_table(self) -> np.ndarray:
        """Per-actuator constants, one row per joint (layout in plant.pxd ACT_*)."""
        v = self.values
        rows = []
        # motor: kind 0; 'areas' are the displacement, volumes fixed
        rows.append([0.0, 0.0, 0.0, 0.0, v["motor.displacement_m3_rad"], v["motor.displacement_m3_rad"],
                     0.0, v["motor.chamber_volume_m3"], v["motor.viscous_friction_nms_rad"]])
        for j in ("cylinder2", "cylinder3"):
            rows.append([1.0, v[f"{j}.base_mount_m"], v[f"{j}.rod_mount_m"], v[f"{j}.mount_angle_at_zero_rad"],
                         v[f"{j}.cap_area_m2"], v[f"{j}.annulus_area_m2"],
                         2.0 * v[f"{j}.rod_mount_m"], v[f"{j}.dead_volume_m3"], v[f"{j}.viscous_friction_ns_m"]])
        return np.array(rows, dtype=float)

    def hydraulic_vector(self) -> np.ndarray:
        v = self.values
        return np.array([
            v["hydraulics.supply_pressure_pa"], v["hydraulics.return_pressure_pa"], v["hydraulics.bulk_modulus_pa"],
            v["hydraulics.oil_density_kg_m3"], v["hydraulics.orifice_coefficient"], v["hydraulics.valve_area_gradient_m"],
            v["hydraulics.valve_gain_m_per_a"], v["hydraulics.spool_max_m"], v["hydraulics.valve_underlap_m"],
            v["hydraulics.valve_time_constant_s"], v["hydraulics.laminar_pressure_pa"],
            v["hydraulics.leakage_coefficient_m3_pa_s"], v["hydraulics.pressure_floor_pa"],
            v["hydraulics.relief_pressure_pa"],
        ], dtype=float)


def resolve_key(key: str) -> str:
    """Accept `plant.x.y`, `x.y` or a short alias; return the schema's dotted key."""
    if key.startswith("plant."):
        key = key[len("plant."):]
    return ALIASES.get(key, key)


PACKAGED_PLANTS = ("default", "paper")


def load_plant_params(path: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None):
    """Load and validate a plant file (default: the packaged Table 3 file).

    ``path`` may also name a packaged plant: ``default`` or ``paper`` (the paper's own
    model, hil/plant/paper_plant.toml). A file whose ``hydraulics.model`` is ``eq15`` is
    a paper plant too: the result is then a PaperPlantParams (hil.plant.paper_params).
    """
    from .paper_params import PAPER_PLANT_FILE, is_paper_plant_file, load_paper_plant_params

    if path in PACKAGED_PLANTS:
        path = PAPER_PLANT_FILE if path == "paper" else None
    path = Path(path) if path else DEFAULT_PLANT_FILE
    raw = load_toml(str(path))
    if is_paper_plant_file(raw):
        return load_paper_plant_params(path, overrides, raw)
    values = PLANT_SCHEMA.validate(raw, str(path))
    if overrides:
        extra = {resolve_key(k): val for k, val in overrides.items()}
        values = PLANT_SCHEMA.validate({**{k: v for k, v in values.items()}, **extra}, "--set")
    missing = [f.key for f in PLANT_SCHEMA.fields if f.key not in raw]
    if missing and path != DEFAULT_PLANT_FILE:
        # a user file must be complete: a silent default for a physical constant is a trap
        raise ConfigError(str(path), missing[0], "missing key (every plant parameter must be given)")
    return PlantParams(values, str(path))
