"""``candump -L vcan0`` (Debian's can-utils) records frames the project's codec put on the
kernel bus, in each bus profile; the capture decodes with ``cantools decode`` against the
profile's DBC (every frame known) and with the project's ``Codec`` (every frame accepted;
in hdfra-e2e every alive counter and CRC valid).

Every cyclic message of the profile's schedule is encoded by its DBC sender's
``Codec(profile, node=...)`` for ``ROUNDS`` rounds, so every 4-bit alive counter wraps
once. The decoded capture is printed (first and last round) and kept in HDFRA_VM_OUT.
No timing is asserted: inside an emulated guest timing means nothing.
"""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

pytest.importorskip("hdfra_rt.can.codec", reason="compiled codec not built "
                    "(HDFRA_EXT=hdfra_rt.can python3 setup.py build_ext --inplace)")

from hdfra_rt.can.bus import open_bus  # noqa: E402
from hdfra_rt.can.codec import RX_OK, Codec  # noqa: E402
from hdfra_rt.config.controller import load_controller_config  # noqa: E402

from hil.vm.guest import CandumpCapture, check_capture, out_dir, read_candump_log  # noqa: E402

ROUNDS = 18                      # > 16: every alive counter wraps once
BUS = load_controller_config().bus


# the tests' own raw-range oracle (tests/can is not a package: loaded by path)
_spec = importlib.util.spec_from_file_location(
    "hdfra_vcan_signal_ranges", Path(__file__).resolve().parents[1] / "can" / "signal_ranges.py")
_ranges = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ranges)
raw_range = _ranges.raw_range


def values_for(prof, msg, r: int) -> dict:
    """In-range physical values that change from round to round (exact raw steps)."""
    out = {}
    for sig in msg.signals:
        if prof.e2e is not None and sig.name in (prof.e2e.crc, prof.e2e.counter):
            continue
        lo, hi = raw_range(sig)
        raw = lo + ((hi - lo) * (r + 1)) // (ROUNDS + 1)
        out[sig.name] = raw * sig.scale + sig.offset
    return out


@pytest.fixture(scope="module", params=["cia", "hdfra-e2e"])
def sent_and_captured(request, vcan_spec, vcan_iface):
    prof = BUS.profile(request.param)
    names = [e.message for e in prof.schedule().entries]
    codecs = {}
    sent = []                          # (name, frame_id, data, values, counter)
    for r in range(ROUNDS):
        for name in names:
            msg = prof.db.get_message_by_name(name)
            node = msg.senders[0]
            codec = codecs.setdefault(node, Codec(prof, node=node))
            vals = values_for(prof, msg, r)
            sent.append((name, msg.frame_id, codec.encode(name, vals), vals))
    path = out_dir() / f"vcan0-codec-frames-{prof.name}.log"
    dev = open_bus(vcan_spec)          # opened first: candump's socket is the one awaited
    try:
        cap = CandumpCapture(path, iface=vcan_iface, count=len(sent)).start()
        try:
            for _, fid, data, _ in sent:
                assert dev.send_frame(fid, data), dev.stats.as_dict()
        finally:
            n = cap.wait(timeout=120)
    finally:
        dev.shutdown()
    return prof, names, sent, path, n


def test_candump_capture_decodes_with_cantools_and_every_counter_and_crc_is_valid(sent_and_captured, capsys):
    prof, names, sent, path, n = sent_and_captured
    assert n == len(sent), f"candump captured {n} of {len(sent)} frames ({path})"
    frames = read_candump_log(path)
    assert all(f.iface == "vcan0" for f in frames)
    assert [(f.frame_id, f.data) for f in frames] == [(fid, data) for _, fid, data, _ in sent]

    res = check_capture(path, prof)
    lines = [ln for ln in res.decoded_text.splitlines() if " :: " in ln]
    k = len(names)
    with capsys.disabled():
        _show(prof, path, res, lines, k)

    assert not res.unknown, res.unknown[:5]
    assert not res.rejected, res.rejected[:5]
    assert res.ok and res.frames == len(sent)
    assert set(res.by_message) == set(names) and set(res.by_message.values()) == {ROUNDS}
    # cantools names every frame as the message that was sent, in order
    assert [re.search(r":: (\w+)\(", ln).group(1) for ln in lines] == [s[0] for s in sent]
    # alive counters: 0, 1, ..., 15, 0, 1 for every E2E message (none in cia); cantools agrees
    e2e = [nm for nm in names if Codec(prof).info(nm).e2e]
    assert set(res.counters) == set(e2e) and bool(e2e) == (prof.e2e is not None)
    for nm in e2e:
        assert res.counters[nm] == [r % 16 for r in range(ROUNDS)], nm
    for ln, (nm, _, _, _) in zip(lines, sent):
        if nm in e2e:
            assert "AliveCounter: " in ln and "CRC: " in ln, ln


def test_captured_values_decode_to_what_was_sent(sent_and_captured):
    prof, _, sent, path, _ = sent_and_captured
    codec = Codec(prof)
    for f, (name, _, _, vals) in zip(read_candump_log(path), sent):
        d = codec.decode(f.frame_id, f.data)
        assert d.status == RX_OK and d.name == name, (f.line, d.reason)
        msg = prof.db.get_message_by_name(name)
        for sig, v in vals.items():
            tol = msg.get_signal_by_name(sig).scale / 2 + 1e-9 * abs(v)
            assert abs(d.values[sig] - v) <= tol, (name, sig, d.values[sig], v)


def _show(prof, path, res, lines, k):
    """Print the decoded capture (first and last round) past pytest's capture."""
    import sys

    w = sys.stdout
    w.write(f"\n--- candump -L vcan0 | cantools decode -s {prof.dbc_path.name} ({prof.name}, {path}) ---\n")
    shown = lines if len(lines) <= 2 * k else lines[:k] + [f"... {len(lines) - 2 * k} lines ..."] + lines[-k:]
    for ln in shown:
        w.write(ln + "\n")
    w.write(f"--- {res.summary()} ---\n")
    w.flush()
