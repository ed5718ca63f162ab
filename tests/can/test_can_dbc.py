"""The hdfra-e2e profile's DBC is the contract: CANopen ids, nodes, E2E on every cyclic
frame, ranges, tables (the cia profile's: test_can_cia.py)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from hdfra_rt.can.dbc import E2E_DBC_PATH as DBC_PATH, node_ids
from hdfra_rt.can.profile import load_profile

CRC_SIGNAL, COUNTER_SIGNAL = "CRC", "AliveCounter"

NODE_IDS = {"Controller": 0x01, "ValveJ1": 0x10, "ValveJ2": 0x11, "ValveJ3": 0x12,
            "EncoderJ1": 0x20, "EncoderJ2": 0x21, "EncoderJ3": 0x22,
            "PressureJ1": 0x30, "PressureJ2": 0x31, "PressureJ3": 0x32, "StrainL3": 0x40}
CYCLIC = {e.message for e in load_profile("hdfra-e2e").schedule_entries()}
# CiA 301 fixed layouts: SYNC (DLC 1 counter) is cyclic but cannot carry a CRC
FIXED_LAYOUT = {"Sync"}


def test_parses_strictly_with_cantools(db):
    import cantools

    again = cantools.database.load_file(str(DBC_PATH), strict=True)
    # 36 process, service and health messages + an SDO request and response per device
    assert len(again.messages) == len(db.messages) == 36 + 20


def test_nodes_carry_their_canopen_node_ids(db):
    assert node_ids(db) == NODE_IDS


@pytest.mark.parametrize("prefix,base", [("Heartbeat", 0x700), ("Emcy", 0x080)])
def test_heartbeat_and_emcy_ids_follow_cia301(db, prefix, base):
    for node, nid in NODE_IDS.items():
        name = f"{prefix}{node}"
        if prefix == "Emcy" and node == "Controller":
            continue
        m = db.get_message_by_name(name)
        assert m.frame_id == base + nid
        assert m.senders == [node]


def test_fixed_canopen_ids(db):
    assert db.get_message_by_name("Nmt").frame_id == 0x000
    assert db.get_message_by_name("Sync").frame_id == 0x080
    assert db.get_message_by_name("Sync").length == 1
    for node, nid in NODE_IDS.items():
        for kind in ("ValveStatus", "Encoder", "Pressure"):
            if node.startswith(kind.replace("Status", "")) and node[-2:] in ("J1", "J2", "J3"):
                m = db.get_message_by_name(f"{kind}{node[-2:]}")
                assert m.frame_id == 0x180 + nid, m.name   # TPDO1
    assert db.get_message_by_name("StrainL3").frame_id == 0x180 + 0x40
    assert db.get_message_by_name("ValveSetpoints").frame_id == 0x200 + 0x10   # RPDO1
    assert db.get_message_by_name("ValveControlWords").frame_id == 0x300 + 0x10  # RPDO2
    estop = db.get_message_by_name("EStop").frame_id
    assert estop < min(m.frame_id for m in db.messages if 0x180 <= m.frame_id < 0x600)


def test_every_cyclic_frame_has_alive_counter_and_crc(db):
    for name in CYCLIC - FIXED_LAYOUT:
        m = db.get_message_by_name(name)
        crc = m.get_signal_by_name(CRC_SIGNAL)
        ctr = m.get_signal_by_name(COUNTER_SIGNAL)
        assert crc.length == 8 and crc.start % 8 == 0 and not crc.is_signed, name
        assert ctr.length == 4 and not ctr.is_signed, name
        assert ctr.start == 8, f"{name}: counter in the low nibble of byte 1"
    # PDOs: CRC in byte 0 (AUTOSAR style); heartbeats keep CiA 301 byte 0 = state
    for m in db.messages:
        if m.name.startswith("Heartbeat"):
            assert m.get_signal_by_name("NmtState").start == 0
            assert m.get_signal_by_name(CRC_SIGNAL).start == 16
        elif m.name in CYCLIC - FIXED_LAYOUT:
            assert m.get_signal_by_name(CRC_SIGNAL).start == 0


def test_every_signal_declares_scale_offset_and_range(db):
    for m in db.messages:
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, f"{m.name}.{s.name}"
            assert s.minimum <= s.maximum
            assert s.scale != 0 and s.offset is not None


def test_physical_signals_have_si_units(db):
    units = {("ValveSetpoints", "CurrentJ1"): "A", ("ValveStatusJ1", "ActualCurrent"): "A",
             ("ValveStatusJ1", "SpoolPosition"): "1", ("EncoderJ2", "Position"): "rad",
             ("PressureJ3", "PressureB"): "Pa", ("StrainL3", "Strain2"): "m/m"}
    for (mname, sname), unit in units.items():
        assert db.get_message_by_name(mname).get_signal_by_name(sname).unit == unit


def test_states_and_error_codes_have_value_tables(db):
    wanted = {"Nmt": ["Command"], "EStop": ["Active", "Reason"],
              "ValveStatusJ1": ["StatusWord"], "ValveControlWords": ["ControlWordJ1"],
              "EncoderJ1": ["Status"], "PressureJ1": ["Status"], "StrainL3": ["Status"],
              "HeartbeatValveJ1": ["NmtState"], "EmcyValveJ1": ["ErrorCode", "ErrorRegister"]}
    for mname, sigs in wanted.items():
        for sname in sigs:
            assert db.get_message_by_name(mname).get_signal_by_name(sname).choices, f"{mname}.{sname}"
    hb = db.get_message_by_name("HeartbeatEncoderJ1").get_signal_by_name("NmtState").choices
    assert {int(k): str(v) for k, v in hb.items()} == {0: "BOOT_UP", 4: "STOPPED", 5: "OPERATIONAL",
                                                        127: "PRE_OPERATIONAL"}
    emcy = db.get_message_by_name("EmcyPressureJ1").get_signal_by_name("ErrorCode").choices
    assert str(emcy[0x8130]) == "HEARTBEAT_TIMEOUT" and str(emcy[0xFF01]) == "E2E_CRC_ERROR"


def test_resolution_choices_are_documented_ones(db):
    g = lambda m, s: db.get_message_by_name(m).get_signal_by_name(s)  # noqa: E731
    assert g("ValveSetpoints", "CurrentJ1").scale == 1e-5
    assert (g("ValveSetpoints", "CurrentJ1").minimum, g("ValveSetpoints", "CurrentJ1").maximum) == (-0.1, 0.1)
    import math
    assert g("EncoderJ1", "Position").scale == 2 * math.pi / 2 ** 20     # raw = counts
    assert g("EncoderJ1", "Position").length == 32
    assert g("PressureJ1", "PressureA").scale == 500
    assert g("StrainL3", "Strain1").scale == 1e-7


def test_controller_frames_share_one_frame_for_three_joints(db):
    sp = db.get_message_by_name("ValveSetpoints")
    assert {s.name for s in sp.signals} >= {"CurrentJ1", "CurrentJ2", "CurrentJ3"}
    assert set(sp.receivers) == {"ValveJ1", "ValveJ2", "ValveJ3"}


def test_cantools_dump_shows_every_frame(db):
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
                         capture_output=True, text=True, check=True).stdout
    for m in db.messages:
        assert f"Name:           {m.name}\n" in out
        assert f"Id:             0x{m.frame_id:x}\n" in out
