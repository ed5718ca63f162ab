"""`hdfra-rt bench [--json PATH] [--section codec|core|loop ...] [--quick]`
[--repeat N] [--bus unixcan|socketcan:IFACE|virtual] [--compare-python-path]`.

Aggregates the benchmark sections, each provided by a function imported lazily:
codec: hdfra_rt.bench.codec.run_codec_section() (every bus profile), core: hdfra_rt.bench.core.run_core_bench(),
loop: hdfra_rt.bench.loop.run_loop_bench(). A missing or failing section is
reported as {"error": "..."} without failing the others. JSON: {"codec": {...},
"core": {...}, "loop": {...}}.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from ..bench import sections
from ..cli_common import write_json
from ..cli_types import number
from ..errors import UserError

SECTIONS = {
    "codec": ("hdfra_rt.bench.codec", "run_codec_section"),
    "core": ("hdfra_rt.bench.core", "run_core_bench"),
    "loop": ("hdfra_rt.bench.loop", "run_loop_bench"),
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
    g.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run the loop bench N times (each with its cyclictest); report each run and the median")
    g.add_argument("--bus", default="unixcan", metavar="SPEC",
                   help="unixcan (default: a private local pair), socketcan:IFACE (e.g. vcan0 in the guest) "
                        "or virtual[:CHANNEL] (python-can path only)")
    g.add_argument("--path", choices=("raw", "python-can"), default=None,
                   help="the controller endpoint's frame I/O (default: raw on a socket, python-can on virtual)")
    g.add_argument("--compare-python-path", action="store_true",
                   help="also run the same worker over the python-can path in each repeat "
                        "(loop.python_path_p999_ratio = its compute p99.9 / the raw path's), and today's "
                        "Python worker on the same bus (loop.python_worker)")
    g.add_argument("--loop-worker", choices=("frame-replay", "python-replay", "node"), default="frame-replay",
                   help="frame-replay: the compiled worker on the frame I/O interface (default); "
                        "python-replay: the Python worker on python-can messages; node: the deployed "
                        "ControllerNode on its FrameIO against stand-in devices")
    p.set_defaults(func=run)


def run_section(name: str, args: argparse.Namespace) -> dict:
    module_name, func_name = SECTIONS[name]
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
            "bus": args.bus,
            "path": args.path,
            "repeat": args.repeat,
            "compare_python_path": args.compare_python_path,
            "worker": args.loop_worker,
            "log": lambda text: print(text, file=sys.stderr, flush=True),
        }
    return sections.run_section(module_name, func_name, kwargs, debug=getattr(args, "debug", False))


def _print_section(name: str, res: dict) -> None:
    print(f"[{name}]")
    if sections.print_if_error(res):
        return
    if name == "loop":
        _print_loop(res)
        return
    for key, val in sections.flatten(res):
        print(f"  {key} = {val}")


def _row(label: str, s: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:9.2f}"  # noqa: E731
    return f"  {label:<22}" + "".join(f(s.get(k)) for k in ("p50", "p99", "p999", "max"))


def _print_loop(r: dict) -> None:
    runs = r.get("runs") or [r]
    if len(runs) > 1:
        for i, run in enumerate(runs):
            print(f"  run {i + 1}/{len(runs)}:")
            _print_one_loop(run, "    ")
        m = r["median"]
        print(f"  median of {len(runs)}: compute p99.9 {m['compute_p999_us']:.2f} us, overruns "
              f"{m['overruns_per_10k']:g} / 10,000, wake p99 {m['wake_p99_us']:.2f} us / cyclictest p99 "
              + ("-" if m["cyclictest_p99_us"] is None else f"{m['cyclictest_p99_us']:g} us")
              + ("" if m["p99_ratio"] is None else f" (ratio {m['p99_ratio']:.4f})"))
    else:
        _print_one_loop(r, "  ")
    t = r.get("targets_median") or {}
    if t:
        print("  targets (median): compute p99.9 <= 100 us: " + _yes(t.get("compute_p999_le_100us"))
              + "; overruns <= 1 / 10,000: " + _yes(t.get("overruns_le_1_per_10k"))
              + "; wake p99 / cyclictest p99 <= 1: " + _yes(t.get("p99_ratio_le_1")))
    for key, title in (("python_path", "python-can path, same worker"),
                       ("python_worker", "today's Python worker over python-can")):
        v = r.get(key)
        if not v:
            continue
        print(f"  {title} ({v['median']['runs']} run(s)):")
        for i, run in enumerate(v["runs"]):
            print(f"   run {i + 1}:")
            _print_one_loop(run, "    ")
        print(f"  {title} / raw, p99.9 (medians): compute {r[key + '_p999_ratio']}, "
              f"bus drained {r[key + '_drain_p999_ratio']}, cycle busy {r[key + '_busy_p999_ratio']}")


def _yes(v) -> str:
    return "n/a" if v is None else ("met" if v else "NOT met")


def _print_one_loop(r: dict, ind: str) -> None:
    ra = r.get("rt_applied", {})
    print(f"{ind}{r['cycles']} cycles of {r['period_us']} us, spin {r['spin_us']} us, worker "
          f"{r.get('worker', 'synthetic')} over {r.get('bus', 'virtual')} ({r.get('path', 'python-can')} path); "
          f"SCHED_FIFO {ra.get('sched_fifo') or 'no'}, cpu {ra.get('affinity') or 'any'}, "
          f"mlockall {'yes' if ra.get('mlockall') else 'no'}")
    for w in ra.get("warnings") or []:
        print(f"{ind}warning: {w}")
    print(f"{ind}{'[us]':<22}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
    print(ind + _row("wake latency", r["wake_latency_us"])[2:])
    print(ind + _row("timer latency", r["timer_latency_us"])[2:])
    print(ind + _row("bus drained", r["drain_us"])[2:])
    print(ind + _row("compute", r["compute_us"])[2:])
    print(ind + _row("cycle busy", r["busy_cycle_us"])[2:])
    print(ind + _row("period jitter", r["period_jitter_us"])[2:])
    ct = r.get("cyclictest") or {}
    if ct.get("p99") is not None:
        print(ind + _row("cyclictest", ct)[2:])
    print(f"{ind}overruns {r['overruns']} (skipped {r['skipped_periods']}), records lost {r['records_lost']}")
    fio = r.get("frame_io")
    if fio:
        print(f"{ind}frames: tx {fio['tx_frames']} (buffer full {fio['tx_buffer_full']}, errors {fio['tx_errors']}), "
              f"rx {fio['rx_frames']} (error frames {fio['rx_error_frames']}, kernel drops {fio['rx_kernel_drops']})")
    print(f"{ind}compute p99.9 = {100 * r['compute_p999_fraction_of_period']:.2f} % of the substep (target <= 10 %)")
    if r.get("p99_ratio") is not None:
        print(f"{ind}p99 ratio (ours / cyclictest) = {r['p99_ratio']:.4f} (target <= 1); "
              f"timer-only ratio {r.get('timer_p99_ratio')}")
    elif ct.get("available") is False:
        print(f"{ind}cyclictest not installed (apt-get install rt-tests): p99 ratio n/a")
    elif ct.get("error"):
        print(f"{ind}cyclictest failed: {ct['error']}")


def run(args: argparse.Namespace) -> int:
    from ..cli_outputs import check_outputs

    check_outputs({"--json": args.json, "--timing-log": args.timing_log})
    if args.repeat < 1:
        raise UserError(f"--repeat {args.repeat}: must be >= 1")
    if args.bus.split(":", 1)[0] not in ("unixcan", "socketcan", "virtual") or \
            (args.bus.startswith("socketcan") and ":" not in args.bus):
        raise UserError(f"--bus {args.bus}: expected unixcan, socketcan:IFACE or virtual[:CHANNEL]")
    if args.compare_python_path and (args.bus.startswith("virtual") or args.path == "python-can"
                                     or args.loop_worker == "python-replay"):
        raise UserError("--compare-python-path needs the raw path of the frame-replay or node worker: "
                        "--bus unixcan or socketcan:IFACE")
    names = args.section or list(SECTIONS)
    results: dict[str, Any] = {}
    for name in dict.fromkeys(names):
        print(f"running {name} bench ...", file=sys.stderr, flush=True)
        results[name] = run_section(name, args)
        _print_section(name, results[name])
    write_json(args.json, results)
    return 0
