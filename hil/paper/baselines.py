"""Fair baselines: ADRC and PID tuned by one documented procedure, with CC's budget and
bandwidth limits (issue 16, item 5).

How CC's shipped gains were chosen (docs/control.md, points 3-4): one parameter at a time
on a short grid, on the nominal case only (direct transport, 10 s, seed 0), judged by
RMSE_ss, about 16 runs (k_lin 225/350/500/800, k1 0.01/0.5/1/1.3/2, omega0 60/80/100,
deficit pole 45/60/75/90), within two limits set by the bending mode: observer bandwidth
<= 60 rad/s (80 excites it) and SRS small-signal stiffness <= 500 1/s^2 (800 oscillates).

The baselines get the same: a grid over their own gains within the same limits, then a
second stage over the remaining gain at the best point, at most 16 runs each, nominal case
only, objective max over the joints of RMSE_ss (ties: sum of IATER_ss); a run that diverges
scores infinity.

* ADRC (linear ESO + NLSEF): the NLSEF's small-signal stiffness K = k1 delta^(a1-1) in
  {225, 350, 500} 1/s^2 and damping ratio zeta in {0.5, 0.7, 1.0, 1.4} with
  k2 delta^(a2-1) = 2 zeta sqrt(K), at omega0 = 60 (12 runs); then omega0 in {30, 45}.
* PID (valve current out): Kp in {50, 107, 200, 400} mA/rad x Kd in {0, 2, 5} mA s/rad at
  Ki = 50 (12 runs); then Ki in {0, 200} mA/(rad s). (A PID has no observer; its
  position loop is bounded by the valve-servo rule K_v < 2 zeta_h omega_h of the 3.7 Hz
  cylinder resonance instead, which the grid spans.)

The result ships as hil/paper/tuned_baselines.toml (written by `hdfra-hil fair-baselines
--write`); `hdfra-hil table5` runs the baselines with it beside the paper-gain ones.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Callable

from hdfra_rt.config.controller import load_controller_config

TUNED_FILE = Path(__file__).with_name("tuned_baselines.toml")
PROCEDURE = "grid + second stage, nominal case, 10 s direct, objective max-joint RMSE_ss, <= 16 runs"
BUDGET = 16
OBSERVER_LIMIT_RAD_S = 60.0
STIFFNESS_LIMIT_1_S2 = 500.0


def adrc_gains(stiffness: float, zeta: float, a1: float = 0.75, a2: float = 1.25, delta: float = 0.01) -> dict:
    """NLSEF gains with small-signal stiffness K and damping 2 zeta sqrt(K) inside fal's
    linear zone (|e| < delta): k1 delta^(a1-1) = K, k2 delta^(a2-1) = 2 zeta sqrt(K)."""
    return {"adrc.k1": stiffness * delta ** (1.0 - a1), "adrc.k2": 2.0 * zeta * math.sqrt(stiffness) * delta ** (1.0 - a2)}


def candidates(controller: str) -> tuple[list[dict], Callable[[dict], list[dict]]]:
    """The first-stage grid, and the second stage given the best first-stage point."""
    if controller == "adrc":
        grid = [{**adrc_gains(k, z), "adrc.omega0_rad_s": OBSERVER_LIMIT_RAD_S}
                for k in (225.0, 350.0, STIFFNESS_LIMIT_1_S2) for z in (0.5, 0.7, 1.0, 1.4)]
        return grid, lambda best: [{**best, "adrc.omega0_rad_s": w} for w in (30.0, 45.0)]
    if controller == "pid":
        grid = [{"pid.kp_ma_rad": kp, "pid.kd_ma_s_rad": kd, "pid.ki_ma_rad_s": 50.0}
                for kp in (50.0, 107.0, 200.0, 400.0) for kd in (0.0, 2.0, 5.0)]
        return grid, lambda best: [{**best, "pid.ki_ma_rad_s": ki} for ki in (0.0, 200.0)]
    raise ValueError(f"no tuning procedure for {controller!r}")


def score(summary: dict | None) -> tuple[float, float]:
    if summary is None:
        return (math.inf, math.inf)
    m = summary["metrics"]
    worst = max(m["rmse_ss_rad"])
    return (worst if math.isfinite(worst) else math.inf, sum(m["iater_ss"]))


def tune(controller: str, run: Callable[[str, dict], dict | None], progress=None) -> dict:
    """Run the procedure; ``run(controller, overrides)`` returns a run summary (None when
    it diverged). Returns {"best": overrides, "trials": [...]}."""
    first, second = candidates(controller)
    trials = []

    def trial(over):
        summary = run(controller, over)
        s = score(summary)
        trials.append({"overrides": over, "objective_rad": s[0], "iater_ss_sum": s[1],
                       "rmse_ss_rad": summary["metrics"]["rmse_ss_rad"] if summary else None})
        if progress:
            progress(len(trials) / (len(first) + 2), f"{controller} {len(trials)}")
        return s

    scored = [(trial(o), o) for o in first]
    best_s, best = min(scored, key=lambda x: x[0])
    for over in second(best):
        s = trial(over)
        if s < best_s:
            best_s, best = s, over
    assert len(trials) <= BUDGET
    return {"best": best, "objective_rad": best_s[0], "trials": trials}


def load_tuned() -> dict:
    """The shipped tuned gains: {"adrc": {...}, "pid": {...}, "procedure": {...}}."""
    with open(TUNED_FILE, "rb") as fh:
        return tomllib.load(fh)


def tuned_overrides() -> dict:
    doc = load_tuned()
    return {f"{sec}.{k}": v for sec in ("adrc", "pid") for k, v in doc.get(sec, {}).items()}


def tuned_config(config=None, overrides: dict | None = None):
    """The controller configuration with the tuned baseline gains on top."""
    return load_controller_config(config, {**(overrides or {}), **tuned_overrides()})


def tuning_record() -> dict:
    doc = load_tuned()
    return {"procedure_name": PROCEDURE, "file": str(TUNED_FILE), "procedure": doc.get("procedure", {}),
            "gains": {sec: doc.get(sec, {}) for sec in ("adrc", "pid")}}
