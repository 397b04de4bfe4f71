"""Power sequencing on the drive port: one power target at a time, its progress, its waiters.

``request`` sets the target of every drive; ``step`` (once per cycle) reports what happened:
None (nothing new), PowerReached(target) or PowerFailed(target, error). The loop reacts
(e.g. on "enabled" it starts following); the waiters' replies are answered here.
"""

from __future__ import annotations

from typing import NamedTuple

from controller.control import commands as C

__all__ = ["Power", "PowerReached", "PowerFailed"]


class PowerReached(NamedTuple):
    target: str


class PowerFailed(NamedTuple):
    target: str
    error: str


class Power:
    """The power target of a DriveSet and the replies waiting for it."""

    def __init__(self, drives):
        self.drives = drives
        self.target = "disabled"
        self.pending = False
        self._waiters: list = []          # (target, reply)

    def request(self, target: str) -> None:
        self.drives.request_power(target)
        self.target = target
        self.pending = True

    def wait_for(self, target: str, reply: C.Reply) -> None:
        """Answer ``reply`` when ``target`` is reached (or refuse it on a power error)."""
        self._waiters.append((target, reply))

    def error(self) -> str | None:
        """The drives' power error (timeout naming the drive) while no request is pending."""
        return None if self.pending else self.drives.power_state().error

    def step(self) -> PowerReached | PowerFailed | None:
        if not self.pending:
            return None
        ps = self.drives.power_state()
        if ps.error:
            self.pending = False
            for _, rep in self._waiters:
                rep.resolve(C.refused(ps.error))
            self._waiters = []
            return PowerFailed(self.target, ps.error)
        if not ps.reached:
            return None
        self.pending = False
        return PowerReached(self.target)

    def answer_waiters(self) -> None:
        """Answer the replies waiting for the reached target."""
        for tgt, rep in list(self._waiters):
            if tgt == self.target:
                rep.resolve(C.Result(True, "", {"power": tgt}))
                self._waiters.remove((tgt, rep))
