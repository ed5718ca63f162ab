"""CiA 301 process data of the simulated devices in the ``cia`` profile, node by node, no
bus: the TPDO transmission rules (type, SYNC start value, no counter, event timer), the
mapping rules and mapping changes reflected in the frames, the SYNC length check, the
RPDO (synchronous, deadline watchdog), and the CiA 408 / 406 / 404 objects."""
from __future__ import annotations

import numpy as np
import pytest
from canopen.sdo import SdoAbortedError

from firmware_model.encoder import EncoderNode
from firmware_model.pressure import PressureNode
from firmware_model.strain import StrainNode
from firmware_model.valve import ValveConfig, ValveNode

DT = 1e-3


@pytest.fixture(scope="module")
def cia():
    """The cia profile as shipped: SYNC without counter."""
    from hdfra_rt.can.profile import load_profile

    return load_profile("cia")


@pytest.fixture(scope="module")
def cia240(cia):
    """The cia profile with a SYNC counter 1..240 (the default configuration)."""
    return cia.configured(sync_counter_overflow=240)


def operational(node, t=0.0):
    node.boot(t)
    node.start_operational(t)
    node.tx_hb.clear()
    node.tx_emcy.clear()
    return node


def abort_of(fn, *args) -> int:
    with pytest.raises(SdoAbortedError) as exc:
        fn(*args)
    return exc.value.code


def sent_on(node, syncs, counter_of=None):
    """SYNC numbers (0-based) on which the node's TPDO1 is due."""
    out = []
    for n in range(syncs):
        c = None if counter_of is None else counter_of(n)
        data = b"" if c is None else bytes((c,))
        node.sync_counter(data, n * DT)
        if node.tpdo_due(node.last_sync_counter, n * DT):
            out.append(n)
    return out


def encoder(prof, **kw):
    return EncoderNode("EncoderJ1", prof, 0x20, 0, **kw)


def configure_tpdo(node, ttype, start=None, timer=None):
    """Write the TPDO1 communication parameters by the CiA 301 procedure."""
    od = node.od
    cob = od.read(0x1800, 1) & 0x7FF
    od.write(0x1800, 1, cob | 0x80000000)
    od.write(0x1800, 2, ttype)
    if start is not None:
        od.write(0x1800, 6, start)
    if timer is not None:
        od.write(0x1800, 5, timer)
    od.write(0x1800, 1, cob)


# ----------------------------------------------------------------------------- TPDO rules

def test_eds_default_transmission_is_event_driven_without_timer_so_nothing_is_sent(cia):
    node = operational(encoder(cia))
    assert node.od.read(0x1800, 2) == 255 and node.od.read(0x1800, 5) == 0
    assert sent_on(node, 50) == []


@pytest.mark.parametrize("ttype", [1, 2, 10, 20])
def test_type_n_without_counter_counts_syncs_from_nmt_start(cia, ttype):
    node = operational(encoder(cia))
    configure_tpdo(node, ttype)
    assert sent_on(node, 45) == [n for n in range(45) if (n + 1) % ttype == 0]


def test_counting_restarts_at_the_next_nmt_start(cia):
    node = operational(encoder(cia))
    configure_tpdo(node, 10)
    assert sent_on(node, 7) == []
    node.nmt_command("STOP", 0.007)
    assert sent_on(node, 5) == []                           # no PDO outside OPERATIONAL
    node.nmt_command("START", 0.012)
    assert sent_on(node, 25) == [9, 19]


@pytest.mark.parametrize("ttype, start", [(2, 1), (2, 2), (10, 2), (20, 4), (10, 10)])
def test_sync_start_value_phases_the_tpdo_on_the_counter(cia240, ttype, start):
    node = operational(encoder(cia240))
    node.od.write(0x1019, 0, 240)
    configure_tpdo(node, ttype, start=start)
    got = sent_on(node, 300, counter_of=lambda n: n % 240 + 1)
    # first at the SYNC whose counter is the start value, then every n-th
    assert got == [n for n in range(300) if n >= start - 1 and (n - (start - 1)) % ttype == 0]


def test_start_value_waits_for_its_counter_even_after_a_late_start(cia240):
    node = operational(encoder(cia240))
    node.od.write(0x1019, 0, 240)
    configure_tpdo(node, 10, start=4)
    got = sent_on(node, 170, counter_of=lambda n: (n + 100) % 240 + 1)  # the counter is at 101 at start
    # CiA 301: the first transmission is at the SYNC whose counter equals 4 (after the wrap)
    assert got == [143, 153, 163]


def test_start_value_is_ignored_without_a_counter(cia):
    node = operational(encoder(cia))
    configure_tpdo(node, 10, start=4)
    assert sent_on(node, 30) == [9, 19, 29]


def test_event_timer_drives_types_254_and_255(cia):
    node = operational(encoder(cia))
    configure_tpdo(node, 254, timer=5)
    assert sent_on(node, 21) == [5, 10, 15, 20]


@pytest.mark.parametrize("ttype", [0, 241, 251, 252, 253])
def test_unsupported_transmission_types_are_refused(cia, ttype):
    node = encoder(cia)
    node.boot(0.0)
    assert abort_of(node.od.write, 0x1800, 2, ttype) == 0x06090030
    assert node.od.read(0x1800, 2) == 255


def test_inhibit_time_and_start_value_only_while_the_pdo_is_invalid(cia):
    node = encoder(cia)
    node.boot(0.0)
    assert abort_of(node.od.write, 0x1800, 6, 3) == 0x08000022
    assert abort_of(node.od.write, 0x1800, 3, 10) == 0x08000022
    node.od.write(0x1800, 1, 0x800001A0)
    node.od.write(0x1800, 6, 3)
    assert node.od.read(0x1800, 6) == 3


def test_the_cob_id_cannot_move_while_valid_nor_be_extended(cia):
    node = encoder(cia)
    node.boot(0.0)
    assert abort_of(node.od.write, 0x1800, 1, 0x1A5) == 0x06090030
    assert abort_of(node.od.write, 0x1800, 1, 0xA00001A0) == 0x06090030   # 29-bit frame
    node.od.write(0x1800, 1, 0x800001A0)
    node.od.write(0x1800, 1, 0x1A5)
    configure_tpdo(node, 1)
    node.nmt_command("START", 0.0)
    node.sync_counter(b"", 0.0)
    assert node.tpdo_due(None, 0.0) and node.tpdo_frame()[0] == 0x1A5


# ----------------------------------------------------------------------------- mapping

def remap(node, comm, mapping, entries):
    od = node.od
    cob = od.read(comm, 1) & 0x7FF
    od.write(comm, 1, cob | 0x80000000)
    od.write(mapping, 0, 0)
    for i, e in enumerate(entries, 1):
        od.write(mapping, i, e)
    od.write(mapping, 0, len(entries))
    od.write(comm, 1, cob)


def test_mapping_only_while_the_pdo_is_invalid_and_the_count_is_zero(cia):
    node = encoder(cia)
    node.boot(0.0)
    assert abort_of(node.od.write, 0x1A00, 0, 0) == 0x08000022           # PDO valid
    node.od.write(0x1800, 1, 0x800001A0)
    assert abort_of(node.od.write, 0x1A00, 1, 0x60300110) == 0x08000022  # count not 0
    node.od.write(0x1A00, 0, 0)
    node.od.write(0x1A00, 1, 0x60300110)
    assert node.od.read(0x1A00, 1) == 0x60300110


@pytest.mark.parametrize("entry, code", [
    (0x10010008, 0x06040041),        # error register: not mappable
    (0x60040010, 0x06040041),        # wrong length for a 32-bit object
    (0x60300910, 0x06040041),        # no such sub-index
    (0x55550010, 0x06020000),        # no such object
])
def test_mapping_entries_are_checked(cia, entry, code):
    node = encoder(cia)
    node.boot(0.0)
    node.od.write(0x1800, 1, 0x800001A0)
    node.od.write(0x1A00, 0, 0)
    assert abort_of(node.od.write, 0x1A00, 1, entry) == code


def test_more_than_64_bits_are_refused_when_the_count_is_written(cia):
    node = ValveNode("ValveJ1", cia, 0x10, 0)
    node.boot(0.0)
    od = node.od
    od.write(0x1800, 1, 0x80000190)
    od.write(0x1A00, 0, 0)
    for i in range(1, 6):
        od.write(0x1A00, i, 0x63010110)                 # 5 x 16 bits
    assert abort_of(od.write, 0x1A00, 0, 5) == 0x06040042
    od.write(0x1A00, 0, 4)


def test_a_new_tpdo_mapping_is_what_the_frame_carries(cia):
    node = operational(encoder(cia))
    remap(node, 0x1800, 0x1A00, [0x60300110, 0x60040020])    # speed, then position
    configure_tpdo(node, 1)
    node.observe(0.5)
    node.publish(node.sample(0.5, 0.0))
    node.publish(node.sample(0.5 + 1e-3, 1e-3))                # 1 rad/s
    fid, data = node.tpdo_frame()
    assert fid == 0x1A0 and len(data) == 6
    speed = int.from_bytes(data[0:2], "little", signed=True)
    pos = int.from_bytes(data[2:6], "little")
    c0, c1 = (round(a / (2 * np.pi) * 2**20) for a in (0.5, 0.5 + 1e-3))
    assert pos == c1
    assert speed == round((c1 - c0) / 2**20 / 1e-3 * 60 * 10)   # rev/s -> 0.1 rpm, from the counts


def test_a_remapped_frame_no_longer_matches_the_dbc_and_the_controller_drops_it(plant_params):
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet, PlantTruth

    plant = Plant(plant_params)
    plant.reset((0.0, 0.3, 0.2))
    ds = DeviceSet(plant_params, profile="cia")
    ds.boot(0.0, start_operational=True, initial_current_a=plant.rest.hold_current_a)
    v = ds.valves[1]
    v.od.write(0x1800, 1, 0x80000000 | v.tpdo.cob_id)
    v.od.write(0x1A00, 0, 1)                                    # status word only
    v.od.write(0x1800, 1, v.tpdo.cob_id)
    truth = PlantTruth().read(plant.sim)
    frames = {}
    for k in range(24):
        ds.set_setpoints(plant.rest.hold_current_a, k * DT)
        res = ds.sync(k, truth, k * DT)
        frames.update({fid: data for fid, data in res.frames})
    assert len(frames[0x191]) == 2 and len(frames[0x190]) == 4
    assert "ValveStatusJ1" in res.fresh and "ValveStatusJ2" not in res.fresh
    assert np.isnan(ds.measured.spool_pos_frac[1]) and not np.isnan(ds.measured.spool_pos_frac[0])


# ----------------------------------------------------------------------------- SYNC

def test_a_sync_of_the_wrong_length_sends_one_emcy_and_is_still_a_sync(cia):
    node = operational(encoder(cia))
    configure_tpdo(node, 1)
    assert node.od.read(0x1019) == 0
    due = []
    for n in range(5):
        node.sync_counter(bytes((n + 1,)), n * DT)             # a counter the device does not expect
        due.append(node.tpdo_due(node.last_sync_counter, n * DT))
    assert due == [True] * 5
    codes = [node.emcy_codes.name(int.from_bytes(d[:2], "little")) for _, d in node.tx_emcy]
    assert codes == ["SYNC_LENGTH_ERROR"]
    assert node.od.read(0x1001) & 0x10                        # communication error in the register
    node.sync_counter(b"", 0.005)
    assert node.od.read(0x1001) == 0


def test_sync_counter_overflow_one_is_refused(cia):
    node = encoder(cia)
    node.boot(0.0)
    assert abort_of(node.od.write, 0x1019, 0, 1) == 0x06090030
    assert abort_of(node.od.write, 0x1019, 0, 241) == 0x06090031


# ----------------------------------------------------------------------------- valve (CiA 408)

def rpdo(node, cw_name, frac=0.0):
    cw = node.control_words.code(cw_name)
    return node.rpdo.cob_id, cw.to_bytes(2, "little") + int(round(frac * 16384)).to_bytes(2, "little", signed=True)


def test_the_state_machine_runs_through_0x6040_and_0x6041(cia):
    v = operational(ValveNode("ValveJ2", cia, 0x11, 1))
    sw = v.status_words
    assert v.od.read(0x6041) == sw.code("DISABLED")
    v.od.write(0x6040, 0, v.control_words.code("HOLD"))
    assert v.od.read(0x6041) == sw.code("HOLD") and v.od.read(0x6040) == v.control_words.code("HOLD")
    v.od.write(0x6040, 0, v.control_words.code("DEVICE_MODE_ACTIVE"))
    assert v.od.read(0x6041) == sw.code("DEVICE_MODE_ACTIVE")
    v.od.write(0x6040, 0, v.control_words.code("DISABLED"))
    assert v.od.read(0x6041) == sw.code("DISABLED")


def test_an_asynchronous_rpdo_acts_on_reception_a_synchronous_one_at_the_next_sync(cia):
    v = operational(ValveNode("ValveJ1", cia, 0x10, 0))
    assert v.od.read(0x1400, 2) == 255                        # EDS default: asynchronous
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE"), 0.0)
    assert v.amp.state == "DEVICE_MODE_ACTIVE"
    v.on_frame(*rpdo(v, "DISABLED"), 0.0)
    v.od.write(0x1400, 2, 1)                                   # synchronous
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE", 0.5), 0.0005)
    assert v.amp.state == "DISABLED"                           # not yet
    v.sync(0.001)
    assert v.amp.state == "DEVICE_MODE_ACTIVE"
    assert v.amp.setpoint_a == pytest.approx(0.5 * 0.025)     # 50 % of 0x2000 = 25000 uA
    assert v.od.read(0x6300, 1) == 8192


def test_the_setpoint_is_a_fraction_of_the_coil_current_at_100_percent(cia):
    v = operational(ValveNode("ValveJ1", cia, 0x10, 0))
    v.od.write(0x2000, 0, 40000)                               # 40 mA at 100 %
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE", -0.25), 0.0)
    v.sync(0.001)
    assert v.amp.setpoint_a == pytest.approx(-0.25 * 0.040)
    assert abort_of(v.od.write, 0x2000, 0, 30000) == 0x08000022    # not with the output stage on
    assert abort_of(v.od.write, 0x6042, 0, 1) == 0x08000022
    v.on_frame(*rpdo(v, "DISABLED"), 0.002)
    v.od.write(0x6042, 0, 1)
    assert abort_of(v.od.write, 0x6042, 0, 2) == 0x06090031        # EDS range 1..1


def test_the_rpdo_deadline_is_the_setpoint_watchdog(cia):
    v = operational(ValveNode("ValveJ3", cia, 0x12, 2, ValveConfig(watchdog_reaction="FAULT_HOLD")))
    assert v.od.read(0x1400, 5) == 20
    v.od.write(0x1400, 1, 0x80000212)
    v.od.write(0x1400, 5, 50)
    v.od.write(0x1400, 1, 0x212)
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE", 0.1), 0.0)
    for k in range(1, 51):                 # the setpoint was taken over at the SYNC at 1 ms
        v.sync(k * DT)
    assert v.amp.state == "DEVICE_MODE_ACTIVE" and not v.tx_emcy
    v.sync(51 * DT)
    assert v.amp.state == "FAULT_HOLD"
    (fid, data), = v.tx_emcy
    assert fid == 0x92 and v.emcy_codes.name(int.from_bytes(data[:2], "little")) == "RPDO_TIMEOUT"
    assert v.od.read(0x1001) == v.emcy_registers.code("COMMUNICATION")


def test_a_short_rpdo_is_not_processed_and_sends_one_emcy(cia):
    v = operational(ValveNode("ValveJ1", cia, 0x10, 0))
    for _ in range(3):
        v.on_frame(0x210, b"\x07\x00\x00", 0.0)
    assert v.amp.state == "DISABLED" and v.rejected_frames == 3
    assert [v.emcy_codes.name(int.from_bytes(d[:2], "little")) for _, d in v.tx_emcy] == ["PDO_LENGTH_ERROR"]


def test_leaving_operational_disables_the_valve(cia):
    v = operational(ValveNode("ValveJ1", cia, 0x10, 0))
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE", 0.3), 0.0)
    v.sync(0.001)
    assert v.amp.state == "DEVICE_MODE_ACTIVE" and v.amp.command_a > 0
    v.nmt_command("STOP", 0.002)
    assert v.amp.state == "DISABLED" and v.amp.command_a == 0.0
    v.on_frame(*rpdo(v, "DEVICE_MODE_ACTIVE", 0.3), 0.003)     # no RPDO in STOPPED
    assert v.amp.state == "DISABLED"


def test_valve_tpdo_carries_status_word_and_spool_actual_value(cia):
    v = operational(ValveNode("ValveJ1", cia, 0x10, 0, spool_max_m=0.002))
    v.spool_now_m = -0.0005
    fid, data = v.tpdo_frame()
    assert fid == 0x190
    assert int.from_bytes(data[:2], "little") == v.status_words.code("DISABLED")
    assert int.from_bytes(data[2:], "little", signed=True) == -4096
    assert v.od.read(0x6301, 1) == -4096


# ----------------------------------------------------------------------------- encoder (CiA 406)

def test_position_value_wraps_at_2_32_below_zero(cia):
    node = operational(encoder(cia))
    (pv,) = node.sample(-0.001, 0.0)
    assert pv == 2**32 - round(0.001 / (2 * np.pi) * 2**20)


def test_resolution_preset_and_direction_act_on_the_position_value(cia):
    node = encoder(cia)
    node.boot(0.0)
    node.od.write(0x6001, 0, 4096)
    lsb = 2 * np.pi / 4096
    c0 = round(1.0 / lsb)
    node.observe(1.0)
    node.od.write(0x6003, 0, 1000)                            # preset: the position now reads 1000
    assert node.od.read(0x6004) == 1000
    assert node.sample(1.0 + 3 * lsb, 0.0) == (1003,)
    node.od.write(0x6000, 0, 1)                                # code sequence: counting down
    offset = 1000 - c0
    assert node.sample(1.0 + 3 * lsb, 0.001) == ((offset - (c0 + 3)) % 2**32,)
    assert node.sample(1.0 + 5 * lsb, 0.002) == ((offset - (c0 + 5)) % 2**32,)
    node.start_operational(0.0)
    assert abort_of(node.od.write, 0x6001, 0, 1024) == 0x08000022   # not in OPERATIONAL


def test_preset_survives_a_reset_node(cia):
    node = encoder(cia)
    node.boot(0.0)
    node.observe(0.2)
    node.od.write(0x6003, 0, 5)
    node.od.write(0x1017, 0, 40)
    node.nmt_command("RESET_NODE", 0.1)
    assert node.od.read(0x6003) == 5 and node.od.read(0x6004) == 5
    assert node.od.read(0x1017) == 100                         # communication objects: power-on values


def test_encoder_alarm_goes_to_emcy_and_the_alarms_object(cia):
    node = operational(encoder(cia))
    node.enc.set_alarm(True)
    node.sample(0.1, 0.0)
    assert node.od.read(0x6503) == 1
    assert [node.emcy_codes.name(int.from_bytes(d[:2], "little")) for _, d in node.tx_emcy] == ["SENSOR"]
    node.enc.set_alarm(False)
    node.sample(0.1, 0.001)
    assert node.od.read(0x6503) == 0 and node.od.read(0x1001) == 0


def test_speed_above_the_limit_is_a_warning_without_emcy(cia):
    node = operational(encoder(cia))
    node.sample(0.0, 0.0)
    node.sample(0.01, 0.001)                                   # 10 rad/s > 6
    assert node.enc.status == "WARNING" and node.od.read(0x6505) == 1 and not node.tx_emcy


# ----------------------------------------------------------------------------- analogue inputs (CiA 404)

def test_pressure_process_values_in_hundredths_of_a_bar(cia):
    from firmware_model.pressure import PressureConfig

    node = operational(PressureNode("PressureJ1", cia, 0x30, 0, PressureConfig(noise_sigma_pa=0.0)))
    assert node.sample(12.3456e6, 0.4994e6, 0.0) == (12346, 499)
    assert node.od.read(0x7130, 1) == 0                        # published only when sent
    node.publish((12346, 499))
    assert (node.od.read(0x7130, 1), node.od.read(0x7130, 2)) == (12346, 499)
    assert node.tpdo_frame() == (0x1B0, (12346).to_bytes(2, "little") + (499).to_bytes(2, "little"))


def test_pressure_unit_and_decimals_set_the_resolution(cia):
    from firmware_model.pressure import PressureConfig

    node = PressureNode("PressureJ1", cia, 0x30, 0, PressureConfig(noise_sigma_pa=0.0))
    node.boot(0.0)
    node.od.write(0x6131, 1, 0x034E0000)                       # kilobar (prefix 10^3)
    assert node.sample(12.3456e6, 0.0, 0.0)[0] == round(12.3456e6 / 1e8 * 100)
    assert abort_of(node.od.write, 0x6131, 1, 0x00220000) == 0x06090030   # not a pressure unit
    assert abort_of(node.od.write, 0x6132, 1, 3) == 0x06090031


def test_over_range_goes_to_emcy_and_the_ai_status(cia):
    from firmware_model.pressure import PressureConfig

    node = operational(PressureNode("PressureJ2", cia, 0x31, 1, PressureConfig(noise_sigma_pa=0.0)))
    node.sample(40e6, 1e6, 0.0)
    assert (node.od.read(0x6150, 1), node.od.read(0x6150, 2)) == (2, 0)
    assert [node.emcy_codes.name(int.from_bytes(d[:2], "little")) for _, d in node.tx_emcy] == ["SENSOR_OUT_OF_RANGE"]
    node.dev.set_fault(True)
    node.sample(1e6, 1e6, 0.001)
    assert node.od.read(0x6150, 1) == 1


def test_strain_process_values_in_tenths_of_a_microstrain(cia):
    from firmware_model.strain import StrainConfig

    node = operational(StrainNode("StrainL3", cia, 0x40, np.eye(2), StrainConfig(noise_sigma=0.0)))
    assert node.sample(12.34e-6, -3.1e-3, 0.0) == (123, -30000)
    assert node.dev.status == "OVER_RANGE" and node.ai_status == [0, 4]
