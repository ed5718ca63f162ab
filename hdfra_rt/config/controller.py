"""Controller configuration: schema with bounds and units, loaded once and frozen.

`load_controller_config(path, overrides)` returns a ControllerConfig (a read-only flat
mapping of dotted keys). The compiled core builds its C structs from it; nothing reads
the TOML again in the loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from .bus import BUS_RULES, bus_fields
from .ceilings import GAINS, PHYSICAL, apply_ceilings
from .schema import Field, Schema, ValidatedConfig, load_toml

DEFAULT_CONTROLLER_FILE = Path(__file__).with_name("controller.toml")
PAPER_TABLE4_FILE = Path(__file__).with_name("paper_table4.toml")
PACKAGED_CONTROLLERS = {"default": DEFAULT_CONTROLLER_FILE, "paper": PAPER_TABLE4_FILE}

INF = math.inf


def F(key, default, unit="", doc="", lo=None, hi=None, lo_open=False, hi_open=False, kind="float"):
    return Field(key, kind, default, unit, doc, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)


def P(key, default, unit="", doc="", hi=None):
    """A strictly positive float."""
    return F(key, default, unit, doc, lo=0.0, lo_open=True, hi=hi)


def N(key, default, unit="", doc="", hi=None):
    """A non-negative float."""
    return F(key, default, unit, doc, lo=0.0, hi=hi)


def V(key, default, n, unit="", doc="", lo=None, hi=None):
    """A list of n floats (per joint, per mode), each element within [lo, hi] if given."""
    return Field(key, "floats", tuple(default), unit, doc, lo=lo, hi=hi, length=n)


def S(key, default, choices, doc=""):
    """One of a few named forms (the first choice is the shipped one)."""
    return Field(key, "str", default, "", doc, choices=tuple(choices))


def B(key, default, doc=""):
    return Field(key, "bool", default, "", doc)


# the paper's forms of the blocks (docs/control.md, "The paper's scheme as printed"):
# each is a switch whose first choice is the shipped form
TD_FORMS = ("feedforward", "paper")
BESO_FORMS = ("position3", "paper")
VELOCITY_INPUTS = ("encoder_difference", "measured")
SFS_FORMS = ("damping", "paper")
TORQUE_UNITS = ("per_unit", "newton_metre")
PID_REFERENCES = ("td", "trajectory")
HYDRAULIC_MODELS = ("valve", "eq15")


FIELDS = [
    P("schedule.major_period_s", 0.01, "s", "major cycle (SRS rate)", hi=1.0),
    Field("schedule.substeps", "int", 10, "1", "fast substeps per major cycle", lo=1, hi=100),
    P("limits.valve_current_max_a", 0.025, "A", "setpoint saturation", hi=100.0),
    F("limits.torque_capacity_fraction", 0.8, "1", "torque reference clip", lo=0.05, hi=1.0),
    V("td.r_rad_s2", (10.0, 2.0, 2.0), 3, "rad/s^2", "TD acceleration margin per joint"),
    P("td.h0_s", 0.1, "s", "TD filter factor"),
    S("td.form", "feedforward", TD_FORMS,
      "feedforward: fhan on the reference's own error with v', v'' fed forward; paper: eq. 35 on v alone"),
    P("srs.alpha", 1.0, "1", "surface gain on sig(e)^(a/b)"),
    P("srs.beta_s", 0.0667, "s^(p/q)", "surface gain on sig(e')^(p/q)"),
    Field("srs.a", "int", 51, "1", "odd exponent numerator", lo=1),
    Field("srs.b", "int", 35, "1", "odd exponent denominator", lo=1),
    Field("srs.p", "int", 37, "1", "odd exponent numerator", lo=1),
    Field("srs.q", "int", 35, "1", "odd exponent denominator", lo=1),
    N("srs.k1", 1.3, "rad^(1-alpha0)/s^2", "power-rate gain"),
    N("srs.k2", 0.02, "rad/s^2", "switching gain"),
    N("srs.k3", 0.05, "", "error-scheduled linear gain"),
    F("srs.alpha0", 0.5, "1", "power of |s|", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    P("srs.beta0", 0.5, "1", "power of |e'|"),
    P("srs.c", 2.0, "s/rad", "tanh scale"),
    N("srs.boundary_layer", 1e-4, "rad", "switching boundary layer"),
    N("srs.k_linear_1_s2", 350.0, "1/s^2", "linear reaching gain"),
    P("srs.nu_max_rad_s2", 200.0, "rad/s^2", "virtual acceleration limit"),
    B("srs.rigid_feedforward", True,
      "torque reference G1 nu + Phi1 (true) or G1 nu with Phi1 left to the observer, as eq. 34 puts it in f(x)"),
    P("beso.omega0_rad_s", 60.0, "rad/s", "base observer bandwidth"),
    N("beso.eta", 0.7, "1/s", "bandwidth adaptation rate"),
    P("beso.xi_ref_rad", 1.2e-5, "rad", "adaptation error scale (two encoder counts: docs/control.md)"),
    P("beso.tau_gamma_s", 0.05, "s", "adaptive gain relaxation"),
    V("beso.gamma_max", (0.6, 0.0, 0.0), 3, "1", "adaptive gain bound per joint", lo=0.0, hi=10.0),
    V("beso.measured_torque_weight", (0.0, 1.0, 1.0), 3, "1",
      "per joint: 1 = the measured actuator torque drives the observer's prediction, 0 = the reference",
      lo=0.0, hi=1.0),
    P("beso.deficit_omega_rad_s", 60.0, "rad/s", "bandwidth at which the SRS law compensates the torque-loop deficit"),
    S("beso.form", "position3", BESO_FORMS,
      "position3: third-order ESO on the encoder position, torque units; paper: eq. 40 on the velocity"),
    B("beso.sample_time_compensation", True, "an encoder sample whose SYNC went out late (the loop's "
      "wake-up) is moved back to its substep's grid time along the observer's velocity (docs/control.md)"),
    P("beso.theta", 0.5, "1", "eq. 40 correction weight (paper form only)", hi=100.0),
    S("beso.velocity_input", "encoder_difference", VELOCITY_INPUTS,
      "paper form: the velocity it observes (the arm's encoders give positions only)"),
    Field("sfs.enabled", "bool", True, "", "flexible subsystem control on"),
    V("sfs.mode_gain", (1.0, 0.0), 2, "1", "per-mode activation"),
    N("sfs.damping_ratio_target", 0.1, "1", "linear modal damping target", hi=1.0),
    P("sfs.observer_omega_rad_s", 600.0, "rad/s", "modal observer bandwidth"),
    S("sfs.form", "damping", SFS_FORMS, "damping: modal damping law; paper: the AFTSM-ADRC law of eqs. 56-57"),
    N("sfs.torque_limit_nm", 2000.0, "N m", "SFS torque authority"),
    P("fhs.lambda", 20.0, "1/s", "SMO switching gain"),
    N("fhs.lambda3", 2e4, "1/s^2", "SMO disturbance adaptation"),
    P("fhs.epsilon1", 0.01, "1", "SMO boundary layer"),
    V("fhs.lambda1", (150.0, 70.0, 70.0), 3, "1/s", "surface integral gain per actuator"),
    V("fhs.lambda2", (15.0, 7.0, 7.0), 3, "1/s", "reaching gain per actuator"),
    P("fhs.epsilon2", 0.1, "1", "surface boundary layer"),
    Field("fhs.use_observer_state", "bool", False, "", "ISMC on the SMO's torque estimate (else the measurement)"),
    B("fhs.predict_sample_age", False, "the torque the ISMC closes on is predicted over its pressure sample's age "
      "(x' = -A x + C u + known + d1; the pressures come every other substep): off, see docs/control.md"),
    F("fhs.velocity_feedforward_weight", 1.0, "1", "B gamma' term: 1 = TD velocity, 0 = estimate", lo=0.0, hi=1.0),
    S("fhs.torque_unit", "per_unit", TORQUE_UNITS, "unit of the FHS state: per unit of the stall torque, or N m"),
    B("fhs.disturbance_feedforward", True, "the SMO's d1 estimate is fed forward in the ISMC law (eq. 64)"),
    B("fhs.integral", True, "the ISMC surface has its integral term (eq. 62)"),
    P("adrc.omega0_rad_s", 60.0, "rad/s", "LESO bandwidth"),
    N("adrc.k1", 225.0, "1/s^2", "NLSEF position gain"),
    N("adrc.k2", 30.0, "1/s", "NLSEF velocity gain"),
    F("adrc.a1", 0.75, "1", "fal power on e1", lo=0.0, hi=2.0, lo_open=True),
    F("adrc.a2", 1.25, "1", "fal power on e2", lo=0.0, hi=2.0, lo_open=True),
    P("adrc.delta", 0.01, "rad", "fal linear zone"),
    N("pid.kp_ma_rad", 107.0, "mA/rad", "proportional gain"),
    N("pid.ki_ma_rad_s", 50.0, "mA/(rad s)", "integral gain"),
    N("pid.kd_ma_s_rad", 10.0, "mA s/rad", "derivative gain"),
    N("pid.tau_d_s", 0.02, "s", "derivative filter"),
    N("pid.kaw_1_s", 10.0, "1/s", "back-calculation gain"),
    S("pid.reference", "td", PID_REFERENCES, "the PID's reference: the TD output, or the trajectory itself"),
    P("nominal.link1_length_m", 1.8, "m"),
    P("nominal.link2_length_m", 2.5, "m"),
    P("nominal.link3_length_m", 6.0, "m"),
    P("nominal.link1_top_radius_m", 0.2, "m"),
    P("nominal.link1_bottom_radius_m", 0.4, "m"),
    N("nominal.actuator2_mass_kg", 5.0, "kg"),
    N("nominal.actuator3_mass_kg", 8.0, "kg"),
    P("nominal.link1_density_kg_m", 20.0, "kg/m"),
    P("nominal.link2_density_kg_m", 20.0, "kg/m"),
    P("nominal.link3_density_kg_m", 40.0, "kg/m"),
    P("nominal.link3_bending_stiffness_nm2", 1e7, "N m^2"),
    P("nominal.link3_half_depth_m", 0.1, "m"),
    V("nominal.gauge_positions_m", (0.6, 3.0), 2, "m", "strain gauge positions along link 3"),
    N("nominal.payload_mass_kg", 10.0, "kg"),
    N("nominal.turntable_inertia_kgm2", 150.0, "kg m^2"),
    P("nominal.gravity_m_s2", 9.8, "m/s^2"),
    P("nominal.supply_pressure_pa", 28e6, "Pa"),
    N("nominal.return_pressure_pa", 0.3e6, "Pa"),
    P("nominal.bulk_modulus_pa", 7e8, "Pa"),
    P("nominal.oil_density_kg_m3", 870.0, "kg/m^3"),
    F("nominal.orifice_coefficient", 0.8, "1", lo=0.0, lo_open=True, hi=1.0),
    P("nominal.valve_area_gradient_m", 0.04, "m"),
    P("nominal.valve_gain_m_per_a", 0.08, "m/A"),
    N("nominal.flow_pressure_coefficient_m3_pa_s", 4e-13, "m^3/(Pa s)"),
    N("nominal.leakage_coefficient_m3_pa_s", 5e-13, "m^3/(Pa s)"),
    P("nominal.motor_displacement_m3_rad", 2e-3, "m^3/rad"),
    P("nominal.motor_chamber_volume_m3", 1e-3, "m^3"),
    V("nominal.cylinder_base_mount_m", (1.0, 1.0), 2, "m"),
    V("nominal.cylinder_rod_mount_m", (0.2, 0.2), 2, "m"),
    V("nominal.cylinder_mount_angle_at_zero_rad", (1.2217, 1.2217), 2, "rad"),
    V("nominal.cylinder_cap_area_m2", (0.02, 0.02), 2, "m^2"),
    V("nominal.cylinder_annulus_area_m2", (0.015, 0.015), 2, "m^2"),
    V("nominal.cylinder_dead_volume_m3", (3e-4, 3e-4), 2, "m^3"),
    S("nominal.hydraulic_model", "valve", HYDRAULIC_MODELS,
      "valve: motor + two cylinders linearised at the measured pressures; eq15: the paper's eq. 15 on every joint"),
    P("nominal.equivalent_volume_m3", 0.002, "m^3", "upsilon of eq. 14 (eq15 model)"),
    N("nominal.load_pressure_pa", 5e6, "Pa", "P_3 in sigma_1 (eq15 model)"),
]

# ---- upper bounds: physical and tuning ceilings (ceilings.py), and the sampling rates
# the observers run at (a discrete observer's bandwidth above the Nyquist rate pi/T of
# its own sample period cannot be realised)
FIELDS = apply_ceilings(FIELDS, GAINS, PHYSICAL)


def _below_nyquist(key: str, bandwidth, period_key: str, substep: bool = False):
    def rule(v):
        period = v["schedule.major_period_s"] / (v["schedule.substeps"] if substep else 1)
        w = bandwidth(v)
        if w >= math.pi / period:
            return (f"bandwidth {w:g} rad/s is not below the Nyquist rate pi/T = {math.pi / period:.4g} rad/s "
                    f"of its {period * 1e3:g} ms sample period ({period_key})")
        return None
    return (key, rule)


SAMPLING_RULES = [
    _below_nyquist("beso.omega0_rad_s", lambda v: v["beso.omega0_rad_s"] * (1.0 + max(v["beso.gamma_max"])),
                   "schedule.major_period_s; with 1 + beso.gamma_max"),
    _below_nyquist("adrc.omega0_rad_s", lambda v: v["adrc.omega0_rad_s"], "schedule.major_period_s"),
    _below_nyquist("sfs.observer_omega_rad_s", lambda v: v["sfs.observer_omega_rad_s"],
                   "schedule.major_period_s / schedule.substeps", substep=True),
]


def _odd(v, k):
    return v[k] % 2 == 1


RULES = [
    ("srs.p", lambda v: None if 1.0 < v["srs.p"] / v["srs.q"] < 2.0
     else f"p/q = {v['srs.p']}/{v['srs.q']} = {v['srs.p'] / v['srs.q']:.4g} violates bound 1 < p/q < 2"),
    ("srs.a", lambda v: None if v["srs.a"] / v["srs.b"] > v["srs.p"] / v["srs.q"]
     else f"a/b = {v['srs.a'] / v['srs.b']:.4g} violates bound a/b > p/q = {v['srs.p'] / v['srs.q']:.4g}"),
    *[(f"srs.{k}", (lambda k: lambda v: None if _odd(v, f"srs.{k}") else f"value {v[f'srs.{k}']} must be an odd integer")(k))
      for k in ("a", "b", "p", "q")],
    *[(f"fhs.{k}", (lambda k: lambda v: None if all(x > 0 for x in v[f"fhs.{k}"]) else "every value must be > 0")(k))
      for k in ("lambda1", "lambda2")],
    ("td.r_rad_s2", lambda v: None if all(x > 0 for x in v["td.r_rad_s2"]) else "every value must be > 0"),
    ("beso.form", lambda v: None if v["beso.form"] != "paper" or not any(v["beso.measured_torque_weight"])
     else "the paper's eq. 40 takes no measured torque: set beso.measured_torque_weight = [0, 0, 0]"),
    ("td.h0_s", lambda v: None if v["td.h0_s"] >= v["schedule.major_period_s"]
     else f"must be >= the major period {v['schedule.major_period_s']:g} s (fhan's filter factor h0 >= h)"),
    ("nominal.load_pressure_pa", lambda v: None if v["nominal.hydraulic_model"] != "eq15"
     or v["nominal.load_pressure_pa"] < v["nominal.supply_pressure_pa"]
     else "must be below nominal.supply_pressure_pa (sigma_1 takes sqrt(P_1 - P_3))"),
    ("nominal.supply_pressure_pa", lambda v: None if v["nominal.supply_pressure_pa"] > v["nominal.return_pressure_pa"]
     else "supply pressure must exceed the return pressure"),
    ("nominal.gauge_positions_m", lambda v: None
     if all(0.0 < x < v["nominal.link3_length_m"] for x in v["nominal.gauge_positions_m"])
     and v["nominal.gauge_positions_m"][0] != v["nominal.gauge_positions_m"][1]
     else "gauge positions must be distinct and inside (0, link3_length_m)"),
    *SAMPLING_RULES,
]

def _profiles() -> tuple[str, ...]:
    from ..can.profile import list_profiles

    return tuple(list_profiles())


FIELDS += bus_fields(_profiles())
RULES += BUS_RULES
def _setpoint_fits(v) -> str | None:
    """Profiles that send the setpoint as a fraction of full stroke (cia) need the full
    scale to hold the largest command the controller may send."""
    from ..can.profile import load_profile

    prof = load_profile(v["bus.profile"])
    ref = prof.require("valve.setpoint", joint=1)
    unit = prof.db.get_message_by_name(ref.message).get_signal_by_name(ref.signal).unit
    if unit == "1" and v["bus.valve_full_scale_current_a"] < v["limits.valve_current_max_a"]:
        return (f"{v['bus.valve_full_scale_current_a']:g} A is below limits.valve_current_max_a "
                f"= {v['limits.valve_current_max_a']:g} A: a saturated command would not fit a setpoint")
    return None


RULES.append(("bus.valve_full_scale_current_a", _setpoint_fits))

CONTROLLER_SCHEMA = Schema("controller", FIELDS, RULES)


@dataclass(frozen=True)
class ControllerConfig(ValidatedConfig):
    """The controller's validated configuration, with its schedule and bus settings at hand."""

    @property
    def major_period_s(self) -> float:
        return self.values["schedule.major_period_s"]

    @property
    def substeps(self) -> int:
        return self.values["schedule.substeps"]

    @property
    def substep_s(self) -> float:
        return self.major_period_s / self.substeps

    @property
    def bus(self):
        """The [bus] settings (hdfra_rt.config.bus.BusSettings)."""
        from .bus import BusSettings

        return BusSettings.of(self)


def load_controller_config(path: str | Path | None = None,
                           overrides: Mapping[str, Any] | None = None) -> ControllerConfig:
    """Load a controller TOML (default: the packaged file), validate, apply overrides.

    ``path`` may also name a packaged file: ``default``, or ``paper`` (the paper's scheme
    as printed, paper_table4.toml)."""
    path = PACKAGED_CONTROLLERS.get(path, path) if isinstance(path, str) else path
    path = Path(path) if path else DEFAULT_CONTROLLER_FILE
    values = CONTROLLER_SCHEMA.validate(load_toml(str(path)), str(path))
    if overrides:
        extra = {}
        for key, val in overrides.items():
            key = key[len("controller."):] if key.startswith("controller.") else key
            extra[key] = val
        values = CONTROLLER_SCHEMA.validate({**values, **extra}, "--set")
    return ControllerConfig(MappingProxyType(dict(values)), str(path))


# ------------------------------------------------------------------ nominal model vectors
def arm_parameter_vector(v: Mapping[str, Any], prefix: str) -> np.ndarray:
    """The parameter vector of the generated dynamics (hdfra_rt/core/derive.py order) from a
    flat mapping with the arm keys under `prefix` (``"nominal."`` for the controller's
    own model, ``"arm."`` for the plant's): the one place this physics is written."""
    from ..core.beam import ModalShapes

    def g(key):
        return v[prefix + key]

    L3, w3 = g("link3_length_m"), g("link3_density_kg_m")
    I = ModalShapes.pinned_free(L3).integrals()
    ei = g("link3_bending_stiffness_nm2")
    r1, r2 = g("link1_top_radius_m"), g("link1_bottom_radius_m")
    # column: thin tapered shell, mean square radius of a linear taper
    j_column = g("link1_density_kg_m") * g("link1_length_m") * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0
    j1 = g("turntable_inertia_kgm2") + j_column + g("actuator2_mass_kg") * r1 * r1
    return np.array([
        g("link1_length_m"), g("link2_length_m"), L3,
        g("actuator2_mass_kg"), g("actuator3_mass_kg"), g("payload_mass_kg"),
        j1, g("link2_density_kg_m"), w3, g("gravity_m_s2"),
        w3 * L3, w3 * L3**2 / 2.0, w3 * L3**3 / 3.0,
        w3 * I["int_phi"][0], w3 * I["int_phi"][1], w3 * I["int_l_phi"][0], w3 * I["int_l_phi"][1],
        w3 * I["int_phi_phi"][0, 0], w3 * I["int_phi_phi"][0, 1], w3 * I["int_phi_phi"][1, 1],
        I["phi_tip"][0], I["phi_tip"][1], ei * I["int_phidd_sq"][0], ei * I["int_phidd_sq"][1],
    ], dtype=float)


def nominal_arm_vector(cfg: ControllerConfig) -> np.ndarray:
    """The controller's parameter vector for arm_dynamics.h / nominal_rigid.h."""
    return arm_parameter_vector(cfg.values, "nominal.")


def strain_to_modal_matrix(cfg: ControllerConfig) -> np.ndarray:
    """M with p = M @ strain: strain_g = c * sum_i phi_i''(l_g) p_i at the two gauges."""
    from ..core.beam import ModalShapes

    v = cfg.values
    shapes = ModalShapes.pinned_free(v["nominal.link3_length_m"])
    pos = np.asarray(v["nominal.gauge_positions_m"], dtype=float)
    S = v["nominal.link3_half_depth_m"] * shapes.phi_dd(pos).T     # (gauges, modes)
    if abs(np.linalg.det(S)) < 1e-12:
        raise ConfigError(cfg.source, "nominal.gauge_positions_m", "gauges cannot separate the two modes")
    return np.linalg.inv(S)
