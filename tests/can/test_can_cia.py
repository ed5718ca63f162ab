"""The cia bus profile: standard CiA 301/406/408 frames, the roles the codec is built from,
node ids and the SYNC counter as configured, and the controller's fast path on frames a
third-party device (laid out by cantools from the DBC) would send."""
from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import given, settings, strategies as st

from hdfra_rt.can.codec import (RX_OK, RX_UNKNOWN_ID, RX_WRONG_DLC, CommandBuffer, ControllerCodec,
                                MeasurementBuffer)
from hdfra_rt.can.dbc import CIA_DBC_PATH, node_ids
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.errors import ConfigError

PLAIN = load_profile("cia")                                   # as shipped: SYNC without counter
BUS = load_controller_config().bus
CIA = BUS.profile()                                           # as the default [bus] sets it up
NODES = {"ValveJ1": 0x10, "ValveJ2": 0x11, "ValveJ3": 0x12, "EncoderJ1": 0x20, "EncoderJ2": 0x21,
         "EncoderJ3": 0x22, "PressureJ1": 0x30, "PressureJ2": 0x31, "PressureJ3": 0x32, "StrainL3": 0x40}


def ctl(profile=CIA, **over):
    cfg = load_controller_config(overrides=over) if over else None
    return ControllerCodec(profile, bus=cfg.bus if cfg else BUS)


# ------------------------------------------------------------------ the contract
def test_cia_dbc_parses_strictly_and_carries_no_e2e():
    db = cantools.database.load_file(str(CIA_DBC_PATH), strict=True)
    names = {s.name for m in db.messages for s in m.signals}
    assert "CRC" not in names and "AliveCounter" not in names
    assert PLAIN.e2e is None and PLAIN.role("estop.active") is None


def test_cia301_lengths():
    db = PLAIN.db
    assert db.get_message_by_name("Nmt").length == 2
    assert db.get_message_by_name("Sync").length == 0          # 0x1019 = 0: no counter
    for node in NODES:
        assert db.get_message_by_name(f"Heartbeat{node}").length == 1     # state (boot-up 0)
        assert db.get_message_by_name(f"Emcy{node}").length == 8
        assert db.get_message_by_name(f"SdoTx{node}").length == 8


@pytest.mark.parametrize("node,nid", sorted(NODES.items()))
def test_predefined_connection_set(node, nid):
    db = PLAIN.db
    assert node_ids(db)[node] == nid
    for prefix, base in (("Emcy", 0x80), ("SdoTx", 0x580), ("SdoRx", 0x600), ("Heartbeat", 0x700)):
        assert db.get_message_by_name(f"{prefix}{node}").frame_id == base + nid
    tpdo = PLAIN.pdos[[p.node for p in PLAIN.pdos].index(node)]
    assert tpdo.direction == "tpdo" and db.get_message_by_name(tpdo.message).frame_id == 0x180 + nid
    if node.startswith("Valve"):
        assert db.get_message_by_name(f"ValveCommand{node[-2:]}").frame_id == 0x200 + nid


def test_cia408_rpdo1_and_tpdo1_layouts():
    rpdo = PLAIN.db.get_message_by_name("ValveCommandJ2")
    cw, sp = rpdo.signals
    assert (cw.name, cw.start, cw.length, cw.is_signed) == ("ControlWord", 0, 16, False)
    assert (sp.name, sp.start, sp.length, sp.is_signed, sp.scale) == ("Setpoint", 16, 16, True, 1 / 16384)
    assert rpdo.receivers == ["ValveJ2"] or set(cw.receivers) == {"ValveJ2"}
    assert PLAIN.pdo("ValveCommandJ2").mapping_entries() == (0x60400010, 0x63000110)
    assert PLAIN.pdo("ValveStatusJ2").mapping_entries() == (0x60410010, 0x63010110)
    assert PLAIN.pdo("EncoderJ2").mapping_entries() == (0x60040020,)
    assert PLAIN.pdo("PressureJ2").mapping_entries() == (0x71300110, 0x71300210)


# ------------------------------------------------------------------ configuration
def test_node_ids_move_every_cob_id_of_the_node():
    p = PLAIN.configured({"ValveJ2": 0x05})
    db = p.db
    for name, base in (("ValveStatusJ2", 0x180), ("ValveCommandJ2", 0x200), ("SdoTxValveJ2", 0x580),
                       ("SdoRxValveJ2", 0x600), ("HeartbeatValveJ2", 0x700), ("EmcyValveJ2", 0x80)):
        assert db.get_message_by_name(name).frame_id == base + 0x05
    assert p.node_ids()["ValveJ2"] == 0x05
    assert PLAIN.db.get_message_by_name("ValveCommandJ2").frame_id == 0x211   # the shipped DB untouched
    c = ControllerCodec(p, bus=BUS)
    assert c.tx_frame(1)[1] == 0x205


def test_node_id_collisions_and_bounds_are_config_errors():
    with pytest.raises(ConfigError, match="given to both"):
        PLAIN.configured({"ValveJ2": 0x20})
    with pytest.raises(ConfigError, match="outside 1..127"):
        PLAIN.configured({"ValveJ2": 200})
    with pytest.raises(ConfigError, match="no node"):
        PLAIN.configured({"Pump": 3})


def test_sync_counter_on_and_off():
    on = PLAIN.configured(sync_counter_overflow=240)
    assert on.db.get_message_by_name("Sync").length == 1 and on.role("sync.counter").signal == "SyncCounter"
    assert ControllerCodec(on, bus=BUS).encode_sync_py(7) == (RX_OK, b"\x07")
    assert ControllerCodec(PLAIN, bus=BUS).encode_sync_py(7) == (RX_OK, b"")
    with pytest.raises(ConfigError, match="0 \\(no counter\\) or 2..240"):
        PLAIN.configured(sync_counter_overflow=241)
    with pytest.raises(ConfigError, match="always carries its counter"):
        load_profile("hdfra-e2e").configured(sync_counter_overflow=0)


def test_effective_dbc_decodes_with_cantools(tmp_path):
    p = PLAIN.configured({"EncoderJ1": 0x25}, 240)
    path = p.write_dbc(tmp_path / "bus.dbc")
    db = cantools.database.load_file(str(path), strict=True)
    assert db.get_message_by_frame_id(0x1A5).name == "EncoderJ1"
    assert db.decode_message(0x80, b"\x05") == {"SyncCounter": 5}


def test_unknown_profile_is_one_line():
    with pytest.raises(ConfigError) as e:
        load_profile("canopen-fd")
    assert "unknown bus profile" in str(e.value) and "cia" in str(e.value)


@pytest.mark.parametrize("patch,match", [
    (('"encoder.position" = "Encoder{J}.PositionValue"', '"encoder.position" = "Encoder{J}.Nope"'), "no signal"),
    (('"pressure.a" = "Pressure{J}.PressureA"\n', ''), "required role missing"),
    (('"sync" = "Sync"', '"sync" = "Sync"\n"speed" = "Encoder{J}.Speed"'), "unknown role"),
    (('ValveJ3 = { kind = "valve", joint = 3 }', 'ValveJ3 = { kind = "valve", joint = 2 }'), "joints 1, 2, 3"),
])
def test_bad_profile_files_name_the_key(tmp_path, patch, match):
    src = (CIA_DBC_PATH.parent / "cia.toml").read_text()
    assert patch[0] in src
    text = src.replace(patch[0], patch[1]).replace('dbc = "cia.dbc"', f'dbc = "{CIA_DBC_PATH}"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_profile(str(bad))


# ------------------------------------------------------------------ the controller's fast path
def test_frames_of_standard_devices_are_accepted():
    """The frames of the issue: a 1-byte heartbeat, a boot-up, a CiA 406 TPDO1 and a CiA 408
    TPDO1, laid out by cantools (not by our codec)."""
    c = ctl()
    m = MeasurementBuffer()
    db = CIA.db
    assert c.decode_to(m, 0x710, b"\x05") == RX_OK                        # ValveJ1 OPERATIONAL
    assert c.decode_to(m, 0x720, b"\x00") == RX_OK                        # EncoderJ1 boot-up
    assert c.node_health()["nodes"]["ValveJ1"]["nmt_state"] == 5
    assert c.node_health()["nodes"]["EncoderJ1"]["nmt_state"] == 0
    frame = db.encode_message("EncoderJ2", {"PositionValue": 123456})
    assert c.decode_to(m, 0x1A1, frame) == RX_OK
    assert m.as_dict()["joint_pos_rad"][1] == pytest.approx(123456 * 2 * math.pi / 2 ** 20)
    frame = db.encode_message("ValveStatusJ3", {"StatusWord": 15, "ActualValue": 0.25})
    assert c.decode_to(m, 0x192, frame) == RX_OK
    d = m.as_dict()
    assert d["valve_status"][2] == 15 and d["spool_pos_frac"][2] == 0.25
    assert math.isnan(d["valve_current_a"][2])                            # cia carries no coil current
    frame = db.encode_message("PressureJ1", {"PressureA": 21.5e6, "PressureB": 3.0e6})
    assert c.decode_to(m, 0x1B0, frame) == RX_OK
    assert m.as_dict()["p_a_pa"][0] == 21.5e6 and m.as_dict()["p_b_pa"][0] == 3.0e6
    frame = db.encode_message("StrainL3", {"Strain1": 1.5e-4, "Strain2": -2e-5})
    assert c.decode_to(m, 0x1C0, frame) == RX_OK
    assert m.as_dict()["strain"] == pytest.approx([1.5e-4, -2e-5])
    assert c.rejected == 0


def test_wrong_lengths_are_still_rejected():
    c = ctl()
    m = MeasurementBuffer()
    assert c.decode_to(m, 0x1A1, b"\x00\x00\x00\x00\x00\x00") == RX_WRONG_DLC   # an E2E-style 6-byte frame
    assert c.decode_to(m, 0x710, b"\x05\x00\x00") == RX_WRONG_DLC               # a 3-byte heartbeat
    assert c.decode_to(m, 0x101, b"\x00\x00\x00") == RX_UNKNOWN_ID             # no E-stop frame in cia


@pytest.mark.parametrize("offset,direction,counts,angle", [
    (0, 1, 2 ** 32 - 1000, -1000),                    # a position value below zero wraps
    (1000, 1, 0, -1000),
    (2 ** 31, 1, 2 ** 31 + 2 ** 18, 2 ** 18),          # zero in the middle of the range
    (0, -1, 2 ** 18, -(2 ** 18)),
])
def test_encoder_counts_use_the_configured_resolution_zero_and_direction(offset, direction, counts, angle):
    c = ctl(**{"bus.encoder_offset_counts": [0, offset, 0], "bus.encoder_direction": [1, direction, 1]})
    m = MeasurementBuffer()
    assert c.decode_to(m, 0x1A1, CIA.db.encode_message("EncoderJ2", {"PositionValue": counts})) == RX_OK
    assert m.as_dict()["joint_pos_rad"][1] == pytest.approx(angle * 2 * math.pi / 2 ** 20, abs=1e-12)


def test_encoder_resolution_from_the_configuration():
    c = ctl(**{"bus.encoder_counts_per_rev": 4096})
    m = MeasurementBuffer()
    c.decode_to(m, 0x1A0, CIA.db.encode_message("EncoderJ1", {"PositionValue": 1024}))
    assert m.as_dict()["joint_pos_rad"][0] == pytest.approx(math.pi / 2)


def test_fresh_bits_follow_the_roles():
    from hdfra_rt.can.codec import FRESH_BITS

    c = ctl()
    m = MeasurementBuffer()
    for j, fid in enumerate((0x1B0, 0x1B1, 0x1B2)):
        c.decode_to(m, fid, CIA.db.encode_message(f"PressureJ{j + 1}", {"PressureA": 1e6, "PressureB": 1e6}))
    assert m.fresh_mask & FRESH_BITS["pressures"]
    assert m.fresh_mask & FRESH_BITS["pres_j2"] and not m.fresh_mask & FRESH_BITS["encoders"]


def test_each_valve_gets_its_rpdo1_with_control_word_and_setpoint():
    c = ctl()
    assert [c.tx_frame(i)[:3] for i in range(c.n_tx)] == [
        ("ValveCommandJ1", 0x210, 4), ("ValveCommandJ2", 0x211, 4), ("ValveCommandJ3", 0x212, 4)]
    cmd = CommandBuffer((0.0125, -0.025, 0.001), (7, 7, 1))
    for i in range(3):
        st_, frame = c.encode_frame_py(i, cmd)
        ref = CIA.db.encode_message(f"ValveCommandJ{i + 1}", {
            "ControlWord": cmd.control_word[i], "Setpoint": cmd.valve_current_a[i] / 0.025})
        assert st_ == RX_OK and frame == ref
    # 16384 = 100 %: the full-scale current of the valve characteristic
    assert CIA.db.decode_message(0x211, c.encode_frame_py(1, cmd)[1])["Setpoint"] == -1.0


def test_setpoint_scale_follows_the_valve_characteristic():
    c = ctl(**{"bus.valve_full_scale_current_a": 0.05})
    _, frame = c.encode_frame_py(0, CommandBuffer((0.0125, 0, 0), (7, 7, 7)))
    assert CIA.db.decode_message(0x210, frame)["Setpoint"] == 0.25


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(0, 0xFFFF), st.integers(-32768, 32767))
def test_decode_into_equals_cantools_on_every_input(counts, pa, pb, sw, spool):
    c = ctl()
    m = MeasurementBuffer()
    db = CIA.db
    frames = {0x1A2: ("EncoderJ3", {"PositionValue": counts}),
              0x1B2: ("PressureJ3", {"PressureA": pa * 1000.0, "PressureB": pb * 1000.0}),
              0x190: ("ValveStatusJ1", {"StatusWord": sw, "ActualValue": spool / 16384})}
    for fid, (name, vals) in frames.items():
        assert c.decode_to(m, fid, db.encode_message(name, vals)) == RX_OK
    d = m.as_dict()
    ref = db.decode_message(0x1B2, db.encode_message("PressureJ3", frames[0x1B2][1]), decode_choices=False)
    assert (d["p_a_pa"][2], d["p_b_pa"][2]) == (ref["PressureA"], ref["PressureB"])
    raw = counts - 2 ** 32 if counts >= 2 ** 31 else counts
    assert d["joint_pos_rad"][2] == pytest.approx(raw * 2 * math.pi / 2 ** 20, abs=1e-12)
    assert d["valve_status"][0] == sw and d["spool_pos_frac"][0] == spool / 16384


# ------------------------------------------------------------------ cia-shared
def test_cia_shared_extends_cia_with_one_command_frame():
    shared = load_profile("cia-shared").configured(sync_counter_overflow=240)
    assert shared.dbc_path == PLAIN.dbc_path and shared.devices == PLAIN.devices
    assert shared.role("valve.setpoint", joint=2).message == "ValveCommands"
    assert shared.role("valve.control_word", joint=3).message == "ValveCommands"
    assert shared.role("encoder.position", joint=1) == CIA.role("encoder.position", joint=1)
    maps = {p.node: p.mapping_entries() for p in shared.pdos if p.message == "ValveCommands"}
    assert maps == {"ValveJ1": (0x60400010, 0x63000110, 0x00060010, 0x00060010),
                    "ValveJ2": (0x60400010, 0x00060010, 0x63000110, 0x00060010),
                    "ValveJ3": (0x60400010, 0x00060010, 0x00060010, 0x63000110)}
    assert shared.pdo("ValveCommandJ1") is None
    rep = shared.schedule().report()
    assert rep["load_1mbit"] == pytest.approx(0.4399, abs=1e-4) and rep["load_1mbit"] <= 0.5
    rate = {e.message: shared.schedule().rate_hz(e) for e in shared.schedule().entries}
    assert rate["ValveCommands"] == 1000.0 and "ValveCommandJ1" not in rate


def test_cia_shared_frame_equals_cantools():
    shared = BUS.profile("cia-shared")
    c = ControllerCodec(shared, bus=BUS)
    assert c.n_tx == 1 and c.tx_frame(0) == ("ValveCommands", 0x201, 8, True)
    cmd = CommandBuffer((0.0125, -0.025, 0.001), (7, 7, 7))
    ref = shared.db.encode_message("ValveCommands", {"ControlWord": 7, "SetpointJ1": 0.5, "SetpointJ2": -1.0,
                                                     "SetpointJ3": 0.04})
    assert c.encode_frame_py(0, cmd) == (RX_OK, ref)


def test_extends_errors_name_the_key(tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text('extends = "nope"\n')
    with pytest.raises(ConfigError, match="no profile 'nope'"):
        load_profile(str(bad))
