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

import math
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
from controller.service.client import Client, CommandFailed

from .conftest import CHANNEL, DEFAULT_READY_TIMEOUT_S, IN_GUEST, REPO_ROOT, TIME_SCALE, HilProcess

__all__ = ["PLANT_TIME_SCALE", "GUEST_SCHED_ALLOWANCE_S", "tpdo_timeout_cycles", "PLANT_MAX_ADVANCE_S", "GUEST_MAX_STALL_S", "write_config", "write_truth", "popen_python", "SimProcess", "Daemon", "BusRecorder", "write_candump",
           "wait_for", "Feedback", "tpdo_feedback", "rpdo_frames", "TRACE_ROOT", "TRAJECTORY_AXES"]

PLANT_TIME_SCALE = 20.0 if IN_GUEST else 1.0
"""Wall seconds per plant second of the sim process (truth ``plant.time_scale``). The dynamic
plant (5 kHz internal step) needs ~1.7 s of CPU per plant second in the emulated guest (measured
there, quiet; 15-20x the host's): it cannot keep real time next to the daemon on the guest's 2
emulated CPUs, which the shared host often gives much less than 2 cores. Slowed 20x it needs
~0.09 of a CPU, and the HIL control rates (25-50 Hz wall) are 500-1000 Hz in plant time (the
rate the controller runs at on hardware, and above). :func:`write_config` divides the
controller's trajectory limits, planned-move sample steps and pretension settle by the same
factor, so in plant time the motions have their real speeds."""

PLANT_MAX_ADVANCE_S = 0.02
"""Truth ``plant.max_advance`` (plant seconds) of the HIL sim: a sim thread that fell behind (a
starved guest) drops the rest of the backlog instead of integrating it in one long step (0.25 s
of plant time, ~0.4 s of guest CPU, would hold off the drives' TPDOs and heartbeat checks);
20 ms of plant time is 100 internal steps, above one SYNC period (2 ms at 25 Hz, k = 20)."""

TRACE_ROOT = Path(os.environ.get("CDPS_HIL_TRACE_ROOT", REPO_ROOT / "out" / "hil-traces"))
"""Where per-test and per-module trace directories go (as conftest.hil_trace_dir)."""


# ----------------------------------------------------------------------------- configuration
def _ms(seconds: float) -> str:
    return f"{seconds * 1000:g} ms"


TRAJECTORY_AXES = ("roll", "pitch", "yaw", "lift")


def parse_time(text: Any) -> float:
    """``"30 s"`` / ``"40 ms"`` -> seconds."""
    num, unit = str(text).split(" ", 1)
    return float(num) * {"s": 1.0, "ms": 1e-3, "us": 1e-6}[unit.strip()]


def _scale_quantity(text: Any, factor: float) -> str:
    """``"30 deg/s"`` x 2 -> ``"60 deg/s"`` (a YAML quantity: number, space, unit)."""
    num, unit = str(text).split(" ", 1)
    return f"{float(num) * factor:g} {unit}"


GUEST_SCHED_ALLOWANCE_S = 0.5
"""How late a process in the emulated guest may be scheduled (2 emulated CPUs on a shared host:
its processes stall for 100+ ms at times, the sim's answer to a SYNC then comes cycles late)."""


def tpdo_timeout_cycles(rate_hz: float) -> int:
    """``interlocks.tpdo_timeout_cycles`` for the HIL at ``rate_hz``: in the guest the missing
    TPDOs must outlast :data:`GUEST_SCHED_ALLOWANCE_S` (a late sim is not a lost drive), on a
    host 5 cycles."""
    return max(10, math.ceil(GUEST_SCHED_ALLOWANCE_S * rate_hz) + 1) if IN_GUEST else 5


GUEST_MAX_STALL_S = 1.0
"""``control.max_stall`` in the emulated guest (the configuration's largest): its processes stall
for 100+ ms at times (2 emulated CPUs on a shared host; the fault matrix's scheduling allowance
there is 0.5 s), while the default 20 ms is below two cycle periods at the HIL rates (refused).
On a host: the configuration's, raised to two cycle periods where the rate needs it."""


def write_truth(path: Path, time_scale: float = PLANT_TIME_SCALE,
                overrides: dict[str, Any] | None = None) -> Path:
    """The sim's ``--truth`` file: ``plant.time_scale``, ``plant.max_advance`` (PLANT_MAX_ADVANCE_S)
    and ``overrides`` (the truth's nested keys, e.g. ``{"joint": {"payload": {"mass": "0.3 kg"}}}``),
    checked by the sim's loader."""
    from drivers.sim.truth import apply_overlay, load_truth
    data: dict[str, Any] = dict(overrides or {})
    data["plant"] = dict(data.get("plant", {}), time_scale=float(time_scale),
                         max_advance=_ms(PLANT_MAX_ADVANCE_S))
    apply_overlay(load_truth(REPO_ROOT / "config" / "joint.yaml"), data)  # refuse a bad file here
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def write_config(path: Path, *, rate_hz: float, hb_scale: float = 1.0, hb_timeout_extra: float = 1.0,
                 trust_zero: bool = True,
                 limits_scale: float = 1.0, plant_time_scale: float = PLANT_TIME_SCALE,
                 max_stall_s: float | None = None,
                 tpdo_timeout_cycles: int | None = None, miss_limit: int | None = None,
                 pretension_timeout_s: float | None = None, postmortem_dir: Path | None = None,
                 channel: str = CHANNEL, overrides: dict[str, Any] | None = None) -> Path:
    """config/joint.yaml for SocketCAN ``channel`` at ``rate_hz``, heartbeat periods/timeouts
    multiplied by ``hb_scale`` (the drive heartbeat timeout by ``hb_scale * hb_timeout_extra``),
    boot/SDO timeouts and the API's idle-client timeout by TIME_SCALE, state timeouts by min(TIME_SCALE, 5), ``control.max_stall``
    ``max_stall_s`` (default :data:`GUEST_MAX_STALL_S` in the guest), every trajectory
    axis's velocity/acceleration/jerk limit by ``limits_scale`` and by the sim's time dilation
    (velocity / k, acceleration / k^2, jerk / k^3 with k = ``plant_time_scale``: a move then
    has its shape in plant time), the pretension settle (the plant's settling, physics) and the
    planned-move check's sample steps by k, the pretension timeout to at least k times the
    configuration's,
    absolute EDS/post-mortem paths;
    ``trust_zero``: homing.trust_zero_length (the simulated drives' absolute encoders read the
    configured zero; False: cdpsd starts not homed, as with real drives), the tension homing's
    speeds divided and its settle and timeout multiplied by k;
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
    if base.control.status_rate_hz > rate_hz:   # no faster than the cycle (the loader's rule)
        data["control"]["status_rate"] = f"{rate_hz:g} Hz"
    if max_stall_s is None:
        max_stall_s = GUEST_MAX_STALL_S if IN_GUEST else max(base.control.max_stall_s, 2.0 / rate_hz)
    data["control"]["max_stall"] = _ms(max_stall_s)
    data["daemon"]["idle_timeout"] = f"{min(3600.0, base.daemon.idle_timeout_s * TIME_SCALE):g} s"
    ks = plant_time_scale
    if limits_scale != 1.0 or ks != 1.0:
        for ax in TRAJECTORY_AXES:
            lim = data["trajectory"][ax]
            for n, key in enumerate(("velocity", "acceleration", "jerk"), start=1):
                lim[key] = _scale_quantity(lim[key], limits_scale / ks ** n)
    data["homing"]["trust_zero_length"] = bool(trust_zero)
    if ks != 1.0:
        data["interlocks"]["pretension_settle"] = _ms(base.interlocks.pretension_settle_s * ks)
        h = data["homing"]
        for key in ("speed", "sweep_speed"):
            h[key] = _scale_quantity(h[key], 1.0 / ks)
        h["settle"] = _ms(base.homing.settle_s * ks)
        h["timeout"] = f"{min(3600.0, base.homing.timeout_s * ks):g} s"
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
    if ks != 1.0:
        # the planned-move check samples along the move's time, dilated by k: the same samples
        tr = data["trajectory"]
        for key in ("check_step", "stability_step"):
            tr[key] = _scale_quantity(tr[key], ks)
        # the procedure's moves and settles take k times longer against the wall clock
        it = data["interlocks"]
        it["pretension_timeout"] = f"{max(parse_time(it['pretension_timeout']), base.interlocks.pretension_timeout_s * ks):g} s"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    load_config(path)  # refuse a bad test configuration here, with the loader's message
    return path


# ----------------------------------------------------------------------------- processes
def popen_python(args: Sequence[str], name: str, log_dir: Path, stdin: Any = subprocess.DEVNULL,
                 env_extra: dict[str, str] | None = None) -> HilProcess:
    """``[sys.executable, *args]`` in its own session, cwd = repo root, unbuffered, merged
    stdout/stderr logged to ``log_dir/<name>.log`` (conftest.HilProcess), ``env_extra`` added to
    its environment. Stop it with ``.stop()`` (the caller owns it)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", **(env_extra or {}))
    env.pop("CDPS_SOCKET", None)
    popen = subprocess.Popen([sys.executable, *args], stdin=stdin, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, bufsize=1, env=env,
                             cwd=str(REPO_ROOT), start_new_session=True)
    return HilProcess(name, popen, log_dir / f"{name}.log")


class SimProcess:
    """The simulated drives (``python -m drivers.sim``) on SocketCAN; fault commands on stdin.

    Construct (starts the process, returns at once), then :meth:`wait_ready`."""

    def __init__(self, config_path: Path, log_dir: Path, name: str = "sim", channel: str = CHANNEL,
                 cmd_timeout_s: float = 10.0 * TIME_SCALE, truth_path: Path | None = None,
                 extra_args: Sequence[str] = ()) -> None:
        """``truth_path``: the sim's --truth file (default: :func:`write_truth` with
        PLANT_TIME_SCALE in ``log_dir`` when that is not 1, else none); ``extra_args`` go to
        the sim's command line (e.g. ``--profile FILE``)."""
        self.cmd_timeout_s = cmd_timeout_s
        if truth_path is None and PLANT_TIME_SCALE != 1.0:
            truth_path = write_truth(log_dir / f"{name}-truth.yaml")
        self.truth_path = truth_path
        args = ["-m", "drivers.sim", "--channel", channel, "--config", str(config_path)]
        if truth_path is not None:
            args += ["--truth", str(truth_path)]
        args += list(extra_args)
        self.proc = popen_python(args, name, log_dir, stdin=subprocess.PIPE)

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

    def plant(self) -> dict[str, str]:
        """``status``: the sim's plant line as {key: value} (pose, step_max, load = the plant's
        share of one CPU since power-on, time_scale, plant_time)."""
        for line in self.command("status"):
            if line.startswith("STATUS plant:"):
                return dict(kv.split("=", 1) for kv in line.split() if "=" in kv)
        raise AssertionError("sim status has no plant line")

    def wait_repaired(self, timeout_s: float, settle_plant_s: float) -> float:
        """After a ``clear`` of a snap: wait until no replacement cable is being drawn in
        (``repairing=-`` in the plant line) and the plant then ran ``settle_plant_s`` more
        plant seconds (its servo settling); returns the plant seconds it took."""
        t0 = float(self.plant()["plant_time"].rstrip("s"))
        done_at: list[float] = []

        def ready():
            pl = self.plant()
            now = float(pl["plant_time"].rstrip("s"))
            if pl.get("repairing", "-") != "-" or now <= t0 + 0.01:   # the clear applied at a later tick
                done_at.clear()
                return False
            if not done_at:
                done_at.append(now)
            return now - done_at[0] >= settle_plant_s and now - t0
        return wait_for(ready, timeout_s, "the replaced cable drawn in and settled", every_s=0.2)

    def stop(self) -> int | None:
        return self.proc.stop(grace_s=10.0)


class Daemon:
    """``python -m controller.daemon --config F --socket S`` (real SocketCAN mode).

    Construct (starts the process, returns at once), then :meth:`wait_ready` (the daemon's
    "state DISABLED: drives connected" or "start-up fault" log line, needs --log-level INFO) or,
    at a quieter log level, :meth:`wait_serving` (its socket answers)."""

    READY_RE = r"state DISABLED: drives connected|start-up fault"

    def __init__(self, config_path: Path, sock: Path, log_dir: Path, name: str = "cdpsd",
                 log_level: str = "INFO", cmd_timeout_s: float = 10.0 * TIME_SCALE,
                 state_dir: Path | None = None) -> None:
        self.config_path = config_path
        self.sock = sock
        self.name = name
        self.cmd_timeout_s = cmd_timeout_s
        # its own state directory (the homing file, never the developer's): next to its socket
        self.state_dir = state_dir or sock.parent / "state"
        self.proc = popen_python(["-m", "controller.daemon", "--config", str(config_path),
                                  "--socket", str(sock), "--log-level", log_level], name, log_dir,
                                 env_extra={"STATE_DIRECTORY": str(self.state_dir)})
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

    def home_fixture(self, wait_s: float = 10.0 * TIME_SCALE) -> dict:
        """``cdpsctl home --fixture``: the simulated drives power on at home under the pretension.
        Homing is refused (and changes nothing) until every drive has sent a position: in the
        emulated guest the first TPDOs can come after DISABLED; asked again until ``wait_s``."""
        end = time.monotonic() + wait_s
        while True:
            try:
                return self.call("home", {"fixture": True})
            except CommandFailed:
                if time.monotonic() > end:
                    raise
                time.sleep(0.5)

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

