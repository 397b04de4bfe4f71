"""The loop's side of controller.control.plausibility: when each check runs, what it returns to
fault, what it logs as a warning, and its part of the status.

- the torque-sign check runs from the connection on, in every state but OFF/CONNECTING, on
  the fresh readings of each drive, until every cable is confirmed taut with the right sign;
- the tension plausibility runs at rest only (READY, no move, pretensioned, after
  interlocks.pretension_settle without motion), over windows of 0.2 s of cycles.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence

from controller.control.interlocks import MeasuredInput, Violation
from controller.control.plausibility import TensionPlausibility, TorqueSignCheck

__all__ = ["PlausibilityChecks", "WINDOW_S"]

log = logging.getLogger("controller.runtime.loop")

WINDOW_S = 0.2     # the plausibility's mean over this many seconds of cycles at rest


class PlausibilityChecks:
    """Both checks of one controller (cfg: controller.config_types.Config; scales: DriveScale)."""

    def __init__(self, cfg, model, names: Sequence[str], node_ids: Sequence[int], scales, period_s: float):
        signs = [f"direction {s.direction:+d}, torque_polarity {s.torque_polarity:+d}" for s in scales]
        self.sign = TorqueSignCheck(cfg.limits.tension_floor_n, names, node_ids, signs)
        ist = cfg.interlocks
        self.tensions = TensionPlausibility(model, ist.plausibility_warn_n, ist.plausibility_fault_n,
                                            int(round(WINDOW_S / period_s)), names)
        self.settle_s = ist.pretension_settle_s
        self._rest_since: float | None = None
        self._fresh = [False] * 4

    def reset(self) -> None:
        """A new connection or a fault reset: both judged afresh."""
        self.sign.reset()
        self.tensions.clear()
        self._rest_since = None

    def step(self, now_s: float, m: MeasuredInput, pose, at_rest: bool) -> Violation | None:
        """One cycle: the violation to fault on, or None (a warning is logged, not returned)."""
        if not self.sign.done:
            for i in range(4):
                self._fresh[i] = m.missed_tpdo[i] == 0
            v = self.sign.step(m.tensions_n, self._fresh)
            if v is not None:
                return v
        if not at_rest or pose is None or not self.sign.done:
            self._rest_since = None
            self.tensions.pause()
            return None
        if self._rest_since is None:
            self._rest_since = now_s
        if now_s - self._rest_since < self.settle_s:
            return None
        state, v = self.tensions.step(pose, m.tensions_n)
        if v is not None and state == "warning":
            log.warning("plausibility warning: %s", v.message)
            return None
        return v

    def status(self) -> dict:
        t = self.tensions
        return {"state": t.state, "excess_n": [None if x != x else float(x) for x in t.excess_n],
                "warn_n": t.warn_n, "fault_n": t.fault_n,
                "torque_sign_confirmed": list(self.sign.confirmed)}

