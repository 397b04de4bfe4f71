"""The fault-reset procedure: FAULT -> DISABLED once every drive really left CiA 402 Fault.

Stepped once per cycle with what it needs to know; returns its verdict. The fault episode
closes only when no drive is in Fault, the drives reached "disabled" and no cause is still
present (it would fault again at once); else it fails at its deadline naming the causes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

__all__ = ["FaultReset", "ResetDone", "ResetFailed", "reset_deadline_s"]


class ResetDone(NamedTuple):
    pass


class ResetFailed(NamedTuple):
    message: str


def reset_deadline_s(state_timeout_s: float) -> float:
    """How long a reset may take (s): fault reset then disable, each within the drives' state timeout."""
    return 2.0 * state_timeout_s + 1.0


class FaultReset:
    """One reset in progress (``reply``: the requester's handle, answered by the loop)."""

    def __init__(self, reply, deadline_s: float):
        self.reply = reply
        self.deadline_s = deadline_s

    def step(self, now_s: float, *, power_pending: bool, power_error: str | None,
             blockers: Sequence[str], in_fault: bool) -> ResetDone | ResetFailed | None:
        """None while waiting; ResetDone when the episode may close; ResetFailed naming why."""
        if power_error or now_s > self.deadline_s:
            why = ("; ".join(blockers) if blockers
                   else f"drives did not reach disabled ({power_error or 'timeout'})")
            return ResetFailed(f"reset failed: {why}; the fault is kept (FAULT)")
        if not power_pending and not blockers and in_fault:
            return ResetDone()
        return None
