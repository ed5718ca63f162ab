"""Which element of the paper's printed scheme fails on the paper's own plant, how, and the
measurement behind it (issue 16, item 3).

Starting from the scheme as printed (hdfra_rt/config/paper_table4.toml), the elements are
replaced one after the other, cumulatively, by the smallest change that makes each work
(each replacement is the shipped controller's form or value). Every step runs CC, ADRC and
PID on the paper plant, nominal, over the paper's window, and splits CC's error into the
TD's own error (TD output minus the trajectory) and the law's (arm minus TD output) at the
SRS instants: an element that fails shows as the part of the error its replacement removes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core.diag import diag_slices

from ..harness import run_case
from .mode import GOAL_RAD

SCENARIO = "paper-nominal-rest"


@dataclass(frozen=True)
class Element:
    name: str
    printed: str            # what the paper prints
    repair: str             # what replaces it
    overrides: dict = field(default_factory=dict)
    controllers: tuple = ("cc", "adrc", "pid")


SRS_SHIPPED = {"srs.beta_s": 0.0667, "srs.k1": 1.3, "srs.k_linear_1_s2": 350.0, "srs.boundary_layer": 1e-4}

ELEMENTS = (
    Element("td_speed", "TD speed factor delta = 0.0025 read as fhan's r (eq. 36, Table 4)",
            "r = 50 rad/s^2 on every joint (the trajectory needs |v''| <= 4 rad/s^2)",
            {"td.r_rad_s2": [50.0, 50.0, 50.0]}, ("cc", "adrc")),
    Element("td_form", "TD of eq. 35 on the reference position alone (a plain fhan on a moving target)",
            "fhan on the reference's own error with the analytic v', v'' fed forward (the shipped TD form)",
            {"td.form": "feedforward"}, ("cc", "adrc")),
    Element("td_filter", "fhan's filter factor h0 = T = 10 ms (eq. 36): fhan switches branch every few "
            "samples and its acceleration, the law's feed-forward, chatters with it",
            "h0 = 0.1 s (the shipped filter factor)", {"td.h0_s": 0.1}, ("cc", "adrc")),
    Element("aftsm_gains", "AFTSM gains of Table 4: beta = 5, k1 = 0.01, k2 = 0.02, k3 = 0.05, sgn(s), "
            "no linear reaching term (eqs. 41-47)",
            "the shipped SRS gains: beta = 1/15, k1 = 1.3, tanh boundary 1e-4, k_lin = 350 1/s^2",
            SRS_SHIPPED, ("cc",)),
    Element("pid_derivative", "PID Kd = 10 A s/rad sampled at 10 ms: on eq. 15's velocity-source joints "
            "the derivative loop gain per sample is (C/B) Kd = 8.7 > 1",
            "Kd = 0 (PI with the printed Kp, Ki)", {"pid.kd_ma_s_rad": 0.0}, ("pid",)),
)


def error_split(result, substeps: int) -> dict:
    """RMS of the TD's own error (TD output - trajectory) and of the law's (arm - TD
    output) per joint, at the SRS instants (where the TD output is computed)."""
    sl = diag_slices()
    k = np.arange(1, result.t.size)
    k = k[k % substeps == (1 if substeps > 1 else 0)]
    xd = result.diag[k, sl["xd"]]
    gd = result.gamma_d[k - 1]          # gamma_d[i] and gamma[i] are at t = (i + 1) h
    g = result.gamma[k - 1]
    return {"td_error_rms_rad": [float(x) for x in np.sqrt(np.mean((xd - gd) ** 2, axis=0))],
            "law_error_rms_rad": [float(x) for x in np.sqrt(np.mean((g - xd) ** 2, axis=0))]}


def _metrics(summary):
    m = summary["metrics"]
    return {k: m[k] for k in ("mae_rad", "rmse_rad", "iater", "iaocd", "rmse_ss_rad")}


def diagnose(plant_params, duration_s=None, base: str = "paper", progress=None) -> dict:
    """Run the cumulative chain; returns {"rows": [...], "verdict": [...], ...}."""
    overrides: dict = {}
    rows = []
    latest: dict = {}
    steps = [Element("printed", "the scheme as printed", "-", {})] + list(ELEMENTS)
    total = sum(len(e.controllers) if e.name != "printed" else 3 for e in steps)
    done = 0
    for el in steps:
        overrides = {**overrides, **el.overrides}
        cfg = load_controller_config(base, overrides)
        runs = {}
        for ctl in (("cc", "adrc", "pid") if el.name == "printed" else el.controllers):
            res = run_case(ctl, SCENARIO, plant_params=plant_params, ctrl_cfg=cfg, duration_s=duration_s)
            runs[ctl] = {**_metrics(res.summary), **error_split(res, cfg.substeps)}
            done += 1
            if progress:
                progress(done / total, f"{el.name} {ctl}")
        latest.update(runs)
        rows.append({"step": el.name, "printed": el.printed, "repair": el.repair, "changed": dict(el.overrides),
                     "runs": runs, "latest": {c: dict(v) for c, v in latest.items()}})
    return {"scenario": SCENARIO, "rows": rows, "verdict": verdict(rows),
            "goal_met_after_repairs": bool(all(x <= GOAL_RAD for x in latest["cc"]["mae_rad"])),
            "after_repairs": latest}


def verdict(rows: list[dict]) -> list[dict]:
    """Each replaced element: the error of the controllers it touches before and after
    (paper-RMSE, max over joints). It fails where its replacement divides that by >= 2;
    "worse" where the replacement alone multiplies it by >= 2 (the element then hid a
    failure of a later one), "neutral" otherwise."""
    out = []
    for prev, row in zip(rows, rows[1:]):
        for ctl, after in row["runs"].items():
            before = prev["latest"][ctl]
            b, a = max(before["mae_rad"]), max(after["mae_rad"])
            item = {"element": row["step"], "controller": ctl, "printed": row["printed"], "repair": row["repair"],
                    "paper_rmse_before_rad": before["mae_rad"], "paper_rmse_after_rad": after["mae_rad"],
                    "factor": b / a if a > 0 else float("inf"), "fails": bool(b >= 2.0 * a),
                    "effect": "fails" if b >= 2.0 * a else ("worse" if a >= 2.0 * b else "neutral")}
            if ctl == "cc":
                item["td_error_rms_before_rad"] = before["td_error_rms_rad"]
                item["law_error_rms_before_rad"] = before["law_error_rms_rad"]
                item["td_error_rms_after_rad"] = after["td_error_rms_rad"]
                item["law_error_rms_after_rad"] = after["law_error_rms_rad"]
            out.append(item)
    return out


def format_diagnosis(diag: dict) -> str:
    def f3(xs):
        return " ".join(f"{x:.2e}" for x in xs)

    lines = [f"Which element fails (cumulative replacements, {diag['scenario']}, paper-RMSE per joint, rad):"]
    for v in diag["verdict"]:
        tag = {"fails": "FAILS", "worse": "worse", "neutral": "-    "}[v["effect"]]
        line = (f"  [{tag}] {v['element']:<15}{v['controller']:<5} {f3(v['paper_rmse_before_rad'])} -> "
                f"{f3(v['paper_rmse_after_rad'])} (x{v['factor']:.3g})")
        if "td_error_rms_before_rad" in v:
            line += (f"; TD error {f3(v['td_error_rms_before_rad'])} -> {f3(v['td_error_rms_after_rad'])}, "
                     f"law error {f3(v['law_error_rms_before_rad'])} -> {f3(v['law_error_rms_after_rad'])}")
        lines.append(line)
        lines.append(f"          printed: {v['printed']}; replaced by: {v['repair']}")
    after = diag["after_repairs"]
    lines.append("  after every replacement: " + "; ".join(
        f"{c.upper()} {f3(m['mae_rad'])}" for c, m in after.items()))
    lines.append(f"  goal CC paper-RMSE <= {GOAL_RAD:g} rad on every joint after the replacements: "
                 f"{'met' if diag['goal_met_after_repairs'] else 'NOT met'}")
    return "\n".join(lines)
