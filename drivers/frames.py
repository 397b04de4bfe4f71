"""The master's cyclic frame path: frames in and out without python-can's per-frame work where
the bus allows it.

python-can's ``recv()`` builds a ``can.Message`` per frame (and reads the clock, checks filters,
logs) and ``send()`` encodes the message again each time (SocketCAN: a select() first). On the
cyclic path the master needs none of that: ``frame_path(bus)`` gives a path with
- ``recv()``: ``(can_id, data)`` of the next queued frame, or None (never blocks). ``can_id``
  carries SocketCAN's flag bits (``EFF`` extended, ``RTR`` remote, ``ERR`` error frame) above
  the identifier, which is python-can's ``arbitration_id`` of the same frame; so a plain
  11-bit data frame is ``can_id <= 0x7FF``;
- ``frame(cob_id, size)``: a preallocated outgoing frame ``(handle, buffer, offset)``: the
  data bytes are written with ``struct.pack_into(buffer, offset, ...)`` and ``send(handle)``
  sends it, in one system call on a raw path.
Raw paths: SocketCAN (the bus's own socket, classic ``struct can_frame``) and the socket pair
(drivers.pairbus, its 24-byte datagrams, timestamped at send as PairBus does) without receive
filters of its own. Every other bus (python-can's virtual bus, a TracedBus that logs each frame,
a PairBus with filters) gets the same interface over ``bus.recv(0.0)`` / ``bus.send``.
"""
from __future__ import annotations

import errno
import socket
import struct
import time

import can

from .pairbus import _FRAME as _PAIR_FRAME
from .pairbus import PairBus

__all__ = ["EFF", "RTR", "ERR", "frame_path", "message", "GenericPath", "SocketcanPath", "PairPath"]

EFF, RTR, ERR = 0x80000000, 0x40000000, 0x20000000   # linux/can.h CAN_*_FLAG
_PAIR_EXT, _PAIR_RTR, _PAIR_ERR = 1, 2, 4            # drivers.pairbus flags
# linux/can.h struct can_frame (classic): can_id, len, pad, res0, len8_dlc, data; python-can
# writes the DLC into len8_dlc too (the kernel ignores it below 9): the same bytes are sent here
_CAN_FRAME = struct.Struct("=IBxxB8s")
_CAN_ID = struct.Struct("=I").unpack_from
_TS = struct.Struct("<d")
_DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0x40)


def message(cob_id: int, data: bytes) -> can.Message:
    """An 11-bit data frame as a python-can message (its data a bytearray, to pack into)."""
    return can.Message(arbitration_id=cob_id, data=bytearray(data), is_extended_id=False, check=True)


def _flags(msg: can.Message) -> int:
    return (EFF if msg.is_extended_id else 0) | (RTR if msg.is_remote_frame else 0) | \
        (ERR if msg.is_error_frame else 0)


class GenericPath:
    """Any python-can bus: recv(0.0) and send() of preallocated messages."""

    kind = "python-can"

    def __init__(self, bus: can.BusABC) -> None:
        self._recv = bus.recv
        self.send = bus.send

    def recv(self):
        msg = self._recv(0.0)
        if msg is None:
            return None
        return msg.arbitration_id | _flags(msg), msg.data

    @staticmethod
    def frame(cob_id: int, size: int):
        msg = message(cob_id, bytes(size))
        return msg, msg.data, 0


class SocketcanPath:
    """python-can's SocketcanBus: its raw CAN socket, classic frames (16 bytes)."""

    kind = "SocketCAN raw socket"

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self._sock_recv = sock.recv
        self._sock_send = sock.send

    def recv(self):
        try:
            pkt = self._sock_recv(72, _DONTWAIT)        # 72: a CAN FD frame is read whole too
        except BlockingIOError:
            return None
        cid = _CAN_ID(pkt)[0]
        # the identifier as python-can gives it: 29 bits if extended, else 11
        ident = cid & 0x1FFFFFFF if cid & EFF else cid & 0x7FF
        return ident | (cid & (EFF | RTR | ERR)), pkt[8:8 + pkt[4]]

    def send(self, buf) -> None:
        # MSG_DONTWAIT: a full socket buffer raises (as python-can's send without timeout), never
        # blocks; a full TX queue is ENOBUFS from the kernel itself (an OSError, as named by
        # drivers.canlink.tx_failure_text)
        try:
            self._sock_send(buf, _DONTWAIT)
        except BlockingIOError:
            raise can.CanOperationError("SocketCAN: transmit buffer full (socket send buffer)",
                                        errno.ENOBUFS) from None

    @staticmethod
    def frame(cob_id: int, size: int):
        buf = bytearray(_CAN_FRAME.pack(cob_id, size, size, bytes(8)))
        return buf, buf, 8


class PairPath:
    """drivers.pairbus.PairBus without receive filters: its datagrams, decoded as PairBus does."""

    kind = "socket-pair datagrams"

    def __init__(self, sock: socket.socket) -> None:
        self._sock_recv = sock.recv
        self._sock_send = sock.send

    def recv(self):
        while True:
            try:
                pkt = self._sock_recv(64)
            except BlockingIOError:
                return None
            except OSError as e:
                raise can.CanOperationError(f"PairBus: receive failed: {e.strerror or e}", e.errno) from None
            if len(pkt) != 24:
                if not pkt:
                    raise can.CanOperationError("PairBus: the peer closed the socket pair")
                continue                              # not a frame of ours: dropped (as PairBus)
            _ts, cid, flags, dlc, data = _PAIR_FRAME.unpack(pkt)
            if flags:
                cid |= (EFF if flags & _PAIR_EXT else 0) | (RTR if flags & _PAIR_RTR else 0) | \
                    (ERR if flags & _PAIR_ERR else 0)
                if flags & _PAIR_RTR:
                    return cid, b""
            return cid, data[:dlc] if dlc < 8 else data

    def send(self, buf) -> None:
        _TS.pack_into(buf, 0, time.time())
        try:
            self._sock_send(buf)
        except BlockingIOError:
            raise can.CanOperationError("PairBus: transmit buffer full (peer not reading)",
                                        errno.ENOBUFS) from None
        except OSError as e:
            raise can.CanOperationError(f"PairBus: send failed: {e.strerror or e}", e.errno) from None

    @staticmethod
    def frame(cob_id: int, size: int):
        buf = bytearray(_PAIR_FRAME.pack(0.0, cob_id, 0, size, bytes(8)))
        return buf, buf, 16


def frame_path(bus: can.BusABC):
    """The cheapest path this bus allows (see the module docstring)."""
    if type(bus).__name__ == "SocketcanBus" and isinstance(getattr(bus, "socket", None), socket.socket) \
            and getattr(getattr(bus, "_can_protocol", None), "name", "CAN_20") == "CAN_20":
        return SocketcanPath(bus.socket)
    if type(bus) is PairBus and not bus._matchers:
        return PairPath(bus._sock)
    return GenericPath(bus)
