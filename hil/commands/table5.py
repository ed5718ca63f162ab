"""`hdfra-hil table5`: the paper's comparison (3 controllers x 2 conditions).

Prints our metrics beside the paper's Table 5, checks the issue's bars (printed, never
hidden), writes plots like Figures 5-9 and the JSON {"runs": [...], "paper": {...}, ...}.

On the physical plant (the default) it also runs ADRC and PID with the gains of the fair
tuning procedure (hil/paper/baselines.py) beside the paper-gain ones ("tuned_baselines"),
and every controller over the full window with the arm at rest on the reference
("windows": full window from rest beside the t >= 1 s window of the six cases).

With `--plant paper` (the paper's own model) it runs the paper's window and formulas
(hil/paper/mode.py, JSON "paper_mode") and, unless `--no-diagnosis`, says which element of
the printed scheme fails, how, and the measurement (hil/paper/diagnosis.py).
Each case's result is saved as soon as it finishes (``case_<ctrl>_<scenario>.json`` and
its scenario's plots in the output folder, and the --json file with the runs so far,
``"complete": false``): a run stopped half-way keeps every finished case.
"""
from __future__ import annotations

import argparse
import os
import sys

from hdfra_rt.cli_common import write_json
from hdfra_rt.cli_outputs import check_outputs
from hdfra_rt.errors import UserError

from ..harness import run_case
from ..options import (add_common, add_duration, check_capture, check_duration, load_configs, load_safety,
                       split_overrides)
from ..paper.report import check_bars, format_bars, format_table, paper_json, plot_results
from ..progress import Progress

CASES = [(s, c) for s in ("paper-nominal", "paper-disturbed") for c in ("cc", "adrc", "pid")]
REST_SCENARIOS = ("paper-nominal-rest", "paper-disturbed-rest")


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("table5", help="the paper's Table 5: CC vs ADRC vs PID, nominal and disturbed")
    p.add_argument("--json", metavar="PATH", help="write {'runs': [...], 'paper': {...}, ...} ('-' = stdout)")
    add_duration(p)
    p.add_argument("--no-diagnosis", action="store_true",
                   help="--plant paper: skip the runs that say which printed element fails")
    p.add_argument("--six-cases", action="store_true",
                   help="physical plant: only the six cases (no tuned baselines, no full-window runs)")
    add_common(p)
    p.set_defaults(func=run, out=None)


def case_plan(plant, ctrl, args) -> list[tuple[str, str, str, object]]:
    """(scenario, controller, variant, controller config) of every case to run, the six of
    Table 5 first."""
    if getattr(plant, "kind", "physical") == "paper":
        from ..paper.mode import PAPER_CASES

        return [(s, c, "paper-gains", ctrl) for s, c in PAPER_CASES]
    plan = [(s, c, "paper-gains", ctrl) for s, c in CASES]
    if args.six_cases:
        return plan
    from ..paper.baselines import tuned_config

    tuned = tuned_config(args.config, split_overrides(args.set_)[1])
    plan += [(s, c, "tuned", tuned) for s in ("paper-nominal", "paper-disturbed") for c in ("adrc", "pid")]
    for s in REST_SCENARIOS:
        plan += [(s, c, "paper-gains", ctrl) for c in ("cc", "adrc", "pid")]
        plan += [(s, c, "tuned", tuned) for c in ("adrc", "pid")]
    return plan


def run(args: argparse.Namespace) -> int:
    plant, ctrl = load_configs(args)
    safety = load_safety(args)
    duration = check_duration(args.duration)
    out_dir = args.out or os.path.join("out", "table5")
    check_capture(args.capture)
    if args.capture and args.transport == "direct":
        raise UserError("--capture needs a bus transport (virtual or socketcan)")
    check_outputs({"--json": args.json, "--capture": args.capture}, {"--out": out_dir},
                  inputs={"--config": args.config, "--plant": args.plant, "--safety": args.safety})
    plan = case_plan(plant, ctrl, args)
    runs, results, extra, plots_by_scenario = [], {}, [], {}
    bar = Progress("table5", total=len(plan), enabled=not args.no_progress)
    on_bus = args.transport != "direct"
    dbc = None
    if on_bus:
        os.makedirs(out_dir, exist_ok=True)
        # the bus profile's effective DBC (node ids, SYNC as configured): the captures' contract
        prof = ctrl.bus.profile()
        dbc = str(prof.write_dbc(os.path.join(out_dir, f"bus_{prof.name}.dbc")))
    # captures: every case's frames over a bus; in real time only when asked (the capture
    # thread delays 1 % of the SYNCs by ~250 us, docs/hil.md)
    capturing = on_bus and (bool(args.capture) or args.mode != "realtime")
    for i, (scen, ctl, variant, cfg) in enumerate(plan):
        capture = timing_log = None
        name = ctl if variant == "paper-gains" else f"{ctl}-{variant}"
        if on_bus:
            # every frame of every case in candump format, and the loop's timing log
            if capturing:
                root, ext = os.path.splitext(args.capture or os.path.join(out_dir, "capture.log"))
                capture = f"{root}_{name}_{scen}{ext or '.log'}"
            timing_log = os.path.join(out_dir, f"timing_{name}_{scen}.htl")
        result = run_case(ctl, scen, transport=args.transport, mode=args.mode, plant_params=plant,
                          ctrl_cfg=cfg, duration_s=duration, seed=args.seed, channel=args.channel,
                          capture=capture, rt_priority=args.rt_priority, timing_log=timing_log, safety_cfg=safety,
                          progress=lambda f, i=i, s=scen, c=name: bar.update(i + f, f"{c} {s}"))
        if capture:
            result.summary["capture"] = capture
        result.summary["variant"] = variant
        if i < 6:
            runs.append(result.summary)
            results[(scen, ctl)] = result
            plots_by_scenario[scen] = _save_case(scen, ctl, result, results, runs, out_dir, args.json)
        else:
            extra.append(result.summary)
            write_json(os.path.join(out_dir, f"case_{name}_{scen}.json"), result.summary, "--out")
    bar.close()
    reports = _timing_reports(runs + extra, out_dir) if on_bus else []
    plots = [p for paths in plots_by_scenario.values() for p in paths]
    stream = sys.stderr if args.json == "-" else sys.stdout
    if getattr(plant, "kind", "physical") == "paper":
        doc, text = _paper_mode(runs, plant, args, duration)
    else:
        bars = check_bars(runs)
        doc = {"runs": runs, "paper": paper_json(),
               "bars": [{"name": n, "pass": ok, "detail": d} for n, ok, d in bars]}
        text = [format_table(runs), format_bars(bars)]
        if extra:
            more = _fair_comparison(runs, extra)
            doc.update(more)
            text.append(_format_fair(more))
    doc["plots"] = plots
    doc["complete"] = True
    write_json(args.json, doc)
    for block in text:
        print(block, file=stream)
    print(f"plots: {', '.join(plots)}", file=stream)
    note = _command_rate_note(ctrl)
    if note:
        print(note, file=stream)
    if capturing:
        print(f"captures (candump .log, decode with `cantools decode {dbc}`): "
              f"{os.path.join(out_dir, 'capture_*.log')}", file=stream)
    elif on_bus:
        print("captures: none in real time unless --capture is given (a capture delays 1 % of "
              "the SYNCs by ~250 us: docs/hil.md, \"Captures in real time\")", file=stream)
        print(f"timing reports: {', '.join(reports)}", file=stream)
    return 0


def _command_rate_note(ctrl) -> str | None:
    """A profile that sends the valve commands less often than every substep holds the
    baselines back (docs/can.md): say so beside the comparison."""
    prof = ctrl.bus.profile()
    sched = prof.schedule(ctrl.major_period_s, ctrl.substeps)
    msg = prof.require("valve.setpoint", joint=1).message
    every = sched.period_substeps(sched.entry(msg))
    if every <= 1:
        return None
    rate = 1.0 / (every * sched.substep_s)
    return (f"note: bus profile {prof.name} sends the valve commands at {rate:g} Hz, every {every} substeps "
            f"(bus load); CC does not notice, the ADRC baseline's torque loops do (docs/can.md): "
            f"compare controllers with --bus-profile cia-shared (1 kHz)")


def _paper_mode(runs: list[dict], plant, args, duration) -> tuple[dict, list[str]]:
    """The paper's metrics and goal on its own plant, and the diagnosis when it fails."""
    from ..paper.diagnosis import diagnose, format_diagnosis
    from ..paper.mode import FORMULAS, format_paper_table, paper_bars, paper_row

    rows = [paper_row(r) for r in runs]
    bars = paper_bars(rows, "paper_rmse_rad") + paper_bars(rows, "rmse_rad")
    met = all(ok for _, ok, _ in bars[:len(bars) // 2])
    mode = {"window": "0-10 s, arm at rest on the reference at t = 0", "formulas": FORMULAS, "rows": rows,
            "goal_met": met}
    text = [format_paper_table(rows), format_bars(bars)]
    if not met and not args.no_diagnosis:
        bar = Progress("diagnosis", enabled=not args.no_progress)
        mode["diagnosis"] = diagnose(plant, duration, args.config or "paper", progress=bar.update)
        bar.close()
        text.append(format_diagnosis(mode["diagnosis"]))
    doc = {"runs": runs, "paper": paper_json(), "bars": [{"name": n, "pass": ok, "detail": d} for n, ok, d in bars],
           "paper_mode": mode}
    return doc, text


def _fair_comparison(runs: list[dict], extra: list[dict]) -> dict:
    """The tuned baselines beside the paper-gain ones (t >= 1 s, the six cases' start), and
    every controller over the full window with the arm at rest on the reference."""
    from ..paper.baselines import tuning_record

    def row(r, window):
        m = r["metrics"]
        keys = ("rmse_ss_rad", "mae_ss_rad", "iater_ss", "iaocd_ss") if window == "settled" else \
            ("rmse_rad", "mae_rad", "iater", "iaocd")
        return {"scenario": r["scenario"], "controller": r["controller"], "variant": r["variant"],
                **{k: m[k] for k in keys}}

    settled = [r for r in runs + extra if not r["scenario"].endswith("-rest")]
    full = [r for r in extra if r["scenario"].endswith("-rest")]
    return {
        "tuned_baselines": {**tuning_record(), "runs": [r for r in extra if not r["scenario"].endswith("-rest")]},
        "windows": {
            "settled": {"description": "t >= 1 s, arm starting at gamma = 0 (the six cases)",
                        "rows": [row(r, "settled") for r in settled]},
            "full_from_rest": {"description": "0-10 s, arm at rest on the reference at t = 0",
                               "rows": [row(r, "full") for r in full], "runs": full},
        },
    }


def _format_fair(doc: dict) -> str:
    def f3(xs, s):
        return " ".join(f"{x * s:9.3f}" for x in xs)

    lines = [f"Baselines: paper gains and tuned ({doc['tuned_baselines']['procedure_name']}), two windows",
             f"{'case':<18}{'ctrl':<14}{'RMSE_ss x1e-4 (t>=1 s)':<31}{'IATER_ss x1e-3':<31}"
             f"{'RMSE x1e-4 (0-10 s, from rest)':<31}{'IATER x1e-3 (0-10 s)':<31}"]
    full = {(r["scenario"][:-len("-rest")], r["controller"], r["variant"]): r
            for r in doc["windows"]["full_from_rest"]["rows"]}
    for r in doc["windows"]["settled"]["rows"]:
        f = full.get((r["scenario"], r["controller"], r["variant"]))
        name = r["controller"] + ("" if r["variant"] == "paper-gains" else f" ({r['variant']})")
        lines.append(f"{r['scenario']:<18}{name:<14}{f3(r['rmse_ss_rad'], 1e4):<31}{f3(r['iater_ss'], 1e3):<31}"
                     + (f"{f3(f['rmse_rad'], 1e4):<31}{f3(f['iater'], 1e3):<31}" if f else ""))
    return "\n".join(lines)


def _save_case(scen: str, ctl: str, result, results: dict, runs: list[dict], out_dir: str,
               json_path: str | None) -> list[str]:
    """Keep a finished case: its JSON, its scenario's plots with every case finished so
    far, and the --json file with the runs so far. Returns the scenario's plots."""
    write_json(os.path.join(out_dir, f"case_{ctl}_{scen}.json"), result.summary, "--out")
    plots = plot_results({k: r for k, r in results.items() if k[0] == scen}, out_dir)
    if json_path and json_path != "-":
        write_json(json_path, {"runs": runs, "paper": paper_json(), "complete": False})
    return plots


def _timing_reports(runs: list[dict], out_dir: str) -> list[str]:
    """A timing report (text) next to each run's timing log."""
    from hdfra_rt.rt.report import format_text, load_and_analyze

    written = []
    for r in runs:
        log = r.get("timing", {}).get("log")
        if not log or not os.path.exists(log):
            continue
        header, _rec, analysis = load_and_analyze(log)
        path = os.path.splitext(log)[0] + ".txt"
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(format_text(header, analysis, log) + "\n")
        written.append(path)
    return written
