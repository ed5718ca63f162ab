"""The devices' object dictionaries (firmware_model.od, the EDS files) in both profiles:
the EDS defaults are what a device answers before any write, and the communication
objects act on the node (heartbeat producer and consumer, error behaviour, resets)."""
from __future__ import annotations

import numpy as np
import pytest
from canopen.sdo import SdoAbortedError

from firmware_model.encoder import EncoderNode
from firmware_model.od import eds_path
from firmware_model.pressure import PressureNode
from firmware_model.strain import StrainNode
from firmware_model.valve import ValveNode

PROFILES = ("cia", "hdfra-e2e")


def make(kind, profile):
    if kind == "valve":
        return ValveNode("ValveJ2", profile, 0x11, 1)
    if kind == "encoder":
        return EncoderNode("EncoderJ3", profile, 0x22, 2)
    if kind == "pressure":
        return PressureNode("PressureJ1", profile, 0x30, 0)
    return StrainNode("StrainL3", profile, 0x40, np.eye(2))


def eds_defaults(kind, node_id):
    import canopen

    od = canopen.import_od(str(eds_path(kind)), node_id)
    out = {}
    for index in od.indices:
        obj = od[index]
        subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else obj.subindices.values()
        for v in subs:
            if index >= 0x1000 and v.readable:
                out[(index, v.subindex)] = v.encode_raw(v.default)
    return out


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("kind", ["valve", "encoder", "pressure", "strain"])
def test_a_fresh_device_answers_its_eds_defaults(kind, profile):
    node = make(kind, profile)
    node.boot(0.0)
    live = node.od.live_objects()            # read from the model (status, process values, ...)
    want = {k: v for k, v in eds_defaults(kind, node.node_id).items() if k not in live}
    if profile == "hdfra-e2e":               # the E2E firmware's process data are not PDOs
        want = {k: v for k, v in want.items() if not 0x1400 <= k[0] < 0x1C00}
    assert node.od.snapshot() == want
    assert len(want) >= 20 and (0x1001, 0) in live


def test_live_values_at_power_on():
    v = make("valve", "cia")
    v.boot(0.0)
    assert v.od.read(0x1001) == 0 and v.od.read(0x6041) == v.status_words.code("DISABLED")
    assert v.od.read(0x6301, 1) == 0


def test_e2e_firmware_has_no_pdo_objects_and_a_fixed_sync_counter():
    node = make("encoder", "hdfra-e2e")
    node.boot(0.0)
    for index, sub in ((0x1800, 1), (0x1A00, 0), (0x1400, 1)):
        with pytest.raises(SdoAbortedError) as exc:
            node.od.read(index, sub)
        assert exc.value.code == 0x06020000
    assert node.od.read(0x1019) == 240
    with pytest.raises(SdoAbortedError) as exc:
        node.od.write(0x1019, 0, 0)
    assert exc.value.code == 0x08000022


@pytest.mark.parametrize("profile", PROFILES)
def test_producer_heartbeat_time_sets_the_heartbeat(profile):
    node = make("pressure", profile)
    node.boot(0.0)
    node.tx_hb.clear()
    node.od.write(0x1017, 0, 25)
    beats = []
    for k in range(1, 101):
        node.timers(k * 1e-3)
        if node.tx_hb:
            beats.append(k)
            node.tx_hb.clear()
    assert beats == [25, 50, 75, 100]
    node.od.write(0x1017, 0, 0)
    node.timers(0.2)
    assert not node.tx_hb


@pytest.mark.parametrize("profile", PROFILES)
def test_consumer_heartbeat_time_arms_the_consumer(profile):
    node = make("encoder", profile)
    node.boot(0.0)
    node.start_operational(0.0)
    assert node.od.read(0x1016, 1) == 0 and node.hb_consumer.timeout_s == 0
    node.od.write(0x1016, 1, (1 << 16) | 50)
    hb_id = node.id_hb_controller
    data = node.codec.db.get_message_by_frame_id(hb_id)
    from hdfra_rt.can.codec import Codec

    ctl = Codec(profile, node="Controller")
    node.on_frame(hb_id, ctl.encode(data.name, [5]), 0.0)
    node.timers(0.049)
    assert node.nmt.state == "OPERATIONAL"
    node.timers(0.050)
    assert node.nmt.state == "PRE_OPERATIONAL"                  # 0x1029 sub 1 = 0
    assert node.emcy_codes.name(int.from_bytes(node.tx_emcy[-1][1][:2], "little")) == "HEARTBEAT_TIMEOUT"


def test_error_behaviour_no_change_and_stopped():
    for behaviour, after in ((1, "OPERATIONAL"), (2, "STOPPED")):
        node = make("valve", "cia")
        node.boot(0.0)
        node.od.write(0x1029, 1, behaviour)
        node.start_operational(0.0)
        node.on_frame(node.id_hb_controller, b"\x05", 0.0)
        node.timers(0.3)
        assert node.nmt.state == after


def test_resets_restore_the_power_on_values():
    node = make("valve", "cia")
    node.boot(0.0)
    node.od.write(0x1017, 0, 40)
    node.od.write(0x1800, 1, 0x80000191)
    node.od.write(0x1800, 2, 20)
    node.nmt_command("RESET_COMMUNICATION", 0.1)
    assert node.od.read(0x1017) == 100 and node.od.read(0x1800, 2) == 255 and node.tpdo.valid
    assert node.hb.period_s == pytest.approx(0.1)
    node.od.write(0x2000, 0, 30000)
    node.nmt_command("RESET_COMMUNICATION", 0.2)
    assert node.od.read(0x2000) == 30000                        # application objects stay
    node.nmt_command("RESET_NODE", 0.3)
    assert node.od.read(0x2000) == 25000 and node.full_scale_a == pytest.approx(0.025)


def test_stored_parameters_survive_a_reset_node():
    node = make("valve", "cia")
    node.boot(0.0)
    node.od.write(0x1017, 0, 40)
    node.store_parameters()
    node.nmt_command("RESET_NODE", 0.1)
    assert node.od.read(0x1017) == 40


def test_the_sync_cob_id_is_the_profiles():
    node = make("strain", "cia")
    node.boot(0.0)
    node.od.write(0x1005, 0, 0x80)
    for bad in (0x81, 0x40000080):                              # another id; "generate SYNC"
        with pytest.raises(SdoAbortedError) as exc:
            node.od.write(0x1005, 0, bad)
        assert exc.value.code == 0x06090030
