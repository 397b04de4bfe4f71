"""Shared HIL rig: the daemon ``cdpsd`` and the simulated drives (``python -m drivers.sim``) as
separate processes on the real-kernel vcan, a raw-socket bus recorder in the test process and
small helpers. Used by tests/hil/test_controller_hil.py, tests/hil/test_fault_matrix.py and
tests/hil/test_drives_hil.py (the sim only).

Process cost in the emulated guest: ~15 s of imports per Python process, so a test module
starts ONE sim and ONE daemon (module-scoped fixture), started concurrently (the master's
boot-up wait, drives.boot_timeout scaled by TIME_SCALE, covers a sim that comes up later), and
talks JSON to the daemon's Unix socket through ``controller.service.client.Client``.

Everything here is plain functions/classes; no pytest fixtures (the modules own their scope).
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import yaml

from controller.config import Config, load_config
from controller.service.client import Client

from .conftest import CHANNEL, DEFAULT_READY_TIMEOUT_S, REPO_ROOT, TIME_SCALE, HilProcess

__all__ = ["write_config", "popen_python", "SimProcess", "Daemon", "BusRecorder", "write_candump",
           "wait_for", "Feedback", "tpdo_feedback", "rpdo_frames", "TRACE_ROOT", "TRAJECTORY_AXES"]

TRACE_ROOT = Path(os.environ.get("CDPS_HIL_TRACE_ROOT", REPO_ROOT / "out" / "hil-traces"))
"""Where per-test and per-module trace directories go (as conftest.hil_trace_dir)."""


# ----------------------------------------------------------------------------- configuration
def _ms(seconds: float) -> str:
    return f"{seconds * 1000:g} ms"


TRAJECTORY_AXES = ("roll", "pitch", "yaw", "lift")


def _scale_quantity(text: Any, factor: float) -> str:
    """``"30 deg/s"`` x 2 -> ``"60 deg/s"`` (a YAML quantity: number, space, unit)."""
    num, unit = str(text).split(" ", 1)
    return f"{float(num) * factor:g} {unit}"


def write_config(path: Path, *, rate_hz: float, hb_scale: float = 1.0, hb_timeout_extra: float = 1.0,
                 limits_scale: float = 1.0,
                 tpdo_timeout_cycles: int | None = None, miss_limit: int | None = None,
                 pretension_timeout_s: float | None = None, postmortem_dir: Path | None = None,
                 channel: str = CHANNEL, overrides: dict[str, Any] | None = None) -> Path:
    """config/joint.yaml for SocketCAN ``channel`` at ``rate_hz``, heartbeat periods/timeouts
    multiplied by ``hb_scale`` (the drive heartbeat timeout by ``hb_scale * hb_timeout_extra``),
    boot/SDO timeouts by TIME_SCALE, state timeouts by min(TIME_SCALE, 5), every trajectory
    axis's velocity/acceleration/jerk limit by ``limits_scale``, absolute EDS/post-mortem paths;
    ``overrides``: dotted keys of the YAML (e.g. ``{"trajectory.check_step": "40 ms"}``) set
    last. Validated by the loader before use."""
    src = REPO_ROOT / "config" / "joint.yaml"
    data = yaml.safe_load(src.read_text())
    base = load_config(src)
    d = base.drives
    data["drives"]["units"]["eds"] = str(REPO_ROOT / "config" / data["drives"]["units"]["eds"])
    data["bus"].update({"interface": "socketcan", "channel": channel, "trace": "none"})
    data["drives"].update({
        "master_heartbeat_period": _ms(d.master_heartbeat_period_s * hb_scale),
        "drive_consumer_timeout": _ms(d.drive_consumer_timeout_s * hb_scale),
        "drive_heartbeat_period": _ms(d.drive_heartbeat_period_s * hb_scale),
        "drive_heartbeat_timeout": _ms(d.drive_heartbeat_timeout_s * hb_scale * hb_timeout_extra),
        "boot_timeout": _ms(d.boot_timeout_s * TIME_SCALE),
        "sdo_timeout": _ms(d.sdo_timeout_s * TIME_SCALE),
        "state_timeout": _ms(d.state_timeout_s * min(TIME_SCALE, 5.0)),
    })
    data["control"]["rate"] = f"{rate_hz:g} Hz"
    if limits_scale != 1.0:
        for ax in TRAJECTORY_AXES:
            lim = data["trajectory"][ax]
            for k in ("velocity", "acceleration", "jerk"):
                lim[k] = _scale_quantity(lim[k], limits_scale)
    if miss_limit is not None:
        data["control"]["deadline_miss_limit"] = int(miss_limit)
    if tpdo_timeout_cycles is not None:
        data["interlocks"]["tpdo_timeout_cycles"] = int(tpdo_timeout_cycles)
    if pretension_timeout_s is not None:
        data["interlocks"]["pretension_timeout"] = f"{pretension_timeout_s:g} s"
    if postmortem_dir is not None:
        data["telemetry"]["postmortem_dir"] = str(postmortem_dir)
    for key, value in (overrides or {}).items():
        node = data
        *parents, leaf = key.split(".")
        for k in parents:
            node = node[k]
        if leaf not in node:
            raise KeyError(f"write_config override {key!r}: no such key in config/joint.yaml")
        node[leaf] = value
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    load_config(path)  # refuse a bad test configuration here, with the loader's message
    return path


# ----------------------------------------------------------------------------- processes
def popen_python(args: Sequence[str], name: str, log_dir: Path, stdin: Any = subprocess.DEVNULL) -> HilProcess:
    """``[sys.executable, *args]`` in its own session, cwd = repo root, unbuffered, merged
    stdout/stderr logged to ``log_dir/<name>.log`` (conftest.HilProcess). Stop it with
    ``.stop()`` (the caller owns it)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("CDPS_SOCKET", None)
    popen = subprocess.Popen([sys.executable, *args], stdin=stdin, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, bufsize=1, env=env,
                             cwd=str(REPO_ROOT), start_new_session=True)
    return HilProcess(name, popen, log_dir / f"{name}.log")


class SimProcess:
    """The simulated drives (``python -m drivers.sim``) on SocketCAN; fault commands on stdin.

    Construct (starts the process, returns at once), then :meth:`wait_ready`."""

    def __init__(self, config_path: Path, log_dir: Path, name: str = "sim", channel: str = CHANNEL,
                 cmd_timeout_s: float = 10.0 * TIME_SCALE) -> None:
        self.cmd_timeout_s = cmd_timeout_s
        self.proc = popen_python(["-m", "drivers.sim", "--channel", channel, "--config", str(config_path)],
                                 name, log_dir, stdin=subprocess.PIPE)

    def wait_ready(self, timeout_s: float = DEFAULT_READY_TIMEOUT_S, nodes: Sequence[int] | None = None) -> str:
        """The sim's ``READY nodes=...`` line; with ``nodes``, exactly those node ids."""
        pattern = r"^READY nodes=" if nodes is None else rf"^READY nodes={','.join(map(str, nodes))} "
        return self.proc.wait_for_line(pattern, timeout_s).string

    def command(self, line: str) -> list[str]:
        """Send one stdin command; return its output lines up to its ``OK`` line (a test
        failure on ``ERROR``)."""
        start = len(self.proc.lines())
        assert self.proc.popen.stdin is not None
        self.proc.popen.stdin.write(line + "\n")
        self.proc.popen.stdin.flush()
        m = self.proc.wait_for_line(r"^(OK|ERROR)\b", self.cmd_timeout_s, start=start)
        assert m.group(1) == "OK", f"sim refused {line!r}: {m.string}"
        lines = self.proc.lines()[start:]
        return lines[: lines.index(m.string) + 1]

    def states(self) -> dict[int, dict[str, str]]:
        """``status``: node id -> {key: value} of the sim's STATUS lines (e.g. state, pos)."""
        out: dict[int, dict[str, str]] = {}
        for line in self.command("status"):
            if line.startswith("STATUS node "):
                head, rest = line[len("STATUS node "):].split(":", 1)
                out[int(head)] = dict(kv.split("=", 1) for kv in rest.split() if "=" in kv)
        return out

    def stop(self) -> int | None:
        return self.proc.stop(grace_s=10.0)


class Daemon:
    """``python -m controller.daemon --config F --socket S`` (real SocketCAN mode).

    Construct (starts the process, returns at once), then :meth:`wait_ready` (the daemon's
    "state DISABLED: drives connected" or "start-up fault" log line, needs --log-level INFO) or,
    at a quieter log level, :meth:`wait_serving` (its socket answers)."""

    READY_RE = r"state DISABLED: drives connected|start-up fault"

    def __init__(self, config_path: Path, sock: Path, log_dir: Path, name: str = "cdpsd",
                 log_level: str = "INFO", cmd_timeout_s: float = 10.0 * TIME_SCALE) -> None:
        self.config_path = config_path
        self.sock = sock
        self.name = name
        self.cmd_timeout_s = cmd_timeout_s
        self.proc = popen_python(["-m", "controller.daemon", "--config", str(config_path),
                                  "--socket", str(sock), "--log-level", log_level], name, log_dir)
        self.client = Client(sock, timeout_s=cmd_timeout_s)

    @cached_property
    def config(self) -> Config:
        """The configuration the daemon was started with (loaded on first use)."""
        return load_config(self.config_path)

    def wait_ready(self, timeout_s: float = DEFAULT_READY_TIMEOUT_S + 60 * TIME_SCALE) -> str:
        return self.proc.wait_for_line(self.READY_RE, timeout_s).string

    def wait_serving(self, states: Sequence[str] = ("DISABLED", "FAULT"),
                     timeout_s: float = DEFAULT_READY_TIMEOUT_S + 60 * TIME_SCALE,
                     every_s: float = 0.5) -> dict:
        """Poll ``status`` on the socket until the state is one of ``states`` (returned status);
        AssertionError with the log tail if the daemon exits or is not up in ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            if self.proc.returncode is not None:
                raise AssertionError(f"{self.name} exited {self.proc.returncode}:\n{self.proc.tail()}")
            try:
                st = self.client.call("status")
                if st["state"] in states:
                    return st
            except Exception:
                self.client.close()
            if time.monotonic() > end:
                raise AssertionError(f"{self.name} not up:\n{self.proc.tail()}")
            time.sleep(every_s)

    def call(self, cmd: str, args: dict | None = None, timeout_s: float | None = None) -> Any:
        """``Client.call`` (result, or raises controller.service.client.CommandFailed)."""
        return self.client.call(cmd, args or {}, timeout_s=timeout_s or self.cmd_timeout_s)

    def request(self, cmd: str, args: dict | None = None, timeout_s: float | None = None) -> dict:
        """The whole reply dict (ok true or false)."""
        return self.client.request(cmd, args or {}, timeout_s=timeout_s or self.cmd_timeout_s)

    def status(self) -> dict:
        return self.call("status")

    def stop(self, grace_s: float = 15.0) -> int | None:
        self.client.close()
        return self.proc.stop(grace_s=grace_s)


# ----------------------------------------------------------------------------- bus recorder
SOL_CAN_RAW, CAN_RAW_FILTER, SO_RXQ_OVFL, SO_RCVBUFFORCE = 101, 1, 40, 33
CAN_EFF, CAN_RTR, CAN_ERR = 0x80000000, 0x40000000, 0x20000000

Frame = tuple  # (t_monotonic_s, can_id with flags, data bytes)


class BusRecorder:
    """Every classic CAN frame on ``channel`` (raw socket, own thread), stamped with
    CLOCK_MONOTONIC at receive (shared by every process of the kernel); counts kernel drops
    (SO_RXQ_OVFL). ``skip_low_ids``: kernel filters keep ids 0x001-0x07F out (a flooder)."""

    def __init__(self, channel: str = CHANNEL, skip_low_ids: bool = False) -> None:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        if skip_low_ids:
            filt = [(0x000, 0x7FF)] + [(k << 7, 0x780) for k in range(1, 16)]
            s.setsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, b"".join(struct.pack("=II", i, m) for i, m in filt))
        for opt in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
            try:
                s.setsockopt(socket.SOL_SOCKET, opt, 8 << 20)
                break
            except OSError:
                continue
        s.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        s.bind((channel,))
        s.settimeout(0.2)
        self.sock = s
        self.channel = channel
        self.frames: list[Frame] = []
        self.dropped = 0
        self.wall_offset = time.time() - time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bus-recorder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        recvmsg, mono, append = self.sock.recvmsg, time.monotonic, self.frames.append
        space = socket.CMSG_SPACE(4)
        while not self._stop.is_set():
            try:
                raw, anc, _, _ = recvmsg(16, space)
            except TimeoutError:
                continue
            except OSError:
                return
            t = mono()
            if len(raw) < 16:
                continue
            cid, dlc = struct.unpack_from("=IB", raw)
            for lvl, typ, val in anc:
                if lvl == socket.SOL_SOCKET and typ == SO_RXQ_OVFL and len(val) >= 4:
                    self.dropped = struct.unpack("=I", val[:4])[0]
            append((t, cid, raw[8:8 + min(dlc, 8)]))

    def mark(self) -> int:
        """Index of the next frame (use with :meth:`since`)."""
        return len(self.frames)

    def since(self, start: int, end: int | None = None) -> list[Frame]:
        return self.frames[start:end]

    def after(self, t_s: float) -> list[Frame]:
        """Frames received at or after monotonic time ``t_s``."""
        return [f for f in list(self.frames) if f[0] >= t_s]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def write_candump(frames: Iterable[Frame], path: Path, channel: str = CHANNEL,
                  wall_offset: float | None = None) -> int:
    """candump ``-l`` format: ``(wall time) channel ID#DATA`` per line; returns the count."""
    off = time.time() - time.monotonic() if wall_offset is None else wall_offset
    path.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with path.open("w") as f:
        for t, cid, data in frames:
            ident = f"{cid & 0x1FFFFFFF:08X}" if cid & CAN_EFF else f"{cid & 0x7FF:03X}"
            body = "R" if cid & CAN_RTR else data.hex().upper()
            f.write(f"({t + off:.6f}) {channel} {ident}#{body}\n")
            n += 1
    return n


# ----------------------------------------------------------------------------- decoding
class Feedback(tuple):
    """One TPDO1 decoded: (t_s, node_id, statusword, position_counts, torque_permille)."""

    __slots__ = ()

    def __new__(cls, t_s: float, node_id: int, statusword: int, counts: int, permille: int):
        return super().__new__(cls, (t_s, node_id, statusword, counts, permille))

    t_s = property(lambda s: s[0])
    node_id = property(lambda s: s[1])
    statusword = property(lambda s: s[2])
    counts = property(lambda s: s[3])
    permille = property(lambda s: s[4])


def _plain(cid: int) -> bool:
    return not cid & (CAN_EFF | CAN_RTR | CAN_ERR)


def _pdo1(frames: Iterable[Frame], node_ids: Sequence[int], cob_base: int) -> Iterable[tuple]:
    """Every 8-byte classic frame on ``cob_base`` + node: (t_s, node_id, u16, i32, i16), LE."""
    cobs = {cob_base + n: n for n in node_ids}
    for t, cid, data in frames:
        n = cobs.get(cid)
        if n is not None and _plain(cid) and len(data) == 8:
            yield (t, n, *struct.unpack("<Hih", data))


def tpdo_feedback(frames: Iterable[Frame], node_ids: Sequence[int]) -> list[Feedback]:
    """Every TPDO1 (0x180 + node, 8 bytes: statusword u16, position i32, torque i16, LE)."""
    return [Feedback(*f) for f in _pdo1(frames, node_ids, 0x180)]


def rpdo_frames(frames: Iterable[Frame], node_ids: Sequence[int]) -> list[tuple[float, int, int, int, int]]:
    """Every RPDO1 (0x200 + node, 8 bytes): (t_s, node_id, controlword, target counts, torque offset ‰)."""
    return list(_pdo1(frames, node_ids, 0x200))


def wait_for(pred: Callable[[], Any], timeout_s: float, what: str, every_s: float = 0.05) -> Any:
    """Poll ``pred`` until truthy (returned); AssertionError naming ``what`` and the last value."""
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = pred()
        if last:
            return last
        time.sleep(every_s)
    raise AssertionError(f"{what} not within {timeout_s:.1f} s (last: {last!r})")

