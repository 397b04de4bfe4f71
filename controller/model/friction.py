"""Hole friction: the drum's tension reading and the span's tension (capstan at the base hole).

Each cable runs from its drum along +Z to its base hole P, wraps there by the angle beta
between +Z and the span, and runs to the platform hole Q. While the drum winds the cable in
the material slips through the hole toward the drum with drum tension T_r = T_s exp(mu beta);
paid out, T_r = T_s exp(-mu beta) (mu: the hole friction identified by ``cdpsctl calibrate``).
Between the two the cable sticks and the ratio lies anywhere in that band (at rest the servo's
last micrometres decide where): the fit uses the bound of a sweep's known direction, the
plausibility check at rest the whole band. The one rule between a drive's tension reading and the
span's tension (what the statics predict). SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from controller.model.kinematics import Geometry, Pose, cable_vectors

__all__ = ["wrap_angles", "span_from_drum", "drum_from_span"]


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
