"""One case of a campaign, from its row: run it, measure it, judge it.

``run_row(row, rules)`` needs nothing but the row's input columns (controller,
scenario, trajectory, seed, duration, transport, plant/config files, the override
mapping) and the failure rules, so any row of a results table can be run again and
gives the same outcome (run facts aside: wall times, worker pid and memory). It never
raises for a case that goes wrong: a non-finite plant or a refused input becomes a row
with ``status = "error"``, which counts as a failure.

Failure criteria, in the order ``failure`` names the first one met (``trips`` lists all):

  nonfinite   the plant state or the controller's input/output became non-finite
  limits      a true joint angle left the safety config's position limits
  saturation  a valve current stayed at its limit longer than ``saturation_max_s``
  tracking    a joint's steady-state error exceeded ``max_abs_error_ss_rad``
  safety      (bus transports) the safety supervisor tripped
  error       the case could not run (message in ``error``)
"""
from __future__ import annotations

import math
import os
import resource
import time

import numpy as np

from . import overrides as ov

METRICS = ("rmse_ss_rad", "mae_ss_rad", "max_abs_error_ss_rad", "iater_ss", "iaocd_ss", "rmse_rad")
JOINTS = ("j1", "j2", "j3")
#: columns that describe how a case ran, not what it gave: they differ between runs
RUN_FACTS = ("wall_s", "cpu_s", "loop_wall_s", "worker_pid", "worker_peak_rss_mb")
CRITERIA = ("nonfinite", "limits", "saturation", "tracking", "safety", "error")


def default_rules() -> dict:
    from .spec import FailureRules

    return rules_dict(FailureRules())


def rules_dict(rules) -> dict:
    """The failure rules as plain data (the safety config fills what the spec leaves out)."""
    from hdfra_rt.safety.config import load_safety_config

    safety = load_safety_config()
    sat = rules.saturation_max_s if rules.saturation_max_s is not None else safety["output.saturation_max_s"]
    return {"max_abs_error_ss_rad": float(rules.max_abs_error_ss_rad), "saturation_max_s": float(sat),
            "position_limits": bool(rules.position_limits),
            "position_min_rad": list(safety["limits.position_min_rad"]),
            "position_max_rad": list(safety["limits.position_max_rad"])}


def _empty_outcome() -> dict:
    out = {"status": "ok", "error": "", "failed": False, "failure": "", "trips": ""}
    for m in METRICS:
        for j in JOINTS:
            out[f"{m}_{j}"] = math.nan
    for j in JOINTS:
        out[f"observer_ratio_{j}"] = math.nan
    out.update(controller_status_bits=0, saturated_s=math.nan, longest_saturation_s=math.nan,
               min_position_margin_rad=math.nan, dropped_frames=0, safety_trip="", engine="",
               fallback_reason="")
    return out


def _longest_run(mask: np.ndarray) -> int:
    if not mask.any():
        return 0
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return int((ends - starts).max())


def _run(row) -> "RunResult":  # noqa: F821 - hil.transports.direct.RunResult
    from ..scenarios import get_scenario
    from ..transports.direct import run_direct

    plant, ctrl, devices, faults = ov.build_inputs(ov.loads(row["overrides"]), row["plant_file"], row["config_file"])
    scenario = get_scenario(row["scenario"], int(row["seed"]))
    trajectory = row["trajectory_spec"] or None
    duration = float(row["duration_s"])
    if row["transport"] == "direct":
        return run_direct(row["controller"], scenario, plant, ctrl, trajectory, duration,
                          device_configs=devices, faults=faults)
    from ..transports.bus import run_bus

    return run_bus(row["controller"], scenario, transport=row["transport"], plant_params=plant, ctrl_cfg=ctrl,
                   trajectory=trajectory, duration_s=duration, faults=faults or None)


def warm_up() -> int:
    """Import and build once what every case uses (run on each worker before the first
    case, so that case wall times measure cases, not imports). Returns the pid."""
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.core.controllers import make_controller

    from ..plant.model import Plant
    from ..rig.devices import DeviceSet
    from ..transports import direct_loop  # noqa: F401
    from ..transports.direct import run_direct  # noqa: F401 - the import is the point

    import scipy.signal  # noqa: F401 - the metrics' filters

    from hdfra_rt.reference import reference_table

    cfg = load_controller_config()
    for name in ("cc", "adrc", "pid"):
        make_controller(name, cfg)
    DeviceSet()
    Plant().reset()
    reference_table(("t", "t", "t"), 1.0, 0.001)
    default_rules()
    return os.getpid()


def run_row(row, rules: dict | None = None) -> dict:
    """The row with its outcome columns (see the module docstring)."""
    from ..transports.direct_loop import STATUS_BITS

    rules = rules or default_rules()
    row = dict(row)
    out = _empty_outcome()
    t0, c0 = time.perf_counter(), time.process_time()
    trips: list[str] = []
    try:
        res = _run(row)
    except FloatingPointError as exc:
        out.update(status="error", error=f"FloatingPointError: {exc}")
        trips.append("nonfinite")
        res = None
    except Exception as exc:  # noqa: BLE001 - one bad case is a row, not the end of the sweep
        out.update(status="error", error=f"{type(exc).__name__}: {exc}")
        trips.append("error")
        res = None
    if res is not None:
        s = res.summary
        for m in METRICS:
            for j, v in zip(JOINTS, s["metrics"][m]):
                out[f"{m}_{j}"] = float(v)
        ratio = s.get("observer", {}).get("disturbance_error_ratio")
        if ratio:
            for j, v in zip(JOINTS, ratio):
                out[f"observer_ratio_{j}"] = float(v)
        bits = int(s["controller_status_bits"])
        out["controller_status_bits"] = bits
        h = s["major_period_s"] / s["substeps"]
        if res.status is not None:
            sat = (np.asarray(res.status) & STATUS_BITS["SATURATED"]) != 0
            out["saturated_s"] = float(sat.sum() * h)
            out["longest_saturation_s"] = float(_longest_run(sat) * h)
        lo = np.asarray(rules["position_min_rad"])
        hi = np.asarray(rules["position_max_rad"])
        out["min_position_margin_rad"] = float(np.min(np.minimum(res.gamma - lo, hi - res.gamma)))
        out["dropped_frames"] = int(sum(f.get("affected", 0) for f in s.get("faults", []) if f["kind"] == "drop"))
        eng = s.get("engine", {})
        out["engine"] = eng.get("name", s.get("transport", ""))
        out["fallback_reason"] = eng.get("fallback_reason") or ""
        safety = s.get("safety") or {}
        if safety.get("tripped"):
            first = safety.get("first") or {}
            out["safety_trip"] = str(first.get("cause", "tripped"))
        loop_wall = float(s.get("loop_wall_s", s["wall_s"]))   # bus transports: without commissioning
        if bits & (STATUS_BITS["NONFINITE_INPUT"] | STATUS_BITS["NONFINITE_OUTPUT"]) or \
                not np.all(np.isfinite([out[f"rmse_ss_rad_{j}"] for j in JOINTS])):
            trips.append("nonfinite")
        if rules["position_limits"] and out["min_position_margin_rad"] < 0:
            trips.append("limits")
        if out["longest_saturation_s"] > rules["saturation_max_s"]:
            trips.append("saturation")
        if max(out[f"max_abs_error_ss_rad_{j}"] for j in JOINTS) > rules["max_abs_error_ss_rad"]:
            trips.append("tracking")
        if out["safety_trip"]:
            trips.append("safety")
    else:
        loop_wall = math.nan
    trips = [c for c in CRITERIA if c in trips]
    out["failed"] = bool(trips)
    out["failure"] = trips[0] if trips else ""
    out["trips"] = ",".join(trips)
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    out["loop_wall_s"] = loop_wall
    out["worker_pid"] = os.getpid()
    out["worker_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    row.update(out)
    return row
