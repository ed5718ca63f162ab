"""`hdfra-hil tune`: gains chosen on training cases, judged on held-out cases.

The tune spec names a sweep spec (the distribution of arms, trajectories, seeds, frame
loss) and the gains to search. Two disjoint case sets are drawn from that sweep with
its sampler: ``train_points`` (seed ``(sweep seed, tune seed, 0)``) and
``holdout_points`` (``(..., 1)``). Optuna's TPE sampler (seeded; docs/decisions.md says
why not scipy.optimize) proposes gains; each trial runs the training cases in parallel
on the cluster and scores them:

    case score = mean over joints of RMSE_ss (rad); a case that errors scores error_score_rad
    objective  = 95th percentile of the case scores + trip_penalty_rad x failure rate

The shipped gains are trial 0 when they lie in the search box (so the best trial is at
least as good as them on training). Then the best gains and the shipped ones both run
the held-out cases, which played no part in the choice. Outputs in DIR:

    tuned_controller.toml   the full controller config with the tuned gains
                            (``hdfra-hil run --config DIR/tuned_controller.toml``)
    report.json, report.md  shipped vs tuned on both sets (objective, p50/p95 per joint,
                            failure rate), the gains, the trials
    trials.parquet          one row per trial: gains, objective, p95, failure rate
    cases.parquet           every case run (set, config, trial, and the sweep's columns)
"""
from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from hdfra_rt.cli_common import write_json

from . import overrides as ov
from .runner import JOINTS, rules_dict, run_row, warm_up
from .sampling import inputs_hash, plan, point_overrides
from .spec import TuneSpec, base_value


def case_sets(spec: TuneSpec) -> tuple[list[dict], list[dict]]:
    s = spec.sweep
    common = dict(controllers=(spec.controller,), duration_s=spec.duration_s)
    train = plan(s, points=spec.train_points, seed=(s.seed, spec.seed, 0), **common)
    holdout = plan(s, points=spec.holdout_points, seed=(s.seed, spec.seed, 1), case_offset=len(train), **common)
    return train, holdout


def shipped_values(spec: TuneSpec) -> dict:
    """Each gain's value in the shipped config (1.0 for a relative gain)."""
    out = {}
    for g in spec.gains:
        if g.relative:
            out[g.name] = 1.0
            continue
        v = base_value(g.keys[0], spec.sweep.plant_file, spec.sweep.config_file)
        out[g.name] = float(v[g.index] if g.index is not None else v)
    return out


def with_gains(rows: list[dict], spec: TuneSpec, values: dict | None) -> list[dict]:
    """The rows with the gains' controller overrides merged in (None: shipped gains)."""
    if values is None:
        return [dict(r) for r in rows]
    gains = point_overrides(spec.gains, [values[g.name] for g in spec.gains], spec.sweep.plant_file,
                            spec.sweep.config_file)["controller"]
    out = []
    for r in rows:
        over = ov.loads(r["overrides"])
        over["controller"] = {**over["controller"], **gains}
        row = dict(r, overrides=ov.dumps(over))
        row["inputs_hash"] = inputs_hash(row)
        out.append(row)
    return out


def score(rows: list[dict], spec: TuneSpec) -> dict:
    """The objective of a set of finished rows, and what it is made of."""
    s = []
    for r in rows:
        m = np.mean([r[f"rmse_ss_rad_{j}"] for j in JOINTS])
        s.append(m if r["status"] == "ok" and math.isfinite(m) else spec.error_score_rad)
    s = np.asarray(s)
    rate = float(np.mean([bool(r["failed"]) for r in rows]))
    ok = [r for r in rows if r["status"] == "ok"]
    rmse = np.array([[r[f"rmse_ss_rad_{j}"] for j in JOINTS] for r in ok]) if ok else np.zeros((0, 3))
    p95 = float(np.percentile(s, 95))
    return {
        "objective": p95 + spec.trip_penalty_rad * rate,
        "p95_case_score_rad": p95,
        "failure_rate": rate,
        "failures": int(sum(bool(r["failed"]) for r in rows)),
        "cases": len(rows),
        "rmse_ss_rad_p50": [float(x) for x in np.median(rmse, axis=0)] if len(rmse) else None,
        "rmse_ss_rad_p95": [float(x) for x in np.percentile(rmse, 95, axis=0)] if len(rmse) else None,
    }


def _evaluate(client, rows: list[dict], rules: dict, tag: str) -> list[dict]:
    keys = [f"hdfra-tune-{tag}-{r['case']}-{r['inputs_hash']}" for r in rows]
    futures = client.map(run_row, rows, rules=rules, key=keys)
    out = client.gather(futures)
    return sorted(out, key=lambda r: r["case"])


def run_tune(spec: TuneSpec, out_dir: str, *, workers: int | None = None, scheduler: str | None = None,
             progress: bool = True) -> dict:
    import optuna
    import pandas as pd

    from ..progress import Progress
    from .cluster import describe, open_client

    t0 = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    rules = rules_dict(spec.sweep.failure)
    train, holdout = case_sets(spec)
    shipped = shipped_values(spec)
    in_box = all(g.low <= shipped[g.name] <= g.high for g in spec.gains)
    trials_rows: list[dict] = []
    case_rows: list[dict] = []
    bar = Progress(f"tune {spec.controller}", total=spec.trials, enabled=progress)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with open_client(workers, scheduler) as client:
        client.run(warm_up)
        cluster = describe(client)

        def objective(trial: "optuna.Trial") -> float:
            values = {g.name: trial.suggest_float(g.name, g.low, g.high, log=g.distribution == "loguniform")
                      for g in spec.gains}
            rows = _evaluate(client, with_gains(train, spec, values), rules, f"t{trial.number}")
            sc = score(rows, spec)
            trials_rows.append({"trial": trial.number, **values, **{k: v for k, v in sc.items()
                                                                     if not isinstance(v, list)}})
            case_rows.extend(dict(r, set="train", config=f"trial {trial.number}", trial=trial.number) for r in rows)
            pd.DataFrame(trials_rows).to_parquet(os.path.join(out_dir, "trials.parquet"), index=False)
            bar.update(trial.number + 1, f"best {min(t['objective'] for t in trials_rows):.3e}")
            return sc["objective"]

        study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=spec.seed))
        if in_box:
            study.enqueue_trial(shipped)
        study.optimize(objective, n_trials=spec.trials)
        bar.close()
        best = dict(study.best_trial.params)
        best_number = study.best_trial.number
        train_tuned = [r for r in case_rows if r["trial"] == best_number]
        if in_box:
            train_shipped = [r for r in case_rows if r["trial"] == 0]
        else:
            train_shipped = _evaluate(client, with_gains(train, spec, None), rules, "shipped-train")
            case_rows.extend(dict(r, set="train", config="shipped", trial=-1) for r in train_shipped)
        hold_shipped = _evaluate(client, with_gains(holdout, spec, None), rules, "shipped-holdout")
        hold_tuned = _evaluate(client, with_gains(holdout, spec, best), rules, "tuned-holdout")
    case_rows.extend(dict(r, set="holdout", config="shipped", trial=-1) for r in hold_shipped)
    case_rows.extend(dict(r, set="holdout", config="tuned", trial=best_number) for r in hold_tuned)
    pd.DataFrame(case_rows).to_parquet(os.path.join(out_dir, "cases.parquet"), index=False)

    toml_path = os.path.join(out_dir, "tuned_controller.toml")
    tuned_over = ov.loads(with_gains(train[:1], spec, best)[0]["overrides"])["controller"]
    write_controller_toml(toml_path, spec, tuned_over, best, best_number)
    report = {
        "spec": spec.source,
        "sweep": spec.sweep.source,
        "controller": spec.controller,
        "optimizer": "optuna TPESampler",
        "objective": "p95 over cases of the mean-over-joints RMSE_ss (rad) + trip_penalty_rad x failure rate",
        "trip_penalty_rad": spec.trip_penalty_rad,
        "error_score_rad": spec.error_score_rad,
        "duration_s": spec.duration_s,
        "train_cases": len(train), "holdout_cases": len(holdout),
        "trials": spec.trials, "best_trial": best_number, "shipped_was_trial_0": in_box,
        "gains": {g.name: {"keys": list(g.keys), "index": g.index, "relative": g.relative, "low": g.low,
                           "high": g.high, "log": g.distribution == "loguniform",
                           "shipped": shipped[g.name], "tuned": best[g.name]} for g in spec.gains},
        "train": {"shipped": score(train_shipped, spec), "tuned": score(train_tuned, spec)},
        "holdout": {"shipped": score(hold_shipped, spec), "tuned": score(hold_tuned, spec)},
        "tuned_config": toml_path,
        "cluster": cluster,
        "wall_s": time.perf_counter() - t0,
    }
    write_json(os.path.join(out_dir, "report.json"), report)
    with open(os.path.join(out_dir, "report.md"), "w", encoding="utf-8") as fh:
        fh.write(format_report(report) + "\n")
    return report


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_controller_toml(path: str, spec: TuneSpec, controller_overrides: dict, best: dict, trial: int) -> None:
    """The full controller config (base file + tuned keys) as TOML; checked by loading it."""
    from hdfra_rt.config.controller import load_controller_config

    cfg = load_controller_config(spec.sweep.config_file or None, controller_overrides)
    values = dict(cfg.values)
    lines = [f"# hdfra controller configuration tuned by `hdfra-hil tune {spec.source}` (trial {trial}).",
             "# Tuned: " + ", ".join(f"{k} = {v!r}" for k, v in best.items()) + ".",
             f"# Base: {spec.sweep.config_file or 'the packaged hdfra_rt/config/controller.toml'}; "
             "load with `hdfra-hil run --config FILE`.", ""]
    section = None
    for key in sorted(values, key=lambda k: (k.rpartition(".")[0], k)):      # one table per section
        head, _, leaf = key.rpartition(".")
        if head != section:
            if section is not None:
                lines.append("")
            lines.append(f"[{head}]")
            section = head
        mark = "   # tuned" if key in controller_overrides else ""
        lines.append(f"{leaf} = {_toml_value(values[key])}{mark}")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    back = load_controller_config(path)
    if dict(back.values) != values:
        raise RuntimeError(f"{path} does not load back to the tuned configuration")


def format_report(r: dict) -> str:
    def row(name, s):
        p95 = " ".join(f"{x:.2e}" for x in s["rmse_ss_rad_p95"]) if s["rmse_ss_rad_p95"] else "-"
        p50 = " ".join(f"{x:.2e}" for x in s["rmse_ss_rad_p50"]) if s["rmse_ss_rad_p50"] else "-"
        return (f"| {name} | {s['objective']:.3e} | {s['p95_case_score_rad']:.3e} | {s['failure_rate'] * 100:.1f} % "
                f"| {p50} | {p95} |")

    lines = [f"# Tuning {r['controller'].upper()}: {r['trials']} trials on {r['train_cases']} training cases, "
             f"judged on {r['holdout_cases']} held-out cases", "",
             f"Objective: {r['objective']} (trip penalty {r['trip_penalty_rad']:g} rad). Best trial {r['best_trial']}.",
             "", "| gain | shipped | tuned | range |", "|---|---|---|---|"]
    for name, g in r["gains"].items():
        target = ", ".join(g["keys"]) + ("" if g["index"] is None else f"[{g['index']}]")
        scale = ", x shipped" if g["relative"] else ""
        log = " (log)" if g["log"] else ""
        lines.append(f"| {name} ({target}{scale}) | {g['shipped']:.4g} | {g['tuned']:.4g} | "
                     f"{g['low']:g} .. {g['high']:g}{log} |")
    lines += ["", "| set, gains | objective | p95 case score [rad] | failed | RMSE_ss p50 J1 J2 J3 [rad] | "
                  "RMSE_ss p95 J1 J2 J3 [rad] |", "|---|---|---|---|---|---|"]
    for s in ("train", "holdout"):
        for c in ("shipped", "tuned"):
            lines.append(row(f"{s}, {c}", r[s][c]))
    lines += ["", f"Tuned config: `{r['tuned_config']}`."]
    return "\n".join(lines)
