"""Feasibility maps over (roll, pitch) at a chosen yaw, with fixed lift or auto-lift.

A grid point is feasible when it lies inside the configured tilt/yaw/lift limits, the statics
are well conditioned and every tension is inside [floor, ceiling]. Pure functions of plain
data (config + model); the CLI plots the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.config_types import LimitsConfig
from controller.control.interlocks import workspace_violation
from controller.model.joint import JointModel
from controller.model.kinematics import Pose
from controller.model.statics import PretensionError, auto_lift, check_tensions, solve_statics

__all__ = ["WorkspaceMap", "pose_verdict", "feasibility_map"]

_BOX_CODES = {"tilt": 1, "yaw": 2, "lift": 3}

# reason codes of the map (index into REASONS)
REASONS = ("feasible", "tilt limit", "yaw limit", "lift limit", "pretension unreachable",
           "ill-conditioned", "slack cable", "tension ceiling")


@dataclass(frozen=True)
class WorkspaceMap:
    """roll/pitch axes (rad), and per grid cell [pitch index][roll index]: reason code
    (0 = feasible), lift (m) and min/max tension (N)."""

    yaw_rad: float
    auto_lift: bool
    roll_rad: tuple[float, ...]
    pitch_rad: tuple[float, ...]
    code: tuple[tuple[int, ...], ...]
    lift_m: tuple[tuple[float, ...], ...]
    min_tension_n: tuple[tuple[float, ...], ...]
    max_tension_n: tuple[tuple[float, ...], ...]

    @property
    def feasible_fraction(self) -> float:
        cells = [c for row in self.code for c in row]
        return sum(1 for c in cells if c == 0) / len(cells)


def pose_verdict(model: JointModel, limits: LimitsConfig, pose: Pose):
    """(code, statics result or None) for one pose against the limits."""
    box = workspace_violation(pose, limits)      # the one workspace-box check
    if box is not None:
        return _BOX_CODES.get(box.axis, 1), None
    res = solve_statics(model, pose)
    v = check_tensions(res, limits.tension_floor_n, limits.tension_ceiling_n, limits.max_condition)
    if v.ok:
        return 0, res
    if v.cable < 0:
        return 5, res
    return (6 if v.value < limits.tension_floor_n else 7), res


def feasibility_map(model: JointModel, limits: LimitsConfig, *, yaw_rad: float = 0.0,
                    lift_m: float | None = None, pretension_n: float | None = None,
                    n: int = 41, span_rad: float | None = None) -> WorkspaceMap:
    """Map an n x n grid over roll, pitch in [-span, span] (default: 1.25 x max tilt).

    With ``pretension_n`` (auto-lift) the lift at each point keeps min tension at the
    pretension; otherwise ``lift_m`` (default: the home lift) is used everywhere."""
    span = span_rad if span_rad is not None else 1.25 * limits.max_tilt_rad
    axis = tuple(-span + 2 * span * i / (n - 1) for i in range(n))
    fixed = lift_m if lift_m is not None else model.home.lift_m
    codes, lifts, tmin, tmax = [], [], [], []
    for pitch in axis:
        rc, rl, rmin, rmax = [], [], [], []
        for roll in axis:
            lift = fixed
            code = None
            if pretension_n is not None and math.hypot(roll, pitch) <= limits.max_tilt_rad:
                try:
                    lift = auto_lift(model, roll, pitch, yaw_rad, pretension_n,
                                     limits.lift_min_m, limits.lift_max_m, tol_n=1e-6)
                except PretensionError:
                    code, res = 4, None
            if code is None:
                code, res = pose_verdict(model, limits, Pose(roll, pitch, yaw_rad, lift))
            rc.append(code)
            rl.append(lift)
            rmin.append(min(res.tensions_n) if res else math.nan)
            rmax.append(max(res.tensions_n) if res else math.nan)
        codes.append(tuple(rc))
        lifts.append(tuple(rl))
        tmin.append(tuple(rmin))
        tmax.append(tuple(rmax))
    return WorkspaceMap(yaw_rad, pretension_n is not None, axis, axis, tuple(codes),
                        tuple(lifts), tuple(tmin), tuple(tmax))
