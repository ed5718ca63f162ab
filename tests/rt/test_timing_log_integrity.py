"""Timing log format 2: a CRC-32 per record (and over the header and the footer). A
corrupt region is reported as corrupt, named, and left out of every figure; it never
turns into wrong counts. Format-1 logs (no checksums) still read."""
from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from hdfra_rt.cli import main
from hdfra_rt.rt import loop
from hdfra_rt.rt.report import analyze
from hdfra_rt.rt.runtime import Runtime
from hdfra_rt.rt.schedule import Schedule
from hdfra_rt.rt.timing_log import (FILE_RECORD_DTYPE, RECORD_DTYPE, TimingLogError, read_timing_log)

from .conftest import SimWorker

P = 1_000_000
V1_FIXTURE = Path(__file__).with_name("fixtures") / "timing_v1.htl"
# an overrun every 37 cycles (2 periods late): overruns are spread over the records
SPANS = {n: 2 * P for n in range(50, 3000, 37)}


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("htl") / "clean.htl"
    Runtime(Schedule(), lambda s: SimWorker(compute_ns=lambda n: SPANS.get(n, 30_000)),
            clock=loop.SimClock(start_ns=0, wake_latency_ns=2_000), timing_log=str(path), max_cycles=2500,
            flush_interval_s=0.01).run()
    return path


def _body_start(data: bytes) -> int:
    return 24 + int.from_bytes(data[12:16], "little")


def _corrupt(clean: Path, out: Path, offset_in_records: int, payload: bytes) -> None:
    data = bytearray(clean.read_bytes())
    start = _body_start(data) + offset_in_records
    data[start:start + len(payload)] = payload
    out.write_bytes(bytes(data))


def test_every_stored_record_carries_the_crc32_of_its_80_bytes(clean_log):
    data = clean_log.read_bytes()
    assert data[:8] == b"HDFRATL\0" and struct.unpack_from("<I", data, 8)[0] == 2
    hlen, hcrc, size = struct.unpack_from("<III", data, 12)
    assert size == FILE_RECORD_DTYPE.itemsize == 84 and zlib.crc32(data[24:24 + hlen]) == hcrc
    header, rec = read_timing_log(str(clean_log))
    raw = np.frombuffer(data, dtype=FILE_RECORD_DTYPE, count=len(rec), offset=_body_start(data))
    first = raw[:1].view(np.uint8)
    assert zlib.crc32(first[:80].tobytes()) == int(raw["crc32"][0])
    assert header["integrity"] == {"format_version": 2, "checksums": header["record"]["checksum"],
                                   "corrupt_records": 0, "corrupt_ranges": [], "footer": "ok"}


@pytest.mark.parametrize("kind", ["random", "0xff"])
def test_400_corrupt_bytes_are_named_and_left_out_of_every_figure(clean_log, tmp_path, capsys, kind):
    h0, clean = read_timing_log(str(clean_log))
    a0 = analyze(h0, clean)
    # place the damage over an overrun record, starting inside the record before it
    first_ov = int(np.nonzero(clean["overrun"])[0][3])
    offset = (first_ov - 1) * 84 + 29
    payload = (np.random.default_rng(17).integers(0, 256, 400, dtype=np.uint8).tobytes()
               if kind == "random" else b"\xff" * 400)
    bad = tmp_path / "bad.htl"
    _corrupt(clean_log, bad, offset, payload)
    hit = list(range(offset // 84, (offset + 399) // 84 + 1))          # the records the bytes touch
    assert len(hit) == 6 and first_ov in hit
    js = tmp_path / "r.json"
    assert main(["timing-report", str(bad), "--json", str(js)]) == 0
    cap = capsys.readouterr()
    d = json.loads(js.read_text())
    cr = d["corrupt_records"]
    assert cr["count"] == len(hit)
    (run,) = cr["ranges"]
    assert (run["first_record"], run["last_record"]) == (hit[0], hit[-1])
    assert (run["seq_first"], run["seq_last"], run["seq_exact"]) == (hit[0], hit[-1], True)
    # the figures: the clean log's minus what was in the corrupt records, nothing invented
    lost_overruns = int(clean["overrun"][hit].sum())
    assert lost_overruns >= 1
    assert d["overruns"]["count"] == a0["overruns"]["count"] - lost_overruns
    assert d["overruns"]["skipped_periods"] == a0["overruns"]["skipped_periods"] - int(clean["skipped"][hit].sum())
    assert d["records"] == a0["records"] - len(hit)
    assert d["missing_records"] == 0                                     # corrupt, not missing
    assert d["frames"]["sent"] == a0["frames"]["sent"] - int(clean["frames_sent"][hit].sum())
    assert d["overruns"]["loop_count"] == a0["overruns"]["count"]        # the footer still says what ran
    assert f"records {hit[0]}..{hit[-1]} of the file ({len(hit)}), seq {hit[0]}..{hit[-1]}" in cap.out
    assert "CORRUPT" in cap.out and "warning:" in cap.err


def test_a_corrupt_footer_is_reported_and_the_records_still_count(clean_log, tmp_path):
    data = bytearray(clean_log.read_bytes())
    data[-20] ^= 0x01                                  # inside the footer's JSON
    p = tmp_path / "f.htl"
    p.write_bytes(bytes(data))
    header, rec = read_timing_log(str(p))
    _, clean = read_timing_log(str(clean_log))
    assert header["footer"] is None and header["integrity"]["footer"] == "corrupt"
    assert np.array_equal(rec, clean)
    a = analyze(header, rec)
    assert a["corrupt_records"]["count"] == 0 and not a["complete"]


def test_a_corrupt_header_is_an_error_not_a_guess(clean_log, tmp_path):
    data = bytearray(clean_log.read_bytes())
    data[30] ^= 0x20
    p = tmp_path / "h.htl"
    p.write_bytes(bytes(data))
    with pytest.raises(TimingLogError, match="header is corrupt"):
        read_timing_log(str(p))


def test_a_format_1_log_still_reads():
    """tests/rt/fixtures/timing_v1.htl was written by the format-1 writer (300 substeps,
    overruns at cycles 40, 123 and 250)."""
    header, rec = read_timing_log(str(V1_FIXTURE))
    assert header["format_version"] == 1 and header["integrity"]["checksums"] == "none (format 1)"
    assert rec.dtype == RECORD_DTYPE and len(rec) == 300
    a = analyze(header, rec)
    assert a["complete"] and a["overruns"]["count"] == 3 and a["missing_records"] == 0
    assert a["corrupt_records"]["count"] == 0
    assert sorted(int(c) for c in rec["cycle"][rec["overrun"] == 1]) == [40, 123, 250]


def test_timing_report_reads_the_format_1_fixture(capsys):
    assert main(["timing-report", str(V1_FIXTURE)]) == 0
    out = capsys.readouterr().out
    assert "overruns : 3" in out and "complete" in out
