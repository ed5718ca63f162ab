"""`hdfra-rt bench [--json PATH] [--section codec|core|loop ...] [--quick]`.

Aggregates the benchmark sections, each provided by a function imported lazily:
codec: hdfra_rt.bench_codec.run_codec_section() (every bus profile), core: hdfra_rt.bench_core.run_core_bench(),
loop: hdfra_rt.rt.bench_loop.run_loop_bench(). A missing or failing section is
reported as {"error": "..."} without failing the others. JSON: {"codec": {...},
"core": {...}, "loop": {...}}.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import traceback
from typing import Any

from ..cli_common import write_json
from ..cli_types import number

SECTIONS = {
    "codec": ("hdfra_rt.bench_codec", "run_codec_section"),
    "core": ("hdfra_rt.bench_core", "run_core_bench"),
    "loop": ("hdfra_rt.rt.bench_loop", "run_loop_bench"),
}


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="benchmarks: codec, control core, real-time loop (vs cyclictest)")
    p.add_argument("--json", metavar="PATH", help="write the nested results as JSON ('-' = stdout)")
    p.add_argument("--section", action="append", choices=list(SECTIONS),
                   help="run only this section (repeatable; default: all)")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test, CI)")
    g = p.add_argument_group("loop section")
    g.add_argument("--cycles", type=number(1, 10_000_000, integer=True), default=None, help="loop cycles (default 10000 = 10 s; --quick 1000)")
    g.add_argument("--rt-priority", type=number(0, 99, integer=True), default=80, metavar="N",
                   help="SCHED_FIFO priority of the loop and of cyclictest (default 80; 0 = none)")
    g.add_argument("--cpu", type=number(0, integer=True), default=None, metavar="K", help="pin the loop and cyclictest to CPU K")
    g.add_argument("--spin-us", type=number(0.0, 1e6, unit="us"), default=150.0, metavar="US", help="spin tail (default 150 us)")
    g.add_argument("--busy-us", type=number(0.0, 1e6, unit="us"), default=8.0, metavar="US",
                   help="compiled work per substep of the synthetic worker (default 8 us)")
    g.add_argument("--period-us", type=number(10, 1_000_000, integer=True), default=1000, metavar="US", help="substep period (default 1000)")
    g.add_argument("--no-cyclictest", action="store_true", help="do not run cyclictest")
    g.add_argument("--no-mlock", action="store_true", help="do not mlockall")
    g.add_argument("--require-rt", action="store_true", help="fail if the RT settings are not permitted")
    g.add_argument("--timing-log", metavar="PATH", help="also write the loop's timing log")
    p.set_defaults(func=run)


def _call(fn: Any, **kwargs: Any) -> Any:
    """Pass only the keyword arguments the section function accepts."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return fn(**kwargs)
    return fn(**{k: v for k, v in kwargs.items() if k in params})


def run_section(name: str, args: argparse.Namespace) -> dict:
    module_name, func_name = SECTIONS[name]
    try:
        module = importlib.import_module(module_name)
        fn = getattr(module, func_name)
    except Exception as exc:  # noqa: BLE001 - a missing section degrades to an error entry
        return {"error": f"section unavailable: {type(exc).__name__}: {exc}"}
    kwargs: dict[str, Any] = {"quick": args.quick}
    if name == "loop":
        kwargs = {
            "cycles": args.cycles or (1000 if args.quick else 10_000),
            "priority": args.rt_priority or None,
            "spin_us": args.spin_us,
            "cpu": args.cpu,
            "period_us": args.period_us,
            "busy_us": args.busy_us,
            "cyclictest": not args.no_cyclictest,
            "timing_log": args.timing_log,
            "mlock": not args.no_mlock,
            "require_rt": args.require_rt,
        }
    try:
        result = _call(fn, **kwargs)
    except Exception as exc:  # noqa: BLE001
        if getattr(args, "debug", False):
            traceback.print_exc()
        return {"error": f"{type(exc).__name__}: {exc}"}
    return result if isinstance(result, dict) else {"result": result}


def _print_section(name: str, res: dict) -> None:
    print(f"[{name}]")
    if "error" in res and len(res) == 1:
        print(f"  error: {res['error']}")
        return
    if name == "loop":
        _print_loop(res)
        return
    for key, val in _flatten(res):
        print(f"  {key} = {val}")


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(_flatten(v, f"{prefix}{k}."))
        else:
            out.append((f"{prefix}{k}", v))
    return out


def _row(label: str, s: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:9.2f}"  # noqa: E731
    return f"  {label:<22}" + "".join(f(s.get(k)) for k in ("p50", "p99", "p999", "max"))


def _print_loop(r: dict) -> None:
    ra = r.get("rt_applied", {})
    print(f"  {r['cycles']} cycles of {r['period_us']} us, spin {r['spin_us']} us, worker "
          f"{r.get('worker', 'synthetic')}; SCHED_FIFO {ra.get('sched_fifo') or 'no'}, cpu {ra.get('affinity') or 'any'}, "
          f"mlockall {'yes' if ra.get('mlockall') else 'no'}")
    for w in ra.get("warnings") or []:
        print(f"  warning: {w}")
    print(f"  {'[us]':<22}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
    print(_row("wake latency", r["wake_latency_us"]))
    print(_row("timer latency", r["timer_latency_us"]))
    print(_row("bus drained", r["drain_us"]))
    print(_row("compute", r["compute_us"]))
    print(_row("cycle busy", r["busy_cycle_us"]))
    print(_row("period jitter", r["period_jitter_us"]))
    ct = r.get("cyclictest") or {}
    if ct.get("p99") is not None:
        print(_row("cyclictest", ct))
    print(f"  overruns {r['overruns']} (skipped {r['skipped_periods']}), records lost {r['records_lost']}")
    print(f"  compute p99.9 = {100 * r['compute_p999_fraction_of_period']:.2f} % of the substep (target <= 10 %)")
    if r.get("p99_ratio") is not None:
        print(f"  p99 ratio (ours / cyclictest) = {r['p99_ratio']:.4f} (target <= 1); "
              f"timer-only ratio {r.get('timer_p99_ratio')}")
    elif ct.get("available") is False:
        print("  cyclictest not installed (apt-get install rt-tests): p99 ratio n/a")
    elif ct.get("error"):
        print(f"  cyclictest failed: {ct['error']}")


def run(args: argparse.Namespace) -> int:
    from ..cli_outputs import check_outputs

    check_outputs({"--json": args.json, "--timing-log": args.timing_log})
    names = args.section or list(SECTIONS)
    results: dict[str, Any] = {}
    for name in dict.fromkeys(names):
        print(f"running {name} bench ...", file=sys.stderr, flush=True)
        results[name] = run_section(name, args)
        _print_section(name, results[name])
    write_json(args.json, results)
    return 0
