"""cdpsd's side of ``--ros``: start the bridge as a child process (its own interpreter, so it
shares neither the GIL nor the loop's timing) and stop it at shutdown."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

__all__ = ["start_bridge", "stop_bridge"]

log = logging.getLogger("cdpsd")


def start_bridge(config_path: str | None, socket_path: Path, log_level: str = "INFO",
                 loop_cpus: tuple[int, ...] = ()) -> subprocess.Popen | None:
    """Start ``cdps-ros-bridge`` for this daemon; it exits by itself if cdpsd dies. It is kept
    off the loop's CPUs (control.realtime.cpus): there the SCHED_FIFO loop would starve it, and
    it would take the loop's cache."""
    cmd = [sys.executable, "-m", "controller.service.ros.bridge", "--socket", str(socket_path),
           "--parent-pid", str(os.getpid()), "--log-level", log_level]
    if config_path:
        cmd += ["--config", str(config_path)]
    try:
        p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
    except OSError as e:
        log.error("cannot start the ROS 2 bridge: %s", e)
        return None
    try:
        allowed = set(os.sched_getaffinity(0)) - set(loop_cpus)
        if allowed and loop_cpus:
            os.sched_setaffinity(p.pid, allowed)
    except OSError as e:
        log.info("ROS 2 bridge: CPU affinity not set (%s)", e.strerror)
    log.info("ROS 2 bridge started (pid %d)", p.pid)
    return p


def stop_bridge(p: subprocess.Popen | None, timeout_s: float = 5.0) -> None:
    if p is None or p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        log.warning("the ROS 2 bridge did not stop in %.0f s; killing it", timeout_s)
        p.kill()
        p.wait(2.0)
