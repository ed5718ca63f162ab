"""`hdfra-rt bus-load [--bus-profile NAME] [--config FILE]`: frames per second and
worst-case bus load of a bus profile's schedule, with every profile side by side."""
from __future__ import annotations

import argparse

from ..cli_common import write_json
from ..cli_outputs import check_outputs
from ..cli_types import number
from ..errors import UserError


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "bus-load",
        help="frames/s and worst-case (bit-stuffed) CAN bus load of the bus schedule",
        description="Print, for a bus profile's schedule (the [[schedule]] of can_dbc/<profile>.toml, "
                    "ids and lengths from its DBC, set up by the controller configuration's [bus] "
                    "table), every cyclic frame with its rate, the total frames per second and the "
                    "worst-case bus load with bit stuffing at 1 Mbit/s and 500 kbit/s (and at "
                    "--bitrate), then the same totals of every profile side by side.",
    )
    p.add_argument("--bitrate", type=number(integer=True), default=None, metavar="N",
                   help="also report the load at N bit/s")
    p.add_argument("--major-period-ms", type=number(0.1, 1000.0, unit="ms"), default=None, metavar="MS",
                   help="major cycle period in ms (default 10)")
    p.add_argument("--substeps", type=number(1, 100, integer=True), default=None, metavar="N",
                   help="fast substeps per major cycle (default 10)")
    p.add_argument("--bus-profile", default=None, metavar="NAME",
                   help="bus profile (default: the configuration's [bus] profile, cia)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="controller configuration ([bus] and [schedule]; default: the packaged one)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the report as JSON ('-' = stdout)")
    p.add_argument("--quiet", action="store_true", help="no table, only the JSON (with --json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..can.profile import list_profiles
    from ..config.controller import load_controller_config

    if args.bitrate is not None and not 10_000 <= args.bitrate <= 8_000_000:
        raise UserError(f"--bitrate {args.bitrate}: expected 10000..8000000 bit/s")
    check_outputs({"--json": args.json}, inputs={"--config": args.config})
    cfg = load_controller_config(args.config)
    major = cfg.major_period_s if args.major_period_ms is None else args.major_period_ms / 1000.0
    substeps = cfg.substeps if args.substeps is None else args.substeps
    bus = cfg.bus
    chosen = bus.profile(args.bus_profile)
    rep = chosen.schedule(major, substeps).report(args.bitrate)
    rep["profile"] = chosen.name
    rep["sync_counter_overflow"] = chosen.sync_counter_overflow
    rep["profiles"] = {}
    for name in list_profiles():
        prof = chosen if name == chosen.name else bus.profile(name)
        r = rep if prof is chosen else prof.schedule(major, substeps).report(args.bitrate)
        rep["profiles"][name] = {k: r[k] for k in ("frames_per_s", "bits_per_s", "load_1mbit", "load_500kbit",
                                                   "within_budget_1mbit", "peak_substep")}
        rep["profiles"][name]["sync_counter_overflow"] = prof.sync_counter_overflow
    if not args.quiet:
        print(format_report(rep))
    write_json(args.json, rep)
    return 0


def format_report(rep: dict) -> str:
    lines = [
        f"bus profile {rep.get('profile', '?')}: major cycle {rep['major_period_s'] * 1e3:g} ms, "
        f"{rep['substeps']} substeps of {rep['substep_s'] * 1e3:g} ms, SYNC "
        + (f"with a counter 1..{rep['sync_counter_overflow']}" if rep.get("sync_counter_overflow") else "without counter"),
        f"worst-case frame length: {rep['stuffed_bits_formula']} bits (11-bit id, with bit stuffing)",
        "",
        f"{'frame':<22} {'id':>5}  {'sender':<11} {'dlc':>3} {'bits':>4}  {'trigger':<7} "
        f"{'rate':<17} {'phase':>5} {'frames/s':>9} {'kbit/s':>8}",
    ]
    for r in rep["frames"]:
        phase = "" if r["phase"] is None else str(r["phase"])
        lines.append(
            f"{r['message']:<22} 0x{r['id']:03X}  {r['sender']:<11} {r['dlc']:>3} {r['bits']:>4}  "
            f"{r['trigger']:<7} {r['every']:<17} {phase:>5} {r['frames_per_s']:>9.1f} "
            f"{r['bits_per_s'] / 1e3:>8.2f}")
    pk = rep["peak_substep"]
    lines += [
        "",
        f"total: {rep['frames_per_s']:.1f} frames/s, {rep['bits_per_s'] / 1e3:.2f} kbit/s worst case",
        f"bus load at 1 Mbit/s:   {rep['load_1mbit'] * 100:6.2f} %  (budget {rep['budget'] * 100:.0f} %: "
        f"{'OK' if rep['within_budget_1mbit'] else 'OVER'})",
        f"bus load at 500 kbit/s: {rep['load_500kbit'] * 100:6.2f} %",
    ]
    if "load_at_bitrate" in rep:
        lines.append(f"bus load at {rep['bitrate']} bit/s: {rep['load_at_bitrate'] * 100:6.2f} %")
    lines += [
        f"busiest substep: #{pk['index']} with {pk['bits']} bits = {pk['fraction_of_substep_1mbit'] * 100:.0f} % "
        f"of a substep at 1 Mbit/s ({pk['fraction_of_substep_500kbit'] * 100:.0f} % at 500 kbit/s); "
        f"timer frames add up to {pk['timer_frames_burst_bits']} bits if they coincide",
        "event frames (not in the figure): " + ", ".join(rep["event_frames"]),
    ]
    if rep.get("profiles"):
        lines += ["", f"{'profile':<12} {'frames/s':>9} {'load 1 Mbit/s':>14} {'load 500 kbit/s':>16} "
                      f"{'busiest substep':>16}"]
        for name, r in rep["profiles"].items():
            lines.append(f"{name:<12} {r['frames_per_s']:>9.1f} {r['load_1mbit'] * 100:>13.1f}% "
                         f"{r['load_500kbit'] * 100:>15.1f}% {r['peak_substep']['fraction_of_substep_1mbit'] * 100:>15.0f}%")
    return "\n".join(lines)
