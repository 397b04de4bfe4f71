"""Keeping the model true between calibrations: tension residuals and their drift.

A residual is the measured tension minus the statics at the measured pose (N, per cable).
At rest a drum reading sits anywhere inside the hole-friction band, and during motion the servo
lags, so single residuals are noisy; their slow mean is what drifts when the joint changes (a
cable creeps, a payload is added, the spring sets). :class:`DriftTracker` keeps an
exponentially weighted mean per cable, fed only at rest, and recommends recalibration when one
mean leaves its bound: before the drift becomes a tension or following-error fault.

:func:`free_length_from_pretension`: the online correction of the one belief that pretension
measures directly: the lift at which every cable carries the pretension at home fixes the
spring's free length (so that auto-lift does not undo what pretension found).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.model.joint import JointModel
from controller.model.kinematics import Pose
from controller.model.statics import PretensionError, solve_statics

__all__ = ["DriftParams", "DriftTracker", "free_length_from_pretension"]


@dataclass(frozen=True, slots=True)
class DriftParams:
    """``time_constant_s``: of the mean (s); ``bound_n``: |mean| beyond it recommends a
    recalibration (N); ``warmup_s``: time at rest before a recommendation may be given (s)."""

    time_constant_s: float = 30.0
    bound_n: float = 1.5
    warmup_s: float = 10.0

    def __post_init__(self) -> None:
        for k in ("time_constant_s", "bound_n", "warmup_s"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{k}: got {v!r}, expected a finite value > 0")


class DriftTracker:
    """Exponentially weighted mean of the tension residuals per cable (fed at rest only)."""

    def __init__(self, params: DriftParams, names: Sequence[str] = ("1", "2", "3", "4")):
        self.p = params
        self.names = tuple(names)
        self.mean_n = [0.0] * len(self.names)
        self.rest_s = 0.0          # time at rest fed so far (s)
        self._was = False

    def update(self, dt_s: float, residuals_n: Sequence[float], at_rest: bool) -> None:
        """Feed one cycle: its length (s), the residuals (N), whether the joint is at rest."""
        if not at_rest or not dt_s > 0.0 or any(not math.isfinite(r) for r in residuals_n):
            return
        a = 1.0 - math.exp(-dt_s / self.p.time_constant_s)
        if self.rest_s == 0.0:
            a = 1.0                # the first sample starts the mean (no bias toward zero)
        self.mean_n = [m + a * (r - m) for m, r in zip(self.mean_n, residuals_n)]
        self.rest_s += dt_s

    def verdict(self) -> dict:
        """{"mean_n", "bound_n", "recalibrate", "reason"} (reason names the cable and figures)."""
        worst = max(range(len(self.mean_n)), key=lambda i: abs(self.mean_n[i]))
        over = self.rest_s >= self.p.warmup_s and abs(self.mean_n[worst]) > self.p.bound_n
        reason = (f"cable {self.names[worst]}: tension residual mean {self.mean_n[worst]:+.2f} N beyond "
                  f"+-{self.p.bound_n:g} N (measured - statics at the measured pose): run `cdpsctl calibrate`"
                  if over else "")
        return {"mean_n": list(self.mean_n), "bound_n": self.p.bound_n, "recalibrate": over, "reason": reason}


def free_length_from_pretension(model: JointModel, lift_m: float, tensions_n: Sequence[float]) -> JointModel:
    """``model`` with the spring free length at which the home attitude at ``lift_m`` carries
    the mean of ``tensions_n`` (N, what the pretension procedure measured there; the mean, as
    each drum reading sits anywhere in its friction band). Tensions are affine in the spring
    force at a fixed pose, so two statics solutions give it."""
    pose = Pose(0.0, 0.0, 0.0, lift_m)
    l_here = model.d1_m + lift_m
    k = model.spring_rate_n_per_m
    t0 = solve_statics(model.with_free_length(l_here), pose).tensions_n              # spring force 0
    t1 = solve_statics(model.with_free_length(l_here + 1.0 / k), pose).tensions_n    # spring force 1 N
    slope = sum(b - a for a, b in zip(t0, t1)) / len(t0)
    if not slope > 0.0:
        raise PretensionError("the spring force does not raise the cables' tension at this pose")
    force = (sum(tensions_n) / len(tensions_n) - sum(t0) / len(t0)) / slope
    return model.with_free_length(l_here + force / k)
