"""One entry point for a closed-loop case over any transport (direct, virtual, socketcan)."""
from __future__ import annotations

from hdfra_rt.errors import UserError

from .closed_loop import run_direct
from .scenarios import get_scenario


def run_case(controller: str, scenario_name: str, *, transport: str = "direct", mode: str = "lockstep",
             plant_params=None, ctrl_cfg=None, trajectory=None, duration_s=None, seed: int = 0,
             channel: str | None = None, capture: str | None = None, rt_priority: int | None = None,
             faults=None, progress=None, timing_log: str | None = None, engine: str = "auto"):
    scenario = get_scenario(scenario_name, seed)
    if getattr(plant_params, "kind", "physical") == "paper":
        return _run_paper_plant(controller, scenario, transport, mode, plant_params, ctrl_cfg, trajectory,
                                duration_s, capture, faults, progress)
    if transport == "direct":
        if mode != "lockstep":
            raise UserError("--transport direct runs in lockstep only (there is no clock to follow)")
        if capture:
            raise UserError("--capture needs a bus transport (virtual or socketcan)")
        return run_direct(controller, scenario, plant_params, ctrl_cfg, trajectory, duration_s, progress=progress,
                          faults=faults, engine=engine)
    try:
        from .bus_harness import run_bus
    except ImportError as exc:  # pragma: no cover - shipped together
        raise UserError(f"bus transport unavailable: {exc}") from None
    return run_bus(controller, scenario, transport=transport, mode=mode, plant_params=plant_params,
                   ctrl_cfg=ctrl_cfg, trajectory=trajectory, duration_s=duration_s, channel=channel,
                   capture=capture, rt_priority=rt_priority, faults=faults, progress=progress,
                   timing_log=timing_log)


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
    from .ideal_loop import run_direct_ideal

    return run_direct_ideal(controller, scenario, plant_params, ctrl_cfg, trajectory, duration_s, progress=progress)
