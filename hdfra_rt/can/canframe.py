"""Linux's ``struct can_frame`` (linux/can.h) as Python sees it: the 16-byte layout and
the conversions to and from ``can.Message``. Pure module functions (testable without a
kernel), used wherever Python meets the raw frame: the unixcan interface's datagrams,
the python-can side of the compiled frame I/O, the capture thread.

Layout: u32 ``can_id`` (host byte order; 11-bit id, or 29-bit with ``CAN_EFF_FLAG``;
``CAN_RTR_FLAG`` remote frame; ``CAN_ERR_FLAG`` error frame, class bits in the id),
u8 ``len`` (0..8), u8 __pad, u8 __res0, u8 ``len8_dlc``, u8 ``data[8]``.
"""
from __future__ import annotations

import struct
from typing import Any

from can import Message

#: struct can_frame: can_id, len, __pad, __res0, len8_dlc, data[8]
FRAME = struct.Struct("=IBBBB8s")
FRAME_SIZE = FRAME.size
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF


def pack_frame(msg: Message) -> bytes:
    """A python-can message as one struct can_frame (16 bytes)."""
    if msg.is_fd or len(msg.data) > 8:
        raise ValueError("a struct can_frame carries classic CAN frames (at most 8 data bytes)")
    can_id = msg.arbitration_id & (CAN_EFF_MASK if msg.is_extended_id else CAN_SFF_MASK)
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    n = msg.dlc if msg.is_remote_frame else len(msg.data)
    return FRAME.pack(can_id, n, 0, 0, 0, bytes(msg.data).ljust(8, b"\0"))


def unpack_frame(data: bytes, timestamp: float = 0.0, channel: Any = None, is_rx: bool = True) -> Message:
    """One struct can_frame as a python-can message (the inverse of ``pack_frame``)."""
    can_id, n, _pad, _res0, _len8, payload = FRAME.unpack(data)
    ext = bool(can_id & CAN_EFF_FLAG)
    remote = bool(can_id & CAN_RTR_FLAG)
    n = min(n, 8)
    return Message(timestamp=timestamp, arbitration_id=can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK),
                   is_extended_id=ext, is_remote_frame=remote, is_error_frame=bool(can_id & CAN_ERR_FLAG),
                   dlc=n, data=b"" if remote else payload[:n], channel=channel, is_rx=is_rx)
