"""Defence in depth: the rest-length range each drive may ever be commanded to, from the workspace.

The master writes these as software position limits (0x607D) and the tension ceiling as max
torque (0x6072) at start-up (drivers.cia402.Cia402Master.set_drive_limits), so a wrong setpoint
is stopped by the drive even if the controller is wrong.

The range of cable i is the hull, over the whole configured workspace box (tilt up to
limits.max_tilt in every direction, yaw and lift over their ranges, corners included), of its
geometric length L, taken as rest length L/(1 + T/EA) at T = tension ceiling for the short end
and at T = 0 for the long end, widened by `trim_m` on both sides. The box is sampled on a grid
(tilt rings x directions x yaw x lift); lengths are smooth in the pose, so the grid plus the
trim bounds every reachable value. SI units: m, N.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from controller.model.joint import JointModel, rest_length_m
from controller.model.kinematics import Pose, cable_lengths

__all__ = ["DriveLimits", "rest_length_ranges", "limits_of_config", "TRIM_MARGIN_M"]

TRIM_MARGIN_M = 2e-3   # beyond the largest pretension trim: following transients, calibration zeros


class DriveLimits(NamedTuple):
    """Per cable (cable order) the allowed rest-length range (m), and the tension ceiling (N)."""

    rest_ranges_m: tuple[tuple[float, float], ...]
    max_tension_n: float


def rest_length_ranges(model: JointModel, limits, *, trim_m: float = 2e-3, rings: int = 6,
                       directions: int = 24, yaw_steps: int = 7, lift_steps: int = 5) -> DriveLimits:
    """The drive limits of the workspace box of ``limits`` (controller.config.LimitsConfig)."""
    if not trim_m >= 0:
        raise ValueError(f"trim must be >= 0 m, got {trim_m!r}")
    ea = model.axial_rigidity_n
    lo = [math.inf] * 4
    hi = [-math.inf] * 4

    def span(a: float, b: float, n: int) -> list[float]:
        return [a + (b - a) * k / (n - 1) for k in range(n)] if n > 1 else [a]

    tilts = [(0.0, 0.0)] + [(limits.max_tilt_rad * r / rings * math.cos(2 * math.pi * d / directions),
                             limits.max_tilt_rad * r / rings * math.sin(2 * math.pi * d / directions))
                            for r in range(1, rings + 1) for d in range(directions)]
    for roll, pitch in tilts:
        for yaw in span(limits.yaw_min_rad, limits.yaw_max_rad, yaw_steps):
            for lift in span(limits.lift_min_m, limits.lift_max_m, lift_steps):
                lengths = cable_lengths(model.geo, Pose(roll, pitch, yaw, lift))
                for i, L in enumerate(lengths):
                    short = rest_length_m(L, limits.tension_ceiling_n, ea[i])
                    if short < lo[i]:
                        lo[i] = short
                    if L > hi[i]:
                        hi[i] = L
    return DriveLimits(tuple((lo[i] - trim_m, hi[i] + trim_m) for i in range(4)), limits.tension_ceiling_n)


def limits_of_config(model: JointModel, cfg) -> DriveLimits:
    """What cdpsd gives the drives (controller.config_types.Config): the workspace box of
    cfg.limits, widened by the largest pretension trim (the controller adds trims to the rest
    lengths) plus TRIM_MARGIN_M, and the tension ceiling."""
    return rest_length_ranges(model, cfg.limits, trim_m=cfg.interlocks.pretension_max_trim_m + TRIM_MARGIN_M)
