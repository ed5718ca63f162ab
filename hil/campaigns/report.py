"""What a sweep's table says: per controller the failure rate (by criterion), the
distribution of RMSE_ss per joint (median, 95th percentile, worst), the worst cases
with their inputs, paired comparisons between controllers on the same points, and the
sensitivity of RMSE_ss to each parameter (Spearman rank correlation over the cases that
ran). Written as DIR/summary.json; ``format_summary`` prints the table of it.

Percentiles and correlations use the cases with finite metrics (status "ok"); errors
count as failures and are listed. Everything here is computed from the Parquet table,
so it can be recomputed from any results table (``summarise(pandas.read_parquet(...))``).
"""
from __future__ import annotations

import math

import numpy as np

from hdfra_rt.cli_common import write_json

from .runner import CRITERIA, JOINTS

WORST_N = 5


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _per_joint(values, fn) -> list:
    return [_f(fn(values[:, j])) if len(values) else None for j in range(values.shape[1])]


def controller_stats(df, params: list[str]) -> dict:
    """Failure rate, RMSE_ss distribution and worst cases of one controller's rows."""
    ok = df[df["status"] == "ok"]
    rmse = ok[[f"rmse_ss_rad_{j}" for j in JOINTS]].to_numpy(float)
    maxe = ok[[f"max_abs_error_ss_rad_{j}" for j in JOINTS]].to_numpy(float)
    n = len(df)
    by = {c: int(df["trips"].str.split(",").apply(lambda t, c=c: c in t).sum()) for c in CRITERIA}
    worst_score = df[[f"rmse_ss_rad_{j}" for j in JOINTS]].max(axis=1).fillna(np.inf)
    worst = df.assign(_score=worst_score).sort_values(["_score", "case"], ascending=[False, True]).head(WORST_N)
    inputs = ["case", "point", "scenario", "trajectory", "seed", *params]
    return {
        "cases": n,
        "errors": int((df["status"] != "ok").sum()),
        "failures": int(df["failed"].sum()),
        "failure_rate": float(df["failed"].mean()) if n else None,
        "failures_by_criterion": {c: v for c, v in by.items() if v},
        "rmse_ss_rad": {"p50": _per_joint(rmse, np.median), "p95": _per_joint(rmse, lambda x: np.percentile(x, 95)),
                        "max": _per_joint(rmse, np.max), "mean": _per_joint(rmse, np.mean)},
        "max_abs_error_ss_rad_p95": _per_joint(maxe, lambda x: np.percentile(x, 95)),
        "worst_cases": [
            {**{k: (r[k].item() if hasattr(r[k], "item") else r[k]) for k in inputs},
             "rmse_ss_rad": [_f(r[f"rmse_ss_rad_{j}"]) for j in JOINTS], "failure": r["failure"],
             "error": r["error"]}
            for _, r in worst.iterrows()],
    }


def sensitivity(df, params: list[str]) -> dict:
    """Spearman rho of RMSE_ss (per joint) with each parameter, per controller."""
    from scipy.stats import spearmanr

    out = {}
    for c, g in df[df["status"] == "ok"].groupby("controller", sort=False):
        out[c] = {}
        for p in params:
            x = g[p].to_numpy(float)
            out[c][p] = {}
            for j in JOINTS:
                y = g[f"rmse_ss_rad_{j}"].to_numpy(float)
                rho = spearmanr(x, y).statistic if len(x) > 2 and np.ptp(x) > 0 and np.ptp(y) > 0 else math.nan
                out[c][p][j] = _f(rho)
    return out


def paired(df, controllers: list[str]) -> dict:
    """On the same points: how often the first controller's mean RMSE_ss beats the other's."""
    if "cc" not in controllers:
        return {}
    score = df.assign(_m=df[[f"rmse_ss_rad_{j}" for j in JOINTS]].mean(axis=1)).pivot_table(
        index="point", columns="controller", values="_m")
    out = {}
    for other in controllers:
        if other == "cc" or other not in score:
            continue
        both = score[["cc", other]].dropna()
        out[f"cc_better_than_{other}"] = _f((both["cc"] < both[other]).mean()) if len(both) else None
        out[f"points_compared_{other}"] = int(len(both))
    return out


def summarise(df, spec, run: dict) -> dict:
    params = [p.name for p in spec.parameters]
    controllers = list(spec.controllers)
    by_controller = {c: controller_stats(df[df["controller"] == c], params) for c in controllers
                     if len(df) and (df["controller"] == c).any()}
    per_worker = {}
    if len(df):
        per_worker = df.groupby("worker_pid")["worker_peak_rss_mb"].max()
    summary = {
        "spec": spec.source,
        "complete": len(df) == spec.cases,
        "cases": spec.cases,
        "finished": int(len(df)),
        "points": spec.points,
        "controllers": controllers,
        "sampling": {"method": spec.method, "seed": spec.seed},
        "failure_rules": run.get("rules") or {},
        "by_controller": by_controller,
        "paired": paired(df, controllers) if len(df) else {},
        "sensitivity": sensitivity(df, params) if len(df) and params else {},
        "run": {
            "cases_run": run["run"], "cases_skipped": run["skipped"], "lost": run["lost"],
            "interrupted": run["interrupted"], "cluster": run.get("cluster", {}),
            "wall_s": run["wall_s"], "cluster_start_s": run["cluster_start_s"], "run_wall_s": run["run_wall_s"],
            "cases_per_s": run["cases_per_s"],
            "case_wall_s_mean": _f(df["wall_s"].mean()) if len(df) else None,
            "case_cpu_s_mean": _f(df["cpu_s"].mean()) if len(df) and "cpu_s" in df else None,
            "memory_per_worker_mb": {"max": _f(max(per_worker.values)) if len(per_worker) else None,
                                     "mean": _f(np.mean(per_worker.values)) if len(per_worker) else None,
                                     "workers_seen": int(len(per_worker))},
        },
    }
    return summary


def write_summary(summary: dict, out_dir: str) -> None:
    import os

    write_json(os.path.join(out_dir, "summary.json"), summary)


def format_summary(s: dict) -> str:
    lines = [f"{s['finished']} of {s['cases']} cases ({s['points']} points x {len(s['controllers'])} controllers)"]
    lines.append(f"  {'controller':<11}{'failed':>8}{'rate':>8}   RMSE_ss p50 [rad] (J1 J2 J3)        "
                 "RMSE_ss p95 [rad] (J1 J2 J3)")
    for c, st in s["by_controller"].items():
        def fmt(v):
            return " ".join(f"{x:.2e}" if x is not None else "   -    " for x in v)
        lines.append(f"  {c:<11}{st['failures']:>8}{(st['failure_rate'] or 0) * 100:>7.1f}%   "
                     f"{fmt(st['rmse_ss_rad']['p50'])}   {fmt(st['rmse_ss_rad']['p95'])}")
        if st["failures_by_criterion"]:
            lines.append(f"  {'':<11}  failures by criterion: " +
                         ", ".join(f"{k} {v}" for k, v in st["failures_by_criterion"].items()))
    for k, v in s.get("paired", {}).items():
        if k.startswith("cc_better_than_") and v is not None:
            lines.append(f"  CC's mean RMSE_ss below {k.rsplit('_', 1)[-1].upper()}'s on {v * 100:.0f} % of the points")
    r = s["run"]
    if r["cases_run"]:
        mem = r["memory_per_worker_mb"]
        lines.append(f"  ran {r['cases_run']} cases ({r['cases_skipped']} already done) on "
                     f"{r['cluster'].get('workers', '?')} workers in {r['run_wall_s']:.1f} s "
                     f"({r['cases_per_s']:.2f} cases/s; cluster start {r['cluster_start_s']:.1f} s); "
                     f"peak memory per worker {mem['max']:.0f} MB")
        if r.get("case_cpu_s_mean") is not None:
            lines.append(f"  per case: {r['case_wall_s_mean']:.2f} s wall, {r['case_cpu_s_mean']:.2f} s CPU (mean)")
    elif r["cases_skipped"]:
        lines.append(f"  nothing to run: all {r['cases_skipped']} cases were already in the folder")
    if r["lost"]:
        lines.append(f"  lost: {len(r['lost'])} cases (rerun to retry)")
    return "\n".join(lines)
