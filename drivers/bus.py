"""Open python-can buses from the configuration; kernel filters; trace recording.

`open_bus(bus_cfg, node_ids=..., trace_path=...)` returns a python-can bus. SocketCAN errors
become a `BusError` that says what is missing and how to create it. A trace (candump `.log`,
or `.asc`) is written by `TracedBus`, a wrapper that logs every frame it sends and every
frame it returns from recv(), so recording needs no second reader of the bus.
"""
from __future__ import annotations

import errno
import logging
import os
import threading
import time
from collections.abc import Iterable

import can

from .base import DriveError
from .pdo import emcy_cob_id, heartbeat_cob_id, sdo_tx_cob_id, tpdo_cob_id
from .retention import prune_oldest
from .settings import BusSettings

__all__ = ["BusError", "drive_filters", "open_bus", "TracedBus", "trace_path_for", "INTERFACES"]

log = logging.getLogger(__name__)

INTERFACES = ("socketcan", "virtual")


class BusError(DriveError):
    """The bus could not be opened or used; the message says how to fix it."""

    def __init__(self, message: str) -> None:
        super().__init__(message, node_id=None, step="bus")


def drive_filters(node_ids: Iterable[int], sdo: bool = True) -> list[dict]:
    """Exact-match receive filters (11-bit) for the frames a master reads from these drives:
    TPDO1 0x180+n, EMCY 0x080+n, heartbeat 0x700+n and (if sdo) SDO responses 0x580+n."""
    out = []
    for n in node_ids:
        if not 1 <= n <= 127:
            raise ValueError(f"node id must be 1..127, got {n!r}")
        ids = [tpdo_cob_id(n), emcy_cob_id(n), heartbeat_cob_id(n)] + ([sdo_tx_cob_id(n)] if sdo else [])
        out += [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]
    return out


def _howto(channel: str) -> str:
    if channel.startswith("vcan"):
        return f"create it with: sudo ip link add dev {channel} type vcan && sudo ip link set up {channel}"
    return (f"check the adapter, then: sudo ip link set {channel} type can bitrate <bitrate> && "
            f"sudo ip link set up {channel} (for a virtual bus: ip link add dev vcan0 type vcan && "
            f"ip link set up vcan0)")


def _open_socketcan(channel: str, can_filters, receive_own_messages: bool) -> can.BusABC:
    sysfs = f"/sys/class/net/{channel}"
    try:
        bus = can.Bus(interface="socketcan", channel=channel, can_filters=can_filters,
                      receive_own_messages=receive_own_messages)
    except OSError as e:
        if e.errno == errno.EAFNOSUPPORT:
            raise BusError(
                f"bus.interface 'socketcan': this kernel has no SocketCAN (AF_CAN: address family "
                f"not supported). Use bus.interface 'virtual' for in-process runs, or run on a kernel "
                f"with the can/vcan modules (tools/hil boots one under qemu), then "
                f"{_howto(channel)}") from None
        if e.errno in (errno.ENODEV, errno.ENXIO) or not os.path.exists(sysfs):
            raise BusError(f"bus.channel '{channel}': no such CAN interface; {_howto(channel)}") from None
        raise BusError(f"bus.channel '{channel}': cannot open SocketCAN ({e}); {_howto(channel)}") from None
    except can.CanError as e:
        raise BusError(f"bus.channel '{channel}': cannot open SocketCAN ({e}); {_howto(channel)}") from None
    state = _operstate(sysfs)
    if state == "down":
        bus.shutdown()
        raise BusError(f"bus.channel '{channel}' exists but is down: sudo ip link set up {channel}")
    return bus


def _operstate(sysfs: str) -> str | None:
    try:
        with open(os.path.join(sysfs, "operstate")) as f:
            return f.read().strip()
    except OSError:
        return None


def open_bus(bus_cfg: BusSettings, node_ids: Iterable[int] | None = None, *, trace_path: str | None = None,
             receive_own_messages: bool = False) -> can.BusABC:
    """Open the bus of `bus_cfg` (drivers.settings.BusSettings); on SocketCAN with kernel
    receive filters for `node_ids` (see drive_filters; the virtual bus gets none).

    trace_path: a `.log` (candump) or `.asc` file; None and bus_cfg.trace_dir set -> a
    timestamped `.log` in trace_dir. The returned bus is a TracedBus when a trace is recorded.
    """
    filters = drive_filters(node_ids) if node_ids is not None else None
    if bus_cfg.interface == "socketcan":
        bus = _open_socketcan(bus_cfg.channel, filters, receive_own_messages)
    elif bus_cfg.interface == "virtual":
        # No filters here: python-can filters a virtual bus in software, and recv(0) then
        # returns None at the first non-matching frame even if matching ones follow, which
        # would stall a non-blocking poll. The master ignores foreign COB-IDs itself.
        bus = can.Bus(interface="virtual", channel=bus_cfg.channel,
                      receive_own_messages=receive_own_messages)
    else:
        raise BusError(f"bus.interface must be one of {INTERFACES}, got {bus_cfg.interface!r}")
    keep = None
    if trace_path is None and bus_cfg.trace_dir:
        trace_path = trace_path_for(bus_cfg.trace_dir, bus_cfg.channel)
        keep = bus_cfg.trace_keep  # the configured directory is bounded by count
    if trace_path is not None:
        try:
            return TracedBus(bus, trace_path, channel=bus_cfg.channel,
                             max_bytes=bus_cfg.trace_max_bytes, keep=keep)
        except OSError as e:
            bus.shutdown()
            raise BusError(f"bus.trace: cannot write trace file {trace_path!r}: {e}") from None
    return bus


def trace_path_for(trace_dir: str, channel: str, stem: str = "cdps") -> str:
    """A new candump-format trace path in trace_dir (created if missing)."""
    os.makedirs(trace_dir, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return os.path.join(trace_dir, f"{stem}-{stamp}-{os.getpid()}-{channel}.log")


TRACE_PATTERN = "cdps-*.log"   # the files trace_path_for names (and their rotated segments)


def _make_writer(path: str, channel: str, max_bytes: int = 0, keep: int | None = None):
    """A python-can writer for ``path``; with ``max_bytes`` a SizedRotatingLogger that starts a
    new file at that size (the full one renamed <stem>_<time>_#NNN.log) and, with ``keep``,
    removes the oldest trace files of the directory beyond ``keep``."""
    if not (path.endswith(".log") or path.endswith(".asc")):
        raise ValueError(f"trace file must end in .log (candump) or .asc, got {path!r}")
    kw = {"channel": channel} if path.endswith(".log") else {}
    if max_bytes <= 0:
        return can.CanutilsLogWriter(path, **kw) if path.endswith(".log") else can.ASCWriter(path)
    w = can.SizedRotatingLogger(path, max_bytes=max_bytes, **kw)
    if keep is not None:
        def rotate(source: str, dest: str) -> None:
            if os.path.exists(source):
                os.rename(source, dest)
            if keep > 1:  # the new live file (created next) is the keep-th
                prune_oldest(os.path.dirname(os.path.abspath(path)), TRACE_PATTERN, keep - 1)
            elif os.path.exists(dest):
                os.unlink(dest)
        w.rotator = rotate
        prune_oldest(os.path.dirname(os.path.abspath(path)), TRACE_PATTERN, keep, exclude=(path,))
    return w


def _file_of(writer):
    """The open file object of a writer (a rotating logger holds its current writer)."""
    inner = getattr(writer, "writer", writer)
    return getattr(inner, "file", None)


class TracedBus(can.BusABC):
    """A bus wrapper that records every sent and received frame to a python-can writer.

    Logging happens in send() and recv() of the caller's thread: no extra reader thread.
    Sent frames without a timestamp are stamped with time.time() (wall clock, as received ones).
    """

    def __init__(self, bus: can.BusABC, path: str, channel: str | None = None, *,
                 max_bytes: int = 0, keep: int | None = None) -> None:
        self._inner = bus
        self.path = path
        self._writer = _make_writer(path, channel or str(bus.channel_info), max_bytes, keep)
        self._lock = threading.Lock()          # start-up: canopen's notifier thread also logs
        self.frames_logged = 0
        super().__init__(channel=getattr(bus, "channel", channel), can_filters=None)
        self.channel_info = f"traced {bus.channel_info} -> {path}"

    @property
    def inner(self) -> can.BusABC:
        return self._inner

    def _log(self, msg: can.Message) -> None:
        with self._lock:
            if self._writer is not None:
                self._writer.on_message_received(msg)
                self.frames_logged += 1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        msg.is_rx = False                      # candump 'T' flag
        if not msg.timestamp:
            msg.timestamp = time.time()
            self._log(msg)
            msg.timestamp = 0.0
        else:
            self._log(msg)

    def _recv_internal(self, timeout: float | None):
        msg = self._inner.recv(timeout)
        if msg is not None:
            self._log(msg)
        return msg, True

    def fileno(self) -> int:
        return self._inner.fileno()

    @property
    def state(self):
        return self._inner.state

    def flush_trace(self) -> None:
        with self._lock:
            f = _file_of(self._writer) if self._writer is not None else None
            if f is not None:
                f.flush()

    def shutdown(self) -> None:
        with self._lock:
            if self._writer is not None:
                self._writer.stop()
                self._writer = None
        try:
            self._inner.shutdown()
        finally:
            super().shutdown()
