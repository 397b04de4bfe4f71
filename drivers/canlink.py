"""The CAN link under the master: the interface's real bitrate and state, error frames, TX failures.

- `read_link(channel)` asks the kernel (`ip -details -json link show dev CH`, iproute2) for
  the interface kind (can | vcan | ...), its controller state and bitrate; `check_link(info,
  configured_bps)` refuses a mismatch with the configured bitrate (the bus budget is computed
  from it) and a controller that is bus-off or stopped. A vcan has no bitrate: that is said.
- `decode_error_frame(can_id_bits, data)` names a SocketCAN error frame (linux/can/error.h):
  error-passive, bus-off, restarted, no ACK, protocol violation, controller overflow, ...
- `tx_failure_text(exc)` names why send() raised (ENOBUFS: TX queue full, ENETDOWN, ...).
Pure functions except read_link (one subprocess, start-up only).
"""
from __future__ import annotations

import errno
import json
import logging
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass

from .bus import BusError

__all__ = ["LinkInfo", "read_link", "check_link", "decode_error_frame", "tx_failure_text",
           "ERR_BUSOFF", "ERR_CRTL", "ERR_RESTARTED", "SEVERE"]

log = logging.getLogger(__name__)

# error classes (can_id bits of an error frame) and controller status (data[1]), linux/can/error.h
ERR_TX_TIMEOUT, ERR_LOSTARB, ERR_CRTL, ERR_PROT = 0x001, 0x002, 0x004, 0x008
ERR_TRX, ERR_ACK, ERR_BUSOFF, ERR_BUSERROR, ERR_RESTARTED, ERR_CNT = 0x010, 0x020, 0x040, 0x080, 0x100, 0x200
_CLASSES = ((ERR_TX_TIMEOUT, "TX timeout"), (ERR_LOSTARB, "lost arbitration"), (ERR_CRTL, "controller problem"),
            (ERR_PROT, "protocol violation"), (ERR_TRX, "transceiver status"), (ERR_ACK, "no ACK on transmission"),
            (ERR_BUSOFF, "bus-off"), (ERR_BUSERROR, "bus error"), (ERR_RESTARTED, "controller restarted"),
            (ERR_CNT, "error counters"))
_CRTL = ((0x01, "RX buffer overflow"), (0x02, "TX buffer overflow"), (0x04, "RX error warning"),
         (0x08, "TX error warning"), (0x10, "RX error-passive"), (0x20, "TX error-passive"),
         (0x40, "back to error-active"))
SEVERE = ERR_BUSOFF            # the controller stopped taking part in the bus: a fault


@dataclass(frozen=True, slots=True)
class LinkInfo:
    """What the kernel says about a CAN interface; bitrate None on vcan or when unknown."""

    channel: str
    kind: str | None            # "can" | "vcan" | other | None (unknown)
    operstate: str | None       # "UP" | "DOWN" | "UNKNOWN" ...
    state: str | None           # controller state: ERROR-ACTIVE | ERROR-WARNING | ERROR-PASSIVE | BUS-OFF | STOPPED
    bitrate_bps: int | None
    error: str | None = None    # why it could not be read


def read_link(channel: str, run: Callable = subprocess.run) -> LinkInfo:
    """Ask iproute2 about ``channel``; a LinkInfo with ``error`` set if that is not possible."""
    if run is subprocess.run and shutil.which("ip") is None:
        return LinkInfo(channel, None, None, None, None, "the 'ip' command (iproute2) is not installed")
    try:
        out = run(["ip", "-details", "-json", "link", "show", "dev", channel], capture_output=True,
                  text=True, timeout=5.0, check=False)
    except (OSError, subprocess.SubprocessError) as e:
        return LinkInfo(channel, None, None, None, None, f"ip failed: {e}")
    if out.returncode != 0:
        return LinkInfo(channel, None, None, None, None, (out.stderr or "").strip() or f"ip exit {out.returncode}")
    return parse_link(channel, out.stdout)


def parse_link(channel: str, text: str) -> LinkInfo:
    """LinkInfo from the JSON of ``ip -details -json link show dev CH``."""
    try:
        data = json.loads(text)
        dev = data[0]
    except (ValueError, IndexError, KeyError, TypeError) as e:
        return LinkInfo(channel, None, None, None, None, f"unreadable ip output: {e}")
    info = dev.get("linkinfo") or {}
    kind = info.get("info_kind")
    idata = info.get("info_data") or {}
    bt = idata.get("bittiming") or {}
    rate = bt.get("bitrate")
    return LinkInfo(channel, kind, dev.get("operstate"), idata.get("state"),
                    int(rate) if isinstance(rate, (int, float)) else None)


def check_link(info: LinkInfo, configured_bps: int) -> str:
    """A one-line account of the link; BusError (code E_BITRATE / E_CAN_STATE) if unusable."""
    ch = info.channel
    if info.error is not None:
        return f"bus.channel '{ch}': bitrate not checked ({info.error})"
    if info.kind == "vcan":
        return (f"bus.channel '{ch}' is a virtual CAN (vcan): it has no bitrate; the configured "
                f"{configured_bps} bit/s only sizes the bus budget")
    if info.kind != "can":
        return f"bus.channel '{ch}' is a '{info.kind}' interface: bitrate not checked"
    if info.state in ("BUS-OFF", "STOPPED"):
        e = BusError(f"bus.channel '{ch}': the CAN controller is {info.state}; restart it: "
                     f"sudo ip link set {ch} down && sudo ip link set {ch} up type can restart-ms 100")
        e.code = "E_CAN_STATE"
        raise e
    if info.bitrate_bps is None:
        return f"bus.channel '{ch}': the kernel reports no bitrate (controller not configured?)"
    if info.bitrate_bps != configured_bps:
        e = BusError(f"bus.bitrate: configured {configured_bps} bit/s but '{ch}' runs at "
                     f"{info.bitrate_bps} bit/s; set bus.bitrate to {info.bitrate_bps / 1e3:g} kbit/s "
                     f"or: sudo ip link set {ch} type can bitrate {configured_bps}")
        e.code = "E_BITRATE"
        raise e
    return f"bus.channel '{ch}': CAN at {info.bitrate_bps} bit/s as configured, state {info.state}"


def decode_error_frame(class_bits: int, data: bytes) -> tuple[int, str]:
    """(error class bits, text) of a SocketCAN error frame."""
    names = [name for bit, name in _CLASSES if class_bits & bit]
    if class_bits & ERR_CRTL and len(data) > 1:
        ctl = [name for bit, name in _CRTL if data[1] & bit]
        if ctl:
            names[names.index("controller problem")] = "controller: " + ", ".join(ctl)
    if class_bits & ERR_CNT and len(data) > 7:
        names.append(f"TX errors {data[6]}, RX errors {data[7]}")
    return class_bits, "CAN error frame: " + ("; ".join(names) or f"class 0x{class_bits:03X}")


def tx_failure_text(exc: BaseException) -> str:
    """Why a send() raised, named for the operator (ENOBUFS: the TX queue is full, ...)."""
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    cause = exc.__cause__ or exc.__context__
    if code is None and cause is not None:
        code = getattr(cause, "errno", None)
    why = {errno.ENOBUFS: "TX queue full (ENOBUFS): the bus does not take frames as fast as they are "
                          "sent (no ACK: drives off or unplugged? bus-off?)",
           errno.ENETDOWN: "the interface is down (ENETDOWN)",
           errno.ENXIO: "the interface is gone (ENXIO)", errno.ENODEV: "the interface is gone (ENODEV)"}
    return why.get(code, f"{type(exc).__name__}: {exc}")


class LinkMonitor:
    """The master's account of CAN-level trouble: error frames and refused sends, each named
    once per `interval_s` per cause (no event flood), bus-off remembered until a restart."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self.error_frames = 0
        self.tx_errors = 0
        self.bus_off = False
        self.last: str | None = None
        self._said: dict[str, float] = {}

    def _due(self, now_s: float, text: str) -> bool:
        t = self._said.get(text)
        if t is not None and now_s - t < self.interval_s:
            return False
        self._said[text] = now_s
        return True

    def error_frame(self, now_s: float, class_bits: int, data: bytes) -> tuple[str, bool] | None:
        """(text, severe) to report for an error frame, or None (said within the interval)."""
        self.error_frames += 1
        bits, text = decode_error_frame(class_bits, bytes(data))
        if bits & ERR_RESTARTED:
            self.bus_off = False
        if bits & SEVERE:
            self.bus_off = True
        self.last = text
        return (text, bool(bits & SEVERE)) if self._due(now_s, text) else None

    def tx_failed(self, now_s: float, exc: BaseException, what: str) -> str:
        self.tx_errors += 1
        text = f"CAN send of {what} failed: {tx_failure_text(exc)} ({self.tx_errors} so far)"
        self.last = text
        return text
