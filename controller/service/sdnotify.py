"""systemd notification (sd_notify) over ``$NOTIFY_SOCKET``, and a watchdog fed by the loop.

The protocol is one AF_UNIX datagram of ``KEY=VALUE`` lines to the socket systemd names in
``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract namespace); a plain socket suffices,
no dependency. Without ``$NOTIFY_SOCKET`` (not run by systemd with Type=notify) every call is a
no-op. ``ready`` sends READY=1 and, when systemd set ``$WATCHDOG_USEC`` (WatchdogSec=) for this
process, starts a thread that sends WATCHDOG=1 every half period, but only if the control
loop's cycle counter advanced since the previous ping: a stalled loop stops the pings, and
systemd then kills and restarts the daemon.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable, Mapping

__all__ = ["notify", "watchdog_period_s", "Watchdog", "ready", "stopping"]

log = logging.getLogger(__name__)


def _address(env: Mapping[str, str]) -> str | None:
    addr = env.get("NOTIFY_SOCKET", "")
    if not addr or not (addr.startswith("/") or addr.startswith("@")):
        return None  # unset, or a vsock address this daemon does not speak
    return "\0" + addr[1:] if addr.startswith("@") else addr


def notify(message: str, *, env: Mapping[str, str] | None = None) -> bool:
    """Send ``message`` (``READY=1``, ``WATCHDOG=1``, ``STATUS=...``, lines joined by newlines)
    to $NOTIFY_SOCKET. Returns True if sent; False without a socket or on a send error (logged)."""
    addr = _address(os.environ if env is None else env)
    if addr is None:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
            s.sendto(message.encode("utf-8"), addr)
        return True
    except OSError as e:
        log.warning("sd_notify %r to %s failed: %s", message.split("\n")[0], addr.lstrip("\0"), e)
        return False


def watchdog_period_s(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """systemd's watchdog period (s) for this process, or None (no WatchdogSec=, or meant for
    another process: $WATCHDOG_PID)."""
    env = os.environ if env is None else env
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    wpid = env.get("WATCHDOG_PID", "")
    if wpid and wpid != str(os.getpid() if pid is None else pid):
        return None
    return usec / 1e6 if usec > 0 else None


class Watchdog:
    """A thread pinging WATCHDOG=1 every ``interval_s`` while ``counter()`` (the loop's cycle
    count) advances between pings."""

    def __init__(self, counter: Callable[[], int], interval_s: float, *,
                 env: Mapping[str, str] | None = None):
        self.counter, self.interval_s, self.env = counter, float(interval_s), env
        self.pings = 0
        self.skipped = 0
        self._stop = threading.Event()
        self._last = counter()
        self._thread = threading.Thread(target=self._run, name="cdps-watchdog", daemon=True)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    def tick(self) -> bool:
        """One check: ping if the counter advanced (True), else skip (False)."""
        now = self.counter()
        if now != self._last:
            self._last = now
            if notify("WATCHDOG=1", env=self.env):
                self.pings += 1
                return True
            return False
        self.skipped += 1
        if self.skipped == 1 or self.skipped % 10 == 0:
            log.warning("watchdog: the control loop did not cycle for %.3g s; not pinging systemd",
                        self.interval_s * self.skipped)
        return False

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.tick()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2 * self.interval_s + 1.0)


def ready(counter: Callable[[], int], *, env: Mapping[str, str] | None = None,
          status: str = "drives connected, DISABLED") -> Watchdog | None:
    """READY=1 (+ STATUS); start the loop-fed watchdog if systemd asked for one."""
    notify(f"READY=1\nSTATUS={status}", env=env)
    period = watchdog_period_s(env)
    if period is None or _address(os.environ if env is None else env) is None:
        return None
    log.info("systemd watchdog: %g s, pinged every %g s while the loop cycles", period, period / 2)
    return Watchdog(counter, period / 2, env=env).start()


def stopping(watchdog: Watchdog | None, *, env: Mapping[str, str] | None = None) -> None:
    """STOPPING=1 and stop the watchdog thread (shutdown has begun)."""
    notify("STOPPING=1", env=env)
    if watchdog is not None:
        watchdog.stop()
