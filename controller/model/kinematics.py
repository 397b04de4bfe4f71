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
from dataclasses import dataclass
from typing import NamedTuple, Sequence

from controller.model.linalg4 import solve4

__all__ = [
    "Pose", "Geometry", "FKError", "FKResult", "HOME",
    "tilt_from_roll_pitch", "roll_pitch_from_tilt", "pose_from_paper", "paper_from_pose",
    "rotation_h", "transform", "platform_points", "cable_vectors", "cable_lengths",
    "jacobian", "forward_kinematics", "series_coefficients",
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

    base: P_i in the global frame (m); plat: q_i in the platform frame (m).
    """

    base: tuple[Vec3, Vec3, Vec3, Vec3]
    plat: tuple[Vec3, Vec3, Vec3, Vec3]
    d1_m: float
    p_m: float

    @classmethod
    def from_holes(cls, p_m: float, q_m: float, d1_m: float,
                   topology: Sequence[tuple[str, str]]) -> "Geometry":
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
    Jacobian. Mirror roots below the base are rejected; inconsistent lengths raise FKError."""
    if len(lengths_m) != 4 or not all(math.isfinite(x) and x > 0.0 for x in lengths_m):
        raise FKError(f"lengths must be four positive finite numbers (m), got {list(lengths_m)!r}")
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
