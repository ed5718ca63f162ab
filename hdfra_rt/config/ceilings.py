"""Upper bounds for configuration values that have no other: what still makes physical sense.

A schema field without an upper bound accepts ``1e30``: a gain or a mass that no machine
has, which then overflows or silently saturates somewhere in the loop. Each ceiling here
lies far beyond any real machine or any useful tuning (so it never constrains a real
choice) and refuses such values at load, as one ``ConfigError``.

* ``PHYSICAL``: arm and hydraulic quantities, keyed by the parameter's name (the last part
  of its dotted key), shared by the controller's nominal model (``nominal.*``) and the HIL
  plant (``arm.*``, ``hydraulics.*``, ``motor.*``, ``cylinder*.*``): one physics, one table.
* ``GAINS``: the controller's tuning, keyed by the full key.

``apply_ceilings`` puts them into the fields that have no ``hi`` yet (a field's own bound
wins) and refuses an entry that names no field, so the table cannot go stale silently.
docs/control.md ("Parameter bounds") gives the reasoning per group.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Mapping

from .schema import Field

PHYSICAL: dict[str, float] = {
    # geometry: a 100 m hydraulic arm is beyond the largest built (truck-mounted booms ~70 m)
    "link1_length_m": 100.0, "link2_length_m": 100.0, "link3_length_m": 100.0,
    "link1_top_radius_m": 10.0, "link1_bottom_radius_m": 10.0, "link3_half_depth_m": 5.0,
    "gauge_positions_m": 100.0,
    "base_mount_m": 10.0, "rod_mount_m": 10.0, "max_length_m": 20.0,
    "cylinder_base_mount_m": 10.0, "cylinder_rod_mount_m": 10.0,
    "cylinder_mount_angle_at_zero_rad": math.pi,
    # masses and inertias: a 100 t actuator, a solid steel bar of 1.1 m x 1.1 m per metre
    "actuator2_mass_kg": 1e5, "actuator3_mass_kg": 1e5, "payload_mass_kg": 1e5,
    "link1_density_kg_m": 1e4, "link2_density_kg_m": 1e4, "link3_density_kg_m": 1e4,
    "turntable_inertia_kgm2": 1e8,
    # a solid steel beam of 1 m diameter has EI ~ 1e10 N m^2
    "link3_bending_stiffness_nm2": 1e12,
    "gravity_m_s2": 100.0,
    # hydraulics: 100 MPa is above the 70 MPa of the highest-pressure industrial systems
    "supply_pressure_pa": 1e8, "return_pressure_pa": 1e8, "relief_pressure_pa": 1e8,
    "laminar_pressure_pa": 1e7, "pressure_floor_pa": 1e7,
    # mineral oil ~1.5e9 Pa, steel 1.6e11: a stiffness 10x above oil's is no oil
    "bulk_modulus_pa": 1e10,
    "oil_density_kg_m3": 2000.0,
    "valve_area_gradient_m": 1.0, "valve_gain_m_per_a": 10.0, "spool_max_m": 0.1, "valve_underlap_m": 0.01,
    # 1e-8 m^3/(Pa s) at 10 MPa is 0.1 m^3/s: all the flow of a large valve lost to leakage
    "flow_pressure_coefficient_m3_pa_s": 1e-8, "leakage_coefficient_m3_pa_s": 1e-8,
    "displacement_m3_rad": 1.0, "motor_displacement_m3_rad": 1.0,
    "chamber_volume_m3": 1.0, "motor_chamber_volume_m3": 1.0,
    "dead_volume_m3": 1.0, "cylinder_dead_volume_m3": 1.0,
    "cylinder_cap_area_m2": 1.0, "cylinder_annulus_area_m2": 1.0,
    "viscous_friction_nms_rad": 1e8, "viscous_friction_ns_m": 1e8,
    # the controller's nominal eq. 15 model (paper form): the same limits as the plant's
    "equivalent_volume_m3": 1.0, "load_pressure_pa": 1e8,
}

GAINS: dict[str, float] = {
    # accelerations: 1e4 rad/s^2 is ~1000 g at the tip of a 6 m link
    "td.r_rad_s2": 1e4, "srs.nu_max_rad_s2": 1e5, "srs.k2": 1e4,
    "td.h0_s": 10.0,
    # the surface and reaching gains: beyond these the terms are pure switching at 100 Hz
    "srs.alpha": 1e4, "srs.beta_s": 1e4, "srs.k1": 1e5, "srs.k3": 1e5, "srs.beta0": 10.0, "srs.c": 1e4,
    "srs.k_linear_1_s2": 1e6,
    "srs.a": 999, "srs.b": 999, "srs.p": 999, "srs.q": 999,
    "srs.boundary_layer": 0.1,
    # bandwidths (rad/s): a hard ceiling here, the sampling rules below the tighter one
    "beso.omega0_rad_s": 1e5, "beso.deficit_omega_rad_s": 1e5, "adrc.omega0_rad_s": 1e5,
    "sfs.observer_omega_rad_s": 1e6,
    # xi_ref 1 rad and tau_gamma 1e6 s: the paper form (paper_table4.toml: no scale, no leak)
    "beso.eta": 1e4, "beso.xi_ref_rad": 10.0, "beso.tau_gamma_s": 1e7,
    "sfs.mode_gain": 10.0, "sfs.torque_limit_nm": 1e7,
    "fhs.lambda": 1e6, "fhs.lambda3": 1e10, "fhs.epsilon1": 10.0, "fhs.lambda1": 1e6, "fhs.lambda2": 1e6,
    "fhs.epsilon2": 10.0,
    "adrc.k1": 1e8, "adrc.k2": 1e5, "adrc.delta": 1.0,
    # PID in mA: 1e6 mA/rad is 1 A per mrad, 40 x the valve's full current
    "pid.kp_ma_rad": 1e6, "pid.ki_ma_rad_s": 1e6, "pid.kd_ma_s_rad": 1e5, "pid.tau_d_s": 10.0,
    "pid.kaw_1_s": 1e5,
}


def apply_ceilings(fields: Iterable[Field], by_key: Mapping[str, float] | None = None,
                   by_name: Mapping[str, float] | None = None) -> list[Field]:
    """The fields with ``hi`` from the tables where they have none (by full key first,
    then by the last part of the key). Raises ValueError for a ``by_key`` entry that
    names no field (``by_name`` is shared by two schemas: a test checks that each of
    its names is used by one of them)."""
    by_key = dict(by_key or {})
    by_name = dict(by_name or {})
    out = []
    for f in fields:
        ceiling = by_key.get(f.key, by_name.get(f.key.rsplit(".", 1)[-1]))
        if ceiling is not None and f.hi is None and f.kind in ("float", "int", "floats", "ints"):
            f = dataclasses.replace(f, hi=ceiling)
        out.append(f)
    stale = set(by_key) - {f.key for f in out}
    if stale:
        raise ValueError(f"ceilings for unknown keys: {', '.join(sorted(stale))}")
    return out
