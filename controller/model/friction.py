"""Hole friction: the drum's tension reading and the span's tension (capstan at the base hole).

Each cable runs from its drum along +Z to its base hole P, wraps there by the angle beta
between +Z and the span, and runs to the platform hole Q. While the drum winds the cable in
the material slips through the hole toward the drum with drum tension T_r = T_s exp(mu beta);
paid out, T_r = T_s exp(-mu beta) (mu: the hole friction identified by ``cdpsctl calibrate``).
Between the two the cable sticks and the ratio lies anywhere in that band: the sign of the last
motion is the best estimate (``sign`` 0: unknown, no correction). The one rule that turns a
drive's tension reading into the span's tension (what the statics predict) and back. SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from controller.model.kinematics import Geometry, Pose, cable_vectors

__all__ = ["wrap_angles", "span_from_drum", "drum_from_span", "ApproachSigns", "APPROACH_STEP_M"]

APPROACH_STEP_M = 5e-6
"""Rest-length travel (m) one way after which the capstan slips that way: the friction band
(2 mu beta T, ~1 N) over the routing's stiffness (E A / routing length, ~0.4 N/um) is a few um."""


def wrap_angles(geo: Geometry, pose: Pose | Sequence[float]) -> list[float]:
    """Wrap angle (rad) at each base hole between +Z (the routing) and the span toward Q."""
    st = cable_vectors(geo, pose if isinstance(pose, Pose) else Pose(*pose))
    return [math.acos(max(-1.0, min(1.0, -st.units[i][2]))) for i in range(4)]


def span_from_drum(drum_n: float, sign: int, mu: float, beta_rad: float) -> float:
    """The span tension (N) behind a drum reading ``drum_n`` (N); ``sign`` +1 wound in last,
    -1 paid out, 0 unknown."""
    return drum_n * math.exp(-sign * mu * beta_rad)


def drum_from_span(span_n: float, sign: int, mu: float, beta_rad: float) -> float:
    """The drum reading (N) of a span tension ``span_n`` (N): the inverse of span_from_drum."""
    return span_n * math.exp(sign * mu * beta_rad)


class ApproachSigns:
    """Per cable, the direction of the last commanded rest-length travel beyond ``step_m``:
    +1 wound in (rest length fell), -1 paid out, 0 not yet known. Fed every cycle; no allocation."""

    __slots__ = ("signs", "_anchor", "step_m")

    def __init__(self, step_m: float = APPROACH_STEP_M):
        self.step_m = step_m
        self.signs = [0, 0, 0, 0]
        self._anchor = [math.nan] * 4

    def update(self, rest_m: Sequence[float]) -> None:
        for i in range(4):
            r = rest_m[i]
            if r != r:
                continue
            a = self._anchor[i]
            if a != a:
                self._anchor[i] = r
            elif self.signs[i] >= 0 and r < a - (0.0 if self.signs[i] == 1 else self.step_m):
                self.signs[i], self._anchor[i] = 1, r          # winding in: follows the lowest point
            elif self.signs[i] <= 0 and r > a + (0.0 if self.signs[i] == -1 else self.step_m):
                self.signs[i], self._anchor[i] = -1, r         # paying out: follows the highest point
            elif self.signs[i] == 1 and r > a + self.step_m:
                self.signs[i], self._anchor[i] = -1, r
            elif self.signs[i] == -1 and r < a - self.step_m:
                self.signs[i], self._anchor[i] = 1, r
