"""The plant simulator on a bus (in-process: a thread on python-can's virtual bus)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from .conftest import check_answers, wait_boot_up

DT = 1e-3


@pytest.fixture
def start_sim(sims):
    return lambda spec, **kw: sims(spec, kw.pop("bus_profile", "hdfra-e2e"), **kw)


def enable(ctl):
    ctl.nmt("START")
    ctl.control_words(("DEVICE_MODE_ACTIVE",) * 3)


def test_answers_every_sync_with_the_expected_frames(bus_spec, controller_factory, start_sim, cantools_db):
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec)
    assert len(wait_boot_up(ctl, cantools_db)) == 10
    enable(ctl)
    sched = sim.devices.schedule
    for n in range(205):
        frames = ctl.sync((0.001, -0.002, 0.0), expected=len(_exp(sched, cantools_db, n)))
        check_answers(frames, n, sched, cantools_db, ctl.rx)
    assert sim.devices.valve_states == ("DEVICE_MODE_ACTIVE",) * 3
    assert sim.devices.emcy_log() == []


def _exp(sched, db, n):
    from .conftest import expected_ids

    return expected_ids(sched, db, n)


def _scripted_run(spec, controller_factory, start_sim, seed, n_sync=260):
    ctl = controller_factory(spec)
    sim = start_sim(spec, seed=seed)
    wait_boot_up(ctl, sim.devices.db)
    enable(ctl)
    received = []
    for n in range(n_sync):
        u = (0.01 * np.sin(0.03 * n), 0.012 if n < 150 else -0.012, 0.004)
        frames = ctl.sync(u, expected=len(_exp(sim.devices.schedule, sim.devices.db, n)))
        received.append([(m.arbitration_id, bytes(m.data)) for m in frames])
    sim.stop()
    sim.join(10.0)
    return sim, received


def test_lockstep_same_seed_gives_an_identical_frame_log(controller_factory, start_sim):
    from .conftest import fresh_bus_spec

    a, rx_a = _scripted_run(fresh_bus_spec(), controller_factory, start_sim, seed=42)
    b, rx_b = _scripted_run(fresh_bus_spec(), controller_factory, start_sim, seed=42)
    assert len(a.frame_log) > 600
    assert a.frame_log == b.frame_log
    assert rx_a == rx_b
    ta, tb = a.ground_truth(), b.ground_truth()
    for key in ta:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)
    c, _ = _scripted_run(fresh_bus_spec(), controller_factory, start_sim, seed=43)
    assert c.frame_log != a.frame_log                   # the pressure noise differs
    assert [f[:2] for f in c.frame_log] == [f[:2] for f in a.frame_log]


def _emcy_in_log(sim, cantools_db):
    """{EMCY message name: (SYNC index it answered, ErrorCode)} from the simulator's log."""
    out = {}
    for n, fid, data in sim.frame_log:
        name = cantools_db.get_message_by_frame_id(fid).name
        if name.startswith("Emcy"):
            out.setdefault(name, (n, cantools_db.decode_message(fid, data)["ErrorCode"]))
    return out


def test_watchdog_over_the_bus_sends_emcy_and_goes_fail_safe(bus_spec, controller_factory, start_sim, cantools_db):
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    last = 29
    received = []
    for n in range(80):
        received += ctl.sync((0.02, 0.0, 0.0) if n <= last else None, quiet_s=0.001, timeout_s=0.002)
    sim.stop()
    sim.join(10.0)
    received += ctl.bus.drain(10000)
    # setpoint sent after SYNC 29 is latched at SYNC 30; 20 ms later (SYNC 50) the watchdog trips
    assert _emcy_in_log(sim, cantools_db) == {f"EmcyValveJ{j}": (last + 1 + 20, "RPDO_TIMEOUT") for j in (1, 2, 3)}
    emcy = [m for m in received if m.arbitration_id in (0x90, 0x91, 0x92)]
    assert len(emcy) == 3                               # and the controller got them
    for m in emcy:
        d = cantools_db.decode_message(m.arbitration_id, bytes(m.data))
        assert d["ErrorCode"] == "RPDO_TIMEOUT" and d["ErrorRegister"] == "COMMUNICATION"
    trip = last + 1 + 20
    tr = sim.ground_truth()
    assert np.all(tr["current_cmd_a"][trip:] == 0.0)
    spool_max = sim.params["hydraulics.spool_max_m"]
    assert tr["spool_m"][trip - 1, 0] > 0.5 * spool_max
    assert np.all(np.abs(tr["spool_m"][trip + 10:, 0]) < 0.02 * spool_max)
    assert sim.devices.valve_states == ("FAULT_DISABLED",) * 3


def test_estop_frame_faults_the_valves_at_once(bus_spec, controller_factory, start_sim, cantools_db):
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    for n in range(5):
        ctl.sync((0.01, 0.01, 0.01), quiet_s=0.002)
    ctl.estop(True, reason=1)
    frames = ctl.collect(expected=3)
    assert sorted(m.arbitration_id for m in frames) == [0x90, 0x91, 0x92]
    for m in frames:
        d = cantools_db.decode_message(m.arbitration_id, bytes(m.data))
        assert d["ErrorCode"] == "ESTOP_RECEIVED"
    # the next valve status (SYNC with k % 20 == 3) reports FAULT_DISABLED
    while True:
        frames = ctl.sync((0.01, 0.01, 0.01), quiet_s=0.002)
        status = [m for m in frames if m.arbitration_id == 0x190]
        if status:
            d = cantools_db.decode_message(0x190, bytes(status[0].data))
            assert d["StatusWord"] == "FAULT_DISABLED" and d["ActualCurrent"] == 0.0
            break
    assert sim.devices.valve_states == ("FAULT_DISABLED",) * 3


def test_controller_heartbeat_timeout_faults_the_valves(bus_spec, controller_factory, start_sim, cantools_db):
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    ctl.heartbeat()
    for n in range(310):
        ctl.sync((0.0, 0.0, 0.0), quiet_s=0.001, timeout_s=0.002)
    sim.stop()
    sim.join(10.0)
    # heartbeat received before SYNC 0 (node time 0); timeout 300 ms -> SYNC 300
    assert _emcy_in_log(sim, cantools_db) == {f"EmcyValveJ{j}": (300, "HEARTBEAT_TIMEOUT") for j in (1, 2, 3)}
    assert sim.devices.valve_states == ("FAULT_DISABLED",) * 3
    assert {sim.devices.node(f"ValveJ{j}").nmt.state for j in (1, 2, 3)} == {"PRE_OPERATIONAL"}
    assert not any(fid == 0x190 and n > 300 for n, fid, _ in sim.frame_log)   # no more valve PDOs


class _Scenario:
    name = "test-step"
    gamma0 = (0.1, 0.2, -0.1)

    def disturbance(self, t_s, k):
        return np.array([0.5, 0.0, 0.0]) if k >= 10 else np.zeros(3), np.array([0.0, 0.0, 100.0 * t_s])


def test_ground_truth_contents_and_npz(bus_spec, controller_factory, start_sim, cantools_db, tmp_path):
    path = tmp_path / "truth.npz"
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec, scenario=_Scenario(), truth_path=str(path), seed=4)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    sent = []
    for n in range(50):
        u = (0.001 * n, 0.0, -0.002)
        ctl.sync(u, expected=len(_exp(sim.devices.schedule, cantools_db, n)))
        sent.append(u)
    sim.stop()
    sim.join(10.0)
    z = np.load(path)
    assert z["t"].shape == (50,) and z["q"].shape == (50, 5)
    np.testing.assert_allclose(z["t"], np.arange(50) * DT, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(z["sync_counter"], np.arange(1, 51))
    np.testing.assert_allclose(z["q"][0, :3], _Scenario.gamma0, atol=1e-15)
    # a setpoint sent after SYNC n is latched at SYNC n+1
    np.testing.assert_allclose(z["setpoint_a"][1:], np.array(sent[:-1]), atol=5e-6)
    assert np.all(z["d_acc"][:10, 0] == 0) and np.all(z["d_acc"][10:, 0] == 0.5)
    np.testing.assert_allclose(z["d_torque_rate"][:, 2], 100 * z["t"])
    for key in ("qd", "torque_nm", "current_a", "current_cmd_a", "p_a_pa", "p_b_pa", "spool_m"):
        assert z[key].shape == (50, 3 if key != "qd" else 5) and np.all(np.isfinite(z[key]))
    import json

    meta = json.loads(str(z["meta_json"]))
    assert meta["mode"] == "lockstep" and meta["seed"] == 4 and meta["syncs"] == 50


def test_realtime_mode_integrates_against_the_wall_clock(bus_spec, controller_factory, start_sim, cantools_db):
    """SYNC every 2 ms of wall time (twice the 1 ms substep): in realtime the node time
    follows the wall clock (lockstep would advance 1 ms per SYNC), every SYNC is answered
    on the schedule, and the plant keeps integrating after the last SYNC."""
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec, mode="realtime", sync_timeout_s=0.3)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    period = 2e-3
    t0 = time.monotonic()
    n_sync = 0
    while time.monotonic() - t0 < 0.4:
        ctl.send("Sync", [n_sync % 240 + 1])
        ctl.send("ValveSetpoints", [0.0, 0.0, 0.0])
        n_sync += 1
        delay = t0 + n_sync * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)                  # releases the GIL for the simulator thread
    wall = time.monotonic() - t0
    summary = sim.join(10.0)
    assert summary["end_reason"] == "sync timeout"
    pressures = sum(m.arbitration_id == 0x1B0 for m in ctl.bus.drain(10000))
    tr = sim.ground_truth()
    assert tr["t"].shape[0] == n_sync
    span = tr["t"][-1] - tr["t"][0]
    assert 0.75 * wall <= span <= wall + 0.3
    assert span > 1.4 * (n_sync - 1) * DT      # not one substep per SYNC
    assert pressures == (n_sync + 1) // 2      # even k: 0, 2, 4, ...
    assert summary["sim_time_s"] > tr["t"][-1] + 0.2


def test_realtime_samples_the_plant_when_each_sync_arrived(bus_spec, controller_factory, start_sim, cantools_db):
    """A sensor samples when the SYNC reaches it, not when the simulator's loop gets round
    to the frame nor on the integrator's 0.2 ms grid: the ground truth's times are the
    SYNCs' send times (SYNC every 1.3 ms, off the grid), to a few microseconds."""
    ctl = controller_factory(bus_spec)
    sim = start_sim(bus_spec, mode="realtime", sync_timeout_s=0.3)
    wait_boot_up(ctl, cantools_db)
    enable(ctl)
    period = 1.3e-3
    sent = []
    t0 = time.monotonic()
    while len(sent) < 200:
        sent.append(time.monotonic())
        ctl.send("Sync", [len(sent) % 240 + 1])
        delay = t0 + len(sent) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    sim.join(10.0)
    t = sim.ground_truth()["t"]
    assert len(t) == len(sent)
    err = np.abs((t - t[0]) - (np.array(sent) - sent[0]))
    # (the grid would put a median 0.1 ms and up to 0.2 ms on these)
    assert np.median(err) < 20e-6 and np.percentile(err, 90) < 60e-6, (np.median(err), err.max())


@pytest.mark.vcan
def test_out_of_process_on_socketcan(controller_factory, cantools_db, tmp_path):
    """Same code, separate process: ``hdfra-hil plant --bus socketcan:vcan0``."""
    import os
    import subprocess
    import sys

    spec = os.environ.get("HDFRA_TEST_BUS", "")
    if not spec.startswith("socketcan:"):
        pytest.skip("needs HDFRA_TEST_BUS=socketcan:vcan0 (inside the VM)")
    ctl = controller_factory(spec)
    proc = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--bus", spec, "--bus-profile", "hdfra-e2e",
                             "--mode", "lockstep", "--sync-timeout", "0.5", "--truth", str(tmp_path / "t.npz")])
    try:
        # the plant process starts slowly under emulation: its boot-ups say it listens
        assert len(wait_boot_up(ctl, cantools_db, timeout_s=300.0)) == 10
        enable(ctl)
        from hdfra_rt.can.schedule import default_schedule

        sched = default_schedule(profile="hdfra-e2e")
        for n in range(45):
            frames = ctl.sync((0.0, 0.0, 0.0), expected=len(_exp(sched, cantools_db, n)), timeout_s=5.0)
            check_answers(frames, n, sched, cantools_db, ctl.rx)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
    assert np.load(tmp_path / "t.npz")["t"].shape == (45,)


def test_frames_sent_before_power_up_are_not_answered_after_it():
    """A node that is off hears nothing: SDO requests a waiting controller sent to the
    simulator's bus before it started (boot probes) get no answer once it runs; a
    request after its boot-up does."""
    import uuid

    import can

    from hil.rig.plant_sim import PlantSimulator
    from hil.scenarios import get_scenario

    spec = f"virtual:poweroff-{uuid.uuid4().hex[:6]}"
    sim = PlantSimulator(spec, scenario=get_scenario("paper-nominal"), mode="realtime", record_frames=False,
                         bus_profile="cia")
    ctl = can.Bus(interface="virtual", channel=spec.split(":", 1)[1])
    valve = sim.devices.valves[0].node_id
    probe = can.Message(arbitration_id=0x600 + valve, data=bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]),
                        is_extended_id=False)
    try:
        for _ in range(5):
            ctl.send(probe)
        sim.start()

        def sdo_answers(listen_s):         # heartbeats keep coming: listen for a while
            n, t_end = 0, time.monotonic() + listen_s
            while (left := t_end - time.monotonic()) > 0:
                m = ctl.recv(left)
                n += m is not None and m.arbitration_id == 0x580 + valve
            return n

        assert sdo_answers(0.5) == 0                  # the boot-ups came, no answer to the old probes
        ctl.send(probe)
        assert sdo_answers(0.5) == 1
    finally:
        sim.stop()
        sim.join(10)
        ctl.shutdown()


def test_a_frame_stamped_by_another_clock_is_taken_at_its_read_time():
    """Some adapters stamp frames with their own timebase: a timestamp that is not the
    host's clock (or is older than the arrival window) must not freeze the plant."""
    import types
    import uuid

    from hil.rig.plant_sim import ARRIVAL_WINDOW_S, PlantSimulator
    from hil.scenarios import get_scenario

    sim = PlantSimulator(f"virtual:clock-{uuid.uuid4().hex[:6]}", scenario=get_scenario("paper-nominal"),
                         mode="realtime", record_frames=False)
    try:
        sim._t0 = time.monotonic() - 2.0                  # node time 2 s
        sim._epoch_minus_mono = time.time() - time.monotonic()
        sim._t_plant = 1.5
        at = lambda ts: sim._arrival(types.SimpleNamespace(timestamp=ts))
        assert abs(at(time.time() - 0.010) - 1.990) < 2e-3          # the host's clock: its arrival
        assert abs(at(time.time() - 0.6) - 2.0) < 2e-3              # older than the window: read time
        assert abs(at(12.345) - 2.0) < 2e-3                         # an adapter's own clock: read time
        assert abs(at(0.0) - 2.0) < 2e-3                            # no timestamp: read time
        sim._t_plant = 1.995
        assert abs(at(time.time() - 0.010) - 1.995) < 1e-9          # never before the plant's time
        assert ARRIVAL_WINDOW_S < 0.6
    finally:
        sim.close()


def test_stop_may_run_again_inside_itself_as_a_signal_handler_can():
    """stop() is the plant command's SIGTERM handler, and a handler can run again at any
    bytecode of itself: when a multi-threaded controller dies, the kernel sends the
    parent-death SIGTERM once per reparenting. A stop() re-entered at every line it runs
    returns, and the loop then ends at once (a threading.Event deadlocked here on its
    condition's lock: the CI failure of 2026-12-24, the plant outliving its controller)."""
    import sys
    import threading
    import uuid

    from hil.rig.plant_sim import PlantSimulator
    from hil.scenarios import get_scenario

    sim = PlantSimulator(f"virtual:stop-{uuid.uuid4().hex[:6]}", scenario=get_scenario("paper-nominal"),
                         mode="realtime", record_frames=False)
    reentered = []

    def like_a_signal(frame, event, arg):       # a nested stop() before each line (not traced itself)
        if event == "line":
            reentered.append(frame.f_code.co_name)
            sim.stop()
        return like_a_signal

    def stop_under_signals():
        sys.settrace(like_a_signal)
        try:
            sim.stop()
        finally:
            sys.settrace(None)

    th = threading.Thread(target=stop_under_signals, daemon=True)
    th.start()
    th.join(5.0)
    assert not th.is_alive(), f"stop() blocked when re-entered (in {reentered[-1]})"
    assert reentered, "the nested stops never ran"
    summary = sim.run()                          # the request stands: the loop never begins
    assert summary["end_reason"] == "stopped" and summary["syncs"] == 0
