"""The loop's side of controller.control.plausibility: when each check runs, what it returns to
fault, what it logs as a warning, and its part of the status.

- the torque-sign check runs from the connection on, in every state but OFF/CONNECTING, on
  the fresh readings of each drive, until every cable is confirmed taut with the right sign;
- the tension plausibility runs at rest only (READY, no move, pretensioned, after
  interlocks.pretension_settle without motion), over windows of 0.2 s of cycles; while a
  calibration session is open (controller.control.commands.CALIBRATION_SESSION_RULE) it warns
  instead of faulting;
- each window's mean residual feeds the drift tracker (controller.control.residuals), whose
  recommendation to recalibrate is in the status and logged once when it is first given; its
  bound is three quarters of interlocks.plausibility_fault (it speaks before the fault).
"""
from __future__ import annotations

import logging
from collections.abc import Sequence

from controller.control.interlocks import MeasuredInput, Violation
from controller.control.plausibility import TensionPlausibility, TorqueSignCheck
from controller.control.residuals import DriftParams, DriftTracker

__all__ = ["PlausibilityChecks", "WINDOW_S"]

log = logging.getLogger("controller.runtime.loop")

WINDOW_S = 0.2     # the plausibility's mean over this many seconds of cycles at rest
DRIFT_SHARE = 0.75  # the drift bound as a share of interlocks.plausibility_fault: it speaks first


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
        self.drift = DriftTracker(DriftParams(bound_n=DRIFT_SHARE * ist.plausibility_fault_n), names)
        self._window_s = self.tensions.window * period_s
        self._recommended = False
        self.calibration_until_s: float | None = None   # an open calibration session ends then (s)

    def calibrating(self, now_s: float) -> bool:
        """A calibration session is open at ``now_s`` (it closes by itself at its deadline)."""
        u = self.calibration_until_s
        if u is not None and now_s >= u:
            self.calibration_until_s = u = None
            log.warning("calibration session timed out: the tension plausibility check faults again")
        return u is not None

    def reset(self) -> None:
        """A new connection or a fault reset: both judged afresh."""
        self.sign.reset()
        self.tensions.clear()
        self._rest_since = None

    def step(self, now_s: float, m: MeasuredInput, pose, at_rest: bool,
             mu_beta: Sequence[float] | None = None) -> Violation | None:
        """One cycle: the violation to fault on, or None (a warning is logged, not returned).
        ``mu_beta``: hole friction x wrap angle per cable (the readings' capstan band; none: no band)."""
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
        t = self.tensions
        before = t.excess_n
        state, v = t.step(pose, m.tensions_n, warn_only=self.calibrating(now_s), mu_beta=mu_beta)
        if t.excess_n is not before:          # a window was completed: its mean residual
            self.drift.update(self._window_s, t.excess_n, True)
            rec = self.drift.verdict()["recalibrate"]
            if rec and not self._recommended:
                log.warning("drift: %s", self.drift.verdict()["reason"])
            self._recommended = rec
        if v is not None and state == "warning":
            log.warning("plausibility warning: %s", v.message)
            return None
        return v

    def status(self) -> dict:
        t = self.tensions
        return {"state": t.state, "excess_n": [None if x != x else float(x) for x in t.excess_n],
                "warn_n": t.warn_n, "fault_n": t.fault_n,
                "torque_sign_confirmed": list(self.sign.confirmed),
                "calibrating": self.calibration_until_s is not None,
                "drift": {**self.drift.verdict(), "rest_s": self.drift.rest_s}}

