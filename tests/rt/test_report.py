"""timing-report figures, text, JSON and PNG; the timing log reader's edge cases."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hdfra_rt.cli import main
from hdfra_rt.rt import loop
from hdfra_rt.rt.report import analyze, format_text, stats
from hdfra_rt.rt.runtime import Runtime
from hdfra_rt.rt.schedule import Schedule
from hdfra_rt.rt.timing_log import (RECORD_DTYPE, TimingLogError, encode_header,
                                    read_timing_log)

from .conftest import SimWorker

P = 1_000_000


def make_log(tmp_path, cycles=2000, spans=None, wake_latency_ns=2_000):
    spans = spans or {}
    clock = loop.SimClock(start_ns=0, wake_latency_ns=wake_latency_ns)
    path = str(tmp_path / "r.htl")
    Runtime(Schedule(), lambda s: SimWorker(compute_ns=lambda n: spans.get(n, 30_000)), clock=clock,
            timing_log=path, max_cycles=cycles, flush_interval_s=0.01).run()
    return path


def test_stats_percentiles():
    s = stats(np.arange(1001, dtype=float))
    assert s["min"] == 0 and s["max"] == 1000 and s["p50"] == 500 and s["p99"] == 990
    assert s["p999"] == pytest.approx(999) and s["avg"] == 500
    assert stats(np.zeros(0))["p99"] is None


def test_analyze_figures(tmp_path):
    path = make_log(tmp_path, spans={105: 3 * P + 10, 707: P + 1})
    header, rec = read_timing_log(path)
    a = analyze(header, rec)
    assert a["records"] == 2000 and a["complete"] and a["missing_records"] == 0
    assert a["wake_latency_us"]["p50"] == 2.0 and a["wake_latency_us"]["max"] == 2.0
    assert a["compute_us"]["p50"] == 30.0
    assert a["drain_us"]["p99"] == 0.0
    assert a["period_jitter_us"]["max"] == 0.0
    ov = a["overruns"]
    assert ov["count"] == 2 and ov["skipped_periods"] == 3 + 1
    assert ov["by_substep"][5] == 1 and ov["by_substep"][7] == 1
    e = ov["events"][0]
    assert (e["cycle"], e["major"], e["substep"], e["skipped"]) == (105, 10, 5, 3)
    assert e["compute_us"] == pytest.approx(3000.01) and e["late_us"] > 2000
    assert sum(a["histogram"]["counts"]) == 2000
    assert a["frames"] == {"sent": 4000, "received": 6000, "rejected": 2000, "max_received_per_substep": 3}


def test_text_report_lists_everything(tmp_path):
    path = make_log(tmp_path, spans={105: 3 * P})
    header, rec = read_timing_log(path)
    text = format_text(header, analyze(header, rec), path)
    for needle in ("wake latency", "timer latency", "compute", "period jitter", "p99.9", "overruns : 1",
                   "10.5", "histogram", "schedule", "settings", "host", "versions", "complete"):
        assert needle in text, needle


def test_cli_timing_report_json_and_plot(tmp_path, capsys):
    path = make_log(tmp_path, spans={12: 2 * P})
    js = tmp_path / "r.json"
    png = tmp_path / "r.png"
    args = ["timing-report", path, "--json", str(js)]
    try:
        import matplotlib  # noqa: F401
        args += ["--plot", str(png)]
    except ImportError:
        png = None
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "wake latency" in out and "overruns : 1" in out
    d = json.loads(js.read_text())
    for key in ("wake_latency_us", "compute_us", "period_jitter_us", "timer_latency_us"):
        assert set(d[key]) >= {"min", "avg", "p50", "p99", "p999", "max"}
    assert d["overruns"]["count"] == 1 and d["overruns"]["events"][0]["cycle"] == 12
    assert d["header"]["schedule"]["substeps"] == 10
    if png is not None:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_timing_report_errors(tmp_path, capsys):
    assert main(["timing-report", str(tmp_path / "missing.htl")]) == 2
    bad = tmp_path / "bad.htl"
    bad.write_bytes(b"not a log at all")
    assert main(["timing-report", str(bad)]) == 2
    assert "not an hdfra timing log" in capsys.readouterr().err


def test_empty_log_reads(tmp_path):
    p = tmp_path / "e.htl"
    p.write_bytes(encode_header({"schedule": Schedule().as_dict()}))
    header, rec = read_timing_log(str(p))
    assert len(rec) == 0 and header["footer"] is None
    a = analyze(header, rec)
    assert a["records"] == 0 and "records" in format_text(header, a)


def test_reader_rejects_other_versions(tmp_path):
    data = bytearray(encode_header({}))
    data[8] = 9
    p = tmp_path / "v.htl"
    p.write_bytes(bytes(data))
    with pytest.raises(TimingLogError, match="version"):
        read_timing_log(str(p))


def test_header_is_aligned_and_documents_the_record(tmp_path):
    path = make_log(tmp_path, cycles=10)
    data = open(path, "rb").read()
    hlen = int.from_bytes(data[12:16], "little")
    assert (24 + hlen) % 64 == 0      # format 2: a 24-byte preamble (magic, version, H, CRC, record size)
    header, _ = read_timing_log(path)
    assert header["record"]["itemsize"] == RECORD_DTYPE.itemsize
    assert [f[0] for f in header["record"]["fields"]] == list(RECORD_DTYPE.names)
    for key in ("schedule", "settings", "host", "versions", "clock", "start_ns"):
        assert key in header
    assert {"python", "cython", "python_can", "numpy"} <= set(header["versions"])
