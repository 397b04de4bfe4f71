"""SDO transfers while the master is cyclic: a worker thread asks, the loop thread carries.

After start-up the loop thread is the only reader of the bus (drivers.cia402), so an SDO job
(re-commissioning a drive that rebooted, re-writing its limits after homing, its CiA 402 homing
mode) runs in a worker thread whose SDO client (:class:`CyclicSdo`) only posts requests; the
loop thread sends them in ``pump`` and hands the answers back in ``on_response``. The client
has the two calls drivers.startup and drivers.identity use (``upload``/``download``), so the
start-up's read-before-write commissioning runs unchanged. Expedited transfers only (CiA 301,
objects of up to 4 bytes: every object the master touches); a segmented answer, an abort and a
timeout raise canopen's own SDO exceptions. Times are seconds on the loop's clock.
"""
from __future__ import annotations

import logging
import struct
import threading
from collections.abc import Callable

import can

from .pdo import sdo_rx_cob_id

__all__ = ["CyclicSdo", "SdoJob", "WALL_TIMEOUT_S"]

log = logging.getLogger(__name__)

_HDR = struct.Struct("<BHB")
WALL_TIMEOUT_S = 30.0         # the worker's last resort when the loop stops carrying (shutdown)


def _errors():
    import canopen  # the SDO exception types the start-up code maps (drivers.startup)
    return canopen.SdoAbortedError, canopen.SdoCommunicationError


class CyclicSdo:
    """An expedited SDO client of node ``node_id`` carried by the loop thread.

    send: the loop thread's ``bus.send``; timeout_s: the answer's deadline after the request went
    out (loop clock)."""

    def __init__(self, node_id: int, send: Callable[[can.Message], None], timeout_s: float) -> None:
        self.node_id = node_id
        self._send = send
        self.timeout_s = timeout_s
        self._lock = threading.Lock()
        self._request: bytes | None = None      # posted by the worker, not sent yet
        self._sent_s: float | None = None       # when the loop sent it
        self._answer: tuple[str, object] | None = None
        self._done = threading.Event()
        self.transfers = 0

    # ------------------------------------------------------------------ worker side
    def _transfer(self, data: bytes) -> bytes:
        aborted, no_answer = _errors()
        with self._lock:
            self._request, self._sent_s, self._answer = data, None, None
            self._done.clear()
        if not self._done.wait(WALL_TIMEOUT_S):
            with self._lock:
                self._request = None
            raise no_answer(f"no SDO answer from node {self.node_id}: the cyclic loop did not carry the request")
        kind, value = self._answer
        if kind == "abort":
            raise aborted(value)
        if kind == "error":
            raise no_answer(str(value))
        return value

    def upload(self, index: int, sub: int) -> bytes:
        """Read index:sub (bytes as the drive sent them)."""
        resp = self._transfer(_HDR.pack(0x40, index, sub) + bytes(4))
        cmd = resp[0]
        if cmd & 0xE0 != 0x40:
            raise _errors()[1](f"node {self.node_id}: unexpected SDO answer 0x{cmd:02X} to an upload")
        if not cmd & 0x02:
            raise _errors()[1](f"node {self.node_id}: 0x{index:04X}:{sub:02X} needs a segmented transfer "
                               f"(not carried in cyclic operation)")
        n = 4 - ((cmd >> 2) & 0x03) if cmd & 0x01 else 4
        return bytes(resp[4:4 + n])

    def download(self, index: int, sub: int, data: bytes) -> None:
        """Write index:sub (1..4 bytes, expedited)."""
        if not 1 <= len(data) <= 4:
            raise _errors()[1](f"node {self.node_id}: 0x{index:04X}:{sub:02X}: {len(data)} bytes cannot be "
                               f"written expedited")
        cmd = 0x23 | ((4 - len(data)) << 2)
        resp = self._transfer(_HDR.pack(cmd, index, sub) + bytes(data) + bytes(4 - len(data)))
        if resp[0] != 0x60:
            raise _errors()[1](f"node {self.node_id}: unexpected SDO answer 0x{resp[0]:02X} to a download")

    # ------------------------------------------------------------------ loop side
    def _finish(self, kind: str, value) -> None:
        self._request, self._sent_s, self._answer = None, None, (kind, value)
        self._done.set()

    def pump(self, now_s: float) -> None:
        """Loop thread, every cycle: send a posted request; time out an unanswered one."""
        with self._lock:
            req = self._request
            if req is None:
                return
            if self._sent_s is None:
                self._sent_s = now_s
                try:
                    self._send(can.Message(arbitration_id=sdo_rx_cob_id(self.node_id), data=req,
                                           is_extended_id=False))
                    self.transfers += 1
                except (can.CanError, OSError) as e:
                    self._finish("error", f"node {self.node_id}: SDO request not sent: {e}")
            elif now_s - self._sent_s > self.timeout_s:
                index, sub = _HDR.unpack_from(req)[1:]
                self._finish("error", f"node {self.node_id}: no SDO answer for 0x{index:04X}:{sub:02X} within "
                                      f"{self.timeout_s:g} s")

    def on_response(self, data: bytes) -> bool:
        """Loop thread: an SDO answer frame of this node; False if none was expected (ignored)."""
        with self._lock:
            req = self._request
            if req is None or self._sent_s is None or len(data) != 8:
                return False
            if data[0] == 0x80:
                if bytes(data[1:4]) != req[1:4]:
                    return False
                self._finish("abort", struct.unpack_from("<I", data, 4)[0])
                return True
            if bytes(data[1:4]) != req[1:4]:
                return False            # an answer to another request (a stale one)
            self._finish("ok", bytes(data))
            return True


class SdoJob:
    """A function run in a daemon worker thread; the loop thread reads ``done``/``result``."""

    def __init__(self, name: str, fn: Callable[[], object]) -> None:
        self.name = name
        self.result: object = None
        self.error: BaseException | None = None
        self._done = threading.Event()

        def run() -> None:
            try:
                self.result = fn()
            except Exception as e:  # noqa: BLE001 - reported to the loop, never lost
                log.exception("SDO job %s failed", name)
                self.error = e
            finally:
                self._done.set()

        self._thread = threading.Thread(target=run, name=f"sdo-{name}", daemon=True)
        self._thread.start()

    @property
    def done(self) -> bool:
        return self._done.is_set()
