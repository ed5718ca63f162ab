"""The deployed controller node moves every frame through a FrameIO: on a socket (here
the unixcan transport, on a rig SocketCAN) it takes the raw path, a device's frame
arrives decoded into its measurement, and error frames and a full transmit queue are
counted by the node's bus statistics while the loop runs on."""
from __future__ import annotations

import time

import can
import numpy as np
import pytest

pytest.importorskip("hdfra_rt.can.frameio", reason="compiled frame I/O not built")

from hdfra_rt.can.bus import CAN_ERR_BUSOFF, CAN_ERR_CRTL, CanBus  # noqa: E402
from hdfra_rt.can.codec import Codec, ControllerCodec  # noqa: E402
from hdfra_rt.can.interfaces.unixcan import open_pair  # noqa: E402
from hdfra_rt.config.controller import load_controller_config  # noqa: E402
from hdfra_rt.core.controllers import make_controller  # noqa: E402
from hdfra_rt.node import ControllerNode  # noqa: E402

CFG = load_controller_config()
PROFILE = CFG.bus.profile()


@pytest.fixture
def pair():
    """(the controller's CanBus on a unixcan endpoint, the device endpoint)."""
    a, b = open_pair(names=("controller", "device"))
    codec = ControllerCodec(PROFILE, bus=CFG.bus)
    bus = CanBus(a, "unixcan:test", "unixcan", "test", rx_ids=codec.rx_ids)
    yield bus, b, codec
    bus.shutdown()
    b.shutdown()


def make_node(bus, codec):
    return ControllerNode(bus, make_controller("cc", CFG), PROFILE.schedule(CFG.major_period_s, CFG.substeps),
                          codec)


def role_frame(role: str, value: float, **joint) -> can.Message:
    """The device frame carrying ``role`` (of ``joint=j`` where it has one) at ``value``,
    every other signal 0 (status OK)."""
    ref = PROFILE.require(role, **joint)
    msg = PROFILE.db.get_message_by_name(ref.message)
    values = {s.name: 0 for s in msg.signals}
    values[ref.signal] = value
    data = Codec(PROFILE, node=msg.senders[0]).encode(ref.message, values)
    return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)


def pressure_frame(pa_pa: float) -> can.Message:
    return role_frame("pressure.a", pa_pa, joint=1)


def frames_heard(dev, quiet_s=0.05) -> list[int]:
    ids = []
    while (m := dev.recv(quiet_s)) is not None:
        ids.append(m.arbitration_id)
    return ids


def test_the_node_takes_the_raw_path_on_a_socket_and_decodes_what_arrives(pair):
    bus, dev, codec = pair
    node = make_node(bus, codec)
    assert node.io_path is None                   # before commissioning hands the bus back
    node.send_heartbeat()                         # ... frames still go through the CanBus
    assert bus.stats.tx_frames == 1 and frames_heard(dev) == [codec.heartbeat_id]
    node.open_io()
    assert node.io_path == "raw" and node.open_io() is node.frame_io   # idempotent
    dev.send(pressure_frame(1.5e6))
    time.sleep(0.01)
    node.io_and_step(0, 0, 0.0)                   # the real-time substep (no GIL on this path)
    assert node.frames_received == 1 and node.frames_rejected == 0
    assert node._meas_dict()["p_a_pa"][0] == pytest.approx(1.5e6)
    stats = node.bus_stats()
    assert stats["io_path"] == "raw" and stats["frame_io"]["rx_frames"] == 1
    assert stats["rejected_by_reason"]["ok"] == 1
    # the substep's SYNC then, on the first substep, every Command frame, through the raw socket
    heard = frames_heard(dev)
    assert heard == [codec.sync_id] + [codec.tx_frame(i)[1] for i in range(codec.n_tx)]
    assert node.frames_sent == 1 + len(heard) and stats["frame_io"]["tx_frames"] == len(heard)
    # the adapter's counters add the CanBus's (before open_io) and the FrameIO's
    assert node.adapter_stats()["tx_frames"] == len(heard) + 1


def test_error_frames_through_the_node_are_counted_and_the_loop_goes_on(pair):
    bus, dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    dev.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    dev.send(can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))
    dev.send(pressure_frame(2e6))
    time.sleep(0.01)
    for k in range(3):
        node.io_and_step(k, 0, k * CFG.substep_s)
    adapter = node.adapter_stats()
    assert adapter["rx_error_frames"] == 2 and adapter["bus_off"] == 1 and adapter["error_passive"] == 1
    assert adapter["error_classes"] == {"bus_off": 1, "controller": 1}
    assert node.frames_received == 1 and node.substeps_run == 3   # the data frame decoded, every substep ran


def test_a_full_transmit_queue_is_counted_and_does_not_stop_the_loop(pair):
    """The device stops reading: its queue fills, the node's sends fail with EAGAIN
    (ENOBUFS on SocketCAN), counted as tx_buffer_full; every cycle runs anyway."""
    from hdfra_rt.rt import loop
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    bus, _dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0                   # nothing answers: do not wait for it
    cycles = 300
    res = Runtime(Schedule(), lambda s: loop.PyWorkerAdapter(node), clock=loop.SimClock(),
                  max_cycles=cycles).run()
    c = node.bus_stats()["frame_io"]
    assert res.stop_reason == "done" and res.records == cycles and node.substeps_run == cycles
    assert c["tx_buffer_full"] > 0 and c["tx_last_errno"] == "EAGAIN"
    assert c["tx_frames"] == node.frames_sent and c["tx_errors"] == 0
    assert node.adapter_stats()["tx_buffer_full"] == c["tx_buffer_full"]


def test_the_virtual_bus_keeps_the_python_can_path():
    from hdfra_rt.can.bus import open_bus

    codec = ControllerCodec(PROFILE, bus=CFG.bus)
    bus = open_bus("virtual:node-frameio-test", rx_ids=codec.rx_ids)
    dev = can.Bus(interface="virtual", channel="node-frameio-test")
    try:
        node = make_node(bus, codec)
        node.open_io()
        assert node.io_path == "python-can"
        dev.send(pressure_frame(1e6))
        node.wait_for(frozenset([pressure_frame(0).arbitration_id]), 1.0)
        assert node.frames_received == 1 and node._meas_dict()["p_a_pa"][0] == pytest.approx(1e6)
    finally:
        bus.shutdown()
        dev.shutdown()


def test_a_capture_continues_from_the_frame_io_ring(tmp_path):
    """--capture: commissioning's frames are written by the CanBus, the loop's from the
    FrameIO's ring, into the same file; close_io flushes it."""
    from hdfra_rt.can.bus import open_bus

    codec = ControllerCodec(PROFILE, bus=CFG.bus)
    path = tmp_path / "cap.log"
    bus = open_bus("virtual:node-capture-test", rx_ids=codec.rx_ids, capture=str(path))
    dev = can.Bus(interface="virtual", channel="node-capture-test")
    try:
        node = make_node(bus, codec)
        node.send_heartbeat()                     # before open_io: the CanBus writes it
        node.open_io()
        dev.send(pressure_frame(1e6))
        node.wait_for(frozenset([pressure_frame(0).arbitration_id]), 1.0)
        node.send_heartbeat()                     # after: the ring
        node.close_io()
    finally:
        bus.shutdown()
        dev.shutdown()
    lines = path.read_text().splitlines()
    hb, pa = f"{codec.heartbeat_id:03X}#", f"{pressure_frame(0).arbitration_id:03X}#"
    assert [(hb in ln, pa in ln, ln.endswith(" R")) for ln in lines] == [
        (True, False, False), (False, True, True), (True, False, False)], lines


def test_frames_due_in_a_substep_an_overrun_skipped_go_out_at_the_next_one(pair):
    """The cia valves' setpoints are due on every other substep. Overruns that keep the
    loop on the other parity must not silence them (the valves' 20 ms setpoint watchdog
    trips): what was due in the skipped substeps is sent once, at the next one run."""
    bus, dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0
    sched = PROFILE.schedule(CFG.major_period_s, CFG.substeps)
    cmd_ids = {codec.tx_frame(i)[1] for i in range(codec.n_tx)}
    due_odd = [k for k in range(1, 20) if {n for n in sched.due(k, trigger="loop")} & {
        PROFILE.db.get_message_by_frame_id(f).name for f in cmd_ids}]
    assert due_odd and all(k % 2 == 1 for k in due_odd)       # the premise: odd substeps only
    node.io_and_step(0, 0, 0.0)
    frames_heard(dev)
    for k in range(2, 20, 2):                                 # only even substeps run
        node.io_and_step(k % CFG.substeps, k // CFG.substeps, k * CFG.substep_s)
        heard = frames_heard(dev, 0.02)
        commands = [f for f in heard if f in cmd_ids]
        # each valve's frame once: the one due in the skipped odd substep k-1
        assert sorted(commands) == sorted(cmd_ids), (k, [hex(f) for f in heard])
    # a substep run in its own period sends only what is due in it
    node.io_and_step(1, 2, 21 * CFG.substep_s)
    assert sorted(f for f in frames_heard(dev, 0.02) if f in cmd_ids) == sorted(cmd_ids)
    node.io_and_step(2, 2, 22 * CFG.substep_s)
    assert [f for f in frames_heard(dev, 0.02) if f in cmd_ids] == []


def _syncs_heard(dev, sync_id) -> list[bytes]:
    out = []
    while (m := dev.recv(0.02)) is not None:
        if m.arbitration_id == sync_id:
            out.append(bytes(m.data))
    return out


def test_syncs_an_overrun_skipped_are_sent_late_so_counting_devices_keep_their_phase(pair):
    """CiA 301 devices send a synchronous TPDO on every n-th SYNC they receive: a SYNC
    the loop skips would shift them against the schedule for good (the loop then waits
    for answers that come a substep later, and the supervisor trips on late frames).
    So the skipped substeps' SYNCs go out first, with their counters, modulo the
    devices' phase period (here lcm(2, 10, 20) = 20)."""
    bus, dev, codec = pair
    assert PROFILE.pdos                                       # the cia profile: counting devices
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0
    h = CFG.substep_s
    node.io_and_step(0, 0, 0.0)
    assert _syncs_heard(dev, codec.sync_id) == [bytes([1])]
    node.io_and_step(3, 0, 3 * h)                             # substeps 1 and 2 skipped
    assert _syncs_heard(dev, codec.sync_id) == [bytes([2]), bytes([3]), bytes([4])]
    node.io_and_step(9, 2, 29 * h)                            # 25 skipped: 25 % 20 = 5 sent
    assert _syncs_heard(dev, codec.sync_id) == [bytes([c]) for c in range(25, 31)]
    assert node.bus_stats()["catchup_syncs"] == 2 + 5


def test_devices_that_read_the_sync_counter_get_no_late_syncs():
    """hdfra-e2e devices take their phase from the SYNC counter itself: nothing to catch up."""
    from hdfra_rt.can.profile import load_profile

    prof = load_profile("hdfra-e2e")
    a, b = open_pair(names=("controller", "device"))
    codec = ControllerCodec(prof)
    bus = CanBus(a, "unixcan:test", "unixcan", "test", rx_ids=codec.rx_ids)
    try:
        node = ControllerNode(bus, make_controller("cc", CFG), prof.schedule(CFG.major_period_s, CFG.substeps),
                              codec)
        node.open_io()
        node.answer_timeout_s = 0.0
        node.io_and_step(0, 0, 0.0)
        node.io_and_step(3, 0, 3 * CFG.substep_s)
        assert len(_syncs_heard(b, codec.sync_id)) == 2 and node.bus_stats()["catchup_syncs"] == 0
    finally:
        bus.shutdown()
        b.shutdown()


def _every_measurement_frame() -> list[can.Message]:
    """One frame of every encoder, pressure and strain TPDO, mid-range values."""
    out = []
    for role in ("encoder.position", "pressure.a", "pressure.b", "strain.gauge1", "strain.gauge2"):
        value = 1.0e6 if role.startswith("pressure") else 0.0
        for j in (1, 2, 3):
            try:
                out.append(role_frame(role, value, joint=j))
            except Exception:  # noqa: BLE001 - strain roles have no joint
                try:
                    out.append(role_frame(role, value))
                except Exception:  # noqa: BLE001
                    continue
    return list({m.arbitration_id: m for m in out}.values())


def test_the_controller_steps_through_substeps_an_overrun_skipped(pair):
    """The controller counts its time in substeps (reference, TD, observers, major
    cycle): after an overrun it runs the skipped ones on the measurement at hand, so its
    clock stays the bus's instead of falling one substep behind per skipped period."""
    from hdfra_rt.reference import paper_reference_table

    bus, dev, codec = pair
    h = CFG.substep_s
    ctrl = make_controller("cc", CFG)
    ctrl.set_reference(paper_reference_table(None, 1.0, h), h)
    node = ControllerNode(bus, ctrl, PROFILE.schedule(CFG.major_period_s, CFG.substeps), codec)
    node.open_io()
    node.answer_timeout_s = 0.0
    for m in _every_measurement_frame():
        dev.send(m)
    time.sleep(0.02)
    node.io_and_step(0, 0, 0.0)
    assert node.progress_fields()["active"], node.progress_fields()
    node.io_and_step(1, 0, 1 * h)
    assert node.bus_stats()["catchup_substeps"] == 0
    node.io_and_step(5, 0, 5 * h)                              # 2, 3 and 4 skipped
    assert node.bus_stats()["catchup_substeps"] == 3
    node.io_and_step(6, 0, 6 * h)
    assert node.bus_stats()["catchup_substeps"] == 3
    # a long stall: at most one major cycle is stepped, the clock jumps the rest (a
    # machine that cannot keep up must not spend ever longer catching up)
    node.io_and_step(7, 3, 37 * h)                             # 30 skipped
    assert node.bus_stats()["catchup_substeps"] == 3 + 10


def test_a_late_answer_does_not_stand_in_for_the_next_syncs_answer(pair):
    """An answer that missed its substep's wait is still queued when the next SYNC goes
    out. It must not count as the new SYNC's answer: the wait would then end before that
    frame's fresh answer arrived, and the controller would run one substep behind on it,
    substep after substep (each late answer standing in for the next)."""
    import threading

    bus, dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.5                   # room for a slow machine: the wait ends on the answers
    schedule = PROFILE.schedule(CFG.major_period_s, CFG.substeps)
    due = schedule.due(0, trigger="sync")
    late = pressure_frame(1.0e6)                  # PressureJ1, answering an earlier SYNC
    assert PROFILE.db.get_message_by_frame_id(late.arbitration_id).name in due
    others = []
    for name in due:
        msg = PROFILE.db.get_message_by_name(name)
        if msg.frame_id != late.arbitration_id:
            data = Codec(PROFILE, node=msg.senders[0]).encode(name, {s.name: 0 for s in msg.signals})
            others.append(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))
    dev.send(late)
    time.sleep(0.01)

    def devices():                                # on the SYNC: the others at once, PressureJ1 20 ms later
        while (m := dev.recv(2.0)) is not None and m.arbitration_id != codec.sync_id:
            pass
        for m in others:
            dev.send(m)
        time.sleep(0.02)
        dev.send(pressure_frame(2.0e6))

    answering = threading.Thread(target=devices)
    answering.start()
    node.io_and_step(0, 0, 0.0)
    answering.join(5.0)
    assert node._meas_dict()["p_a_pa"][0] == pytest.approx(2.0e6)   # this SYNC's answer, waited for
    assert node.frames_received == len(due) + 1                       # the late one was taken too


def test_the_substeps_an_overrun_skipped_are_stepped_without_a_sample():
    """No SYNC went out in a skipped substep, so no sample was taken there: the catch-up
    steps predict only, exactly as substeps whose answers were all lost. Fed this
    substep's sample once per skipped substep, the observers saw the arm stand still and
    jump."""
    from hdfra_rt.reference import paper_reference_table

    h = CFG.substep_s
    frames = _every_measurement_frame()
    currents = {}
    for run in ("overrun", "answers lost"):
        a, dev = open_pair(names=("controller", "device"))
        codec = ControllerCodec(PROFILE, bus=CFG.bus)
        bus = CanBus(a, "unixcan:test", "unixcan", "test", rx_ids=codec.rx_ids)
        try:
            ctrl = make_controller("cc", CFG)
            ctrl.set_reference(paper_reference_table(None, 1.0, h), h)
            node = ControllerNode(bus, ctrl, PROFILE.schedule(CFG.major_period_s, CFG.substeps), codec)
            node.open_io()
            node.answer_timeout_s = 0.0

            def substep(k, with_frames):
                if with_frames:
                    for m in frames:
                        dev.send(m)
                    time.sleep(0.01)
                node.io_and_step(k, 0, k * h)

            substep(0, True)
            substep(1, True)
            if run == "answers lost":
                for k in (2, 3, 4):
                    substep(k, False)
            substep(5, True)                      # "overrun": 2, 3 and 4 skipped, caught up here
            assert node.progress_fields()["active"]
            currents[run] = np.array(node.command_currents)
            assert node.bus_stats()["catchup_substeps"] == (3 if run == "overrun" else 0)
        finally:
            bus.shutdown()
            dev.shutdown()
    assert np.array_equal(currents["overrun"], currents["answers lost"]), currents


def test_the_node_times_each_sync_against_the_substep_grid(pair):
    """The devices sample when the SYNC arrives, so a SYNC the loop sent late is a sample
    of a later time: the node tells the controller how late (Measurement.sample_late_s),
    measured from the earliest send time seen on the grid. A new run (the substep count
    back at 0) starts a new grid instead of reading as a huge lateness."""
    bus, dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0
    h = CFG.substep_s
    t0 = time.monotonic()

    def substep_at(k, extra_s=0.0):
        while time.monotonic() < t0 + k * h + extra_s:
            pass
        node.io_and_step(k % CFG.substeps, k // CFG.substeps, k * h)
        return node._meas_dict()["sample_late_s"]

    on_time = [substep_at(k) for k in range(5)]
    late = substep_at(5, extra_s=0.4e-3)
    assert on_time[0] == 0.0 and min(on_time) >= 0.0
    assert 0.35e-3 <= late <= h, (on_time, late)          # clamped at a substep (an overrun)
    stats = node.bus_stats()["sync_late"]
    assert stats["timed"] == 6 and stats["max_us"] >= 350.0 and stats["over_100us"] >= 1
    time.sleep(0.05)
    assert substep_at(0, extra_s=0.06) == 0.0               # a new run: a new grid


def _encoder_frames(counts: int) -> list[can.Message]:
    return [role_frame("encoder.position", counts, joint=j) for j in (1, 2, 3)]


@pytest.mark.parametrize("fresh_after_sync", [False, True])
def test_encoder_answers_one_sync_late_are_samples_of_the_previous_sync(pair, fresh_after_sync):
    """Encoder answers queued before this substep's SYNC answer the previous one. When this
    SYNC brings none of its own, they are this substep's encoder samples, of a time one
    substep earlier (sample_late_s = the previous SYNC's lateness - h); when it does, its
    own answers are the samples, at its own lateness."""
    import threading

    bus, dev, codec = pair
    node = make_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.02 if fresh_after_sync else 0.0
    h = CFG.substep_s
    late_counts, own_counts = 1000, 2000

    def rad(counts):                              # as the controller's codec reads the frame
        from hdfra_rt.can.codec import MeasurementBuffer

        buf = MeasurementBuffer()
        m = _encoder_frames(counts)[0]
        codec.decode_to(buf, m.arbitration_id, bytes(m.data))
        return buf.as_dict()["joint_pos_rad"][0]

    assert rad(late_counts) != rad(own_counts)
    node.io_and_step(0, 0, 0.0)                   # the grid's origin
    # the devices take SYNC 0 now: left queued, the answering thread below took it for
    # SYNC 1 and answered before that SYNC went out (1 run in 7 failed that way)
    while (m := dev.recv(1.0)) is not None and m.arbitration_id != codec.sync_id:
        pass
    assert m is not None, "SYNC 0 never reached the devices"
    for m in _encoder_frames(late_counts):
        dev.send(m)                               # answers to SYNC 0, arriving late
    time.sleep(0.01)

    def devices():
        while (m := dev.recv(2.0)) is not None and m.arbitration_id != codec.sync_id:
            pass
        for m in _encoder_frames(own_counts):
            dev.send(m)

    answering = threading.Thread(target=devices)
    if fresh_after_sync:
        answering.start()
    node.io_and_step(1, 0, 1 * h)
    if fresh_after_sync:
        answering.join(5.0)
    meas = node._meas_dict()
    if fresh_after_sync:
        assert meas["joint_pos_rad"][0] == pytest.approx(rad(own_counts))
        assert 0.0 <= meas["sample_late_s"] <= h
        assert node.bus_stats()["sync_late"]["late_encoder_samples"] == 0
    else:
        assert meas["joint_pos_rad"][0] == pytest.approx(rad(late_counts))
        assert -h <= meas["sample_late_s"] <= 0.0
        assert node.bus_stats()["sync_late"]["late_encoder_samples"] == 1


def make_tracking_node(bus, codec, seconds=5.0):
    """A node whose controller has the paper's reference (it can activate and step)."""
    from hdfra_rt.reference import paper_reference_table

    ctrl = make_controller("cc", CFG)
    ctrl.set_reference(paper_reference_table(None, seconds, CFG.substep_s), CFG.substep_s)
    return ControllerNode(bus, ctrl, PROFILE.schedule(CFG.major_period_s, CFG.substeps), codec)


def measurement_frames() -> list[can.Message]:
    """One frame of every device message the controller needs to activate (each
    joint's encoder and pressures, the strain gauges), at the arm's rest (0, pressures 1.5 MPa)."""
    roles = [("encoder.position", 0.0, {"joint": j}) for j in (1, 2, 3)]
    roles += [("pressure.a", 1.5e6, {"joint": j}) for j in (1, 2, 3)]
    roles += [("strain.gauge1", 0.0, {}), ("strain.gauge2", 0.0, {})]
    by_message: dict[str, can.Message] = {}
    for role, value, joint in roles:
        ref = PROFILE.require(role, **joint)
        msg = PROFILE.db.get_message_by_name(ref.message)
        values = {s.name: 0 for s in msg.signals}
        if ref.message in by_message:
            continue
        values[ref.signal] = value
        by_message[ref.message] = can.Message(arbitration_id=msg.frame_id, is_extended_id=False,
                                              data=Codec(PROFILE, node=msg.senders[0]).encode(ref.message, values))
    return list(by_message.values())


def _substeps_while_a_thread_holds_the_gil(node, make_worker, cycles=600):
    """Run the loop in real time for ``cycles`` substeps while another thread, once the
    loop has run 20 of them, holds the GIL in one long C call (``sum`` over a range runs no
    bytecode, so it never hands the GIL over). Returns (substeps that ended inside that
    call, the worker, the run's result)."""
    import threading

    from hdfra_rt.rt import loop
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    held = {}

    def hold() -> None:
        while node.substeps_run < 20:
            time.sleep(0.005)
        held["t0"] = time.monotonic_ns()
        sum(range(10**7))                        # ~0.2 s with the GIL held throughout
        held["t1"] = time.monotonic_ns()

    box = []
    th = threading.Thread(target=hold, daemon=True)

    def factory(_s):
        box.append(make_worker(node))
        th.start()
        return box[0]

    res = Runtime(Schedule(), factory, max_cycles=cycles, clock=loop.MonotonicClock(), keep_records=True).run()
    th.join(5.0)
    assert "t1" in held, "the GIL was not held during the run"
    end = res.records_array["t_end_ns"]
    return int(((end > held["t0"]) & (end < held["t1"])).sum()), box[0], res


def test_once_active_the_nodes_substeps_run_on_while_a_python_thread_holds_the_gil(pair):
    bus, dev, codec = pair
    node = make_tracking_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0                   # nothing answers after activation: do not wait
    for m in measurement_frames():
        dev.send(m)
    time.sleep(0.01)
    inside, worker, res = _substeps_while_a_thread_holds_the_gil(node, lambda n: n.cycle_worker())
    assert res.stop_reason == "done" and node.k_active == 0        # activated on the first substep
    # the first substep took the Python path (activation); every other one ran in C
    assert worker.python_substeps == 1 and worker.nogil_substeps == res.records - 1
    assert inside >= 50, f"only {inside} substeps ended while the GIL was held (~200 expected)"


def test_the_python_path_stops_while_a_thread_holds_the_gil(pair):
    """The same run through PyWorkerAdapter (the node's glue under the GIL, as before):
    no substep can end while another thread holds it."""
    from hdfra_rt.rt import loop

    bus, dev, codec = pair
    node = make_tracking_node(bus, codec)
    node.open_io()
    node.answer_timeout_s = 0.0
    for m in measurement_frames():
        dev.send(m)
    time.sleep(0.01)
    inside, _worker, res = _substeps_while_a_thread_holds_the_gil(node, loop.PyWorkerAdapter)
    assert res.stop_reason == "done" and inside <= 1


def test_the_node_logs_its_substeps_from_c_into_preallocated_rows(pair):
    from hdfra_rt.core.controllers import DIAG_SIZE

    bus, dev, codec = pair
    node = make_tracking_node(bus, codec)
    node.open_io()
    n = 8
    current, diag, status = np.full((n, 3), np.nan), np.zeros((n, DIAG_SIZE)), np.full(n, -1, dtype=np.int64)
    with pytest.raises(ValueError, match="rows must agree"):
        node.record_into(current, diag[:4], status)
    node.record_into(current, diag, status)
    node.answer_timeout_s = 0.0
    for m in measurement_frames():
        dev.send(m)
    time.sleep(0.01)
    for k in (0, 1, 2, 5):                       # substeps 3-4 skipped (an overrun)
        node.io_and_step(k, 0, k * CFG.substep_s)
    assert node.log_k_last == 5
    np.testing.assert_array_equal(current[5], node.command_currents)
    d = np.zeros(DIAG_SIZE)
    node.diag_into(d)
    np.testing.assert_array_equal(diag[5], d)
    # the skipped substeps sent nothing: their rows hold the last command sent
    np.testing.assert_array_equal(current[3], current[2])
    np.testing.assert_array_equal(current[4], current[2])
    assert (status[:6] >= 0).all() and (status[6:] == -1).all() and np.isnan(current[6:]).all()
