"""Capture writer for the HIL rig and field debugging.

Writes every frame given to it with python-can's ``can.Logger``: the format follows the
suffix (``.log`` = candump text, which ``cantools decode can_dbc/hdfra.dbc`` reads from
stdin; ``.asc``, ``.blf``, ``.csv``, ``.mf4`` also work). Usable standalone or as the
``capture=`` of ``open_bus``.
"""
from __future__ import annotations

import os
from typing import Iterable

import can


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
