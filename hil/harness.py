"""One entry point for a closed-loop case over any transport (direct, virtual, socketcan).

Everything a case can refuse is refused here, before any simulation: the transport's
options (faults, captures and timing logs need a bus), faults that would never act
within the run, and a reference the arm cannot follow (hil/feasibility.py). The
feasibility figures and warnings go into the result (``reference``).
"""
from __future__ import annotations

import sys

from hdfra_rt.errors import UserError

from .scenarios import get_scenario
from .transports.direct import run_direct


def check_faults(faults, transport: str, duration_s: float, ctrl_cfg=None):
    """Parse the --fault specs against the run's bus profile; refuse them where they
    cannot act: on the direct transport every kind but ``drop`` (loss of device TPDOs)
    and the device-level ones (hil.transports.direct.direct_faults), and any fault with an
    onset after the end of the run."""
    if not faults:
        return []
    from hdfra_rt.config.controller import load_controller_config

    from .rig.faults import parse_faults
    from .transports.direct import direct_faults

    profile = (ctrl_cfg or load_controller_config()).bus.profile()
    parsed = direct_faults(faults, profile) if transport == "direct" else parse_faults(faults, profile)
    for f in parsed:
        if f.onset_s >= duration_s:
            raise UserError(f"--fault {f.spec!r}: onset {f.onset_s:g} s is not within the run "
                            f"(--duration {duration_s:g} s)")
    return parsed


def prepare_reference(trajectory, scenario, plant_params, ctrl_cfg, duration_s: float, safety_cfg=None) -> dict:
    """Tabulate the reference as the runs will and check the arm can follow it."""
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.reference import reference_table

    from .feasibility import check_reference
    from .plant.params import load_plant_params

    ctrl_cfg = ctrl_cfg or load_controller_config()
    h = ctrl_cfg.substep_s
    table = reference_table(trajectory or scenario.trajectory, duration_s + 2 * h, h)
    return check_reference(table, h, plant_params or load_plant_params(), safety_cfg)


def run_case(controller: str, scenario_name: str, *, transport: str = "direct", mode: str = "lockstep",
             plant_params=None, ctrl_cfg=None, trajectory=None, duration_s=None, seed: int = 0,
             channel: str | None = None, capture: str | None = None, rt_priority: int | None = None,
             faults=None, progress=None, timing_log: str | None = None, engine: str = "auto", safety_cfg=None):
    scenario = get_scenario(scenario_name, seed)
    if getattr(plant_params, "kind", "physical") == "paper":
        return _run_paper_plant(controller, scenario, transport, mode, plant_params, ctrl_cfg, trajectory,
                                duration_s, capture, faults, progress)
    duration = float(duration_s if duration_s is not None else scenario.duration_s)
    if transport == "direct":
        if mode != "lockstep":
            raise UserError("--transport direct runs in lockstep only (there is no clock to follow)")
        if capture:
            raise UserError("--capture needs a bus transport (virtual or socketcan)")
        if timing_log:
            raise UserError("--timing-log needs a bus transport (virtual or socketcan): the direct transport "
                            "has no real-time loop")
    check_faults(faults, transport, duration, ctrl_cfg)
    reference = prepare_reference(trajectory, scenario, plant_params, ctrl_cfg, duration, safety_cfg)
    for w in reference["warnings"]:
        print(f"warning: --trajectory: {w}", file=sys.stderr)
    if transport == "direct":
        result = run_direct(controller, scenario, plant_params, ctrl_cfg, trajectory, duration_s, progress=progress,
                            faults=faults, engine=engine)
    else:
        try:
            from .transports.bus import run_bus
        except ImportError as exc:  # pragma: no cover - shipped together
            raise UserError(f"bus transport unavailable: {exc}") from None
        result = run_bus(controller, scenario, transport=transport, mode=mode, plant_params=plant_params,
                         ctrl_cfg=ctrl_cfg, trajectory=trajectory, duration_s=duration_s, channel=channel,
                         capture=capture, rt_priority=rt_priority, faults=faults, progress=progress,
                         timing_log=timing_log, safety_cfg=safety_cfg)
    result.summary["reference"] = reference
    return result


def _run_paper_plant(controller, scenario, transport, mode, plant_params, ctrl_cfg, trajectory, duration_s,
                     capture, faults, progress):
    """The paper's own plant runs in-process with ideal sensors and actuators only: its
    valve currents are micro- to amperes of eq. 15 flow current (C = 4.9e10 N m/(A s)),
    which the bus contract's 10 uA setpoint resolution cannot carry (docs/model.md)."""
    if transport != "direct":
        raise UserError(f"--plant paper runs over --transport direct only: eq. 15's currents (C = "
                        f"{plant_params.eq15()['C']:.3g} N m/(A s), holding torques need micro-amperes) cannot "
                        f"be carried by the DBC's 10 uA valve setpoints, so --transport {transport} would not "
                        "be the paper's model")
    if mode != "lockstep":
        raise UserError("--transport direct runs in lockstep only (there is no clock to follow)")
    if capture or faults:
        raise UserError("--capture and --fault need a bus transport; the paper plant has none")
    from .transports.ideal import run_direct_ideal

    return run_direct_ideal(controller, scenario, plant_params, ctrl_cfg, trajectory, duration_s, progress=progress)
