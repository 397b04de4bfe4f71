"""The pretension procedure: go home, then adjust lift and per-cable trims until every cable
carries the pretension within tolerance.

Phases: power (wait until the drives follow) -> plan (the approach to home is validated) ->
approach (planner and trims settle) -> settle (interlocks.pretension_settle) -> measure
(``interlocks.pretension_step``) -> done, or approach again with new trims and lift. Stepped
once per cycle; every step returns an intent for the loop, never touches the controller.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from controller.control.interlocks import pretension_step
from controller.model.kinematics import Pose

__all__ = ["PretensionParams", "PretensionProcedure", "PlanApproach", "Retarget", "Finished", "Failed"]


@dataclass(frozen=True, slots=True)
class PretensionParams:
    """SI: target and tolerance (N), settle and timeout (s), max trim and lift range (m),
    the rest-length compliance at home (m/N, 4x4) and dL/dlift per cable."""

    target_n: float
    tolerance_n: float
    settle_s: float
    timeout_s: float
    max_trim_m: float
    lift_min_m: float
    lift_max_m: float
    compliance_m_per_n: tuple
    dlength_dlift: tuple
    names: tuple
    correctable: tuple | None = None   # projector onto the correctable tension patterns (4x4)


class PlanApproach(NamedTuple):
    """Validate the approach move to ``target`` (the loop answers ``planned``)."""
    target: Pose


class Retarget(NamedTuple):
    """Start the validated move to ``target`` (the answer to a PlanApproach)."""
    target: Pose


class Finished(NamedTuple):
    reason: str
    data: dict


class Failed(NamedTuple):
    why: str
    to_disabled: bool = True


class PretensionProcedure:
    """One run of the procedure (``reply``: the requester's handle, answered by the loop)."""

    def __init__(self, p: PretensionParams, now_s: float, lift_m: float, trims_m: Sequence[float],
                 reply=None):
        self.p = p
        self.reply = reply
        self.phase = "power"
        self.started_s = now_s
        self.phase_s = now_s
        self.lift_m = lift_m
        self.trim_target = list(trims_m)
        self.iterations = 0

    def enabled(self, trims_m: Sequence[float]) -> None:
        """The drives came up holding where they are: the trims start from there."""
        self.trim_target = list(trims_m)

    def planned(self, now_s: float, violation_message: str | None, target: Pose | None):
        """The approach was validated (Retarget) or refused (Failed)."""
        if violation_message is not None:
            what = (f"lift correction to {self.lift_m * 1e3:.1f} mm refused" if self.iterations
                    else f"approach to home (lift {self.lift_m * 1e3:.1f} mm) refused")
            return Failed(f"{what}: {violation_message}")
        self.phase, self.phase_s = "approach", now_s
        return Retarget(target)

    def step(self, now_s: float, *, faulted: bool, following: bool, planner_idle: bool,
             trims_m: Sequence[float], tensions_n: Sequence[float]):
        """One cycle: None, or an intent (PlanApproach, Retarget, Finished, Failed)."""
        p = self.p
        if faulted:
            return Failed("a fault occurred", to_disabled=False)
        if now_s - self.started_s > p.timeout_s + 5.0:
            return Failed(f"pretension did not finish within {p.timeout_s:g} s (interlocks.pretension_timeout)")
        if self.phase == "power":
            if following:
                self.phase, self.phase_s = "plan", now_s
                return PlanApproach(Pose(0.0, 0.0, 0.0, self.lift_m))
            return None
        if self.phase == "plan":
            return None
        if self.phase == "approach":
            trims_done = all(abs(self.trim_target[i] - trims_m[i]) < 1e-12 for i in range(4))
            if planner_idle and trims_done:
                self.phase, self.phase_s = "settle", now_s
            return None
        if self.phase == "settle":
            if now_s - self.phase_s < p.settle_s:
                return None
            self.phase = "measure"
        self.iterations += 1
        d = pretension_step(tensions_n, p.target_n, p.tolerance_n, trims_m, self.lift_m,
                            compliance_m_per_n=p.compliance_m_per_n, dlength_dlift=p.dlength_dlift,
                            max_trim_m=p.max_trim_m, lift_min_m=p.lift_min_m, lift_max_m=p.lift_max_m,
                            elapsed_s=now_s - self.started_s, timeout_s=p.timeout_s, names=p.names,
                            correctable=p.correctable)
        if d.done:
            return Finished(f"pretension within {p.tolerance_n:g} N after {self.iterations} measurement(s)",
                            {"tensions_n": [float(x) for x in tensions_n],
                             "trims_m": [float(x) for x in trims_m], "lift_m": self.lift_m,
                             "iterations": self.iterations})
        if d.failed is not None:
            return Failed(d.failed.message)
        self.trim_target = list(d.trims_m)
        self.phase, self.phase_s = "approach", now_s
        if abs(d.lift_m - self.lift_m) > 1e-9:
            # a lift correction is a move like any other: validated before it starts
            self.lift_m = d.lift_m
            self.phase = "plan"
            return PlanApproach(Pose(0.0, 0.0, 0.0, self.lift_m))
        return None

    def progress(self, now_s: float) -> str:
        """What the procedure is doing, for the status (operator text)."""
        t = now_s - self.started_s
        what = {"power": "enabling the drives", "plan": f"checking the move home (lift {self.lift_m * 1e3:.1f} mm)",
                "approach": f"moving home / trimming (lift {self.lift_m * 1e3:.1f} mm)",
                "settle": "settling", "measure": "measuring tensions"}.get(self.phase, self.phase)
        return f"{what}, measurement {self.iterations}, {t:.1f} s of {self.p.timeout_s:g} s"
