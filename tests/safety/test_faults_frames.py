"""Frame-level faults: the effect of each on a frame list, determinism with a seed."""
import pytest

from hdfra_rt.can.codec import Codec, ControllerCodec
from hil.rig.faults import ErrorFrame, FaultInjector, FaultyBus, send_frames

from .synth import db, profile, BUS

C = Codec(profile())


def sync_frames(n):
    """A small device frame list per SYNC: a pressure, an encoder every 10th."""
    c = n % 16
    out = [(0x1B0, C.encode("PressureJ1", (0, 1e7, 2e7), counter=c))]
    if n % 10 == 1:
        out.append((0x1A1, C.encode("EncoderJ2", (0, 0.001 * n), counter=(n // 10) % 16)))
    out.append((0x720, C.encode("HeartbeatEncoderJ1", (5,), counter=c)))
    return out


def run(specs, n_syncs=200, seed=0, dt=0.001):
    inj = FaultInjector(specs, seed, profile=profile(), substep_s=dt)
    got = []
    for n in range(n_syncs):
        t = n * dt
        inj.before_sync(n, t, None)
        got.append(inj.on_sync(n, t, sync_frames(n)))
    return inj, got


def test_no_fault_is_identity():
    _, got = run([])
    assert got == [sync_frames(n) for n in range(200)]


def test_random_drop_rate_and_determinism():
    inj, got = run(["drop:0.2"], 2000)
    total = sum(len(sync_frames(n)) for n in range(2000))
    kept = sum(len(g) for g in got)
    assert 0.15 < 1 - kept / total < 0.25
    _, again = run(["drop:0.2"], 2000)
    assert again == got
    _, other = run(["drop:0.2"], 2000, seed=1)
    assert other != got
    assert inj.records()[0]["affected"] == total - kept


def test_drop_by_id_in_window():
    inj, got = run(["drop:0x1A1@0.05s+50ms"])
    for n, g in enumerate(got):
        ids = [f[0] for f in g]
        expect = n % 10 == 1 and not (50 <= n < 100)
        assert (0x1A1 in ids) == expect
    r = inj.records()[0]
    assert r["onset_s"] == pytest.approx(0.051) and r["affected"] == 5


def test_node_silence_and_timeout():
    _, got = run(["node-silence:EncoderJ1@0.1s"])
    assert all(0x720 not in [f[0] for f in g] for g in got[100:])
    assert all(0x720 in [f[0] for f in g] for g in got[:100])
    _, got = run(["encoder-timeout:J2@0.1s"])
    assert all(0x1A1 not in [f[0] for f in g] for g in got[100:])


def test_delay_whole_substeps():
    _, got = run(["delay:5ms@0.1s"])
    assert got[100] == [] and got[104] == []
    assert got[105] == sync_frames(100)
    assert got[150] == sync_frames(145)


def test_delay_one_id_only():
    _, got = run(["delay:3ms@0.1s,id=EncoderJ2"])
    assert [f[0] for f in got[101]] == [0x1B0, 0x720]
    assert got[104][0] == sync_frames(101)[1]


def test_duplicate_rejected_as_repeated_counter():
    _, got = run(["duplicate:PressureJ1@0.1s"])
    assert got[150][0] == got[150][1]
    rx = ControllerCodec(profile(), bus=BUS)
    from hdfra_rt.can.codec import RX_REPEATED_COUNTER, MeasurementBuffer
    m = MeasurementBuffer()
    assert [rx.decode_to(m, *f) for f in got[150][:2]] == [0, RX_REPEATED_COUNTER]


def test_reorder_swaps_behind_next_frame_of_same_id():
    _, got = run(["reorder:PressureJ1@0.1s+1ms"])
    assert [f[0] for f in got[100]] == [0x720]
    assert got[101][0] == sync_frames(101)[0] and got[101][1] == sync_frames(100)[0]


def test_crc_corruption_rejected():
    _, got = run(["crc:PressureJ1@0.1s"])
    from hdfra_rt.can.codec import RX_BAD_CRC, MeasurementBuffer
    rx = ControllerCodec(profile(), bus=BUS)
    assert rx.decode_to(MeasurementBuffer(), *got[120][0]) == RX_BAD_CRC
    assert rx.decode_to(MeasurementBuffer(), *got[50][0]) == 0


def test_stuck_counter_valid_crc_repeated_counter():
    from hdfra_rt.can.codec import RX_REPEATED_COUNTER, MeasurementBuffer
    _, got = run(["stuck-counter:PressureJ1@0.1s"])
    rx = ControllerCodec(profile(), bus=BUS)
    m = MeasurementBuffer()
    status = [rx.decode_to(m, *g[0]) for g in got[95:110]]
    assert status[:5] == [0] * 5
    assert all(s == RX_REPEATED_COUNTER for s in status[5:])


def test_bus_error_frames_in_window():
    inj, got = run(["bus-error@0.1s+10ms,rate=2"])
    errs = [sum(isinstance(f, ErrorFrame) for f in g) for g in got]
    assert errs[99] == 0 and errs[100] == 2 and errs[109] == 2 and errs[110] == 0
    assert inj.records()[0]["affected"] == 20


def test_kill_plant_silences_everything_and_calls_back():
    calls = []
    inj = FaultInjector(["kill-plant@0.1s"], on_kill_plant=lambda: calls.append(1))
    for n in range(200):
        inj.before_sync(n, n * 0.001, None)
        out = inj.on_sync(n, n * 0.001, sync_frames(n))
        assert (out == []) == (n >= 100)
    assert calls == [1] and inj.plant_killed
    assert inj.filter_async(0.2, [(0x90, bytes(8))]) == []


def test_kill_controller_callback_once():
    calls = []
    inj = FaultInjector(["kill-controller@0.05s"], on_kill_controller=lambda: calls.append(1))
    for n in range(100):
        inj.before_sync(n, n * 0.001, None)
    assert calls == [1] and inj.records()[0]["onset_s"] == pytest.approx(0.05)


def test_records_format():
    inj, _ = run(["drop:0.05", "estop@5s"], 100)
    r = inj.records()
    assert set(r[0]) == {"kind", "spec", "target", "scheduled_s", "onset_s", "end_s", "affected"}
    assert r[1]["onset_s"] is None                   # never reached


def test_faulty_bus_and_send_frames_on_virtual_bus():
    import uuid

    from hdfra_rt.can.bus import open_bus
    ch = f"virtual:faults-{uuid.uuid4().hex[:8]}"
    a, b = open_bus(ch), open_bus(ch)
    try:
        inj = FaultInjector(["node-silence:EncoderJ1@0s", "bus-error@0s+1ms"])
        fb = FaultyBus(a, inj)
        assert fb.send_frame(0x720, C.encode("HeartbeatEncoderJ1", (5,))) is False
        assert fb.send_frame(0x1B0, sync_frames(0)[0][1])
        inj.before_sync(0, 0.0, None)
        fb.sync(0, 0.0, sync_frames(0))
        got = b.drain()
        assert [m.arbitration_id for m in got] == [0x1B0, 0x1B0]
        assert b.stats.rx_error_frames == 1
        assert fb.stats is a.stats
    finally:
        a.shutdown()
        b.shutdown()
