"""Timing log: file format, writer thread and reader. Format: docs/timing_log.md.

    magic  b"HDFRATL\\0"          8 bytes
    u32    format version (1)     little-endian
    u32    header length H        bytes of JSON (UTF-8, space padded so records
    H      header JSON            start at a multiple of 64)
    N*80   records                RECORD_DTYPE, little-endian, fixed size
    [F     footer JSON            only after a clean close
     u32   F
     8     b"HDFRAEND"]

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
from typing import Any

import numpy as np

MAGIC = b"HDFRATL\0"
END_MAGIC = b"HDFRAEND"
FORMAT_VERSION = 1
HEADER_ALIGN = 64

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


class TimingLogError(Exception):
    """The file is not a timing log (bad magic, version or header)."""


def dtype_description(dtype: np.dtype = RECORD_DTYPE) -> dict:
    return {
        "itemsize": dtype.itemsize,
        "byteorder": "little",
        "fields": [[name, dtype.fields[name][0].str, dtype.fields[name][1]] for name in dtype.names],
    }


def encode_header(header: dict) -> bytes:
    body = json.dumps(header, sort_keys=False, default=str).encode("utf-8")
    total = 16 + len(body)
    pad = (-total) % HEADER_ALIGN
    body += b" " * pad
    return MAGIC + struct.pack("<II", FORMAT_VERSION, len(body)) + body


def encode_footer(footer: dict) -> bytes:
    body = json.dumps(footer, default=str).encode("utf-8")
    return body + struct.pack("<I", len(body)) + END_MAGIC


def read_timing_log(path: str) -> tuple[dict, np.ndarray]:
    """Read a timing log. Returns (header, records).

    header is the JSON header plus header["footer"] (the footer dict, or None when the
    run did not close the file, e.g. SIGKILL) and header["truncated_bytes"] (bytes of an
    incomplete last record that were ignored). records is a RECORD_DTYPE array."""
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) < 16 or data[:8] != MAGIC:
        raise TimingLogError(f"{path}: not an hdfra timing log (bad magic)")
    version, hlen = struct.unpack_from("<II", data, 8)
    if version != FORMAT_VERSION:
        raise TimingLogError(f"{path}: unsupported timing log version {version}")
    if 16 + hlen > len(data):
        raise TimingLogError(f"{path}: header truncated")
    try:
        header = json.loads(data[16 : 16 + hlen].decode("utf-8"))
    except ValueError as exc:
        raise TimingLogError(f"{path}: header is not JSON ({exc})") from exc
    itemsize = int(header.get("record", {}).get("itemsize", RECORD_DTYPE.itemsize))
    if itemsize != RECORD_DTYPE.itemsize:
        raise TimingLogError(f"{path}: record size {itemsize} != {RECORD_DTYPE.itemsize}")
    body_start = 16 + hlen
    body_end = len(data)
    footer = None
    if body_end - body_start >= 12 and data[-8:] == END_MAGIC:
        (flen,) = struct.unpack_from("<I", data, body_end - 12)
        fstart = body_end - 12 - flen
        if fstart >= body_start and (fstart - body_start) % itemsize == 0:
            try:
                footer = json.loads(data[fstart : body_end - 12].decode("utf-8"))
                body_end = fstart
            except ValueError:
                footer = None
    nbytes = body_end - body_start
    n = nbytes // itemsize
    records = np.frombuffer(data, dtype=RECORD_DTYPE, count=n, offset=body_start).copy()
    # a record torn by a kill can only be the last one; also drop trailing garbage whose
    # seq does not continue the sequence
    if n > 1 and footer is None:
        seq = records["seq"].astype(np.int64)
        bad = np.nonzero(np.diff(seq) <= 0)[0]
        if bad.size:
            records = records[: bad[0] + 1]
    header["footer"] = footer
    header["truncated_bytes"] = int(nbytes - n * itemsize)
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
                self._write(chunk.tobytes())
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
