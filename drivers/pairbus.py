"""A python-can bus between two processes of one host over a Unix socket pair.

Each frame is one SOCK_SEQPACKET datagram of 24 bytes (timestamp float64 s, CAN id, flags,
DLC, 8 data bytes), so boundaries and order are kept and nothing is lost or coalesced. It
serves the benchmark that runs the simulated drives in their own process (as hardware would
be), where python-can's ``virtual`` bus cannot reach: sending costs one system call, as on
SocketCAN, and the two processes share no GIL.

``socket_pair()`` gives two connected sockets; ``PairBus(sock)`` (or ``PairBus(channel=fd)``
with an inherited file descriptor) is a ``can.BusABC``. Sends never block: a full peer buffer
raises ``can.CanOperationError`` as SocketCAN's "no buffer space" does, and so does a closed
peer. Receive filters are applied here (a non-matching frame is skipped and the next one read),
with python-can's semantics (``can_id``, ``can_mask``, optional ``extended``). Classic CAN only.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import time

import can

__all__ = ["PairBus", "socket_pair", "FRAME_BYTES"]

_FRAME = struct.Struct("<dIBB2x8s")
FRAME_BYTES = _FRAME.size
_EXT, _RTR, _ERR = 1, 2, 4


def socket_pair() -> tuple[socket.socket, socket.socket]:
    """Two connected SOCK_SEQPACKET sockets (the second one usually goes to a child)."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


class PairBus(can.BusABC):
    """One end of a socket pair as a python-can bus (see the module docstring)."""

    def __init__(self, channel: int | str | None = None, can_filters=None, *,
                 sock: socket.socket | None = None, **kwargs) -> None:
        if sock is None:
            if channel is None:
                raise ValueError("PairBus: give sock= or channel=<inherited file descriptor>")
            try:
                fd = int(channel)
            except (TypeError, ValueError):
                raise ValueError(f"PairBus channel: got {channel!r}; expected a file descriptor number") from None
            sock = socket.socket(fileno=fd)
            if sock.type != socket.SOCK_SEQPACKET or sock.family != socket.AF_UNIX:
                sock.detach()                   # not ours: leave the descriptor open
                raise ValueError(f"PairBus channel {fd}: not a Unix SOCK_SEQPACKET socket")
        self._sock = sock
        self._sock.setblocking(False)
        self._matchers: tuple = ()
        self.channel_info = f"socket pair fd {self._sock.fileno()}"
        super().__init__(channel=channel if channel is not None else self._sock.fileno(),
                         can_filters=None, **kwargs)
        self.set_filters(can_filters)

    # ------------------------------------------------------------------ filters
    def _apply_filters(self, filters) -> None:
        m = []
        for f in filters or ():
            m.append((int(f["can_id"]), int(f["can_mask"]), f.get("extended")))
        self._matchers = tuple(m)

    def _match(self, can_id: int, ext: bool) -> bool:
        if not self._matchers:
            return True
        for fid, mask, fext in self._matchers:
            if fext is not None and bool(fext) != ext:
                continue
            if (can_id ^ fid) & mask == 0:
                return True
        return False

    # ------------------------------------------------------------------ I/O
    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        if msg.is_fd or msg.dlc > 8 or len(msg.data) > 8:
            raise can.CanOperationError(f"PairBus: classic CAN frames only (dlc {msg.dlc})")
        flags = (_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0) | \
            (_ERR if msg.is_error_frame else 0)
        data = bytes(msg.data)
        pkt = _FRAME.pack(msg.timestamp or time.time(), msg.arbitration_id, flags, msg.dlc, data)
        try:
            self._sock.send(pkt)
        except BlockingIOError:
            raise can.CanOperationError("PairBus: transmit buffer full (peer not reading)",
                                        errno.ENOBUFS) from None
        except OSError as e:
            raise can.CanOperationError(f"PairBus: send failed: {e.strerror or e}", e.errno) from None

    def _read_one(self) -> can.Message | None:
        """One matching frame if any is queued, else None (never blocks)."""
        while True:
            try:
                pkt = self._sock.recv(64)
            except BlockingIOError:
                return None
            except OSError as e:
                raise can.CanOperationError(f"PairBus: receive failed: {e.strerror or e}", e.errno) from None
            if not pkt:
                raise can.CanOperationError("PairBus: the peer closed the socket pair")
            if len(pkt) != FRAME_BYTES:
                continue                                # not a frame of ours: dropped
            ts, cid, flags, dlc, data = _FRAME.unpack(pkt)
            ext = bool(flags & _EXT)
            if not self._match(cid, ext):
                continue
            n = min(dlc, 8)
            return can.Message(timestamp=ts, arbitration_id=cid, is_extended_id=ext,
                               is_remote_frame=bool(flags & _RTR), is_error_frame=bool(flags & _ERR),
                               dlc=dlc, data=b"" if flags & _RTR else data[:n], channel=self.channel_info)

    def _recv_internal(self, timeout: float | None):
        msg = self._read_one()
        if msg is not None or timeout == 0:
            return msg, True
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = None if end is None else max(0.0, end - time.monotonic())
            r, _, _ = select.select([self._sock], [], [], wait)
            if r:
                msg = self._read_one()
                if msg is not None:
                    return msg, True
            if end is not None and time.monotonic() >= end:
                return None, True

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        try:
            self._sock.close()
        except OSError:
            pass
