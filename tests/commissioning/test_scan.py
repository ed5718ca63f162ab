"""`hdfra-rt scan`: the nodes on the bus, their NMT state, device type, identity and profile as
an independent master reads them by SDO (the EDS values), matched against the configuration."""
from __future__ import annotations

import json

import canopen

from hdfra_rt.cli import main
from hdfra_rt.commissioning.scan import scan

from canopen_arm import EDS_DIR, EDS_FILES

PROFILES = {"valve": "CiA 408 fluid power (valve)", "encoder": "CiA 406 encoder",
            "pressure": "CiA 404 measuring device", "strain": "CiA 404 measuring device"}


def test_scan_finds_every_node_and_reads_its_identity(arm, bus_spec, config_file, settings_of, capsys, tmp_path):
    cfg = config_file()
    profile = settings_of(cfg).profile()
    devices = arm(profile, absent=("EncoderJ3",), values={"PressureJ2": {(0x1018, 1): 0x0000ABCD}})
    out = tmp_path / "scan.json"
    rc = main(["scan", "--bus", bus_spec, "--timeout", "0.3", "--config", str(cfg), "--json", str(out)])
    table = capsys.readouterr().out
    assert rc == 0
    rep = json.loads(out.read_text())
    ids = profile.node_ids()
    by_id = {n["node_id"]: n for n in rep["nodes"]}
    assert sorted(by_id) == sorted(d.node_id for d in devices.devices.values())
    for name, dev in devices.devices.items():
        od = canopen.import_od(str(EDS_DIR / EDS_FILES[dev.kind]), dev.node_id)
        n = by_id[ids[name]]
        vendor = 0x0000ABCD if name == "PressureJ2" else od[0x1018][1].default
        assert (n["device_type"], n["vendor_id"], n["product_code"], n["revision"], n["serial"]) == \
            (od[0x1000].default, vendor, od[0x1018][2].default, od[0x1018][3].default, od[0x1018][4].default)
        assert n["name"] == od[0x1008].default                 # 0x1008 is longer than 4 bytes: segmented
        assert n["state"] == "PRE-OPERATIONAL" and n["profile"] == PROFILES[dev.kind]
        assert n["configured"] == name
        assert n["match"] == ("ok" if name != "PressureJ2" else "vendor id 0x0000ABCD, expected 0x48444652")
    assert rep["missing"] == [{"node": "EncoderJ3", "node_id": 0x22}]
    assert "missing: EncoderJ3 (0x22) is configured but did not answer" in table
    assert devices.nmt_log == [] and all(not d.writes for d in devices.devices.values())   # read only


def test_scan_reports_the_state_of_running_nodes_and_unknown_without_heartbeats(arm, controller_bus, channel):
    from hdfra_rt.config.bus import BusSettings
    from hdfra_rt.config.controller import load_controller_config

    profile = BusSettings.of(load_controller_config()).profile()
    devices = arm(profile, values={"ValveJ1": {(0x1017, 0): 0}})       # ValveJ1 sends no heartbeat
    controller_bus.send_frame(0x000, bytes((0x01, 0x20)))                # START EncoderJ1
    assert devices.wait_until(lambda: devices["EncoderJ1"].operational)
    rep = scan(controller_bus, 0.3)
    state = {n.node_id: n.state for n in rep.nodes}
    assert state[0x20] == "OPERATIONAL" and state[0x10] == "unknown" and state[0x11] == "PRE-OPERATIONAL"
    assert all(n.configured is None and n.match is None for n in rep.nodes)   # no configuration given


def test_scan_of_an_empty_bus(controller_bus, capsys):
    rep = scan(controller_bus, 0.1)
    assert rep.nodes == [] and "no CANopen node answered" in rep.table()
