"""The figures `hdfra-hil model-info` prints: modes, hydraulic frequencies, time scales,
torque capacity against the paper trajectory's demand, and the integrator step.

Everything is computed from the compiled plant (mass matrix, bias, derivative), so the
figures describe the model the HIL runs actually integrate. Definitions (docs/model.md):

- locked modes: eigenvalues of M_pp^-1 K, M_pp the modal block of D(q), K the modal
  stiffness (joints held, no gravity stiffening: gravity only adds O(1e-4) here);
- hydraulic natural frequency of actuator j: w_h = sqrt(k_h / D_jj), with the
  joint-space oil stiffness k_h = beta (A_a^2/V_a + A_b^2/V_b) J^2 (J the moment arm
  dl/dgamma; motor: k_h = beta Dm^2 (2/V)) and D_jj the diagonal of the mass matrix at
  the rest pose (the joint's own inertia with the other joints held);
- linearised plant: eigenvalues of the numerical Jacobian of derivative() at the rest
  state with the hold currents (every coupling included: oil, arm, beam, valve).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .integrator import CompiledPlant
from .model import IY_QD, NY, rest_state
from .modes import beam_frequency_hz, clamped_free_roots, pinned_free_roots
from .params import PlantParams

TWO_PI = 2.0 * math.pi
# the paper's desired trajectory gamma_d = [cos 2t, 0.8 sin 1.5t, 0.3 sin 1.2t] (Sec. 5)
TRAJ_AMP = np.array([1.0, 0.8, 0.3])
TRAJ_W = np.array([2.0, 1.5, 1.2])
TRAJ_DURATION_S = 10.0      # the paper's simulation length
SECOND_POSE = (0.0, 0.8, 0.0)
RK4_IMAG_AXIS_LIMIT = 2.0 * math.sqrt(2.0)   # |h lambda| stability bound of RK4 on the imaginary axis
COORDS = ("g1", "g2", "g3", "p1", "p2")

TIMESCALE_NOTE = (
    "Open loop, with these physically sized cylinders the hydraulic resonance of joints 2-3 "
    "lies BELOW the first bending mode (only the yaw motor comes close to it), so the plant "
    "itself does not have the ordering hydraulic > flexible > rigid that the paper's singular "
    "perturbation assumes. The separation the SPT needs is provided by the closed torque "
    "loop at the 1 ms substep: the controller runs the hydraulic subsystem at 1 kHz with a "
    "torque-loop bandwidth reported by the controller (hdfra-rt), not by this plant."
)


def with_values(params: PlantParams, **changes: Any) -> PlantParams:
    """A copy of params with some dotted keys changed (no re-validation: internal use)."""
    vals = dict(params.values)
    for key, val in changes.items():
        vals[key.replace("__", ".")] = val
    return PlantParams(vals, params.source)


# --- mechanics ------------------------------------------------------------------------
def locked_modes_hz(params: PlantParams, gamma=(0.0, 0.0, 0.0), plant: CompiledPlant | None = None) -> np.ndarray:
    """Bending frequencies (Hz) with the three joints locked at gamma."""
    plant = plant or CompiledPlant(params)
    D = plant.mass_matrix(np.concatenate([np.asarray(gamma, float), np.zeros(2)]))
    arm = params.arm_vector()
    K = np.diag([arm[22], arm[23]])
    w2 = np.linalg.eigvals(np.linalg.solve(D[3:, 3:], K)).real
    return np.sort(np.sqrt(w2)) / TWO_PI


def beam_reference_hz(params: PlantParams) -> dict[str, list[float]]:
    v = params.values
    ei, rho, L = v["arm.link3_bending_stiffness_nm2"], v["arm.link3_density_kg_m"], v["arm.link3_length_m"]
    return {
        "pinned_free": [beam_frequency_hz(r, ei, rho, L) for r in pinned_free_roots()],
        "clamped_free": [beam_frequency_hz(r, ei, rho, L) for r in clamped_free_roots()],
    }


# --- hydraulics -----------------------------------------------------------------------
def actuator_geometry(params: PlantParams, gamma) -> list[dict[str, float]]:
    """Moment arm (m/rad; motor 1), piston position from the retracted stop and chamber
    volumes of each actuator at joint angles gamma (the formulas of integrator.pyx)."""
    act = params.actuator_table()
    rows = []
    for j in range(3):
        kind, a, b, chi0, area_a, area_b, stroke, vol0 = act[j, :8]
        if kind == 0.0:
            rows.append({"moment_arm": 1.0, "piston_m": 0.0, "va_m3": vol0, "vb_m3": vol0,
                         "area_a": area_a, "area_b": area_b, "stroke_m": 0.0})
            continue
        chi = chi0 + gamma[j]
        length = math.sqrt(a * a + b * b - 2.0 * a * b * math.cos(chi))
        xs = length - (a - b)
        rows.append({"moment_arm": a * b * math.sin(chi) / length, "piston_m": xs,
                     "va_m3": vol0 + area_a * max(xs, 0.0), "vb_m3": vol0 + area_b * max(stroke - xs, 0.0),
                     "area_a": area_a, "area_b": area_b, "stroke_m": stroke})
    return rows


def hydraulic_stiffness(params: PlantParams, gamma) -> np.ndarray:
    """Joint-space oil-column stiffness k_h (N m/rad) of each actuator at gamma."""
    beta = params["hydraulics.bulk_modulus_pa"]
    out = []
    for g in actuator_geometry(params, gamma):
        out.append(beta * (g["area_a"] ** 2 / g["va_m3"] + g["area_b"] ** 2 / g["vb_m3"]) * g["moment_arm"] ** 2)
    return np.array(out)


def hydraulic_hz(params: PlantParams, q: np.ndarray, plant: CompiledPlant | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(w_h/2pi per actuator, the inertia D_jj used) at the configuration q (5 coords)."""
    plant = plant or CompiledPlant(params)
    D = plant.mass_matrix(q)
    inertia = np.diag(D)[:3].copy()
    k = hydraulic_stiffness(params, q[:3])
    return np.sqrt(k / inertia) / TWO_PI, inertia


# --- linearisation --------------------------------------------------------------------
def jacobian(plant: CompiledPlant, y0: np.ndarray, currents: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of derivative() (state-scaled steps)."""
    scale = np.concatenate([np.full(5, 1e-7), np.full(5, 1e-6), np.full(3, 1e-9), np.full(6, 1.0)])
    J = np.zeros((NY, NY))
    for k in range(NY):
        e = max(scale[k], 1e-7 * abs(y0[k]))
        yp, ym = y0.copy(), y0.copy()
        yp[k] += e
        ym[k] -= e
        J[:, k] = (plant.derivative(yp, currents) - plant.derivative(ym, currents)) / (2.0 * e)
    return J


def linearised_modes(plant: CompiledPlant, y0: np.ndarray, currents: np.ndarray) -> dict[str, Any]:
    J = jacobian(plant, y0, currents)
    lam, vec = np.linalg.eig(J)
    D = plant.mass_matrix(y0[:5])
    osc = []
    for i in np.argsort(np.abs(lam.imag)):
        li = lam[i]
        if li.imag <= 1e-9 * max(1.0, abs(li)):
            continue
        u = vec[:5, i]
        share = np.real(np.conj(u) * (D @ u))
        share = np.abs(share) / max(np.sum(np.abs(share)), 1e-300)
        order = np.argsort(-share)
        osc.append({
            "hz": abs(li.imag) / TWO_PI,
            "damping_ratio": -li.real / abs(li),
            "kinetic_share": {COORDS[k]: round(float(share[k]), 3) for k in order[:3]},
        })
    real = sorted((float(l.real) for l in lam if abs(l.imag) <= 1e-9 * max(1.0, abs(l))), key=abs, reverse=True)
    return {
        "oscillatory": osc,
        "real_rad_s": real,
        "fastest_abs_rad_s": float(np.max(np.abs(lam))),
        "max_real_part": float(np.max(lam.real)),
    }


# --- torques --------------------------------------------------------------------------
def trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gamma_d and its first two derivatives, each (len(t), 3); joint 1 is a cosine."""
    wt = np.outer(t, TRAJ_W)
    g = TRAJ_AMP * np.sin(wt)
    gd = TRAJ_AMP * TRAJ_W * np.cos(wt)
    gdd = -TRAJ_AMP * TRAJ_W**2 * np.sin(wt)
    # joint 1: cos 2t
    g[:, 0], gd[:, 0], gdd[:, 0] = np.cos(wt[:, 0]), -2.0 * np.sin(wt[:, 0]), -4.0 * np.cos(wt[:, 0])
    return g, gd, gdd


def inverse_dynamics(plant: CompiledPlant, g, gd, gdd) -> np.ndarray:
    """Rigid-model joint torques D(q)[:3,:3] qdd + h[:3] with p = pd = 0 (gravity included)."""
    tau = np.empty_like(g)
    z2 = np.zeros(2)
    for k in range(g.shape[0]):
        q = np.concatenate([g[k], z2])
        D = plant.mass_matrix(q)
        h = plant.bias(q, np.concatenate([gd[k], z2]))
        tau[k] = D[:3, :3] @ gdd[k] + h[:3]
    return tau


def torque_capacity(params: PlantParams, gamma) -> tuple[np.ndarray, np.ndarray]:
    """Stall torque (N m) in the positive and negative direction at gamma: motor
    Dm (Ps - Pt); cylinder extending J (Ps A_cap - Pt A_ann), retracting J (Ps A_ann - Pt A_cap)."""
    ps, pt = params["hydraulics.supply_pressure_pa"], params["hydraulics.return_pressure_pa"]
    pos, neg = np.empty(3), np.empty(3)
    for j, g in enumerate(actuator_geometry(params, gamma)):
        J, aa, ab = g["moment_arm"], g["area_a"], g["area_b"]
        pos[j] = J * (ps * aa - pt * ab)
        neg[j] = J * (ps * ab - pt * aa)
    return pos, neg


def required_pressure(params: PlantParams, gamma, tau) -> np.ndarray:
    """Working-chamber pressure (Pa) that holds tau at stall with the other chamber at return."""
    pt = params["hydraulics.return_pressure_pa"]
    out = np.empty(3)
    for j, g in enumerate(actuator_geometry(params, gamma)):
        force = tau[j] / g["moment_arm"]
        work, other = (g["area_a"], g["area_b"]) if force >= 0 else (g["area_b"], g["area_a"])
        out[j] = (abs(force) + pt * other) / work
    return out


def speed_capacity(params: PlantParams, gamma) -> np.ndarray:
    """No-load joint speed (rad/s) at full spool opening (each metering edge drops
    (Ps - Pt)/2), the slower of the two directions."""
    v = params.values
    kq = v["hydraulics.orifice_coefficient"] * v["hydraulics.valve_area_gradient_m"] * math.sqrt(2.0 / v["hydraulics.oil_density_kg_m3"])
    flow = kq * (v["hydraulics.spool_max_m"] + v["hydraulics.valve_underlap_m"]) * math.sqrt(
        0.5 * (v["hydraulics.supply_pressure_pa"] - v["hydraulics.return_pressure_pa"]))
    return np.array([flow / max(g["area_a"], g["area_b"]) / g["moment_arm"] for g in actuator_geometry(params, gamma)])


def torque_report(params: PlantParams, plant: CompiledPlant, dt: float = 1e-3) -> dict[str, Any]:
    t = np.arange(0.0, TRAJ_DURATION_S + 0.5 * dt, dt)
    g, gd, gdd = trajectory(t)
    tau = inverse_dynamics(plant, g, gd, gdd)
    peak_idx = np.argmax(np.abs(tau), axis=0)
    cap_margin = np.full(3, np.inf)
    p_req = np.zeros(3)
    p_req_t = np.zeros(3)
    for k in range(len(t)):
        pos, neg = torque_capacity(params, g[k])
        cap = np.where(tau[k] >= 0, pos, neg)
        with np.errstate(divide="ignore"):
            cap_margin = np.minimum(cap_margin, np.where(np.abs(tau[k]) > 1.0, cap / np.abs(tau[k]), np.inf))
        pr = required_pressure(params, g[k], tau[k])
        better = pr > p_req
        p_req_t[better] = t[k]
        p_req = np.maximum(p_req, pr)
    home_pos, home_neg = torque_capacity(params, (0.0, 0.0, 0.0))
    speed_cap = np.min([speed_capacity(params, g[k]) for k in range(0, len(t), 50)], axis=0)
    return {
        "capacity_home_nm": {"positive": home_pos.tolist(), "negative": home_neg.tolist(),
                             "note": "motor Dm (Ps - Pt); cylinders extending J (Ps A_cap - Pt A_ann), "
                                     "retracting J (Ps A_ann - Pt A_cap), J the moment arm at gamma = 0"},
        "trajectory": "gamma_d = [cos 2t, 0.8 sin 1.5t, 0.3 sin 1.2t], 0-10 s, rigid model D[:3,:3] qdd + h[:3] at p = 0",
        "peak_demand_nm": np.abs(tau[peak_idx, range(3)]).tolist(),
        "peak_demand_t_s": t[peak_idx].tolist(),
        "capacity_at_peak_nm": [float(np.where(tau[peak_idx[j], j] >= 0, *torque_capacity(params, g[peak_idx[j]]))[j])
                                for j in range(3)],
        "min_margin": cap_margin.tolist(),
        "min_margin_note": "minimum over the trajectory of stall capacity (in the demanded direction, "
                           "moment arm at the current pose) / |demand|",
        "required_pressure_pa": p_req.tolist(),
        "required_pressure_t_s": p_req_t.tolist(),
        "supply_pressure_pa": params["hydraulics.supply_pressure_pa"],
        "peak_speed_rad_s": np.max(np.abs(gd), axis=0).tolist(),
        "speed_capacity_rad_s": speed_cap.tolist(),
    }


# --- the whole report -----------------------------------------------------------------
def model_info(params: PlantParams) -> dict[str, Any]:
    plant = CompiledPlant(params)
    rest = rest_state(params, plant=plant)
    rest2 = rest_state(params, SECOND_POSE, plant=plant)
    no_payload = with_values(params, **{"arm.payload_mass_kg": 0.0})

    modes = locked_modes_hz(params, plant=plant)
    modes0 = locked_modes_hz(no_payload)
    ref = beam_reference_hz(params)
    hyd_home, inertia_home = hydraulic_hz(params, rest.y[:5], plant)
    hyd_2, inertia_2 = hydraulic_hz(params, rest2.y[:5], plant)
    k_home = hydraulic_stiffness(params, rest.y[:3])
    lin = linearised_modes(plant, rest.y, rest.hold_current_a)
    rigid = (TRAJ_W / TWO_PI).tolist()
    h = plant.h
    substep = 1e-3
    D_home = plant.mass_matrix(rest.y[:5])

    sep = {
        "flexible_over_rigid": float(modes[0] / max(rigid)),
        "hydraulic_over_flexible_per_joint": (hyd_home / modes[0]).tolist(),
        "hydraulic_above_flexible": [bool(x > modes[0]) for x in hyd_home],
        "flexible_above_rigid": bool(modes[0] > max(rigid)),
        "ordering_holds_open_loop": bool(np.all(hyd_home > modes[0]) and modes[0] > max(rigid)),
    }
    return {
        "plant_file": params.source,
        "modes_hz": modes.tolist(),
        "modes_note": "bending modes of link 3 with the joints locked (eig of M_pp^-1 K), "
                      f"payload {params['arm.payload_mass_kg']:g} kg",
        "modes_hz_no_payload": modes0.tolist(),
        "euler_bernoulli_hz": ref,
        "modes_error_no_payload": (modes0 / np.array(ref["pinned_free"]) - 1.0).tolist(),
        "hydraulic_hz": hyd_home.tolist(),
        "hydraulic_note": "w_h = sqrt(k_h / D_jj), k_h = beta (A_a^2/V_a + A_b^2/V_b) J^2 (motor beta Dm^2 2/V), "
                          "D_jj the mass-matrix diagonal at the rest pose (the joint's inertia with the others held)",
        "hydraulic_stiffness_nm_rad": k_home.tolist(),
        "hydraulic_inertia_kgm2": inertia_home.tolist(),
        "hydraulic_hz_second_pose": hyd_2.tolist(),
        "hydraulic_inertia_second_pose_kgm2": inertia_2.tolist(),
        "second_pose_rad": list(SECOND_POSE),
        "mass_matrix_home": D_home.tolist(),
        "linearised_home": lin,
        "rigid_hz": rigid,
        "rigid_note": "the paper trajectory's frequencies 2, 1.5, 1.2 rad/s",
        "flexible_hz": modes.tolist(),
        "timescales_s": {
            "rigid": [1.0 / w for w in TRAJ_W],
            "flexible": (1.0 / (TWO_PI * modes)).tolist(),
            "hydraulic": (1.0 / (TWO_PI * hyd_home)).tolist(),
            "spool": params["hydraulics.valve_time_constant_s"],
            "note": "1/omega of each motion",
        },
        "separation": sep,
        "timescale_note": TIMESCALE_NOTE,
        "torques": torque_report(params, plant),
        "rest_home": {"hold_current_a": rest.hold_current_a.tolist(),
                      "pa_pa": rest.y[13:16].tolist(), "pb_pa": rest.y[16:19].tolist(),
                      "static_deflection": rest.y[3:5].tolist()},
        "integrator_step_s": h,
        "integrator": {
            "method": "classical RK4, fixed step, currents held over each substep",
            "substep_s": substep,
            "steps_per_substep": substep / h,
            "fastest_eigenvalue_rad_s": lin["fastest_abs_rad_s"],
            "h_lambda_max": h * lin["fastest_abs_rad_s"],
            "rk4_stability_limit_imag": RK4_IMAG_AXIS_LIMIT,
            "steps_per_fastest_period": TWO_PI / (h * lin["fastest_abs_rad_s"]),
        },
    }


def format_text(info: dict[str, Any]) -> str:
    f2 = lambda xs, fmt="{:8.2f}": "".join(fmt.format(x) for x in xs)  # noqa: E731
    tq = info["torques"]
    lin = info["linearised_home"]
    ig = info["integrator"]
    lines = [
        f"plant: {info['plant_file']}",
        "",
        "bending modes of link 3, joints locked [Hz]      mode 1   mode 2",
        f"  this plant ({info['modes_note'].split('payload ')[-1]} payload)".ljust(46) + f2(info["modes_hz"]),
        "  no payload".ljust(46) + f2(info["modes_hz_no_payload"]),
        "  Euler-Bernoulli pinned-free (model basis)".ljust(46) + f2(info["euler_bernoulli_hz"]["pinned_free"]),
        "  Euler-Bernoulli clamped-free (reference)".ljust(46) + f2(info["euler_bernoulli_hz"]["clamped_free"]),
        "  error without payload vs pinned-free".ljust(46) + f2([100 * e for e in info["modes_error_no_payload"]], "{:7.4f}%"),
        "",
        "hydraulic natural frequency sqrt(k_h/D_jj)      joint 1  joint 2  joint 3",
        "  k_h [MN m/rad]                             " + f2([k / 1e6 for k in info["hydraulic_stiffness_nm_rad"]], "{:9.3f}"),
        "  D_jj at home [kg m^2]                      " + f2(info["hydraulic_inertia_kgm2"], "{:9.1f}"),
        "  w_h at home [Hz]                           " + f2(info["hydraulic_hz"], "{:9.2f}"),
        f"  D_jj at gamma={info['second_pose_rad']} [kg m^2]".ljust(45) + f2(info["hydraulic_inertia_second_pose_kgm2"], "{:9.1f}"),
        f"  w_h at gamma={info['second_pose_rad']} [Hz]".ljust(45) + f2(info["hydraulic_hz_second_pose"], "{:9.2f}"),
        "",
        "linearised plant at home (rest state, hold currents), oscillatory modes:",
        "     f [Hz]   zeta     kinetic-energy shares",
    ]
    for m in lin["oscillatory"]:
        shares = ", ".join(f"{k} {v:.2f}" for k, v in m["kinetic_share"].items())
        lines.append(f"  {m['hz']:9.2f}  {m['damping_ratio']:6.3f}   {shares}")
    real = ", ".join(f"{r:.4g}" for r in lin["real_rad_s"])
    lines += [
        f"  real eigenvalues [1/s]: {real}",
        f"  fastest |lambda| = {lin['fastest_abs_rad_s']:.1f} rad/s; largest real part {lin['max_real_part']:.3g} 1/s"
        " (slow drift of the joints: the valves have no position feedback, joints 2-3 stand upright)",
        "",
        "time scales [Hz]          joint 1  joint 2  joint 3",
        "  rigid (trajectory)    " + f2(info["rigid_hz"], "{:9.3f}"),
        "  hydraulic (home)      " + f2(info["hydraulic_hz"], "{:9.2f}"),
        "  flexible (locked)     " + f2(info["flexible_hz"], "{:9.2f}") + "   (modes 1, 2)",
        f"  flexible/rigid = {info['separation']['flexible_over_rigid']:.0f}; hydraulic/flexible per joint = "
        + ", ".join(f"{x:.2f}" for x in info["separation"]["hydraulic_over_flexible_per_joint"])
        + f"; ordering hydraulic > flexible > rigid open loop: {'yes' if info['separation']['ordering_holds_open_loop'] else 'NO'}",
    ]
    import textwrap

    lines += ["  " + ln for ln in textwrap.wrap("note: " + info["timescale_note"], 86)]
    lines += [
        "",
        "joint torques [kN m]                          joint 1  joint 2  joint 3",
        "  stall capacity at home, + direction       " + f2([x / 1e3 for x in tq["capacity_home_nm"]["positive"]], "{:9.1f}"),
        "  stall capacity at home, - direction       " + f2([x / 1e3 for x in tq["capacity_home_nm"]["negative"]], "{:9.1f}"),
        "  peak demand along the paper trajectory    " + f2([x / 1e3 for x in tq["peak_demand_nm"]], "{:9.1f}"),
        "  capacity at the peak's pose and direction " + f2([x / 1e3 for x in tq["capacity_at_peak_nm"]], "{:9.1f}"),
        "  minimum margin capacity/demand            " + f2(tq["min_margin"], "{:9.2f}"),
        "  stall pressure needed [MPa]               " + f2([x / 1e6 for x in tq["required_pressure_pa"]], "{:9.1f}")
        + f"   (supply {tq['supply_pressure_pa'] / 1e6:g} MPa)",
        "  peak speed / no-load speed cap. [rad/s]   " + "".join(
            f"{a:5.2f}/{b:<4.2f}" for a, b in zip(tq["peak_speed_rad_s"], tq["speed_capacity_rad_s"])),
        "",
        f"integrator: {ig['method']}",
        f"  step {info['integrator_step_s']:g} s = {ig['steps_per_substep']:g} steps per {ig['substep_s'] * 1e3:g} ms substep;"
        f" h |lambda|max = {ig['h_lambda_max']:.3f} (RK4 limit {ig['rk4_stability_limit_imag']:.2f}),"
        f" {ig['steps_per_fastest_period']:.0f} steps per period of the fastest mode",
    ]
    return "\n".join(lines)


# --- the paper's plant (eq. 15) ---------------------------------------------------------
def paper_model_info(params) -> dict[str, Any]:
    """The figures of the paper's plant (`--plant paper`): eq. 15's coefficients, the oil
    columns it makes (sqrt(B / D_jj), damping A / 2 omega), the velocity-source gain C / B,
    the bending modes, and the integrator step against the fastest column (docs/model.md)."""
    from .model import paper_rest_state
    from .paper_integrator import PaperPlant

    plant = PaperPlant(params)
    c = params.eq15()
    out: dict[str, Any] = {"plant_file": params.source, "hydraulic_model": "eq15", "eq15": c,
                           "sigma1_m2_s": params.sigma1(), "velocity_gain_rad_s_per_a": c["C"] / c["B"],
                           "hold_current_a_per_nm": c["A"] / c["C"], "modes_hz": locked_modes_hz(params, plant=plant).tolist()}
    for name, pose in (("home", (0.0, 0.0, 0.0)), ("second_pose", SECOND_POSE)):
        rest = paper_rest_state(params, pose, plant)
        d = np.diag(plant.mass_matrix(rest.y[:5]))[:3]
        w = np.sqrt(c["B"] / d)
        out[f"oil_column_{name}"] = {"inertia_kgm2": d.tolist(), "hz": (w / TWO_PI).tolist(),
                                     "damping_ratio": (c["A"] / (2.0 * w)).tolist()}
    w_max = TWO_PI * max(out["oil_column_home"]["hz"])
    out["second_pose_rad"] = list(SECOND_POSE)
    out["integrator_step_s"] = plant.h
    out["integrator"] = {"method": "classical RK4, fixed step", "h_omega_max": plant.h * w_max,
                         "rk4_damping_per_step": (plant.h * w_max) ** 6 / 144.0,
                         "physical_damping_per_step": c["A"] / 2.0 * plant.h}
    return out


def format_paper_text(info: dict[str, Any]) -> str:
    f3 = lambda xs, fmt="{:11.4g}": "".join(fmt.format(x) for x in xs)  # noqa: E731
    c, ig = info["eq15"], info["integrator"]
    lines = [f"plant: {info['plant_file']} (the paper's eq. 15 on every joint)",
             f"  A = {c['A']:.4g} 1/s, B = {c['B']:.4g} N m/rad, C = {c['C']:.4g} N m/(A s), "
             f"sigma_1 = {info['sigma1_m2_s']:.4g} m^2/s",
             f"  velocity source below the oil columns: gamma' = (C I - A u)/B, {info['velocity_gain_rad_s_per_a']:.3f} "
             f"rad/s per A; holding a torque takes A u / C = {info['hold_current_a_per_nm']:.3g} A per N m",
             "oil columns sqrt(B/D_jj)            joint 1    joint 2    joint 3"]
    for name, label in (("oil_column_home", "home"), ("oil_column_second_pose", f"gamma={info['second_pose_rad']}")):
        col = info[name]
        lines += [f"  D_jj at {label} [kg m^2]".ljust(36) + f3(col["inertia_kgm2"]),
                  f"  f at {label} [Hz]".ljust(36) + f3(col["hz"]),
                  f"  damping ratio A/(2 w)".ljust(36) + f3(col["damping_ratio"])]
    lines += [f"bending modes, joints locked [Hz]: {info['modes_hz'][0]:.2f} / {info['modes_hz'][1]:.2f} (undamped)",
              f"integrator: {ig['method']}, step {info['integrator_step_s']:g} s, h w_max = {ig['h_omega_max']:.3f}; "
              f"RK4 damping per step {ig['rk4_damping_per_step']:.2g} against the physical {ig['physical_damping_per_step']:.2g}"]
    return "\n".join(lines)
