"""`hdfra-hil plant --bus SPEC --mode lockstep|realtime --scenario NAME [--bus-profile NAME]
[--config FILE] [--commissioned] ...`.

Runs the plant simulator (physics + the ten device firmware models) on a CAN bus until
the controller stops sending SYNC (``--sync-timeout``), ``--duration`` elapses, or
Ctrl-C / SIGTERM; the ground truth is saved to ``--truth`` in every case. On
``socketcan:vcan0`` this is the separate plant process; on ``virtual:...`` it must run
in the controller's process (python-can's virtual bus is in-process only), e.g. from a
thread (tests do exactly that with ``hil.cli.main``).

The devices speak the bus profile ``--bus-profile`` (default: the configuration's
``bus.profile``, "cia"); ``--config`` is the controller's configuration, whose [bus] table
sets the node ids and the SYNC counter of the profile (what the controller will send) and,
with ``--commissioned``, what the devices hold at power-on (its commissioning plan, as if
stored in the devices). Without ``--commissioned`` the devices start with their EDS
defaults and wait for a master to configure them over SDO.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from hdfra_rt.cli_common import write_json
from hdfra_rt.cli_outputs import check_outputs
from hdfra_rt.cli_types import number, seed
from hdfra_rt.errors import NotReadyError, UserError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "plant",
        help="run the plant simulator (physics + device models) on a CAN bus",
        description="Simulate the arm and its field devices (valve amplifiers, encoders, pressure "
                    "transducers, strain-gauge node) on a CAN bus in a bus profile (CiA 301/406/408 "
                    "devices answering SDO and sending PDOs as configured, or the E2E firmware), "
                    "answering the controller's SYNC with the frames of the profile's DBC.",
    )
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="bus spec, e.g. socketcan:vcan0 or virtual:hdfra (in-process only)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: one substep per SYNC (deterministic); realtime: wall clock")
    p.add_argument("--scenario", default="paper-nominal", metavar="NAME",
                   help="scenario (hil.scenarios; default paper-nominal)")
    p.add_argument("--seed", type=seed, default=0, help="noise seed of the devices (and the scenario)")
    p.add_argument("--duration", type=number(0.0, 86400.0, lo_open=True, unit="s"), default=None, metavar="S",
                   help="stop after S simulated seconds (lockstep) or wall seconds (realtime)")
    p.add_argument("--plant", metavar="FILE", help="plant parameter file (default hil/plant/default_plant.toml)")
    p.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override one plant parameter (repeatable)")
    p.add_argument("--truth", metavar="PATH", help="save the ground truth here (.npz)")
    p.add_argument("--substeps", type=number(1, 100, integer=True), default=10, metavar="N",
                   help="substeps per major cycle (default 10)")
    p.add_argument("--major-period-ms", type=number(0.1, 1000.0, unit="ms"), default=10.0, metavar="MS",
                   help="major cycle period (default 10 ms)")
    p.add_argument("--sync-timeout", type=number(0.0, 3600.0, lo_open=True, unit="s"), default=2.0, metavar="S",
                   help="exit when no SYNC arrived for S seconds of wall time (default 2)")
    p.add_argument("--start-timeout", type=number(0.0, 86400.0, lo_open=True, unit="s"), default=None, metavar="S",
                   help="fail (exit 3) if the first SYNC does not arrive within S seconds (default: wait)")
    p.add_argument("--bus-profile", metavar="NAME", default=None,
                   help="bus profile of the devices: cia (CiA 301/406/408) or hdfra-e2e "
                        "(default: the configuration's bus.profile)")
    p.add_argument("--config", metavar="FILE",
                   help="controller configuration TOML whose [bus] table sets node ids, SYNC counter "
                        "and the commissioning plan (default: packaged)")
    p.add_argument("--commissioned", action="store_true",
                   help="devices power on commissioned (the configuration's plan applied, as if stored); "
                        "default: EDS defaults, configured by the master over SDO")
    p.add_argument("--capture", metavar="PATH", help="log every frame (candump .log, .asc, .blf by suffix)")
    p.add_argument("--json", metavar="PATH", help="write the run summary as JSON ('-' = stdout)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hdfra_rt.can.profile import load_profile
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.config.schema import parse_set_option
    from hil.plant.params import load_plant_params
    from hil.rig.plant_sim import PlantSimulator, get_scenario

    if args.substeps < 1 or not args.major_period_ms > 0:
        raise UserError("--substeps must be >= 1 and --major-period-ms > 0")
    if args.duration is not None and not args.duration > 0:
        raise UserError("--duration must be > 0")
    overrides = dict(parse_set_option(s) for s in args.set_)
    params = load_plant_params(args.plant, overrides or None)
    if getattr(params, "kind", "physical") == "paper":
        raise UserError("--plant paper cannot be a bus plant: eq. 15's currents are below the DBC's 10 uA "
                        "setpoint resolution (run it with --transport direct)")
    from hil.options import check_substep

    check_substep(params, args.major_period_ms / 1000.0 / args.substeps, "--major-period-ms / --substeps",
                  "hdfra-hil plant")
    scenario = get_scenario(args.scenario, args.seed)
    if args.capture:
        from hil.options import check_capture

        check_capture(args.capture)
    check_outputs({"--json": args.json, "--truth": args.truth, "--capture": args.capture},
                  inputs={"--plant": args.plant, "--config": args.config})
    bus_settings = load_controller_config(args.config).bus
    profile = bus_settings.profile(load_profile(args.bus_profile).name if args.bus_profile else None)
    sim = PlantSimulator(args.bus, params, scenario, args.mode, args.seed,
                         bus_profile=profile, bus_settings=bus_settings, commissioned=args.commissioned,
                         major_period_s=args.major_period_ms / 1000.0, substeps=args.substeps,
                         duration_s=args.duration, sync_timeout_s=args.sync_timeout,
                         start_timeout_s=args.start_timeout, record_frames=False,
                         capture=args.capture, truth_path=args.truth)
    restore = _install_sigterm(sim)
    try:
        summary = sim.run()
    except KeyboardInterrupt:
        sim.close()                     # run() already saved the truth on its way out
        summary = dict(sim.summary, end_reason="interrupted")
    finally:
        restore()
    if not args.quiet and summary.get("end_reason") != "no SYNC":
        print(f"plant {summary['mode']} ({summary['bus_profile']}): {summary['syncs']} SYNCs, {summary['sim_time_s']:.3f} s simulated in "
              f"{summary['wall_s']:.2f} s, {summary['frames_sent']} frames sent, {summary['frames_received']} "
              f"received, end: {summary['end_reason']}, valves {'/'.join(summary['valve_states'])}"
              + (f", truth {args.truth}" if args.truth else ""), file=sys.stderr)
    write_json(args.json, summary)
    if summary.get("end_reason") == "no SYNC":
        # the summary and the truth are written; the start itself failed
        raise NotReadyError(f"no SYNC from a controller on {args.bus} within --start-timeout "
                            f"{args.start_timeout:g} s: is the controller running on that bus?")
    return 0


def _install_sigterm(sim):
    """SIGTERM stops the loop (the truth is saved on the way out). Only the main thread
    may install handlers; elsewhere (tests running the command in a thread) skip."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = signal.getsignal(signal.SIGTERM)

    def handler(signum, frame):  # noqa: ARG001
        # no locks here: when a multi-threaded controller dies, the kernel sends the
        # parent-death SIGTERM once per reparenting, so this can run again inside itself
        sim.end_reason = "SIGTERM"
        sim.stop()

    signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, old)
