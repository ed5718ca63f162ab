"""Timing report: the cyclictest view of a timing log, and more.

Figures (microseconds), each as min / avg / p50 / p99 / p99.9 / max:

* wake latency   t_wake - t_sched: how late the loop started a substep (after sleep +
                 spin tail): what the controller sees;
* timer latency  when clock_nanosleep returned vs. the time it was armed for
                 (deadline - spin): the cyclictest-comparable kernel figure;
* bus drained    t_drained - t_wake (SYNC sent, receive queue empty);
* compute        t_done - t_drained (decode + controller step + encode; measured
                 from t_wake when the worker does not report t_drained);
* cycle busy     t_end - t_wake (worker returned, setpoints sent): I/O + compute,
                 what decides an overrun;
* period jitter  |wake-to-wake interval - period| over consecutive substeps;

plus overruns (count, skipped periods, where: major.substep, and their breakdown),
frame counts, lost records, and a latency histogram (text; PNG with plot()).

Records whose checksum fails (timing log format 2) never reach these figures: the
reader leaves them out, and the report names them (``corrupt_records``: count and the
runs of records with their seq numbers and byte ranges). Missing records (seq gaps the
ring lost) are counted apart from corrupt ones.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .timing_log import read_timing_log

HIST_EDGES_US = [0, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, math.inf]
MAX_EVENTS = 1000


def stats(values_us: np.ndarray) -> dict:
    v = np.asarray(values_us, dtype=np.float64)
    if v.size == 0:
        return {"n": 0, "min": None, "avg": None, "p50": None, "p99": None, "p999": None, "max": None}
    p50, p99, p999 = np.percentile(v, [50, 99, 99.9])
    r = lambda x: round(float(x), 3)  # noqa: E731
    return {"n": int(v.size), "min": r(v.min()), "avg": r(v.mean()), "p50": r(p50),
            "p99": r(p99), "p999": r(p999), "max": r(v.max())}


def histogram(values_us: np.ndarray, edges: list[float] = HIST_EDGES_US) -> dict:
    counts, _ = np.histogram(np.asarray(values_us, dtype=np.float64), bins=np.array(edges))
    return {"edges_us": [e if math.isfinite(e) else None for e in edges],
            "counts": [int(c) for c in counts]}


def _period_ns(header: dict, rec: np.ndarray) -> int:
    sched = header.get("schedule") or {}
    if sched.get("substep_ns"):
        return int(sched["substep_ns"])
    if len(rec) > 1:
        dc = np.diff(rec["cycle"].astype(np.int64))
        dt = np.diff(rec["t_sched_ns"])
        ok = dc > 0
        if ok.any():
            return int(np.median(dt[ok] / dc[ok]))
    return 1_000_000


def analyze(header: dict, rec: np.ndarray) -> dict:
    """All report figures as a JSON-ready dict."""
    period = _period_ns(header, rec)
    sched = header.get("schedule") or {}
    spin = int(sched.get("spin_ns", 0) or 0)
    substeps = int(sched.get("substeps", 1) or 1)
    footer = header.get("footer")
    integrity = header.get("integrity") or {}
    corrupt = int(integrity.get("corrupt_records", 0))
    n = len(rec)
    out: dict[str, Any] = {
        "records": n,
        "complete": bool(footer and footer.get("complete")),
        "stop_reason": (footer or {}).get("stop_reason"),
        "signal": (footer or {}).get("signal"),
        "safe_stop": (footer or {}).get("safe_stop"),
        "error": (footer or {}).get("error"),
        "period_us": period / 1e3,
        "spin_us": spin / 1e3,
        "substeps": substeps,
        "truncated_bytes": header.get("truncated_bytes", 0),
        "checksums": integrity.get("checksums"),
        "footer_state": integrity.get("footer"),
        "corrupt_records": {"count": corrupt, "ranges": integrity.get("corrupt_ranges", [])},
    }
    if n == 0:
        out.update({k: stats(np.zeros(0)) for k in
                    ("wake_latency_us", "timer_latency_us", "drain_us", "compute_us", "busy_us",
                     "period_jitter_us")})
        out["overruns"] = {"count": 0, "skipped_periods": 0, "by_substep": [0] * substeps, "events": []}
        out["frames"] = {"sent": 0, "received": 0, "rejected": 0}
        out["missing_records"] = max(0, int((footer or {}).get("records") or 0) - corrupt)
        out["duration_s"] = 0.0
        out["histogram"] = histogram(np.zeros(0))
        return out
    t_sched = rec["t_sched_ns"].astype(np.int64)
    t_wake = rec["t_wake_ns"].astype(np.int64)
    t_done = rec["t_done_ns"].astype(np.int64)
    t_end = rec["t_end_ns"].astype(np.int64)
    t_drain = rec["t_drained_ns"].astype(np.int64)
    wake = (t_wake - t_sched) / 1e3
    seq = rec["seq"].astype(np.int64)
    # the timer was armed only if the previous cycle ended before deadline - spin (known
    # only when the previous record is there: not after a lost or corrupt one)
    armed = np.ones(n, dtype=bool)
    armed[1:] = (np.diff(seq) == 1) & (t_end[:-1] < (t_sched[1:] - spin))
    timer = (rec["timer_wake_rel_ns"].astype(np.int64) + spin) / 1e3
    has_drain = t_drain > 0
    drain = (t_drain[has_drain] - t_wake[has_drain]) / 1e3
    compute = (t_done - np.where(has_drain, t_drain, t_wake)) / 1e3
    busy = (t_end - t_wake) / 1e3
    cyc = rec["cycle"].astype(np.int64)
    consecutive = (np.diff(cyc) == 1) & (np.diff(seq) == 1)
    jitter = (np.diff(t_wake) - period)[consecutive] / 1e3
    start_ns = header.get("start_ns")
    if start_ns is None:
        start_ns = int(t_sched[0] - cyc[0] * period)
    out["duration_s"] = round(float((t_end[-1] - start_ns) / 1e9), 6)
    out["wake_latency_us"] = stats(wake)
    out["timer_latency_us"] = stats(timer[armed])
    out["drain_us"] = stats(drain)
    out["compute_us"] = stats(compute)
    out["busy_us"] = stats(busy)
    js = stats(np.abs(jitter))
    if jitter.size:
        js["signed_min"] = round(float(jitter.min()), 3)
        js["signed_max"] = round(float(jitter.max()), 3)
    out["period_jitter_us"] = js
    ov = np.nonzero(rec["overrun"] != 0)[0]
    by_sub = np.bincount(rec["substep"][ov].astype(np.int64), minlength=substeps)[:max(substeps, 1)]
    events = []
    for i in ov[:MAX_EVENTS]:
        r = rec[i]
        drained = int(r["t_drained_ns"])
        events.append({
            "seq": int(r["seq"]), "cycle": int(r["cycle"]), "major": int(r["major"]),
            "substep": int(r["substep"]),
            "t_s": round((int(r["t_sched_ns"]) - start_ns) / 1e9, 6),
            "late_us": round((int(r["t_end_ns"]) - int(r["t_sched_ns"]) - period) / 1e3, 3),
            "skipped": int(r["skipped"]),
            "wake_latency_us": round((int(r["t_wake_ns"]) - int(r["t_sched_ns"])) / 1e3, 3),
            "drain_us": round((drained - int(r["t_wake_ns"])) / 1e3, 3) if drained else None,
            "compute_us": round((int(r["t_done_ns"]) - (drained or int(r["t_wake_ns"]))) / 1e3, 3),
            "send_us": round((int(r["t_end_ns"]) - int(r["t_done_ns"])) / 1e3, 3),
            "busy_us": round((int(r["t_end_ns"]) - int(r["t_wake_ns"])) / 1e3, 3),
        })
    out["overruns"] = {
        "count": int(ov.size),
        "loop_count": (footer or {}).get("overruns"),
        "skipped_periods": int(rec["skipped"].astype(np.int64).sum()),
        "by_substep": [int(c) for c in by_sub],
        "events": events,
        "events_truncated": bool(ov.size > MAX_EVENTS),
    }
    out["frames"] = {
        "sent": int(rec["frames_sent"].astype(np.int64).sum()),
        "received": int(rec["frames_received"].astype(np.int64).sum()),
        "rejected": int(rec["frames_rejected"].astype(np.int64).sum()),
        "max_received_per_substep": int(rec["frames_received"].max()),
    }
    # seq gaps hold the records the ring lost and the corrupt ones; count them apart
    gaps = int(np.sum(np.diff(seq) - 1)) if n > 1 else 0
    missing = max(0, gaps - corrupt)
    if footer and footer.get("records") is not None:
        missing = max(missing, int(footer["records"]) - n - corrupt)
    out["missing_records"] = missing
    out["first_seq"] = int(seq[0])
    out["last_seq"] = int(seq[-1])
    out["histogram"] = histogram(wake)
    out["timer_histogram"] = histogram(timer[armed])
    return out


def load_and_analyze(path: str) -> tuple[dict, np.ndarray, dict]:
    header, rec = read_timing_log(path)
    return header, rec, analyze(header, rec)


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:10.2f}"


def format_text(header: dict, a: dict, path: str = "") -> str:
    lines = []
    sched = header.get("schedule") or {}
    st = header.get("settings") or {}
    host = header.get("host") or {}
    ver = header.get("versions") or {}
    lines.append(f"timing log: {path}")
    if sched:
        lines.append(f"  schedule : major {sched.get('major_period_ns', 0) / 1e6:g} ms, "
                     f"{sched.get('substeps')} substeps of {a['period_us']:g} us, "
                     f"spin tail {a['spin_us']:g} us, clock {header.get('clock')}")
    if st:
        prio = st.get("sched_fifo_priority")
        lines.append(f"  settings : {'SCHED_FIFO ' + str(prio) if prio else 'SCHED_OTHER'}, "
                     f"cpu {st.get('affinity') or 'any'}, mlockall {'yes' if st.get('mlockall') else 'no'}"
                     + (f", {len(st.get('warnings') or [])} warning(s)" if st.get("warnings") else ""))
        for w in st.get("warnings") or []:
            lines.append(f"             warning: {w}")
    if host:
        lines.append(f"  host     : {host.get('hostname')} ({host.get('kernel')}"
                     f"{', PREEMPT_RT' if host.get('preempt_rt') else ''}), {host.get('cpu_count')} cpus"
                     + (f", {' '.join(host['isolation'])}" if host.get("isolation") else ""))
    if ver:
        lines.append("  versions : " + ", ".join(f"{k} {v}" for k, v in ver.items())
                     + (f", git {header['git']}" if header.get("git") else ""))
    cr = a.get("corrupt_records") or {"count": 0, "ranges": []}
    lines.append(f"  records  : {a['records']} ({a.get('duration_s', 0):.3f} s), missing {a['missing_records']}, "
                 f"corrupt {cr['count']}, "
                 f"{'complete' if a['complete'] else 'NOT closed (killed?)'}"
                 + (f", stop: {a['stop_reason']}" if a.get("stop_reason") else "")
                 + (f" ({a['signal']})" if a.get("signal") else "")
                 + (f", safe stop: {a['safe_stop']}" if a.get("safe_stop") else ""))
    if a.get("error"):
        lines.append(f"  error    : {a['error']}")
    lines.extend(corrupt_lines(a))
    lines.append("")
    lines.append(f"  {'[us]':<16}{'min':>10}{'avg':>10}{'p50':>10}{'p99':>10}{'p99.9':>10}{'max':>10}")
    rows = [("wake latency", "wake_latency_us"), ("timer latency", "timer_latency_us"),
            ("bus drained", "drain_us"), ("compute", "compute_us"), ("cycle busy", "busy_us"),
            ("period jitter", "period_jitter_us")]
    for label, key in rows:
        s = a[key]
        lines.append(f"  {label:<16}" + "".join(_fmt(s[k]) for k in ("min", "avg", "p50", "p99", "p999", "max")))
    pj = a["period_jitter_us"]
    if pj.get("signed_min") is not None:
        lines.append(f"  {'':<16}(period jitter signed: {pj['signed_min']:+.2f} .. {pj['signed_max']:+.2f} us)")
    lines.append("")
    ov = a["overruns"]
    lines.append(f"  overruns : {ov['count']} (skipped periods {ov['skipped_periods']})"
                 + (f", by substep {ov['by_substep']}" if ov["count"] else "")
                 + (f"; the loop counted {ov['loop_count']} (footer), corrupt records excluded"
                    if cr["count"] and ov.get("loop_count") is not None else ""))
    if ov["events"]:
        lines.append(f"    {'seq':>8} {'major.sub':>10} {'t [s]':>10} {'late':>9} {'skip':>5} "
                     f"{'wake':>8} {'drain':>8} {'compute':>8} {'send':>8}  [us]")
        for e in ov["events"][:20]:
            lines.append(f"    {e['seq']:>8} {str(e['major']) + '.' + str(e['substep']):>10} {e['t_s']:>10.4f} "
                         f"{e['late_us']:>9.1f} {e['skipped']:>5} {e['wake_latency_us']:>8.1f} "
                         f"{(e['drain_us'] if e['drain_us'] is not None else float('nan')):>8.1f} "
                         f"{e['compute_us']:>8.1f} {e['send_us']:>8.1f}")
        if ov["count"] > 20:
            lines.append(f"    ... {ov['count'] - 20} more (see --json)")
    fr = a["frames"]
    lines.append(f"  frames   : sent {fr['sent']}, received {fr['received']}, rejected {fr['rejected']}")
    lines.append("")
    lines.append("  wake latency histogram [us]:")
    lines.extend(_hist_lines(a["histogram"]))
    if a["timer_latency_us"]["n"]:
        lines.append("  timer latency histogram [us] (clock_nanosleep vs its target):")
        lines.extend(_hist_lines(a["timer_histogram"]))
    return "\n".join(lines)


def corrupt_lines(a: dict, limit: int = 20) -> list[str]:
    """The corrupt records, one line per run: what a reader must not trust."""
    cr = a.get("corrupt_records") or {"count": 0, "ranges": []}
    if not cr["count"]:
        if a.get("footer_state") == "corrupt":
            return ["  CORRUPT  : the footer (checksum mismatch): stop reason and loop counters unknown"]
        return []
    out = [f"  CORRUPT  : {cr['count']} record(s) fail their checksum and are left out of every figure below:"]
    for r in cr["ranges"][:limit]:
        seq = (f"seq {r['seq_first']}..{r['seq_last']}" + ("" if r.get("seq_exact") else " (estimated)")
               if r.get("seq_first") is not None else "seq unknown")
        out.append(f"    records {r['first_record']}..{r['last_record']} of the file ({r['records']}), {seq}, "
                   f"bytes {r['bytes'][0]}..{r['bytes'][1]}")
    if len(cr["ranges"]) > limit:
        out.append(f"    ... {len(cr['ranges']) - limit} more runs (see --json)")
    if a.get("footer_state") == "corrupt":
        out.append("    and the footer (checksum mismatch)")
    return out


def _hist_lines(h: dict, width: int = 40) -> list[str]:
    counts = h["counts"]
    edges = h["edges_us"]
    total = sum(counts) or 1
    peak = max(counts) or 1
    # trim empty bins at both ends
    nz = [i for i, c in enumerate(counts) if c]
    if not nz:
        return ["    (empty)"]
    out = []
    for i in range(nz[0], nz[-1] + 1):
        lo = edges[i]
        hi = edges[i + 1]
        label = f"[{lo:>7g}, {hi:>7g})" if hi is not None else f"[{lo:>7g},     inf)"
        c = counts[i]
        bar = "#" * (int(round(width * c / peak)) if c else 0)
        if c and not bar:
            bar = "."
        out.append(f"    {label} {c:>9} {100.0 * c / total:6.2f}% {bar}")
    return out


def plot(header: dict, rec: np.ndarray, a: dict, png: str) -> None:
    """Histogram + time series PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 10))
    wake = (rec["t_wake_ns"].astype(np.int64) - rec["t_sched_ns"].astype(np.int64)) / 1e3
    busy = (rec["t_end_ns"].astype(np.int64) - rec["t_wake_ns"].astype(np.int64)) / 1e3
    drained = rec["t_drained_ns"].astype(np.int64)
    compute = (rec["t_done_ns"].astype(np.int64)
               - np.where(drained > 0, drained, rec["t_wake_ns"].astype(np.int64))) / 1e3
    spin = a["spin_us"]
    timer = (rec["timer_wake_rel_ns"].astype(np.int64) / 1e3) + spin
    ax = axes[0]
    top = max(float(np.max(wake)) if wake.size else 1.0, float(np.max(timer)) if timer.size else 1.0, 1.0)
    bins = np.linspace(0, top * 1.01, 200)
    if wake.size:
        ax.hist(wake, bins=bins, log=True, alpha=0.7, label="wake latency (after spin)")
        ax.hist(timer, bins=bins, log=True, alpha=0.5, label="timer latency (clock_nanosleep)")
    ax.set_xlabel("latency [us]")
    ax.set_ylabel("substeps")
    ax.legend()
    ax.set_title(f"wake latency p99 {a['wake_latency_us']['p99']} us, max {a['wake_latency_us']['max']} us; "
                 f"overruns {a['overruns']['count']}")
    t = (rec["t_sched_ns"].astype(np.int64) - rec["t_sched_ns"][0]) / 1e9 if len(rec) else np.zeros(0)
    ax = axes[1]
    ax.plot(t, wake, ".", ms=1, label="wake latency")
    ax.plot(t, timer, ".", ms=1, label="timer latency")
    ov = rec["overrun"] != 0
    if ov.any():
        ax.plot(t[ov], wake[ov], "rx", label="overrun")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[us]")
    ax.legend(loc="upper right")
    ax = axes[2]
    ax.plot(t, compute, ".", ms=1, label="compute")
    ax.plot(t, busy, ".", ms=1, label="cycle busy")
    ax.axhline(a["period_us"], color="r", lw=0.8, label="substep period")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[us]")
    ax.set_yscale("log")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
