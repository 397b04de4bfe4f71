"""Heartbeat producer (the master's) and monitor (the drives'): pure timing decisions."""
from __future__ import annotations

__all__ = ["ProducerClock", "heartbeat_late"]


class ProducerClock:
    """When the master's heartbeat (period_s) is due; `due(now_s)` advances the schedule."""

    __slots__ = ("period_s", "next_s")

    def __init__(self, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"master_heartbeat_period must be > 0 s, got {period_s!r}")
        self.period_s = period_s
        self.next_s: float | None = None

    def due(self, now_s: float) -> bool:
        if self.next_s is None or now_s >= self.next_s:
            # Re-anchor after a stall rather than sending a burst of catch-up heartbeats.
            nxt = (self.next_s or now_s) + self.period_s
            self.next_s = nxt if nxt > now_s else now_s + self.period_s
            return True
        return False


def heartbeat_late(last_s: float | None, now_s: float, timeout_s: float) -> bool:
    """True if a heartbeat last seen at last_s is more than timeout_s old at now_s."""
    return last_s is None or now_s - last_s > timeout_s
