"""The run half of the end-to-end test: `hdfra-rt run` against devices that are NOT this
project's firmware models (canopen LocalNodes from the shipped EDS files, stepping the
project's plant physics: canopen_arm.CanopenArm) commissions them over SDO, starts them,
and closes the loop in real time: the controller activates on their standard TPDOs, its
codec rejects not a single frame, and the valves drive the plant with its set-points.

Real time on a shared machine: the devices answer every SYNC from Python threads (canopen's
notifier and the arm's SYNC handler), which on a 2-core machine run up to twice slower than
the 1 kHz SYNC (measured: about 2 ms per SYNC), so the valves' RPDO deadline (20 ms) is
switched off here: a Python stand-in falling behind is not what this test is about. The
watchdog itself is tested on the firmware models (tests/hil). The assertions are about
the frames and the loop, not timing."""
from __future__ import annotations

import numpy as np
import pytest

import hdfra_rt.commands.run as run_cmd
from hdfra_rt.cli import main

DURATION_S = 1.5
_NODES: list = []


def _recording_worker(bus, config, schedule, **kw):
    """The packaged controller hook, keeping the node for the test to inspect."""
    from hdfra_rt.controller_worker import make_controller_worker

    node = make_controller_worker(bus, config, schedule, **kw)
    _NODES.append(node)
    return node


@pytest.fixture
def plant():
    from hil.plant.model import Plant

    p = Plant()
    p.reset((0.0, 0.0, 0.0))
    return p


@pytest.mark.parametrize("profile_name", ["cia", "cia-shared"])
def test_hdfra_rt_run_closes_the_loop_on_independent_canopen_devices(arm, bus_spec, config_file, settings_of,
                                                                     plant, monkeypatch, capsys, profile_name):
    _NODES.clear()
    monkeypatch.setattr(run_cmd, "CONTROLLER_HOOK", (__name__, "_recording_worker"))
    cfg = config_file(bus={"profile": profile_name, "valve_rpdo_timeout_ms": 0})
    profile = settings_of(cfg).profile()
    devices = arm(profile, plant=plant, substep_s=profile.schedule().substep_s)
    rc = main(["run", "--bus", bus_spec, "--config", str(cfg), "--duration", str(DURATION_S), "--progress", "off"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert not devices.errors, devices.errors[:3]
    (node,) = _NODES
    stats = node.bus_stats()
    # every device frame the controller received was accepted by its codec. How many arrive
    # is machine timing: the devices are Python threads that fall behind the 1 kHz SYNC and
    # work off their backlog after the controller has stopped listening (in CI: 1499 SYNCs
    # answered, 1111 frames received), so the count is bounded below only by a floor that
    # any closed loop clears (>= 3 frames per SYNC answered in the first ~70 ms).
    assert stats["frames_received"] >= 200 and stats["frames_rejected"] == 0, stats
    assert all(v == 0 for k, v in stats["rejected_by_reason"].items() if k != "ok"), stats
    # the loop closed: activated on the devices' measurements, set-points reached the valves
    assert node.k_active >= 0
    assert devices.syncs > 100                      # (how many it kept up with is machine timing)
    valves = [devices[f"ValveJ{j}"] for j in (1, 2, 3)]
    assert {v.state for v in valves} <= {"DEVICE_MODE_ACTIVE", "DISABLED"}, [(v.state, v.faults) for v in valves]
    spools = np.abs(plant.sim.spool)
    assert np.any(spools > 0), "no valve current reached the plant"
