"""The plant as the rest of hil/ uses it: construction, rest state, reference solver,
and the figures `hdfra-hil model-info` prints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from hdfra_rt.errors import UserError

from .integrator import CompiledPlant
from .params import PlantParams, load_plant_params

NY = 19
IY_QD, IY_XV, IY_PA, IY_PB = 5, 10, 13, 16


def orifice(dp: float, plam: float) -> float:
    return dp / math.sqrt(math.sqrt(dp * dp + plam * plam))


@dataclass
class RestState:
    y: np.ndarray            # full plant state at rest
    hold_current_a: np.ndarray
    static_torque_nm: np.ndarray


def static_modal_deflection(plant: CompiledPlant, gamma: np.ndarray) -> np.ndarray:
    """Modal coordinates that balance gravity on link 3 with the joints held at gamma."""
    p = np.zeros(2)
    for _ in range(20):
        q = np.concatenate([gamma, p])
        h = plant.bias(q, np.zeros(5))[3:]          # includes K p
        D = plant.mass_matrix(q)
        # d h_p / d p is K (plus tiny gravity terms): Newton with a numerical Jacobian
        eps = 1e-7
        Jm = np.zeros((2, 2))
        for i in range(2):
            dq = q.copy()
            dq[3 + i] += eps
            Jm[:, i] = (plant.bias(dq, np.zeros(5))[3:] - h) / eps
        step = np.linalg.solve(Jm, -h)
        p = p + step
        if np.max(np.abs(step)) < 1e-15:
            break
    del D
    return p


def rest_state(params: PlantParams, gamma0=(0.0, 0.0, 0.0), plant: CompiledPlant | None = None) -> RestState:
    """The arm at rest at gamma0: static beam deflection, chamber pressures and spool
    positions that hold the static joint torques with zero flow (no drift)."""
    plant = plant or CompiledPlant(params)
    gamma0 = np.asarray(gamma0, dtype=float)
    p0 = static_modal_deflection(plant, gamma0)
    q0 = np.concatenate([gamma0, p0])
    tau = plant.bias(q0, np.zeros(5))[:3]            # torques the actuators must supply
    hyd = params.hydraulic_vector()
    ps, pt, ge = hyd[0], hyd[1], hyd[6]
    u0, plam, leak = hyd[8], hyd[10], hyd[11]
    act = params.actuator_table()
    y = np.zeros(NY)
    y[:5] = q0
    hold = np.zeros(3)
    for j in range(3):
        kind, a, b, chi0, area_a, area_b = act[j, :6]
        if kind == 0.0:
            arm = 1.0
        else:
            chi = chi0 + gamma0[j]
            length = math.sqrt(a * a + b * b - 2 * a * b * math.cos(chi))
            arm = a * b * math.sin(chi) / length
        force = tau[j] / arm
        f_max, f_min = ps * area_a - pt * area_b, pt * area_a - ps * area_b
        if not f_min < force < f_max:
            raise UserError(f"{params.source}: actuator {j + 1} cannot hold the arm at rest (static torque "
                            f"{tau[j] / 1e3:.4g} kN m, stall capacity {(f_max if force > 0 else f_min) * arm / 1e3:.4g} "
                            "kN m at this pose): the plant parameters describe an arm its hydraulics cannot carry")

        def residual(x, area_a=area_a, area_b=area_b, force=force):
            xv, pa_mpa, pb_mpa = x
            xv *= 1e-6
            pa, pb = pa_mpa * 1e6, pb_mpa * 1e6
            opa, opb = max(u0 + xv, 0.0), max(u0 - xv, 0.0)
            qa = opa * orifice(ps - pa, plam) - opb * orifice(pa - pt, plam)
            qb = opb * orifice(ps - pb, plam) - opa * orifice(pb - pt, plam)
            kq = hyd[4] * hyd[5] * math.sqrt(2.0 / hyd[3])
            return [1e6 * (kq * qa - leak * (pa - pb)), 1e6 * (kq * qb + leak * (pa - pb)),
                    (pa * area_a - pb * area_b - force) / (area_a * 1e6)]

        mid = 0.5 * (ps + pt) / 1e6
        sol, info, ier, msg = fsolve(residual, [0.0, mid, mid], full_output=True, xtol=1e-13)
        # ier 5 ("not making good progress") is also returned once the residual is at
        # round-off (xtol 1e-13 is below what the pressures in MPa can resolve): accept
        # any solution whose scaled residual is negligible
        if ier != 1 and np.max(np.abs(residual(sol))) > 1e-9:
            raise RuntimeError(f"no static equilibrium for actuator {j + 1}: {msg}")
        y[IY_XV + j] = sol[0] * 1e-6
        y[IY_PA + j] = sol[1] * 1e6
        y[IY_PB + j] = sol[2] * 1e6
        hold[j] = y[IY_XV + j] / ge
    return RestState(y, hold, tau)


def paper_rest_state(params, gamma0=(0.0, 0.0, 0.0), plant=None) -> RestState:
    """The paper's plant at rest at gamma0: static beam deflection, joint torques u equal
    to the static load, and the currents that hold them (eq. 15 with gamma' = 0:
    C I = A u)."""
    from .paper_integrator import PaperPlant

    plant = plant or PaperPlant(params)
    gamma0 = np.asarray(gamma0, dtype=float)
    p0 = static_modal_deflection(plant, gamma0)
    q0 = np.concatenate([gamma0, p0])
    tau = plant.bias(q0, np.zeros(5))[:3]
    coef = plant.coefficients
    y = np.zeros(plant.ny)
    y[:5] = q0
    y[10:13] = tau
    return RestState(y, coef["A"] * tau / coef["C"], tau)


class Plant:
    """The compiled plant (CompiledPlant, or PaperPlant for the paper's own model) plus
    its parameters and a well-defined start."""

    def __init__(self, params: PlantParams | None = None, actuators_on: bool = True):
        self.params = params or load_plant_params()
        self.is_paper = getattr(self.params, "kind", "physical") == "paper"
        if self.is_paper:
            from .paper_integrator import PaperPlant

            self.sim = PaperPlant(self.params, actuators_on)
        else:
            self.sim = CompiledPlant(self.params, actuators_on)
        self.rest: RestState | None = None

    def reset(self, gamma0=(0.0, 0.0, 0.0)) -> RestState:
        make = paper_rest_state if self.is_paper else rest_state
        self.rest = make(self.params, gamma0, self.sim)
        self.sim.set_state(self.rest.y)
        self.sim.t = 0.0
        return self.rest

    @property
    def step_s(self) -> float:
        return self.sim.h


def reference_trajectory(params: PlantParams, y0: np.ndarray, currents: Callable[[int], np.ndarray],
                         n_substeps: int, substep_s: float, actuators_on: bool = True,
                         method: str = "Radau", rtol: float = 1e-10, atol: float | None = None) -> np.ndarray:
    """solve_ivp over each ZOH interval (the current jumps between substeps).

    Returns the state after every substep, shape (n_substeps, 19).
    """
    sim = CompiledPlant(params, actuators_on)
    if atol is None:
        atol = np.concatenate([np.full(5, 1e-12), np.full(5, 1e-10), np.full(3, 1e-13), np.full(6, 1e-2)])
    y = np.asarray(y0, dtype=float).copy()
    out = np.empty((n_substeps, NY))
    for k in range(n_substeps):
        i_k = np.asarray(currents(k), dtype=float)
        sol = solve_ivp(lambda _t, yy: sim.derivative(yy, i_k), (0.0, substep_s), y, method=method,
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at substep {k}: {sol.message}")
        y = sol.y[:, -1]
        out[k] = y
    return out
