"""The simulated devices seen by an independent CANopen master: the ``canopen`` package
(``Network`` on a python-can virtual bus, ``RemoteNode(node_id, eds)``) against the plant
simulator in a thread. Identity and device type as the EDS says, expedited and
segmented transfers, the abort codes, the commissioning plan over SDO leaving the same
dictionaries as the plan applied directly, and every frame of a commissioned cia run
decoding with cantools against the profile's DBC."""
from __future__ import annotations

import struct
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

canopen = pytest.importorskip("canopen")

from firmware_model.od import eds_path  # noqa: E402

KIND = {"Valve": "valve", "Encoder": "encoder", "Pressure": "pressure", "Strain": "strain"}


def kind_of(node: str) -> str:
    return next(v for k, v in KIND.items() if node.startswith(k))


@pytest.fixture
def sim_factory(sims):
    return lambda spec, **kw: sims(spec, kw.pop("bus_profile"), **kw)


@contextmanager
def master(spec):
    net = canopen.Network()
    net.connect(interface="virtual", channel=spec.split(":", 1)[1])
    try:
        yield net
    finally:
        net.disconnect()


def remote(net, sim, name):
    nid = sim.profile.node_ids()[name]
    node = canopen.RemoteNode(nid, str(eds_path(kind_of(name))))
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 2.0
    return node


def bus_settings(**changes):
    from hdfra_rt.config.bus import BusSettings
    from hil.rig.devices import default_bus_settings

    base = default_bus_settings()
    return BusSettings({**base.values, **{f"bus.{k}": v for k, v in changes.items()}}, "test")


# ----------------------------------------------------------------------------- identity

@pytest.mark.parametrize("profile", ["cia", "hdfra-e2e"])
def test_master_reads_device_type_and_identity_of_every_device_as_the_eds_says(bus_spec, sim_factory, profile):
    sim = sim_factory(bus_spec, bus_profile=profile)
    with master(bus_spec) as net:
        for name in sim.profile.device_nodes():
            node = remote(net, sim, name)
            eds = canopen.import_od(str(eds_path(kind_of(name))), node.id)     # an independent reading
            assert node.sdo.upload(0x1000, 0) == eds[0x1000].encode_raw(eds[0x1000].default), name
            for sub in (1, 2, 3, 4):
                assert node.sdo[0x1018][sub].raw == eds[0x1018][sub].default, (name, sub)
            assert node.sdo[0x1000].raw & 0xFFFF == sim.profile.device_types[kind_of(name)]
        assert node.sdo[0x1018][4].raw == 0x20260000 + node.id              # $NODEID resolved


# ----------------------------------------------------------------------------- transfers and aborts

def test_segmented_upload_and_download(bus_spec, sim_factory):
    sim = sim_factory(bus_spec, bus_profile="cia")
    with master(bus_spec) as net:
        node = remote(net, sim, "EncoderJ2")
        name = node.sdo.upload(0x1008, 0)
        assert len(name) > 4 and name.decode() == node.object_dictionary[0x1008].default   # segmented
        node.sdo.download(0x1017, 0, struct.pack("<H", 40), force_segment=True)
        assert node.sdo[0x1017].raw == 40
        assert sim.devices.node("EncoderJ2").hb.period_s == pytest.approx(0.040)
        with node.sdo[0x1008].open("rb") as fh:                            # the stream API: segmented
            assert fh.read().decode() == name.decode()


ABORTS = [
    ("object does not exist", lambda n: n.sdo.upload(0x2345, 0), 0x06020000),
    ("sub-index does not exist", lambda n: n.sdo.upload(0x1018, 9), 0x06090011),
    ("read-only", lambda n: n.sdo.download(0x1018, 1, struct.pack("<L", 1)), 0x06010002),
    ("value range exceeded", lambda n: n.sdo.download(0x1800, 2, b"\xF5"), 0x06090030),
    ("value too high", lambda n: n.sdo.download(0x1019, 0, bytes((241,))), 0x06090031),
    ("value too low", lambda n: n.sdo.download(0x6001, 0, struct.pack("<L", 2)), 0x06090032),
    ("data length mismatch", lambda n: n.sdo.download(0x1017, 0, struct.pack("<L", 100)), 0x06070010),
    ("device state", lambda n: n.sdo.download(0x1A00, 1, struct.pack("<L", 0x60300110)), 0x08000022),
]


def test_every_abort_code_reaches_the_master(bus_spec, sim_factory):
    sim = sim_factory(bus_spec, bus_profile="cia")
    with master(bus_spec) as net:
        node = remote(net, sim, "EncoderJ1")
        for what, call, code in ABORTS:
            with pytest.raises(canopen.SdoAbortedError) as exc:
                call(node)
            assert exc.value.code == code, what
        # protocol errors, as raw frames: a toggle bit that does not alternate, an unknown
        # command specifier
        answers = []
        net.subscribe(0x580 + 0x21, lambda cob, data, ts: answers.append(bytes(data)))
        for req in (struct.pack("<BHBL", 0x40, 0x1008, 0, 0),       # initiate upload (segmented)
                    bytes((0x70,)) + bytes(7),                       # segment with toggle 1 first
                    struct.pack("<BHBL", 0xE0, 0x1000, 0, 0)):       # command specifier 7
            net.send_message(0x600 + 0x21, req)
            deadline = time.monotonic() + 2.0
            n = len(answers)
            while len(answers) == n and time.monotonic() < deadline:
                time.sleep(0.002)
        codes = [struct.unpack_from("<L", a, 4)[0] for a in answers if a[0] == 0x80]
        assert codes == [0x05030000, 0x05040001]
    assert (0x1008, 0, 0x05030000) in sim.devices.node("EncoderJ2").od.aborts


def test_a_write_only_object_answers_write_only(plant_params):
    from canopen.sdo import SdoAbortedError

    from firmware_model.encoder import EncoderNode

    od = canopen.import_od(str(eds_path("encoder")), 0x20)
    od[0x6003].access_type = "wo"                  # a dictionary with a write-only object
    node = EncoderNode("EncoderJ1", "cia", 0x20, 0, eds=od)
    node.boot(0.0)
    node.od.write(0x6003, 0, 7)
    with pytest.raises(SdoAbortedError) as exc:
        node.od.read(0x6003)
    assert exc.value.code == 0x06010001
    node.on_frame(0x620, struct.pack("<BHBL", 0x40, 0x6003, 0, 0), 0.0)
    (fid, data), = node.tx_sdo
    assert fid == 0x5A0 and struct.unpack_from("<BHBL", data) == (0x80, 0x6003, 0, 0x06010001)


def test_a_segment_of_no_transfer_or_of_the_other_direction_is_an_unknown_command():
    from firmware_model.encoder import EncoderNode

    node = EncoderNode("EncoderJ1", "cia", 0x20, 0)
    node.boot(0.0)

    def ask(req):
        node.on_frame(0x620, req, 0.0)
        (_, data), = node.tx_sdo
        node.tx_sdo.clear()
        return data

    assert ask(bytes((0x60,)) + bytes(7))[0] == 0x80                          # upload segment, no transfer
    assert ask(struct.pack("<BHBL", 0x40, 0x1008, 0, 0))[0] == 0x41           # segmented upload begins
    resp = ask(bytes((0x00,)) + bytes(7))                                     # a download segment instead
    assert struct.unpack_from("<BHBL", resp) == (0x80, 0x1008, 0, 0x05040001)
    assert ask(struct.pack("<BHBL", 0x40, 0x1008, 0, 0))[0] == 0x41           # a new transfer works
    assert ask(bytes((0x60,)) + bytes(7))[0] & 0xE0 == 0x00                   # its first segment


def test_no_sdo_in_stopped(plant_params):
    from firmware_model.encoder import EncoderNode

    node = EncoderNode("EncoderJ1", "cia", 0x20, 0)
    node.boot(0.0)
    node.nmt_command("STOP", 0.0)
    node.on_frame(0x620, struct.pack("<BHBL", 0x40, 0x1000, 0, 0), 0.0)
    assert node.tx_sdo == []
    node.nmt_command("ENTER_PRE_OPERATIONAL", 0.0)
    node.on_frame(0x620, struct.pack("<BHBL", 0x40, 0x1000, 0, 0), 0.0)
    assert node.tx_sdo[0][1][:4] == bytes((0x43, 0x00, 0x10, 0x00))


# ----------------------------------------------------------------------------- commissioning

def commission_over_sdo(net, sim, plan):
    """What a commissioning master does: every step of the plan over SDO."""
    nodes = {}
    for st in plan:
        node = nodes.get(st.node) or nodes.setdefault(st.node, remote(net, sim, st.node))
        if st.action == "write":
            node.sdo.download(st.index, st.sub, st.encode())
        else:
            node.sdo.upload(st.index, st.sub)


def test_the_plan_over_sdo_and_applied_directly_leave_identical_dictionaries(bus_spec, sim_factory, plant_params):
    from hil.rig.devices import DeviceSet

    bus = bus_settings(heartbeat_producer_ms=80, valve_rpdo_timeout_ms=30)
    sim = sim_factory(bus_spec, bus_profile="cia", bus_settings=bus)
    plan = sim.devices.plan()
    assert sum(st.action == "write" for st in plan) > 100
    with master(bus_spec) as net:
        commission_over_sdo(net, sim, plan)
    sim.stop()
    sim.join(10.0)
    direct = DeviceSet(plant_params, profile="cia", bus=bus)
    direct.boot(0.0)
    direct.apply_plan(direct.plan())
    over_sdo = sim.devices.dictionaries()
    assert over_sdo == direct.dictionaries()
    fresh = DeviceSet(plant_params, profile="cia", bus=bus)
    fresh.boot(0.0)
    assert fresh.dictionaries() != over_sdo                  # the plan did change something
    v = sim.devices.valves[2]
    assert v.od.read(0x1017) == 80 and v.amp.watchdog_s == pytest.approx(0.030)


def test_commissioned_cia_run_decodes_with_cantools_against_the_profiles_dbc(bus_spec, sim_factory):
    """Commissioned over SDO by the master, then NMT START, SYNC without counter (the
    shipped cia.dbc), valve commands, controller heartbeats: every frame on the bus is a
    frame of can_dbc/cia.dbc that cantools decodes, and the controller's codec rejects none."""
    import can
    import cantools

    from hdfra_rt.can.codec import CommandBuffer, ControllerCodec, MeasurementBuffer
    from hdfra_rt.can.dbc import CIA_DBC_PATH

    db = cantools.database.load_file(str(CIA_DBC_PATH), database_format="dbc", strict=True)
    bus = bus_settings(sync_counter_overflow=0)
    channel = bus_spec.split(":", 1)[1]
    tap = can.Bus(interface="virtual", channel=channel)               # sees every frame
    frames: list = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            m = tap.recv(0.01)
            if m is not None:
                frames.append(m)

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    try:
        sim = sim_factory(bus_spec, bus_profile="cia", bus_settings=bus)
        sim.devices.controller_view = True     # the direct transport's measurement, held against the bus's
        ctl = ControllerCodec(sim.profile, bus=bus)
        with master(bus_spec) as net:
            commission_over_sdo(net, sim, sim.devices.plan())
            net.nmt.send_command(1)                                       # START, all nodes
            time.sleep(0.05)
            cmd = CommandBuffer(sim.rest.hold_current_a, [sim.devices.control_words.code("DEVICE_MODE_ACTIVE")] * 3)
            for k in range(45):
                n0 = len(frames)
                net.send_message(ctl.sync_id, ctl.encode_sync_py(0)[1])
                for i in range(ctl.n_tx):
                    name, fid, _, _ = ctl.tx_frame(i)
                    if sim.devices.schedule.is_due(name, k):
                        net.send_message(fid, ctl.encode_frame_py(i, cmd)[1])
                if k % 10 == 7:
                    net.send_message(ctl.heartbeat_id, ctl.encode_heartbeat_py(5)[1])
                expect = len(sim.devices.schedule.due(k, trigger="sync"))
                deadline = time.monotonic() + 2.0
                while time.monotonic() < deadline and \
                        sum(0x180 <= f.arbitration_id < 0x200 for f in frames[n0:]) < expect:
                    time.sleep(0.001)
            time.sleep(0.05)
    finally:
        stop.set()
        th.join(2.0)
        tap.shutdown()
    assert sim.devices.valve_states == ("DEVICE_MODE_ACTIVE",) * 3
    assert sim.devices.emcy_log() == []
    meas = MeasurementBuffer()
    kinds = set()
    for m in frames:
        msg = db.get_message_by_frame_id(m.arbitration_id)              # KeyError: not a cia frame
        assert len(m.data) == msg.length, msg.name
        db.decode_message(m.arbitration_id, bytes(m.data))               # raises on any failure
        if ctl.consumes(m.arbitration_id):
            assert ctl.decode_to(meas, m.arbitration_id, bytes(m.data)) == 0, msg.name
        kinds.add(msg.name.rstrip("123").rstrip("J").rstrip("L"))
    assert {"SdoRxValve", "SdoTxValve", "Nmt", "Sync", "ValveCommand", "ValveStatus", "Encoder", "Pressure",
            "Strain", "HeartbeatController"} <= kinds
    held = sim.devices.measured
    np.testing.assert_array_equal(held.joint_pos_rad, meas.as_dict()["joint_pos_rad"])
    np.testing.assert_array_equal(held.p_a_pa, meas.as_dict()["p_a_pa"])
