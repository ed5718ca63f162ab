"""Capture writer for the HIL rig and field debugging.

Writes every frame given to it with python-can's ``can.Logger``: the format follows the
suffix (``.log`` = candump text, which ``cantools decode can_dbc/hdfra.dbc`` reads from
stdin; ``.asc``, ``.blf``, ``.csv``, ``.mf4`` also work). Usable standalone or as the
``capture=`` of ``open_bus``.

For the compiled frame I/O (hdfra_rt/can/frameio.pyx) the hot path only appends to a
preallocated ``CaptureRing``; ``RingCaptureThread`` (``start_ring_capture``) drains that
ring into a ``CaptureWriter`` from an ordinary thread, so formatting and disk writes
never run in the loop.
"""
from __future__ import annotations

import os
import threading
from typing import Iterable

import can
import numpy as np

from .canframe import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG


class CaptureWriter:
    def __init__(self, path: str | os.PathLike, channel: str = "vcan0"):
        self.path = os.fspath(path)
        folder = os.path.dirname(self.path)
        if folder:
            os.makedirs(folder, exist_ok=True)
        self.channel = channel
        self._writer = can.Logger(self.path)
        self.frames = 0

    def write(self, msg: can.Message) -> None:
        if msg.channel is None or self.path.endswith(".log"):
            # candump lines need an interface name (letters and digits)
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, channel=self.channel,
                              dlc=msg.dlc, data=msg.data, is_rx=msg.is_rx)
        self._writer.on_message_received(msg)
        self.frames += 1

    @property
    def candump(self):
        """The python-can candump writer behind a ``.log`` capture (None for other formats):
        batches of data frames are written to it as lines, without a Message each."""
        return self._writer if isinstance(self._writer, can.CanutilsLogWriter) else None

    def write_frame(self, frame_id: int, data: bytes, timestamp: float = 0.0) -> None:
        self.write(can.Message(timestamp=timestamp, arbitration_id=frame_id, data=data,
                               is_extended_id=False))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
            self._writer = None

    def __enter__(self) -> "CaptureWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_capture(path: str | os.PathLike, frames: Iterable, channel: str = "vcan0") -> int:
    """Write ``can.Message`` objects or ``(timestamp, frame_id, data)`` tuples; returns
    the number of frames written."""
    with CaptureWriter(path, channel) as w:
        for f in frames:
            if isinstance(f, can.Message):
                w.write(f)
            else:
                ts, fid, data = f
                w.write_frame(fid, data, ts)
        return w.frames


_SPECIAL_FLAGS = CAN_RTR_FLAG | CAN_ERR_FLAG


def _write_candump_lines(log, entries, channel: str) -> int:
    """Data frames of a capture ring batch as candump lines, in one write: the lines
    python-can's CanutilsLogWriter would write (a test compares them byte for byte), at
    2-4 us a line on this machine against 20 us for a Message and a write per frame. This
    thread holds the GIL meanwhile, which the real-time loop's substeps need; the faster
    formatting did not remove the lateness a capture adds to real-time sampling, though
    (docs/hil.md, "Captures in real time")."""
    from .frameio import DIRECTION_RX

    ts = entries["t_ns"] * 1e-9
    if log.last_timestamp is None:        # as python-can: no line earlier than the first one
        log.last_timestamp = float(ts[0]) or 0.0
    ts = np.maximum(ts, log.last_timestamp)
    ids = entries["can_id"]
    ext = ((ids & CAN_EFF_FLAG) != 0).tolist()
    n2 = (2 * np.minimum(entries["len"], 8)).tolist()
    rx = (entries["direction"] == DIRECTION_RX).tolist()
    hexes = entries["data"].tobytes().hex().upper()       # 16 hex digits per entry
    lines = [f"({t:f}) {channel} {(f'{i & 0x1FFFFFFF:08X}' if e else f'{i & 0x7FF:03X}')}#"
             f"{hexes[16 * k:16 * k + m]}{' R' if r else ' T'}\n"
             for k, (t, i, e, m, r) in enumerate(zip(ts.tolist(), ids.tolist(), ext, n2, rx))]
    log.file.write("".join(lines))
    return len(lines)


class RingCaptureThread(threading.Thread):
    """Drains a ``CaptureRing`` into a ``CaptureWriter`` every ``interval_s`` (a
    SCHED_OTHER thread: it takes the GIL, the loop that fills the ring does not need
    it). ``stop()`` drains what is left, closes the writer and returns the frames
    written. Entries the ring had no room for are counted by the FrameIO
    (``capture_dropped``), never waited for."""

    def __init__(self, ring, writer: CaptureWriter, interval_s: float = 0.05):
        super().__init__(name="hdfra-capture", daemon=True)
        self.ring = ring
        self.writer = writer
        self.interval_s = interval_s
        self._halt = threading.Event()
        self.frames = 0
        self.error: BaseException | None = None

    def flush(self) -> int:
        entries = self.ring.take()
        if len(entries) == 0:
            return 0
        log = getattr(self.writer, "candump", None)       # (a writer of another kind may be given)
        if log is not None and not np.any(entries["can_id"] & _SPECIAL_FLAGS):
            self.writer.frames += _write_candump_lines(log, entries, self.writer.channel)
        else:
            self._flush_messages(entries)
        self.frames += len(entries)
        return len(entries)

    def _flush_messages(self, entries) -> None:
        """One python-can Message per entry (other formats, remote and error frames)."""
        from .canframe import unpack_frame
        from .frameio import DIRECTION_RX

        raw = entries.tobytes()
        size = entries.dtype.itemsize
        at = entries.dtype.fields["can_id"][1]             # where the entry's struct can_frame starts
        for i, e in enumerate(entries):
            frame = raw[i * size + at:i * size + at + 16]
            self.writer.write(unpack_frame(frame, int(e["t_ns"]) * 1e-9, self.writer.channel,
                                           is_rx=int(e["direction"]) == DIRECTION_RX))

    def run(self) -> None:
        try:
            while not self._halt.wait(self.interval_s):
                self.flush()
        except BaseException as exc:  # noqa: BLE001 - a full disk must not stop the loop
            self.error = exc

    def stop(self) -> int:
        self._halt.set()
        if self.is_alive():
            self.join(timeout=5.0)
        try:
            if self.error is None:
                self.flush()
        finally:
            self.writer.close()
        return self.frames


def start_ring_capture(frame_io, path_or_writer, capacity: int = 1 << 14, interval_s: float = 0.05,
                       channel: str = "vcan0") -> RingCaptureThread:
    """Give ``frame_io`` a capture ring and start the thread that writes it to
    ``path_or_writer`` (a path: candump ``.log`` etc. by suffix, or a CaptureWriter)."""
    from .frameio import CaptureRing

    writer = path_or_writer if hasattr(path_or_writer, "write") else CaptureWriter(path_or_writer, channel)
    ring = CaptureRing(capacity)
    frame_io.attach_capture(ring)
    thread = RingCaptureThread(ring, writer, interval_s)
    thread.start()
    return thread
