"""`hdfra-rt run --bus SPEC --config FILE [--duration S] [--timing-log PATH] ...`: the
controller on a bus, as deployed (docs/deploy.md).

The controller worker is plugged in through one hook, imported lazily:

    hdfra_rt.controller_worker.make_controller_worker(bus, config, schedule) -> worker

(`bus`: an open python-can bus; `config`: the --config path; `schedule`:
hdfra_rt.rt.schedule.Schedule). The worker is a compiled hdfra_rt.rt.loop.CycleWorker
or a Python object with io_and_step(); see hdfra_rt/rt/__init__.py. Until that module
exists, `run` fails with a clear error; `--worker synthetic` (SYNC + drain only, no
setpoints) checks the timing of a deployment without the controller.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import traceback
from typing import Any

from ..cli_outputs import check_input_file, check_outputs, expand_time_pattern
from ..cli_types import number
from ..errors import DeviceError, UserError

CONTROLLER_HOOK = ("hdfra_rt.controller_worker", "make_controller_worker")
MAX_DURATION_S = 366 * 86400.0     # a year: the loop's counters and the log stay far from overflow
BOOT_STATUS_EVERY_S = 10.0         # journal; 2 s on a terminal


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run", help="run the controller on a CAN bus in the real-time loop",
        description="Run the fixed-step loop (major cycle + fast substeps, SYNC at every substep) "
                    "with the controller worker on a CAN bus. SIGINT/SIGTERM stop it cleanly: "
                    "safe state, NMT stop, timing log flushed and closed.")
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="python-can bus: INTERFACE:CHANNEL[,key=value...], e.g. socketcan:can0, "
                        "virtual:hil0")
    p.add_argument("--config", metavar="FILE", help="controller configuration (TOML), e.g. /etc/hdfra/controller.toml")
    p.add_argument("--safety", metavar="FILE",
                   help="safety supervisor thresholds and limits (TOML), e.g. /etc/hdfra/safety.toml "
                        "(default: the packaged safety.toml; docs/safety.md)")
    p.add_argument("--duration", type=number(0.0, MAX_DURATION_S, lo_open=True, unit="s"), metavar="S",
                   help="stop after S seconds (default: until SIGINT/SIGTERM)")
    p.add_argument("--timing-log", metavar="PATH",
                   help="write the per-substep timing log here (.htl); strftime fields are expanded "
                        "(timing-%%Y%%m%%d-%%H%%M%%S.htl: one log per start)")
    p.add_argument("--boot-timeout", type=number(0.0, 86400.0, unit="s"), default=None, metavar="S",
                   help="wait at most S seconds for every device to show itself before commissioning "
                        "(boot-up, heartbeat or an SDO answer; default $HDFRA_BOOT_TIMEOUT_S, else "
                        "bus.boot_timeout_s; 0 = wait forever, with a status line); a timeout exits with code 3")
    p.add_argument("--rt-priority", type=number(integer=True), metavar="N", help="SCHED_FIFO priority 1..99 of the loop thread")
    p.add_argument("--cpu", type=number(0, integer=True), metavar="K",
                   help="pin the loop thread to CPU K (isolate it: docs/deploy.md)")
    p.add_argument("--mlock", action="store_true", help="mlockall(MCL_CURRENT|MCL_FUTURE)")
    p.add_argument("--require-rt", action="store_true",
                   help="refuse to run if --rt-priority/--cpu/--mlock cannot be applied (default: warn)")
    p.add_argument("--spin-us", type=number(0.0, 1e6, unit="us"), default=150.0, metavar="US",
                   help="busy-wait tail before each deadline (default 150 us; 0 = sleep only)")
    p.add_argument("--substeps", type=number(1, 100, integer=True), default=10, metavar="N",
                   help="fast substeps per major cycle (default 10)")
    p.add_argument("--major-period-ms", type=number(0.1, 1000.0, unit="ms"), default=10.0, metavar="MS",
                   help="major cycle (default 10 ms)")
    p.add_argument("--worker", choices=("controller", "synthetic"), default="controller",
                   help="controller (default) or synthetic: SYNC + drain only, for timing bring-up")
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                   help="progress line on stderr (auto: on; a line every 10 s when not a terminal)")
    p.set_defaults(func=run)


def open_bus(spec: str) -> Any:
    """INTERFACE:CHANNEL[,key=value...] -> bus. Uses the CAN package's adapter
    (hdfra_rt.can.bus.open_bus -> CanBus: send/drain/shutdown, counters) when present,
    else a plain python-can bus."""
    try:
        mod = importlib.import_module("hdfra_rt.can.bus")
        opener = getattr(mod, "open_bus", None)
    except ImportError:
        opener = None
    if opener is not None:
        return opener(spec)
    if ":" not in spec:
        raise UserError(f"--bus {spec!r}: expected INTERFACE:CHANNEL, e.g. socketcan:can0")
    interface, rest = spec.split(":", 1)
    parts = rest.split(",")
    channel = parts[0]
    kwargs: dict[str, Any] = {}
    for kv in parts[1:]:
        if "=" not in kv:
            raise UserError(f"--bus {spec!r}: option {kv!r} is not key=value")
        k, v = kv.split("=", 1)
        kwargs[k] = int(v) if v.isdigit() else v
    try:
        import can

        return can.Bus(interface=interface, channel=channel, **kwargs)
    except ImportError as exc:
        raise DeviceError(f"python-can is not installed ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - python-can raises many types
        raise DeviceError(f"cannot open bus {spec!r}: {type(exc).__name__}: {exc}") from None


def load_controller_hook() -> Any:
    module_name, func_name = CONTROLLER_HOOK
    try:
        mod = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise UserError(
                f"the controller worker is not available: {module_name} does not exist yet "
                f"(it must define {func_name}(bus, config, schedule)); use --worker synthetic "
                "to check the loop timing on this machine") from None
        raise
    fn = getattr(mod, func_name, None)
    if fn is None:
        raise UserError(f"the controller worker is not available: {module_name} has no {func_name}()")
    return fn


def _make_controller(make_worker: Any, bus: Any, args: argparse.Namespace, schedule: Any,
                     safety: Any = None) -> Any:
    """The controller hook with the boot wait of --boot-timeout (0: forever, a status
    line on stderr meanwhile), for a hook that takes it (the packaged one does; the
    hook contract of docs/deploy.md is (bus, config, schedule)); ``safety``: the
    SafetyConfig loaded from --safety, for a hook that takes it."""
    params = inspect.signature(make_worker).parameters
    extra = {"safety": safety} if safety is not None else {}
    if extra and "safety" not in params:
        raise UserError("--safety: this controller hook takes no safety configuration")
    if "boot_timeout_s" not in params:
        return make_worker(bus, args.config, schedule, **extra)
    every = 2.0 if sys.stderr.isatty() else BOOT_STATUS_EVERY_S

    def status(line: str) -> None:
        limit = ("--boot-timeout 0: waiting until they do" if args.boot_timeout == 0
                 else f"--boot-timeout {args.boot_timeout if args.boot_timeout is not None else 'default'}")
        print(f"{line} ({limit})", file=sys.stderr, flush=True)

    return make_worker(bus, args.config, schedule, boot_timeout_s=args.boot_timeout, boot_status=status,
                       boot_status_every_s=every, **extra)


def run(args: argparse.Namespace) -> int:
    from ..rt.rtsettings import RtSettings
    from ..rt.runtime import Runtime
    from ..rt.schedule import Schedule

    schedule = Schedule.from_ms(args.major_period_ms, args.substeps, args.spin_us)
    settings = RtSettings(priority=args.rt_priority, cpu=args.cpu, mlock=args.mlock,
                          require_rt=args.require_rt)
    settings.validate()
    safety = None
    if args.worker == "controller":
        make_worker = load_controller_hook()
        if not args.config:
            raise UserError("--config FILE is required with the controller worker")
        check_input_file("--config", args.config)
        if args.safety:
            from ..safety.config import load_safety_config

            check_input_file("--safety", args.safety)
            safety = load_safety_config(args.safety)     # every problem before the bus opens
        else:
            print("warning: no --safety: the packaged safety.toml is in force (limits of the simulated arm; "
                  "a real arm needs its own, docs/safety.md \"Configuration\")", file=sys.stderr)
    elif args.safety:
        raise UserError("--safety: the synthetic worker has no supervisor")
    timing_log = expand_time_pattern(args.timing_log)
    check_outputs({"--timing-log": timing_log}, inputs={"--config": args.config, "--safety": args.safety})
    bus = open_bus(args.bus)
    try:
        if args.worker == "controller":
            factory = lambda s: _make_controller(make_worker, bus, args, s, safety)  # noqa: E731
        else:
            def factory(s: Schedule) -> Any:
                from ..bench.workers import SyntheticWorker

                raw = getattr(bus, "bus", bus)  # hdfra_rt.can.bus.CanBus wraps the python-can bus
                return SyntheticWorker(raw, busy_us=0.0, plant_bus=None, respond=0, send_setpoints=False)
        progress = {"auto": True, "on": True, "off": False}[args.progress]
        rt = Runtime(schedule, factory, settings=settings, timing_log=timing_log,
                     duration_s=args.duration, progress=progress,
                     extra_header={"bus": args.bus, "config": args.config, "safety": args.safety,
                                   "worker_kind": args.worker})
        try:
            result = rt.run()
        except UserError:
            raise
        except Exception as exc:  # noqa: BLE001 - the log is closed, the safe state sent
            if args.debug:
                traceback.print_exc()
            print(f"error: the worker failed: {type(exc).__name__}: {exc} "
                  f"(safe state sent, timing log closed)", file=sys.stderr)
            return 1
    finally:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
    print(f"stopped: {result.stop_reason}" + (f" ({result.signal})" if result.signal else "")
          + f"; {result.records} substeps, {result.overruns} overruns ({result.skipped_periods} skipped), "
          f"{result.records_lost} records lost"
          + (f"; safe stop failed: {result.safe_stop_error}" if result.safe_stop_error else "")
          + (f"; timing log {result.timing_log}" if result.timing_log else ""), file=sys.stderr)
    if result.safe_stop_error:
        return 1
    return result.exit_code
