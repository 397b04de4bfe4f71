"""Cycle accounting: wake lateness, compute and validation time per cycle, deadline misses."""

from __future__ import annotations

from array import array

from controller.runtime.status import CycleStats

__all__ = ["Accounting", "ACCT_LEN", "STATS_WINDOW"]

ACCT_LEN = 4096              # cycles of lateness/compute kept for the status statistics
STATS_WINDOW = 1000          # cycles the percentiles of the status are taken over


class Accounting:
    """Preallocated per-cycle records (s) and the miss counters of one loop."""

    def __init__(self, rate_hz: float, acct_cycles: int = ACCT_LEN):
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.length = max(ACCT_LEN, int(acct_cycles))
        self.late = array("d", bytes(8 * self.length))
        self.comp = array("d", bytes(8 * self.length))
        self.work = array("d", bytes(8 * self.length))
        self.wake = array("d", bytes(8 * self.length))
        self.count = 0
        self.misses_total = 0
        self.consecutive_misses = 0

    def add(self, late: float, comp: float, work: float, wake: float, skipped: int = 0,
            timed: bool = True) -> bool:
        """Record one cycle; returns whether it missed its deadline. ``timed`` False
        (simulated time) never counts a miss: the compute is measured on a clock the cycle
        does not follow."""
        i = self.count % self.length
        self.late[i] = late
        self.comp[i] = comp
        self.work[i] = work
        self.wake[i] = wake
        self.count += 1
        miss = timed and (skipped > 0 or late + comp > self.period_s)
        if miss:
            self.misses_total += 1 + max(0, skipped - 1)
            self.consecutive_misses += 1
        else:
            self.consecutive_misses = 0
        return miss

    def stats(self, realtime_text: str) -> CycleStats:
        """p99 of lateness and compute, max compute over the last cycles."""
        n = min(self.count, STATS_WINDOW)
        idx = [(self.count - 1 - k) % self.length for k in range(n)]
        lat = sorted(self.late[i] for i in idx)
        comp = sorted(self.comp[i] for i in idx)
        p = max(0, int(n * 0.99) - 1)
        return CycleStats(self.rate_hz, self.count, self.misses_total, self.consecutive_misses,
                          lat[p] if n else 0.0, comp[p] if n else 0.0, comp[-1] if n else 0.0,
                          realtime_text)

    def kept(self) -> tuple[array, array, array, int]:
        """(wake lateness s, compute s, of which move validation s, cycles) of the cycles kept."""
        n = min(self.count, self.length)
        return self.late[:n], self.comp[:n], self.work[:n], self.count

    def wake_times(self) -> array:
        return self.wake[:min(self.count, self.length)]
