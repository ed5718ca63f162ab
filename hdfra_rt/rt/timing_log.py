"""Timing log: file format, writer thread and reader. Format: docs/timing_log.md.

Version 2 (written), every part checksummed (CRC-32, zlib's polynomial)::

    magic  b"HDFRATL\\0"          8 bytes
    u32    format version (2)     little-endian
    u32    header length H        bytes of JSON (UTF-8, space padded so records
    u32    CRC-32 of the header   start at a multiple of 64)
    u32    file record size (84)
    H      header JSON
    N*84   records                RECORD_DTYPE (80 bytes) + u32 CRC-32 of those 80 bytes
    [F     footer JSON            only after a clean close
     u32   F
     u32   CRC-32 of the footer
     8     b"HDFRAEND"]

Version 1 (still read): a 16-byte preamble (magic, version, H), 80-byte records and a
footer without checksums. A record whose checksum fails is *corrupt*: the reader leaves
it out of the records it returns and describes it in ``header["integrity"]`` (file
position, byte range, the seq numbers it must have held), so no figure is computed
from it and a report can name it.

The writer copies published records out of the preallocated ring every
flush_interval_s (0.1 s) and writes them with one os.write() per chunk (no user-space
buffering), so after a SIGKILL at most the last chunk (< 1 s) is missing and the file
still reads: the reader drops a truncated last record.
"""
from __future__ import annotations

import json
import os
import struct
import threading
import time
import zlib
from typing import Any

import numpy as np

MAGIC = b"HDFRATL\0"
END_MAGIC = b"HDFRAEND"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
HEADER_ALIGN = 64
PREAMBLE_V1 = 16
PREAMBLE = 24
CHECKSUM = "crc32 (zlib) of each record's 80 bytes, u32 little-endian after it"

# Must match `cdef struct TimingRecord` in loop.pxd (checked at ring creation).
RECORD_DTYPE = np.dtype(
    [
        ("seq", "<u8"),
        ("cycle", "<u8"),
        ("t_sched_ns", "<i8"),
        ("t_wake_ns", "<i8"),
        ("t_drained_ns", "<i8"),
        ("t_done_ns", "<i8"),
        ("t_end_ns", "<i8"),
        ("major", "<u4"),
        ("worker_rc", "<i4"),
        ("substep", "<u2"),
        ("frames_sent", "<u2"),
        ("frames_received", "<u2"),
        ("frames_rejected", "<u2"),
        ("timer_wake_rel_ns", "<i4"),
        ("skipped", "<u2"),
        ("overrun", "u1"),
        ("flags", "u1"),
    ]
)
assert RECORD_DTYPE.itemsize == 80
#: a record as stored in a version-2 file: the record and its CRC-32
FILE_RECORD_DTYPE = np.dtype(RECORD_DTYPE.descr + [("crc32", "<u4")])
assert FILE_RECORD_DTYPE.itemsize == 84


class TimingLogError(Exception):
    """The file is not a timing log (bad magic, version or header)."""


def dtype_description(dtype: np.dtype = RECORD_DTYPE) -> dict:
    return {
        "itemsize": dtype.itemsize,
        "file_itemsize": FILE_RECORD_DTYPE.itemsize,
        "checksum": CHECKSUM,
        "byteorder": "little",
        "fields": [[name, dtype.fields[name][0].str, dtype.fields[name][1]] for name in dtype.names],
    }


def encode_header(header: dict) -> bytes:
    body = json.dumps(header, sort_keys=False, default=str).encode("utf-8")
    total = PREAMBLE + len(body)
    pad = (-total) % HEADER_ALIGN
    body += b" " * pad
    return MAGIC + struct.pack("<IIII", FORMAT_VERSION, len(body), zlib.crc32(body),
                               FILE_RECORD_DTYPE.itemsize) + body


def encode_records(records: np.ndarray) -> bytes:
    """RECORD_DTYPE records as stored: each followed by the CRC-32 of its 80 bytes."""
    n = len(records)
    raw = np.ascontiguousarray(records, dtype=RECORD_DTYPE).view(np.uint8).reshape(n, RECORD_DTYPE.itemsize)
    out = np.empty((n, FILE_RECORD_DTYPE.itemsize), dtype=np.uint8)
    out[:, :RECORD_DTYPE.itemsize] = raw
    crc = np.fromiter((zlib.crc32(row) for row in raw), dtype="<u4", count=n)
    out[:, RECORD_DTYPE.itemsize:] = crc.view(np.uint8).reshape(n, 4)
    return out.tobytes()


def encode_footer(footer: dict) -> bytes:
    body = json.dumps(footer, default=str).encode("utf-8")
    return body + struct.pack("<II", len(body), zlib.crc32(body)) + END_MAGIC


def _crc_ok(records: np.ndarray) -> np.ndarray:
    """Per stored record: does its CRC-32 match its 80 bytes?"""
    raw = records.view(np.uint8).reshape(len(records), FILE_RECORD_DTYPE.itemsize)
    crc = np.fromiter((zlib.crc32(row[:RECORD_DTYPE.itemsize]) for row in raw), dtype=np.uint64,
                      count=len(records))
    return crc == records["crc32"].astype(np.uint64)


def _corrupt_ranges(ok: np.ndarray, seq: np.ndarray, body_start: int, itemsize: int) -> list[dict]:
    """Runs of corrupt records: file positions, byte range, and the seq numbers they
    held (exact when the good records around them are consecutive otherwise)."""
    ranges = []
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return ranges
    starts = bad[np.r_[True, np.diff(bad) > 1]]
    ends = bad[np.r_[np.diff(bad) > 1, True]]
    good = np.nonzero(ok)[0]
    for a, b in zip(starts.tolist(), ends.tolist()):
        before = good[good < a]
        after = good[good > b]
        item = {"first_record": a, "last_record": b, "records": b - a + 1,
                "bytes": [body_start + a * itemsize, body_start + (b + 1) * itemsize - 1],
                "seq_first": None, "seq_last": None, "seq_exact": False}
        if before.size:
            item["seq_first"] = int(seq[before[-1]]) + (a - int(before[-1]))
            item["seq_last"] = int(seq[before[-1]]) + (b - int(before[-1]))
            item["seq_exact"] = bool(after.size and int(seq[after[0]]) - int(seq[before[-1]]) == int(after[0] - before[-1]))
        elif after.size:
            item["seq_first"] = int(seq[after[0]]) - (int(after[0]) - a)
            item["seq_last"] = int(seq[after[0]]) - (int(after[0]) - b)
        ranges.append(item)
    return ranges


def read_timing_log(path: str) -> tuple[dict, np.ndarray]:
    """Read a timing log (format 1 or 2). Returns (header, records).

    header is the JSON header plus header["footer"] (the footer dict, or None when the
    run did not close the file, e.g. SIGKILL, or when the footer is corrupt),
    header["truncated_bytes"] (bytes of an incomplete last record that were ignored) and
    header["integrity"] ({checksums, corrupt_records, corrupt_ranges, footer}). records is
    a RECORD_DTYPE array of the records whose checksum holds (format 1: all of them)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) < PREAMBLE_V1 or data[:8] != MAGIC:
        raise TimingLogError(f"{path}: not an hdfra timing log (bad magic)")
    version, hlen = struct.unpack_from("<II", data, 8)
    if version not in READABLE_VERSIONS:
        raise TimingLogError(f"{path}: unsupported timing log version {version}")
    if version == 1:
        body_start, itemsize, tail = PREAMBLE_V1 + hlen, RECORD_DTYPE.itemsize, 12
        if body_start > len(data):
            raise TimingLogError(f"{path}: header truncated")
        hbody = data[PREAMBLE_V1:body_start]
    else:
        if len(data) < PREAMBLE:
            raise TimingLogError(f"{path}: header truncated")
        hcrc, itemsize = struct.unpack_from("<II", data, 16)
        body_start, tail = PREAMBLE + hlen, 16
        if body_start > len(data):
            raise TimingLogError(f"{path}: header truncated")
        hbody = data[PREAMBLE:body_start]
        if zlib.crc32(hbody) != hcrc:
            raise TimingLogError(f"{path}: the header is corrupt (checksum mismatch); the records cannot be "
                                 "interpreted without it")
        if itemsize != FILE_RECORD_DTYPE.itemsize:
            raise TimingLogError(f"{path}: record size {itemsize} != {FILE_RECORD_DTYPE.itemsize}")
    try:
        header = json.loads(hbody.decode("utf-8"))
    except ValueError as exc:
        raise TimingLogError(f"{path}: header is not JSON ({exc})") from exc
    if not isinstance(header, dict):
        raise TimingLogError(f"{path}: header is not a JSON object")
    declared = int((header.get("record") or {}).get("itemsize", RECORD_DTYPE.itemsize))
    if declared != RECORD_DTYPE.itemsize:
        raise TimingLogError(f"{path}: record size {declared} != {RECORD_DTYPE.itemsize}")
    body_end = len(data)
    footer, footer_state = None, "absent"
    if body_end - body_start >= tail and data[-8:] == END_MAGIC:
        (flen,) = struct.unpack_from("<I", data, body_end - tail)
        fstart = body_end - tail - flen
        footer_state = "corrupt"
        if fstart >= body_start and (fstart - body_start) % itemsize == 0:
            fbody = data[fstart: body_end - tail]
            good = version == 1 or zlib.crc32(fbody) == struct.unpack_from("<I", data, body_end - 12)[0]
            try:
                parsed = json.loads(fbody.decode("utf-8")) if good else None
            except ValueError:
                parsed = None
            if isinstance(parsed, dict):
                footer, footer_state = parsed, "ok"
            body_end = fstart
    nbytes = body_end - body_start
    n = nbytes // itemsize
    if version == 1:
        records = np.frombuffer(data, dtype=RECORD_DTYPE, count=n, offset=body_start).copy()
        # a record torn by a kill can only be the last one; also drop trailing garbage whose
        # seq does not continue the sequence
        if n > 1 and footer is None:
            seq = records["seq"].astype(np.int64)
            bad = np.nonzero(np.diff(seq) <= 0)[0]
            if bad.size:
                records = records[: bad[0] + 1]
        ranges: list[dict] = []
        checksums = "none (format 1)"
    else:
        stored = np.frombuffer(data, dtype=FILE_RECORD_DTYPE, count=n, offset=body_start)
        ok = _crc_ok(stored)
        ranges = _corrupt_ranges(ok, stored["seq"], body_start, itemsize)
        records = np.empty(int(ok.sum()), dtype=RECORD_DTYPE)
        good = stored[ok]
        for name in RECORD_DTYPE.names:
            records[name] = good[name]
        checksums = CHECKSUM
    header["footer"] = footer
    header["truncated_bytes"] = int(nbytes - n * itemsize)
    header["integrity"] = {
        "format_version": version,
        "checksums": checksums,
        "corrupt_records": int(sum(r["records"] for r in ranges)),
        "corrupt_ranges": ranges,
        "footer": footer_state,
    }
    return header, records


def _demote_current_thread(avoid_cpu: int | None) -> None:
    """Helper threads: below the loop and off the loop's CPU (threads inherit both).

    Below the loop, not SCHED_OTHER: a helper holds the GIL for a few microseconds at a
    time, but a SCHED_OTHER thread can be preempted by ordinary work while it holds it,
    and a Python worker then waits for the GIL for as long (measured on a loaded 2-core
    machine: bus drains of 5-15 ms in real-time HIL). At SCHED_FIFO 1 it is never
    preempted by ordinary tasks and gives the GIL back at once; the loop, higher, still
    preempts it. A loop that is not real time leaves its helpers as they are."""
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        pass
    if avoid_cpu is not None:
        try:
            cpus = set(range(os.cpu_count() or 1)) - {avoid_cpu}
            allowed = cpus & os.sched_getaffinity(0) or cpus
            if allowed:
                os.sched_setaffinity(0, allowed)
        except (OSError, AttributeError):
            pass


class TimingLogWriter:
    """Consumes the ring in a background thread: writes chunks to the log file (if a
    path is given) and/or keeps them in memory (keep=True, for the bench and tests)."""

    def __init__(self, ring: Any, path: str | None, header: dict, *, keep: bool = False,
                 flush_interval_s: float = 0.1, fsync_interval_s: float = 1.0,
                 avoid_cpu: int | None = None):
        self.ring = ring
        self.path = path
        self.header = dict(header)
        self.header.setdefault("format", "hdfra-timing-log")
        self.header.setdefault("format_version", FORMAT_VERSION)
        self.header["record"] = dtype_description()
        self.keep = keep
        self.flush_interval_s = flush_interval_s
        self.fsync_interval_s = fsync_interval_s
        self.avoid_cpu = avoid_cpu
        self.chunks: list[np.ndarray] = []
        self.written = 0          # records consumed from the ring
        self.lost = 0             # records overwritten before they could be copied
        self.bytes_written = 0
        self.error: BaseException | None = None
        self._fd: int | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._last_fsync = 0.0
        self.closed = False

    # -- lifecycle
    def start(self) -> "TimingLogWriter":
        if self.path:
            folder = os.path.dirname(self.path)
            if folder:
                os.makedirs(folder, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            self._write(encode_header(self.header))
        self._thread = threading.Thread(target=self._run, name="hdfra-timing-log", daemon=True)
        self._thread.start()
        return self

    def close(self, footer: dict | None = None) -> None:
        """Stop the thread, drain the ring, write the footer, fsync and close."""
        if self.closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            self.drain()
            if self._fd is not None:
                try:
                    if footer is not None:
                        f = dict(footer)
                        f.setdefault("records_written", self.written - self.lost)
                        f.setdefault("records_lost", self.lost)
                        self._write(encode_footer(f))
                    os.fsync(self._fd)
                finally:
                    os.close(self._fd)
                    self._fd = None
            self.closed = True

    # -- work
    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self.bytes_written += n

    def drain(self) -> int:
        """Copy everything published so far; returns the number of records taken."""
        ring = self.ring
        head = ring.head
        start = self.written
        if head <= start:
            return 0
        cap = ring.capacity
        if head - start > cap:  # lapped (drop policy): the oldest are gone
            self.lost += head - start - cap
            start = head - cap
        chunk = ring.copy(start, head)
        head2 = ring.head
        if head2 > cap and head2 - cap > start:  # overwritten while copying
            torn = min(head2 - cap - start, len(chunk))
            self.lost += torn
            chunk = chunk[torn:]
        ring.consume(head)
        self.written = head
        if len(chunk):
            if self._fd is not None:
                self._write(encode_records(chunk))
            if self.keep:
                self.chunks.append(chunk)
        return len(chunk)

    def _run(self) -> None:
        _demote_current_thread(self.avoid_cpu)
        try:
            while not self._stop.wait(self.flush_interval_s):
                with self._lock:
                    self.drain()
                    now = time.monotonic()
                    if self._fd is not None and now - self._last_fsync >= self.fsync_interval_s:
                        self._last_fsync = now
                        os.fdatasync(self._fd)
        except BaseException as exc:  # noqa: BLE001 - reported by the runtime
            self.error = exc

    def records(self) -> np.ndarray:
        if not self.chunks:
            return np.zeros(0, dtype=RECORD_DTYPE)
        return np.concatenate(self.chunks)
