"""Commissioning over SDO (hdfra_rt.commissioning.sdo) against independent CANopen devices:
every step of the plan lands in the devices' dictionaries, a dry run changes nothing, the
bus is handed back to the loop, late and quiet nodes are waited for."""
from __future__ import annotations

import threading

import canopen
import pytest

from hdfra_rt.cli import main
from hdfra_rt.commissioning.plan import build_plan
from hdfra_rt.commissioning.sdo import commission

from canopen_arm import EDS_DIR, EDS_FILES

COB_INVALID = 0x80000000


def _notifier_threads() -> int:
    return sum(1 for t in threading.enumerate() if t.name.startswith("Notifier") and t.is_alive())


def test_commissioning_configures_every_node_and_starts_them(arm, controller_bus, config_file, settings_of):
    cfg = config_file()
    settings = settings_of(cfg)
    profile = settings.profile()
    devices = arm(profile)
    threads = _notifier_threads()
    report = commission(controller_bus, cfg)
    schedule = profile.schedule()
    ids = profile.node_ids()
    assert sorted(report.node_ids) == sorted(profile.device_nodes()) and len(report.node_ids) == 10
    for name, dev in devices.devices.items():
        assert dev.value(0x1017) == settings["heartbeat_producer_ms"]
        assert dev.value(0x1019) == 240                   # SYNC with a counter 1..240
        if dev.kind == "valve":
            assert dev.value(0x1016, 1) == (ids["Controller"] << 16) | settings["heartbeat_consumer_ms"]
            assert (dev.value(0x6042), dev.value(0x6043)) == (settings["valve_device_mode"],
                                                              settings["valve_control_mode"])
    for pdo in profile.pdos:
        dev = devices[pdo.node]
        entries = pdo.mapping_entries()
        assert dev.value(pdo.map_index, 0) == len(entries)
        assert [dev.value(pdo.map_index, i) for i in range(1, len(entries) + 1)] == list(entries)
        cob = profile.db.get_message_by_name(pdo.message).frame_id
        assert dev.value(pdo.comm_index, 1) == cob        # valid (bit 31 clear), the DBC's id
        if pdo.direction == "tpdo":
            ttype, start = schedule.transmission(pdo.message)
            assert (dev.value(pdo.comm_index, 2), dev.value(pdo.comm_index, 6)) == (ttype, start)
        else:
            assert dev.value(pdo.comm_index, 2) == 1       # synchronous set-points
            assert dev.value(pdo.comm_index, 5) == settings["valve_rpdo_timeout_ms"]
    # the report: every step, the values the devices hold (the EDS defaults)
    plan = build_plan(profile, settings, schedule)
    assert len(report.results) == len(plan) and all(r.ok for r in report.results)
    assert {r.step for r in report.results} == set(plan)
    for name in profile.device_nodes():
        od = canopen.import_od(str(EDS_DIR / EDS_FILES[profile.devices[name].kind]), ids[name])
        assert report.identity(name) == {"device_type": od[0x1000].default, "vendor_id": od[0x1018][1].default,
                                         "product_code": od[0x1018][2].default, "revision": od[0x1018][3].default,
                                         "serial": od[0x1018][4].default}
    writes = [r for r in report.results if r.step.action == "write"]
    assert writes == report.results[-len(writes):]         # every check passed before the first write
    # started: NMT START to each configured node, none to the whole bus
    assert devices.wait_until(devices.operational)
    assert sorted(devices.nmt_starts()) == sorted(ids[n] for n in profile.device_nodes())
    assert report.started == devices.nmt_starts()
    assert all(d.node.nmt.state == "OPERATIONAL" for d in devices.devices.values())
    # handed back: no receive thread left, and the loop's bus gets the devices' frames
    assert _notifier_threads() == threads
    frame = controller_bus.recv(timeout=1.0)
    assert frame is not None and frame.arbitration_id - 0x700 in report.node_ids.values()
    assert report.as_dict()["counts"] == {"reads": len(plan) - len(writes), "writes": len(writes),
                                          "writes_skipped": 0}


def test_dry_run_reads_and_checks_writes_nothing_starts_nothing(arm, bus_spec, config_file, settings_of, capsys):
    cfg = config_file()
    devices = arm(settings_of(cfg).profile())
    before = {n: {i: dict(s) for i, s in d.node.data_store.items()} for n, d in devices.devices.items()}
    rc = main(["commission", "--bus", bus_spec, "--config", str(cfg), "--dry-run"])
    out = capsys.readouterr().out
    assert rc == 0
    assert all(not d.writes for d in devices.devices.values())
    assert {n: {i: dict(s) for i, s in d.node.data_store.items()} for n, d in devices.devices.items()} == before
    assert devices.nmt_log == []
    assert all(d.node.nmt.state == "PRE-OPERATIONAL" for d in devices.devices.values())
    lines = out.splitlines()
    assert any(l.startswith("ValveJ2 (0x11) write 0x1800 sub 2 = 0x14") and l.endswith("(dry run: not written)")
               for l in lines)
    assert any(l.startswith("EncoderJ1 (0x20) check 0x1000 sub 0 profile 0x196") and l.endswith("-> 0x20196")
               for l in lines)
    assert "dry run" in lines[-1] and "nothing started" in lines[-1]


def test_node_ids_from_the_configuration_move_every_cob_id(arm, controller_bus, config_file, settings_of):
    cfg = config_file(node_ids={"ValveJ1": 5, "EncoderJ3": 0x25})
    profile = settings_of(cfg).profile()
    devices = arm(profile)
    report = commission(controller_bus, cfg)
    assert devices["ValveJ1"].node_id == 5 and report.node_ids["ValveJ1"] == 5
    assert devices["ValveJ1"].value(0x1800, 1) == 0x185 and devices["ValveJ1"].value(0x1400, 1) == 0x205
    assert devices["EncoderJ3"].value(0x1800, 1) == 0x1A5
    assert devices.wait_until(devices.operational)
    assert 5 in devices.nmt_starts() and 0x25 in devices.nmt_starts()


def test_running_nodes_go_back_to_pre_operational_before_they_are_written(arm, controller_bus, config_file,
                                                                         settings_of):
    cfg = config_file()
    devices = arm(settings_of(cfg).profile())
    commission(controller_bus, cfg)                      # a first commissioning: all OPERATIONAL
    assert devices.wait_until(lambda: len(devices.nmt_log) == 20) and devices.wait_until(devices.operational)
    devices.nmt_log.clear()
    writes_before = {n: len(d.writes) for n, d in devices.devices.items()}
    states_at_write: set = set()
    for d in devices.devices.values():                   # the state each device is in when written
        d.node.add_write_callback(lambda d=d, **kw: states_at_write.add(d.node.nmt.state))
    report = commission(controller_bus, cfg)             # the controller restarts
    assert sorted(report.pre_operational) == sorted(report.node_ids.values())
    assert states_at_write == {"PRE-OPERATIONAL"}
    assert all(len(d.writes) > writes_before[n] for n, d in devices.devices.items())
    assert devices.wait_until(lambda: len(devices.nmt_log) == 20) and devices.wait_until(devices.operational)
    assert [cmd for cmd, _ in devices.nmt_log] == [0x80] * 10 + [0x01] * 10


def test_nodes_that_booted_before_we_listened_and_send_no_heartbeat_answer_sdo(arm, controller_bus, config_file,
                                                                              settings_of):
    cfg = config_file()
    profile = settings_of(cfg).profile()
    quiet = {n: {(0x1017, 0): 0} for n in profile.device_nodes()}      # heartbeat producer off
    arm(profile, values=quiet)
    controller_bus.drain(1000)                            # their boot-ups are long gone
    report = commission(controller_bus, cfg, start=False)
    assert {b.seen_by for b in report.boot} == {"sdo"}
    assert report.started == []


@pytest.mark.parametrize("delay_s", [1.1])
def test_a_node_that_boots_late_comes_up_within_the_wait(arm, controller_bus, config_file, settings_of, delay_s):
    cfg = config_file(bus={"boot_timeout_s": 3.0})
    lines: list[str] = []
    devices = arm(settings_of(cfg).profile(), boot_delay_s={"ValveJ3": delay_s})
    report = commission(controller_bus, cfg, progress=lines.append)
    boot = {b.node: b for b in report.boot}
    assert boot["ValveJ3"].seen_by == "boot-up" and boot["ValveJ3"].t_s >= delay_s - 0.2
    assert boot["ValveJ1"].t_s < 0.5
    # a status line every second names the nodes still missing
    assert lines and lines[0].startswith("waiting for 1 of 10 nodes") and lines[0].endswith("ValveJ3 (0x12)")
    assert devices.wait_until(devices.operational)


def test_the_hdfra_e2e_profile_is_commissioned_too(arm, controller_bus, config_file, settings_of):
    cfg = config_file(bus={"profile": "hdfra-e2e"})
    settings = settings_of(cfg)
    profile = settings.profile()
    assert profile.name == "hdfra-e2e" and not profile.pdos       # its frames are fixed: nothing to map
    devices = arm(profile)
    report = commission(controller_bus, cfg)
    written = {(i, s) for d in devices.devices.values() for i, s, _ in d.writes}
    assert written == {(0x1017, 0), (0x1016, 1)}                   # heartbeats only
    assert devices.wait_until(devices.operational) and len(report.started) == 10


def test_a_capture_on_the_loops_bus_records_the_commissioning_traffic(arm, bus_spec, config_file, settings_of,
                                                                     tmp_path):
    import can

    from hdfra_rt.can.bus import open_bus

    cfg = config_file()
    profile = settings_of(cfg).profile()
    devices = arm(profile)
    path = tmp_path / "commission.log"
    with open_bus(bus_spec, capture=path) as bus:
        report = commission(bus, cfg)
    frames = list(can.LogReader(str(path)))
    names = [profile.db.get_message_by_frame_id(f.arbitration_id).name for f in frames]   # all in the DBC
    for f in frames:
        profile.db.decode_message(f.arbitration_id, f.data)          # and every one decodes
    sdo = [n for n in names if n.startswith("Sdo")]
    assert len([n for n in sdo if n.startswith("SdoRx")]) >= len(report.results)    # one request per step at least
    assert names[-10:] == ["Nmt"] * 10 and [f.data[0] for f in frames[-10:]] == [0x01] * 10
    assert devices.wait_until(devices.operational)
