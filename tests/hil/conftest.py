"""Shared fixtures for the hardware-in-the-loop (HIL) tests: real-kernel SocketCAN on vcan.

These tests need a Linux kernel with AF_CAN and a ``vcan`` interface that is up. They are
excluded from the unit run (``norecursedirs`` in pyproject.toml) and are run by ``tools/hil``,
which either uses the host's vcan0 (path A) or boots a real kernel under qemu with
virtme-ng and runs them inside (path B). Run them by hand with ``tools/hil`` or, on a host
that has vcan0, with ``.venv/bin/python -m pytest tests/hil`` (passing the path explicitly
overrides ``norecursedirs``).

Skip/fail policy (environment variables):

``CDPS_HIL=1``
    Set by ``tools/hil``. The CAN interface MUST be usable: if it is missing, not a CAN
    device, down, or the kernel has no AF_CAN, the session stops before running anything
    (``pytest.exit``, exit code 4) with a message naming the interface and the reason.
unset / anything else
    A developer ran ``pytest tests/hil`` by hand: every HIL test is skipped with a reason
    that says what is missing and how to run them (``tools/hil``). Skips are listed by
    ``-ra`` (pyproject addopts) so they are never silent.
``CDPS_HIL_CHANNEL``
    The interface to use (default ``vcan0``).
``CDPS_HIL_GUEST=1``
    Set by ``tools/hil`` inside the qemu guest. Software emulation makes Python 15-30x
    slower; :data:`TIME_SCALE` scales the default timeouts of the helpers below.
``CDPS_HIL_TRACE_ROOT``
    Where per-test trace directories go (default ``<repo>/out/hil-traces``).

Fixtures for test authors (all function-scoped unless noted):

``can_channel`` (session)
    The name of the checked, up CAN interface (``str``), e.g. ``"vcan0"``.
``socketcan_bus_factory``
    ``make(**kwargs) -> can.BusABC``: opens a python-can ``socketcan`` bus on
    ``can_channel`` (kwargs go to ``can.Bus``, e.g. ``can_filters=...``, ``fd=True``);
    every bus opened is shut down at teardown.
``hil_trace_dir``
    A fresh, empty ``pathlib.Path`` per test: ``<trace root>/<test file stem>/<test name>``
    (removed and recreated at setup, kept after the test for inspection).
``start_process``
    ``start(args, ready=r"READY", timeout_s=None, env=None, cwd=None, name=None)
    -> HilProcess``. Starts ``[sys.executable, *args]`` (the venv python running pytest),
    waits until a stdout/stderr line matches the regex ``ready`` (default timeout
    :data:`DEFAULT_READY_TIMEOUT_S`, already scaled for the guest), and kills it at
    teardown (SIGTERM to its process group, then SIGKILL after 5 s). Its output is written to
    ``<hil_trace_dir>/<name>.log``. If the process exits or times out before the ready
    line, the test fails with the exit code and the last output lines. See
    :class:`HilProcess` for ``wait_for_line``, ``wait``, ``lines``, ``tail``, ``stop``.
``time_scale`` (session)
    :data:`TIME_SCALE` as a fixture, to scale a test's own timeouts.

Notes for test authors:

- Inside the emulated guest each Python process needs ~10-15 s to import python-can/numpy
  (bare ``python -c pass`` ~3 s): start few subprocesses, reuse them across assertions.
- Subprocesses get ``PYTHONUNBUFFERED=1``, stdin ``/dev/null``, cwd = repo root, their own
  session/process group; they must print their readiness line only once they listen.
- ``HilProcessError`` (a subclass of ``AssertionError``) and the constants can be imported
  with ``from .conftest import HilProcessError, TIME_SCALE`` (tests/hil is a package).
- The checkout is the guest's only read-write host directory: write traces under
  ``hil_trace_dir`` (inside the repo) so they survive the guest.
- Frames on one vcan reach every socket in send order: check "X is not received" by
  sending a sentinel frame after X and requiring the sentinel first (no long timeouts).

Example::

    def test_sim_drive(start_process, socketcan_bus_factory, hil_trace_dir, time_scale):
        sim = start_process(["-m", "drivers.sim", "--channel", "vcan0"],
                            ready=r"^SIM READY", name="sim")
        bus = socketcan_bus_factory(can_filters=[{"can_id": 0x181, "can_mask": 0x7FF}])
        ...
        assert sim.stop() in (0, -signal.SIGTERM)  # -15 unless it handles SIGTERM
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout this conftest lives in (works from any clone location)."""

HIL_REQUIRED = os.environ.get("CDPS_HIL") == "1"
IN_GUEST = os.environ.get("CDPS_HIL_GUEST") == "1"
CHANNEL = os.environ.get("CDPS_HIL_CHANNEL", "vcan0")

TIME_SCALE = 20.0 if IN_GUEST else 1.0
"""Factor applied to default timeouts: Python in the TCG guest is ~15-30x slower."""

DEFAULT_READY_TIMEOUT_S = 12.0 * TIME_SCALE
"""Default wait for a subprocess readiness line (s); 240 s in the guest (imports ~15 s)."""

ARPHRD_CAN = 280  # include/uapi/linux/if_arp.h
IFF_UP = 0x1


def check_can_interface(channel: str) -> str | None:
    """Return ``None`` if ``channel`` is a usable, up SocketCAN interface, else the reason."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux?)"
    try:
        probe = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no SocketCAN (socket(AF_CAN) failed: {exc})"
    probe.close()
    sysdir = Path("/sys/class/net") / channel
    if not sysdir.is_dir():
        return f"network interface {channel!r} does not exist"
    try:
        iftype = int((sysdir / "type").read_text())
        flags = int((sysdir / "flags").read_text(), 16)
    except (OSError, ValueError) as exc:
        return f"cannot read {sysdir}/type or flags: {exc}"
    if iftype != ARPHRD_CAN:
        return f"interface {channel!r} is not a CAN device (type {iftype}, expected {ARPHRD_CAN})"
    if not flags & IFF_UP:
        return f"interface {channel!r} is down (run: ip link set up {channel})"
    return None


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under ``CDPS_HIL=1`` a missing CAN interface ends the session with an error."""
    if not HIL_REQUIRED:
        return
    reason = check_can_interface(CHANNEL)
    if reason is not None:
        pytest.exit(
            f"CDPS_HIL=1 but the HIL CAN interface is unusable: {reason}. "
            "tools/hil must create it (modprobe vcan; ip link add dev vcan0 type vcan; "
            "ip link set up vcan0) before running pytest.",
            returncode=4,
        )


def pytest_report_header(config: pytest.Config) -> list[str]:
    """Show in the header what the HIL tests run on."""
    reason = check_can_interface(CHANNEL)
    state = "usable" if reason is None else f"UNUSABLE ({reason})"
    return [
        f"hil: kernel {os.uname().release}, channel {CHANNEL} {state}, "
        f"CDPS_HIL={'1' if HIL_REQUIRED else 'unset'}, guest={IN_GUEST}, "
        f"time_scale={TIME_SCALE:g}"
    ]


@pytest.fixture(scope="session")
def time_scale() -> float:
    """Timeout scale factor (1 on a host, 20 in the emulated guest)."""
    return TIME_SCALE


@pytest.fixture(scope="session")
def can_channel() -> str:
    """The checked, up SocketCAN interface name; skips (or errors under CDPS_HIL=1)."""
    reason = check_can_interface(CHANNEL)
    if reason is not None:
        if HIL_REQUIRED:  # pytest_sessionstart already exits; keep this as a backstop
            pytest.fail(f"HIL interface unusable under CDPS_HIL=1: {reason}")
        pytest.skip(
            f"HIL test needs SocketCAN interface {CHANNEL!r}: {reason}. "
            "Run tools/hil (boots a real kernel with vcan under qemu if needed)."
        )
    return CHANNEL


@pytest.fixture(autouse=True)
def _hil_requires_can(request: pytest.FixtureRequest) -> None:
    """Every test in tests/hil needs the CAN interface (skip/fail policy above)."""
    request.getfixturevalue("can_channel")


@pytest.fixture
def socketcan_bus_factory(can_channel: str) -> Iterator[Callable[..., object]]:
    """Factory opening python-can socketcan buses on ``can_channel``; all shut down after."""
    import can

    buses: list[can.BusABC] = []

    def make(**kwargs: object) -> can.BusABC:
        kwargs.setdefault("channel", can_channel)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


def _sanitize(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[:120] or "test"


@pytest.fixture
def hil_trace_dir(request: pytest.FixtureRequest) -> Path:
    """Fresh per-test directory ``<trace root>/<file stem>/<test name>`` (kept afterwards)."""
    root = Path(os.environ.get("CDPS_HIL_TRACE_ROOT", REPO_ROOT / "out" / "hil-traces"))
    path = root / _sanitize(request.path.stem) / _sanitize(request.node.name)
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


class HilProcessError(AssertionError):
    """A HIL subprocess died or did not become ready in time."""


class HilProcess:
    """A Python subprocess whose merged stdout/stderr is read by a thread.

    Attributes: ``name``, ``popen`` (``subprocess.Popen``), ``log_path`` (``Path``).
    """

    def __init__(self, name: str, popen: subprocess.Popen[str], log_path: Path) -> None:
        self.name = name
        self.popen = popen
        self.log_path = log_path
        self._lines: list[str] = []
        self._tail: deque[str] = deque(maxlen=40)
        self._cond = threading.Condition()
        self._eof = False
        self._reader = threading.Thread(target=self._read, name=f"hil-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        with self.log_path.open("w", encoding="utf-8") as log:
            for line in self.popen.stdout:
                line = line.rstrip("\n")
                log.write(line + "\n")
                log.flush()
                with self._cond:
                    self._lines.append(line)
                    self._tail.append(line)
                    self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once exited (negative = killed by that signal), else ``None``."""
        return self.popen.poll()

    def lines(self) -> list[str]:
        """A copy of all output lines so far."""
        with self._cond:
            return list(self._lines)

    def tail(self) -> str:
        """The last (up to 40) output lines, for error messages."""
        with self._cond:
            return "\n".join(self._tail)

    def wait_for_line(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match[str]:
        """Wait until an output line at index >= ``start`` matches the regex ``pattern``.

        Raises :class:`HilProcessError` (a test failure) on timeout or if the process
        ends first, with the exit code and the last output lines.
        """
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        index = start
        with self._cond:
            while True:
                while index < len(self._lines):
                    match = regex.search(self._lines[index])
                    index += 1
                    if match:
                        return match
                if self._eof:
                    self.popen.wait()
                    raise HilProcessError(
                        f"process {self.name!r} (pid {self.pid}) exited with code "
                        f"{self.popen.returncode} before printing a line matching "
                        f"{pattern!r}; last output:\n{self.tail()}"
                    )
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise HilProcessError(
                        f"process {self.name!r} (pid {self.pid}) printed no line matching "
                        f"{pattern!r} within {timeout_s:.1f} s; last output:\n{self.tail()}"
                    )
                self._cond.wait(min(remaining, 0.5))

    def wait(self, timeout_s: float) -> int:
        """Wait for the process to exit by itself; return its exit status.

        Raises :class:`HilProcessError` if it is still running after ``timeout_s``.
        """
        try:
            code = self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise HilProcessError(
                f"process {self.name!r} (pid {self.pid}) still running after {timeout_s:.1f} s; "
                f"last output:\n{self.tail()}"
            ) from None
        self._reader.join(5.0)
        return code

    def _signal_group(self, sig: int) -> None:
        """Signal the process group (the process was started in its own session)."""
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after ``grace_s``; return the exit status."""
        if self.popen.poll() is None:
            self._signal_group(signal.SIGTERM)
            try:
                self.popen.wait(grace_s)
            except subprocess.TimeoutExpired:
                self._signal_group(signal.SIGKILL)
                self.popen.wait()
        self._reader.join(5.0)
        return self.popen.returncode


@pytest.fixture
def start_process(hil_trace_dir: Path) -> Iterator[Callable[..., HilProcess]]:
    """Factory starting venv-python subprocesses and waiting for their readiness line."""
    started: list[HilProcess] = []

    def start(
        args: Sequence[str],
        ready: str | None = r"READY",
        timeout_s: float | None = None,
        env: dict[str, str] | None = None,
        cwd: str | os.PathLike[str] | None = None,
        name: str | None = None,
    ) -> HilProcess:
        """Start ``[sys.executable, *args]``; wait for ``ready`` (regex) unless ``None``."""
        if isinstance(args, str):
            raise TypeError("args must be a sequence of strings, e.g. ['-m', 'drivers.sim']")
        proc_name = _sanitize(name or f"proc{len(started)}")
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"  # readiness lines must not sit in a buffer
        if env:
            full_env.update(env)
        popen = subprocess.Popen(
            [sys.executable, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            env=full_env,
            cwd=str(cwd) if cwd is not None else str(REPO_ROOT),
            start_new_session=True,
        )
        proc = HilProcess(proc_name, popen, hil_trace_dir / f"{proc_name}.log")
        started.append(proc)
        if ready is not None:
            proc.wait_for_line(ready, DEFAULT_READY_TIMEOUT_S if timeout_s is None else timeout_s)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()
