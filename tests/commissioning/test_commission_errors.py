"""Bad input at commissioning (`hdfra-rt commission`): each one line `error: ...` naming the
node, its id and what is wrong, exit code 2 (a node that never appeared within the wait
included: the deployed unit waits for late nodes instead, docs/deploy.md), and nothing started (no NMT START on the bus,
every device still PRE-OPERATIONAL)."""
from __future__ import annotations

import json

import pytest

from hdfra_rt.cli import main
from hdfra_rt.commissioning.sdo import CommissioningError, commission

#: (test id, CanopenArm options, [bus] values (+ "identity": [bus.identity.*], "argv": more
#: options), the error line)
CASES = [
    ("wrong-device-type", {"values": {"EncoderJ2": {(0x1000, 0): 0x00020198}}}, {},
     "error: EncoderJ2 (0x21): wrong device type: 0x1000 = 0x00020198 (CiA 408 fluid power (valve)), "
     "expected a CiA 406 device (bus profile cia)"),
    ("sdo-abort", {"limits": {"ValveJ2": {(0x1800, 2): (254, 255)}}}, {},      # event-driven TPDOs only
     "error: ValveJ2 (0x11): SDO abort writing 0x1800 sub 2: 0x06090030 value range of parameter exceeded "
     "(value 0x14: TPDO1 ValveStatusJ2: synchronous, every 20 SYNC)"),
    ("missing-node", {"absent": ("PressureJ3",)}, {"boot_timeout_s": 0.3},
     "error: PressureJ3 (0x32) never appeared within 0.3 s (bus.boot_timeout_s): no boot-up, heartbeat or "
     "SDO answer (powered? node id, bit rate, termination?)"),
    ("node-gone-quiet", {"mute_sdo": ("StrainL3",)}, {"sdo_timeout_s": 0.1},
     "error: StrainL3 (0x40): no SDO answer reading 0x1000 sub 0 within 3 x 0.1 s (bus.sdo_timeout_s; node gone? "
     "node id or bit rate wrong?)"),
    ("another-vendor", {"values": {"ValveJ3": {(0x1018, 1): 0x000001A2}}}, {},
     "error: ValveJ3 (0x12): another vendor: vendor id 0x000001A2, expected 0x48444652 "
     "(bus.identity.valve.vendor_id)"),
    ("another-product", {"values": {"EncoderJ1": {(0x1018, 2): 0x04060002}}}, {},
     "error: EncoderJ1 (0x20): another product: product code 0x04060002, expected 0x04060001 "
     "(bus.identity.encoder.product_code)"),
    ("old-revision", {"values": {"PressureJ1": {(0x1018, 3): 0x00010000}}},
     {"identity": {"pressure": {"revision_min": 0x00020000}}},
     "error: PressureJ1 (0x30): revision 0x00010000 below the minimum 0x00020000 "
     "(bus.identity.pressure.revision_min)"),
    ("encoder-resolution", {"values": {"EncoderJ3": {(0x6001, 0): 4096}}}, {},
     "error: EncoderJ3 (0x22): encoder resolution 4096 counts per revolution (0x6001), expected 1048576 "
     "(bus.encoder_counts_per_rev)"),
    ("pressure-unit", {"values": {"PressureJ2": {(0x6131, 1): 0x00AB0000}}}, {},        # psi, not bar
     "error: PressureJ2 (0x31): 0x6131 sub 1 = 0xAB0000, expected 0x4E0000 (the DBC's scale assumes this: "
     "[checks.pressure] of profile cia)"),
    ("late-node-after-the-wait", {"boot_delay_s": {"ValveJ1": 1.5}}, {"boot_timeout_s": 10.0, "argv": ["--boot-timeout", "0.3"]},
     "error: ValveJ1 (0x10) never appeared within 0.3 s (bus.boot_timeout_s): no boot-up, heartbeat or SDO "
     "answer (powered? node id, bit rate, termination?)"),
]


@pytest.mark.parametrize("options,bus,expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_started(arm, bus_spec, config_file, settings_of, capsys, tmp_path,
                                                      options, bus, expected):
    bus = dict(bus)
    identity, argv = bus.pop("identity", None), bus.pop("argv", [])
    cfg = config_file(bus=bus, identity=identity)
    devices = arm(settings_of(cfg).profile(), **options)
    out_json = tmp_path / "report.json"
    rc = main(["commission", "--bus", bus_spec, "--config", str(cfg), "--json", str(out_json), *argv])
    err = capsys.readouterr().err
    error_lines = [l for l in err.splitlines() if l.startswith("error:")]
    assert rc == 2
    assert error_lines == [expected], err
    assert "Traceback" not in err
    assert devices.nmt_starts() == []
    assert all(d.node.nmt.state == "PRE-OPERATIONAL" for d in devices.devices.values() if d.powered)
    report = json.loads(out_json.read_text())          # what was done before the failure is kept
    assert report["error"] == expected[len("error: "):] and report["nmt_start"] == []


def test_nothing_is_written_unless_every_node_passed_its_checks(arm, controller_bus, config_file, settings_of):
    cfg = config_file()
    devices = arm(settings_of(cfg).profile(), values={"StrainL3": {(0x1018, 1): 0x1234}})   # the last node
    with pytest.raises(CommissioningError) as info:
        commission(controller_bus, cfg)
    assert info.value.kind == "vendor_id" and (info.value.node, info.value.node_id) == ("StrainL3", 0x40)
    assert (info.value.index, info.value.sub) == (0x1018, 1)
    assert all(not d.writes for d in devices.devices.values())
    assert devices.nmt_log == [] and info.value.report.started == []


def test_an_abort_keeps_its_code_and_where(arm, controller_bus, config_file, settings_of):
    cfg = config_file()
    arm(settings_of(cfg).profile(), limits={"ValveJ1": {(0x6042, 0): (2, 2)}})     # this build: mode 2 only
    with pytest.raises(CommissioningError) as info:
        commission(controller_bus, cfg)
    e = info.value
    assert (e.kind, e.node, e.index, e.sub, e.abort_code) == ("abort", "ValveJ1", 0x6042, 0, 0x06090030)
    assert str(e).startswith("ValveJ1 (0x10): SDO abort writing 0x6042 sub 0: 0x06090030 value range")


@pytest.mark.parametrize("argv,expected", [
    (["--config", "nope.toml"], "nope.toml"),
    (["--bus-profile", "nope"], "unknown bus profile 'nope'"),
    (["--boot-timeout", "-1"], "--boot-timeout: -1 s is out of range"),
], ids=["config-file", "bus-profile", "boot-timeout"])
def test_bad_options_are_one_line_exit_2(bus_spec, config_file, capsys, argv, expected):
    cfg = config_file()
    args = ["commission", "--bus", bus_spec, "--config", str(cfg)]
    if argv[0] == "--config":
        args = ["commission", "--bus", bus_spec] + argv
    else:
        args += argv
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err
