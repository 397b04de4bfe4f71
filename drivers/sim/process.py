"""The four simulated drives in a child process, joined to the caller by a socket-pair bus.

``SimProcess.start(config_path)`` runs ``python -m drivers.sim --interface pair`` with one end
of a :func:`drivers.pairbus.socket_pair` inherited, waits for its READY line and gives the
other end as ``.bus`` (a ``can.BusABC`` for the CiA 402 master). The drives then answer every
SYNC from their own process, as hardware would, sharing no GIL with the control loop.
``stop()`` ends the child (``quit``, then SIGTERM, then SIGKILL) and closes the bus.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time

from drivers.pairbus import PairBus, socket_pair

__all__ = ["SimProcess", "SimProcessError"]

log = logging.getLogger(__name__)


class SimProcessError(RuntimeError):
    """The simulated drives' process did not come up (its output is in the message)."""


class SimProcess:
    def __init__(self, proc: subprocess.Popen, bus: PairBus, ready_line: str):
        self.proc = proc
        self.bus = bus
        self.ready_line = ready_line

    @classmethod
    def start(cls, config_path: str | None = None, *, truth_path: str | None = None, cpus: set[int] | None = None,
              sched_fifo_priority: int = 0, timeout_s: float = 60.0,
              log_level: str = "WARNING") -> SimProcess:
        """Start the child; ``cpus``: its CPU affinity (None: inherited); ``sched_fifo_priority``
        > 0: run it SCHED_FIFO at that priority when permitted (set before it starts its
        threads, which inherit it), as drive firmware would answer a SYNC whatever else runs."""
        mine, theirs = socket_pair()
        fd = theirs.fileno()
        cmd = [sys.executable, "-m", "drivers.sim", "--interface", "pair", "--channel", str(fd),
               "--log-level", log_level]
        if config_path:
            cmd += ["--config", str(config_path)]
        if truth_path:
            cmd += ["--truth", str(truth_path)]
        proc = subprocess.Popen(cmd, pass_fds=(fd,), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True, bufsize=1)
        theirs.close()
        if cpus:
            try:
                os.sched_setaffinity(proc.pid, cpus)
            except OSError as e:
                log.warning("sim process: CPU affinity %s not applied: %s", sorted(cpus), e)
        if sched_fifo_priority > 0:
            try:
                os.sched_setscheduler(proc.pid, os.SCHED_FIFO, os.sched_param(sched_fifo_priority))
            except OSError as e:
                log.warning("sim process: SCHED_FIFO %d not applied: %s", sched_fifo_priority, e)
        end = time.monotonic() + timeout_s
        seen = []
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line.rstrip())
            if line.startswith("READY"):
                return cls(proc, PairBus(sock=mine), line.strip())
            if line.startswith("ERROR"):
                break
        proc.kill()
        proc.wait(5)
        mine.close()
        raise SimProcessError("simulated drives' process did not start: " + (" | ".join(seen) or
                              f"no output (exit {proc.returncode})"))

    def command(self, line: str) -> str:
        """Send one stdin command (e.g. 'inject snap 2'); returns its OK/ERROR answer."""
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        while True:
            out = self.proc.stdout.readline()
            if not out:
                return "ERROR the simulated drives' process ended"
            if out.startswith(("OK", "ERROR")):
                return out.strip()

    def stop(self, timeout_s: float = 5.0) -> int:
        """End the child and close the bus; returns its exit status."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout_s)
        self.bus.shutdown()
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        return self.proc.returncode
