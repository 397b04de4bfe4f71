"""Kinematics of the CDPS wrist (docs/model.md): pose chart, transform, holes, cable lengths,
analytic Jacobian and forward kinematics.

Frames: global O at the universal joint centre, Z up along the lower shaft. A pose is
(roll, pitch, yaw, lift) in rad, rad, rad, m with R_h = expm(skew([roll, pitch, 0])),
R = R_h * Rot_z(yaw), platform centre o = lift * n, n = R_h e_z.

Hot-path functions use plain floats and tuples: at four cables they are several times
faster than numpy (see tools/bench_model).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from math import cos, sin, sqrt
from typing import NamedTuple

from controller.model.linalg4 import lu_solve4, solve4

__all__ = [
    "Pose", "Geometry", "FKError", "FKResult", "HOME",
    "tilt_from_roll_pitch", "roll_pitch_from_tilt", "pose_from_paper", "paper_from_pose",
    "rotation_h", "transform", "platform_points", "cable_vectors", "cable_lengths",
    "jacobian", "forward_kinematics", "FKSolver", "series_coefficients",
]

Vec3 = tuple[float, float, float]


class Pose(NamedTuple):
    """User-facing pose: roll, pitch, yaw (rad) and lift d2 (m)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    lift_m: float

    @property
    def tilt_rad(self) -> float:
        return math.hypot(self.roll_rad, self.pitch_rad)


HOME = Pose(0.0, 0.0, 0.0, 0.05)


@dataclass(frozen=True, slots=True)
class Geometry:
    """Hole positions per cable (cable order of docs/model.md).

    base: P_i in the global frame (m); plat: q_i in the platform frame (m). ``holes`` is the
    same as 24 floats (P_1, q_1, P_2, q_2, ...), derived once, for the unrolled hot paths.
    """

    base: tuple[Vec3, Vec3, Vec3, Vec3]
    plat: tuple[Vec3, Vec3, Vec3, Vec3]
    d1_m: float
    p_m: float
    holes: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.base) != 4 or len(self.plat) != 4:
            raise ValueError("Geometry: four cables, each with a base and a platform hole")
        object.__setattr__(self, "holes", tuple(float(v) for P, q in zip(self.base, self.plat)
                                                for v in (*P, *q)))

    @classmethod
    def from_holes(cls, p_m: float, q_m: float, d1_m: float,
                   topology: Sequence[tuple[str, str]]) -> Geometry:
        """Build from hole radii p, q, lower shaft d1 and (base hole, platform hole) pairs."""
        base_holes = {"P1": (0.0, -p_m, -d1_m), "P2": (0.0, p_m, -d1_m)}
        plat_holes = {"Q1": (-q_m, 0.0, 0.0), "Q2": (q_m, 0.0, 0.0)}
        return cls(tuple(base_holes[b] for b, _ in topology),  # type: ignore[arg-type]
                   tuple(plat_holes[q] for _, q in topology),  # type: ignore[arg-type]
                   d1_m, p_m)


# ----------------------------------------------------------------------------- chart
def tilt_from_roll_pitch(roll: float, pitch: float) -> tuple[float, float]:
    """(roll, pitch) -> (theta_m, theta_b): tilt azimuth and tilt angle (rad)."""
    return math.atan2(-roll, pitch), math.hypot(roll, pitch)


def roll_pitch_from_tilt(theta_m: float, theta_b: float) -> tuple[float, float]:
    """(theta_m, theta_b) -> (roll, pitch) (rad): roll = -theta_b sin theta_m, pitch = theta_b cos theta_m."""
    return -theta_b * math.sin(theta_m), theta_b * math.cos(theta_m)


def pose_from_paper(theta_m: float, theta_b: float, theta_r: float, d2: float) -> Pose:
    """The paper's (theta_m, theta_b, theta_r, d2) -> Pose."""
    r, p = roll_pitch_from_tilt(theta_m, theta_b)
    return Pose(r, p, theta_r, d2)


def paper_from_pose(pose: Pose) -> tuple[float, float, float, float]:
    """Pose -> the paper's (theta_m, theta_b, theta_r, d2)."""
    tm, tb = tilt_from_roll_pitch(pose[0], pose[1])
    return tm, tb, pose[2], pose[3]


def series_coefficients(roll: float, pitch: float) -> tuple[float, float, float]:
    """f1 = sin t/t, f2 = (1-cos t)/t^2, f3 = (t-sin t)/t^3 at t = hypot(roll, pitch), with
    Taylor series near zero tilt (no singularity at the home pose)."""
    t2 = roll * roll + pitch * pitch
    if t2 < 1e-4:
        f1 = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        f2 = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        f3 = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    else:
        t = math.sqrt(t2)
        s, c = math.sin(t), math.cos(t)
        f1, f2, f3 = s / t, (1.0 - c) / t2, (t - s) / (t2 * t)
    return f1, f2, f3


def rotation_h(roll: float, pitch: float) -> tuple[Vec3, Vec3, Vec3]:
    """R_h = expm(skew([roll, pitch, 0])) as three rows (global <- shaft frame)."""
    f1, f2, _ = series_coefficients(roll, pitch)
    r, p = roll, pitch
    return ((1.0 - f2 * p * p, f2 * r * p, f1 * p),
            (f2 * r * p, 1.0 - f2 * r * r, -f1 * r),
            (-f1 * p, f1 * r, 1.0 - f2 * (r * r + p * p)))


def transform(pose: Pose) -> tuple[tuple[float, float, float, float], ...]:
    """Homogeneous 4x4 T = R_h * Trans_z(d2) * Rot_z(yaw), platform -> global (rows)."""
    (a, b, c), (d, e, f), (g, h, i) = rotation_h(pose[0], pose[1])
    cy, sy = math.cos(pose[2]), math.sin(pose[2])
    d2 = pose[3]
    return ((a * cy + b * sy, -a * sy + b * cy, c, c * d2),
            (d * cy + e * sy, -d * sy + e * cy, f, f * d2),
            (g * cy + h * sy, -g * sy + h * cy, i, i * d2),
            (0.0, 0.0, 0.0, 1.0))


def platform_points(geo: Geometry, pose: Pose) -> tuple[Vec3, ...]:
    """Q_i = o + R q_i in the global frame (m), cable order."""
    (a, b, c), (d, e, f), (g, h, i) = rotation_h(pose[0], pose[1])
    cy, sy = math.cos(pose[2]), math.sin(pose[2])
    d2 = pose[3]
    out = []
    for qx, qy, qz in geo.plat:
        sx, sy_, sz = qx * cy - qy * sy, qx * sy + qy * cy, d2 + qz
        out.append((a * sx + b * sy_ + c * sz, d * sx + e * sy_ + f * sz, g * sx + h * sy_ + i * sz))
    return tuple(out)


class CableState(NamedTuple):
    """Per-pose geometry used by statics and the Jacobian (global frame, SI)."""

    points: tuple[Vec3, ...]     # Q_i
    units: tuple[Vec3, ...]      # u_i = (P_i - Q_i)/L_i, platform -> base
    lengths: tuple[float, ...]   # L_i (m)
    n: Vec3                      # upper-shaft axis
    f: tuple[float, float, float]  # series coefficients f1, f2, f3


def cable_vectors(geo: Geometry, pose: Pose) -> CableState:
    """Hole positions, unit vectors and lengths of the four cables at ``pose``."""
    roll, pitch, yaw, d2 = pose
    f1, f2, f3 = series_coefficients(roll, pitch)
    r, p = roll, pitch
    a, b, c = 1.0 - f2 * p * p, f2 * r * p, f1 * p
    d, e, f_ = b, 1.0 - f2 * r * r, -f1 * r
    g, h, i = -c, -f_, 1.0 - f2 * (r * r + p * p)
    cy, sy = math.cos(yaw), math.sin(yaw)
    pts, uns, lens = [], [], []
    for (px, py, pz), (qx, qy, qz) in zip(geo.base, geo.plat):
        sx, sy_, sz = qx * cy - qy * sy, qx * sy + qy * cy, d2 + qz
        Qx = a * sx + b * sy_ + c * sz
        Qy = d * sx + e * sy_ + f_ * sz
        Qz = g * sx + h * sy_ + i * sz
        dx, dy, dz = px - Qx, py - Qy, pz - Qz
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        pts.append((Qx, Qy, Qz))
        uns.append((dx / L, dy / L, dz / L))
        lens.append(L)
    return CableState(tuple(pts), tuple(uns), tuple(lens), (c, f_, i), (f1, f2, f3))


def cable_lengths(geo: Geometry, pose: Pose) -> tuple[float, ...]:
    """L_i = |P_i - Q_i| (m), cable order."""
    return cable_vectors(geo, pose).lengths


def rotation_rates(roll: float, pitch: float, f2: float, f3: float) -> tuple[Vec3, Vec3]:
    """omega_roll, omega_pitch: angular velocity of R_h per unit d(roll), d(pitch)
    (left Jacobian of SO(3) applied to e_x, e_y), global frame."""
    r, p = roll, pitch
    return ((1.0 - f3 * p * p, f3 * r * p, -f2 * p),
            (f3 * r * p, 1.0 - f3 * r * r, f2 * r))


def jacobian_from_state(pose: Pose, st: CableState) -> tuple[tuple[float, float, float, float], ...]:
    """J[i][k] = dL_i/dx_k, x = (roll, pitch, yaw, lift); rows per cable (m/rad, m/m)."""
    wx, wy = rotation_rates(pose[0], pose[1], st.f[1], st.f[2])
    n = st.n
    rows = []
    for (Qx, Qy, Qz), (ux, uy, uz) in zip(st.points, st.units):
        mx, my, mz = Qy * uz - Qz * uy, Qz * ux - Qx * uz, Qx * uy - Qy * ux  # Q x u
        rows.append((-(wx[0] * mx + wx[1] * my + wx[2] * mz),
                     -(wy[0] * mx + wy[1] * my + wy[2] * mz),
                     -(n[0] * mx + n[1] * my + n[2] * mz),
                     -(n[0] * ux + n[1] * uy + n[2] * uz)))
    return tuple(rows)


def jacobian(geo: Geometry, pose: Pose) -> tuple[tuple[float, float, float, float], ...]:
    """Analytic dL/d(roll, pitch, yaw, lift), 4x4, rows per cable."""
    return jacobian_from_state(pose, cable_vectors(geo, pose))


# ----------------------------------------------------------------------------- forward
class FKError(RuntimeError):
    """Forward kinematics found no valid pose for the given lengths."""


class FKResult(NamedTuple):
    pose: Pose
    iterations: int
    residual_m: float   # max |L(pose) - L_measured|


def _valid(geo: Geometry, pose: Pose, st: CableState) -> bool:
    """Reject the mirror roots: the platform must be above the base with the shaft up."""
    if pose[3] <= 0.0 or st.n[2] <= 0.0 or math.hypot(pose[0], pose[1]) >= math.pi / 2:
        return False
    base_z = geo.base[0][2]
    return all(q[2] > base_z for q in st.points)


def forward_kinematics(geo: Geometry, lengths_m: Sequence[float], guess: Pose | None = None,
                       *, tol_m: float = 1e-12, max_iter: int = 30) -> FKResult:
    """Four cable lengths (m) -> pose by damped Newton (Levenberg-Marquardt) on the analytic
    Jacobian, from ``guess`` (then home and two yawed starts). Mirror roots below the base are
    rejected; inconsistent lengths raise FKError. The control cycle uses :class:`FKSolver`."""
    if len(lengths_m) != 4 or not all(math.isfinite(x) and x > 0.0 for x in lengths_m):
        raise FKError(f"lengths must be four positive finite numbers (m), got {list(lengths_m)!r}")
    if guess is not None:
        # the common case (a warm start near the answer): full Newton steps, unrolled
        out = [0.0, 0.0, 0.0, 0.0]
        it, resid = _newton_fast(geo.holes, geo.base[0][2], lengths_m, guess, tol_m, max_iter,
                                 [0.0, 0.0, 0.0, 0.0], out, shared_q=_shares_platform_holes(geo))
        if it >= 0:
            return FKResult(Pose(out[0], out[1], out[2], out[3]), it, resid)
    starts = [guess] if guess is not None else []
    home = Pose(0.0, 0.0, 0.0, max(geo.base[0][2] * -1.0, 1e-3))
    starts += [home, Pose(0.0, 0.0, 0.5, home[3]), Pose(0.0, 0.0, -0.5, home[3])]
    best: tuple[float, Pose] = (math.inf, home)
    for x0 in starts:
        res = _newton(geo, lengths_m, x0, tol_m, max_iter)
        if res is None:
            continue
        pose, it, resid, st = res
        if resid < best[0]:
            best = (resid, pose)
        if resid <= max(tol_m * 1e3, 1e-10) and _valid(geo, pose, st):
            return FKResult(Pose(*pose), it, resid)
    resid, pose = best
    if resid <= 1e-9:
        raise FKError("the only pose matching these lengths is a mirror root below the base "
                      f"(lift {pose[3]*1e3:.3f} mm); rejected")
    raise FKError(f"inconsistent cable lengths {['%.4f mm' % (x*1e3) for x in lengths_m]}: "
                  f"no pose matches them (best residual {resid*1e3:.3g} mm)")


def _newton_fast(holes: tuple, base_z: float, target: Sequence[float], x0: Sequence[float],
                 tol: float, max_iter: int, step: list, out: list, state: list | None = None,
                 state_at_x0: bool = False, shared_q: bool = False) -> tuple[int, float]:
    """Undamped Newton from ``x0``, unrolled over the four cables: the iterates of _newton (the
    expressions and their order of cable_vectors, jacobian_from_state and lu_solve4) while each
    full step lowers the residual. Returns (iterations, residual) and writes the pose into
    ``out[0:4]`` when that converges to ``tol`` within ``max_iter`` steps at a valid pose (the
    result _newton and forward_kinematics would return); (-1, nan) when it needs damping, a
    step is singular or the pose is a mirror root: the caller takes the general path.
    ``step`` is scratch (four floats). ``state`` (STATE_LEN floats, optional): on success the
    cable state at the returned pose is written there; with ``state_at_x0`` it already holds
    the state at ``x0`` (the previous solve ended there), which saves computing it again: the
    same floats, so the same iterates. ``shared_q``: cables 3 and 4 end at the platform holes of
    cables 1 and 2 (``_shares_platform_holes``): their Q_i are those, not computed again (the
    same expressions of the same floats). Allocates nothing.

    The Jacobian is built negated (-J) against the residual (J s = -e is solved as (-J) s = e):
    negation is exact and the pivoted LU is sign-symmetric, so the step is bit for bit the same."""
    (p0x, p0y, p0z, q0x, q0y, q0z, p1x, p1y, p1z, q1x, q1y, q1z,
     p2x, p2y, p2z, q2x, q2y, q2z, p3x, p3y, p3z, q3x, q3y, q3z) = holes
    m0, m1, m2, m3 = target
    r, p, yaw, d2 = x0
    it = 0
    err = math.inf
    cached = state_at_x0 and state is not None
    while True:
        if cached:
            cached = False
            (f2, f3, c, f_, i_, L0, L1, L2, L3, Q0x, Q0y, Q0z, Q1x, Q1y, Q1z, Q2x, Q2y, Q2z, Q3x, Q3y, Q3z,
             u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z, u3x, u3y, u3z) = state
        else:
            # cable state at (r, p, yaw, d2)
            t2 = r * r + p * p
            if t2 < 1e-4:
                f1 = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
                f2 = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
                f3 = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
            else:
                t = sqrt(t2)
                s = sin(t)
                f1, f2, f3 = s / t, (1.0 - cos(t)) / t2, (t - s) / (t2 * t)
            a, b, c = 1.0 - f2 * p * p, f2 * r * p, f1 * p
            d, e, f_ = b, 1.0 - f2 * r * r, -f1 * r
            g, h, i_ = -c, -f_, 1.0 - f2 * t2
            cy, sy = cos(yaw), sin(yaw)
            sx = q0x * cy - q0y * sy
            sy_ = q0x * sy + q0y * cy
            sz = d2 + q0z
            Q0x = a * sx + b * sy_ + c * sz
            Q0y = d * sx + e * sy_ + f_ * sz
            Q0z = g * sx + h * sy_ + i_ * sz
            dx = p0x - Q0x
            dy = p0y - Q0y
            dz = p0z - Q0z
            L0 = sqrt(dx * dx + dy * dy + dz * dz)
            u0x = dx / L0
            u0y = dy / L0
            u0z = dz / L0
            sx = q1x * cy - q1y * sy
            sy_ = q1x * sy + q1y * cy
            sz = d2 + q1z
            Q1x = a * sx + b * sy_ + c * sz
            Q1y = d * sx + e * sy_ + f_ * sz
            Q1z = g * sx + h * sy_ + i_ * sz
            dx = p1x - Q1x
            dy = p1y - Q1y
            dz = p1z - Q1z
            L1 = sqrt(dx * dx + dy * dy + dz * dz)
            u1x = dx / L1
            u1y = dy / L1
            u1z = dz / L1
            if shared_q:
                Q2x, Q2y, Q2z = Q0x, Q0y, Q0z
            else:
                sx = q2x * cy - q2y * sy
                sy_ = q2x * sy + q2y * cy
                sz = d2 + q2z
                Q2x = a * sx + b * sy_ + c * sz
                Q2y = d * sx + e * sy_ + f_ * sz
                Q2z = g * sx + h * sy_ + i_ * sz
            dx = p2x - Q2x
            dy = p2y - Q2y
            dz = p2z - Q2z
            L2 = sqrt(dx * dx + dy * dy + dz * dz)
            u2x = dx / L2
            u2y = dy / L2
            u2z = dz / L2
            if shared_q:
                Q3x, Q3y, Q3z = Q1x, Q1y, Q1z
            else:
                sx = q3x * cy - q3y * sy
                sy_ = q3x * sy + q3y * cy
                sz = d2 + q3z
                Q3x = a * sx + b * sy_ + c * sz
                Q3y = d * sx + e * sy_ + f_ * sz
                Q3z = g * sx + h * sy_ + i_ * sz
            dx = p3x - Q3x
            dy = p3y - Q3y
            dz = p3z - Q3z
            L3 = sqrt(dx * dx + dy * dy + dz * dz)
            u3x = dx / L3
            u3y = dy / L3
            u3z = dz / L3
            # fewer floats alive than CPython's float free list holds (100): no malloc in the solve
            del a, b, d, e, g, h, f1, t2, cy, sy, sx, sy_, sz, dx, dy, dz
        e0, e1, e2, e3 = L0 - m0, L1 - m1, L2 - m2, L3 - m3
        errn = abs(e0)
        v = abs(e1)
        if v > errn:
            errn = v
        v = abs(e2)
        if v > errn:
            errn = v
        v = abs(e3)
        if v > errn:
            errn = v
        if it and not (errn < err or errn <= tol):
            return -1, math.nan
        err = errn
        if err <= tol:
            break
        if it == max_iter:
            return -1, math.nan
        it += 1
        # Jacobian rows, negated (see the docstring), and the full Newton step
        wx0, wx1, wx2 = 1.0 - f3 * p * p, f3 * r * p, -f2 * p
        wy0, wy1 = f3 * r * p, 1.0 - f3 * r * r
        wy2 = f2 * r
        mx = Q0y * u0z - Q0z * u0y
        my = Q0z * u0x - Q0x * u0z
        mz = Q0x * u0y - Q0y * u0x
        j00 = wx0 * mx + wx1 * my + wx2 * mz
        j01 = wy0 * mx + wy1 * my + wy2 * mz
        j02 = c * mx + f_ * my + i_ * mz
        j03 = c * u0x + f_ * u0y + i_ * u0z
        mx = Q1y * u1z - Q1z * u1y
        my = Q1z * u1x - Q1x * u1z
        mz = Q1x * u1y - Q1y * u1x
        j10 = wx0 * mx + wx1 * my + wx2 * mz
        j11 = wy0 * mx + wy1 * my + wy2 * mz
        j12 = c * mx + f_ * my + i_ * mz
        j13 = c * u1x + f_ * u1y + i_ * u1z
        mx = Q2y * u2z - Q2z * u2y
        my = Q2z * u2x - Q2x * u2z
        mz = Q2x * u2y - Q2y * u2x
        j20 = wx0 * mx + wx1 * my + wx2 * mz
        j21 = wy0 * mx + wy1 * my + wy2 * mz
        j22 = c * mx + f_ * my + i_ * mz
        j23 = c * u2x + f_ * u2y + i_ * u2z
        mx = Q3y * u3z - Q3z * u3y
        my = Q3z * u3x - Q3x * u3z
        mz = Q3x * u3y - Q3y * u3x
        j30 = wx0 * mx + wx1 * my + wx2 * mz
        j31 = wy0 * mx + wy1 * my + wy2 * mz
        j32 = c * mx + f_ * my + i_ * mz
        j33 = c * u3x + f_ * u3y + i_ * u3z
        del Q0x, Q0y, Q0z, Q1x, Q1y, Q1z, Q2x, Q2y, Q2z, Q3x, Q3y, Q3z
        del u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z, u3x, u3y, u3z
        del L0, L1, L2, L3, mx, my, mz, wx0, wx1, wx2, wy0, wy1, wy2
        del c, f_, i_, f2, f3
        if lu_solve4(j00, j01, j02, j03, j10, j11, j12, j13, j20, j21, j22, j23, j30, j31, j32, j33,
                     e0, e1, e2, e3, step, False) == 0.0:
            return -1, math.nan
        s0, s1, s2, s3 = step
        scale = max(1.0, max(abs(s0), abs(s1), abs(s2)) / 0.2, abs(s3) / 0.02)
        r, p, yaw, d2 = r + s0 / scale, p + s1 / scale, yaw + s2 / scale, d2 + s3 / scale
    # _valid: the platform above the base with the shaft up
    if not (d2 > 0.0 and i_ > 0.0 and math.hypot(r, p) < math.pi / 2
            and Q0z > base_z and Q1z > base_z and Q2z > base_z and Q3z > base_z):
        return -1, math.nan
    out[0] = r
    out[1] = p
    out[2] = yaw
    out[3] = d2
    if state is not None:
        state[0] = f2
        state[1] = f3
        state[2] = c
        state[3] = f_
        state[4] = i_
        state[5] = L0
        state[6] = L1
        state[7] = L2
        state[8] = L3
        state[9] = Q0x
        state[10] = Q0y
        state[11] = Q0z
        state[12] = Q1x
        state[13] = Q1y
        state[14] = Q1z
        state[15] = Q2x
        state[16] = Q2y
        state[17] = Q2z
        state[18] = Q3x
        state[19] = Q3y
        state[20] = Q3z
        state[21] = u0x
        state[22] = u0y
        state[23] = u0z
        state[24] = u1x
        state[25] = u1y
        state[26] = u1z
        state[27] = u2x
        state[28] = u2y
        state[29] = u2z
        state[30] = u3x
        state[31] = u3y
        state[32] = u3z
    return it, err


STATE_LEN = 33   # _newton_fast's cable state: f2, f3, n (3), L (4), Q (4 x 3), u (4 x 3)


def _shares_platform_holes(geo: Geometry) -> bool:
    """Whether cables 3 and 4 end at the platform holes of cables 1 and 2, bit for bit (the
    paper's topology: two platform holes, two cables each)."""
    h = [tuple(v.hex() for v in q) for q in geo.plat]
    return h[2] == h[0] and h[3] == h[1]


def _newton(geo: Geometry, target: Sequence[float], x0: Pose, tol: float, max_iter: int):
    x = list(x0)
    lam = 0.0
    st = cable_vectors(geo, Pose(*x))
    r = [st.lengths[i] - target[i] for i in range(4)]
    err = max(abs(v) for v in r)
    for it in range(1, max_iter + 1):
        if err <= tol:
            return Pose(*x), it - 1, err, st
        J = jacobian_from_state(Pose(*x), st)
        if lam == 0.0:
            dx = solve4(J, [-v for v in r])
        else:
            # Levenberg-Marquardt: (J^T J + lam I) dx = -J^T r
            JtJ = [[sum(J[i][a] * J[i][b] for i in range(4)) + (lam if a == b else 0.0)
                    for b in range(4)] for a in range(4)]
            Jtr = [-sum(J[i][a] * r[i] for i in range(4)) for a in range(4)]
            dx = solve4(JtJ, Jtr)
        if dx is None:
            lam = max(lam * 10.0, 1e-6)
            continue
        # limit the step: 0.2 rad in angles, 20 mm in lift
        scale = max(1.0, max(abs(dx[0]), abs(dx[1]), abs(dx[2])) / 0.2, abs(dx[3]) / 0.02)
        xn = [x[k] + dx[k] / scale for k in range(4)]
        stn = cable_vectors(geo, Pose(*xn))
        rn = [stn.lengths[i] - target[i] for i in range(4)]
        errn = max(abs(v) for v in rn)
        if errn < err or errn <= tol:
            x, st, r, err = xn, stn, rn, errn
            lam = 0.0 if lam <= 1e-6 else lam * 0.1
        else:
            lam = max(lam * 10.0, 1e-6)
            if lam > 1e6:
                break
    if err <= tol * 1e3:
        return Pose(*x), max_iter, err, st
    return Pose(*x), max_iter, err, st


class FKSolver:
    """Forward kinematics for the control cycle, warm-started at its previous solution.

    ``solve(lengths_m)`` gives the numbers of ``forward_kinematics(geo, lengths_m, guess,
    tol_m=.., max_iter=..)`` with ``guess`` the previous solution (or the one given to the
    constructor / ``reset``), written in place: ``pose`` (a list roll, pitch, yaw, lift in
    rad, m), ``iterations``, ``residual_m``. The common case (a few full Newton steps, usually
    one or two at 2 ms) allocates nothing and starts from the cable state the previous solve
    ended with (the guess is that pose: one evaluation fewer, the same iterates); when the
    residual says the steps need damping, or a pose has no guess, it falls back to
    forward_kinematics (counted in ``fallbacks``). Raises
    FKError as forward_kinematics does, and then keeps the previous pose as the next guess.
    """

    __slots__ = ("geo", "tol_m", "max_iter", "pose", "iterations", "residual_m", "fallbacks",
                 "_has_guess", "_step", "_holes", "_base_z", "_state", "_state_ok", "_shared_q")

    def __init__(self, geo: Geometry, guess: Sequence[float] | None = None, *,
                 tol_m: float = 1e-12, max_iter: int = 30) -> None:
        self.geo = geo
        self.tol_m = tol_m
        self.max_iter = max_iter
        self.pose = [math.nan] * 4
        self.iterations = 0
        self.residual_m = math.nan
        self.fallbacks = 0
        self._has_guess = False
        self._step = [0.0, 0.0, 0.0, 0.0]
        self._holes = geo.holes
        self._base_z = geo.base[0][2]
        self._state = [math.nan] * STATE_LEN   # the cable state at ``pose`` when _state_ok
        self._state_ok = False
        self._shared_q = _shares_platform_holes(geo)
        self.reset(guess)

    def reset(self, guess: Sequence[float] | None) -> None:
        """Start the next solve at ``guess`` (None: from home and the other standard starts)."""
        self._state_ok = False
        if guess is None:
            self._has_guess = False
            self.pose[0] = self.pose[1] = self.pose[2] = self.pose[3] = math.nan
        else:
            self._has_guess = True
            self.pose[0], self.pose[1], self.pose[2], self.pose[3] = guess

    def solve(self, lengths_m: Sequence[float]) -> None:
        """Pose from four cable lengths (m); see the class docstring."""
        if self._has_guess and len(lengths_m) == 4:
            l0, l1, l2, l3 = lengths_m
            # positive and finite (NaN fails every comparison), as forward_kinematics checks
            if 0.0 < l0 < math.inf and 0.0 < l1 < math.inf and 0.0 < l2 < math.inf and 0.0 < l3 < math.inf:
                # the previous solve ended at ``pose``: its cable state is this one's start
                it, resid = _newton_fast(self._holes, self._base_z, lengths_m, self.pose, self.tol_m,
                                         self.max_iter, self._step, self.pose, self._state, self._state_ok,
                                         self._shared_q)
                if it >= 0:
                    self._state_ok = True
                    self.iterations = it
                    self.residual_m = resid
                    return
        guess = Pose(*self.pose) if self._has_guess else None
        self._state_ok = False
        r = forward_kinematics(self.geo, lengths_m, guess, tol_m=self.tol_m, max_iter=self.max_iter)
        self.fallbacks += 1
        self.pose[0], self.pose[1], self.pose[2], self.pose[3] = r.pose
        self.iterations = r.iterations
        self.residual_m = r.residual_m
        self._has_guess = True
