"""The model's hot path as it was before issue 17 (plain floats, lists and tuples), kept
verbatim as the "before" reference of tools/bench_model and as an oracle of the tests: the
optimised code in controller/model must give the same numbers (to 1e-12, most of them bit for
bit). Not used by the controller."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from controller.model.kinematics import CableState, FKError, FKResult, Geometry, Pose

Vec3 = tuple[float, float, float]


def lu4(A: list[list[float]]):
    """In-place LU of a 4x4 (list of row lists) with partial pivoting.

    Returns (LU rows, permutation) or None if singular."""
    perm = [0, 1, 2, 3]
    for k in range(4):
        piv, best = k, abs(A[k][k])
        for r in range(k + 1, 4):
            v = abs(A[r][k])
            if v > best:
                piv, best = r, v
        if best < 1e-300:
            return None
        if piv != k:
            A[k], A[piv] = A[piv], A[k]
            perm[k], perm[piv] = perm[piv], perm[k]
        rk = A[k]
        inv = 1.0 / rk[k]
        for r in range(k + 1, 4):
            rr = A[r]
            f = rr[k] * inv
            rr[k] = f
            for c in range(k + 1, 4):
                rr[c] -= f * rk[c]
    return A, perm


def lu_solve(LU, perm, b: Sequence[float]) -> list[float]:
    """Solve with the factors of :func:`lu4`."""
    y = [b[perm[0]], b[perm[1]], b[perm[2]], b[perm[3]]]
    for i in range(1, 4):
        row = LU[i]
        s = y[i]
        for j in range(i):
            s -= row[j] * y[j]
        y[i] = s
    for i in (3, 2, 1, 0):
        row = LU[i]
        s = y[i]
        for j in range(i + 1, 4):
            s -= row[j] * y[j]
        y[i] = s / row[i]
    return y


def solve4(A: Sequence[Sequence[float]], b: Sequence[float]) -> list[float] | None:
    """Solve A x = b (4x4, not modified); None if A is singular."""
    lu = lu4([list(A[0]), list(A[1]), list(A[2]), list(A[3])])
    if lu is None:
        return None
    return lu_solve(lu[0], lu[1], b)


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


class StaticsResult(NamedTuple):
    lengths_m: tuple[float, ...]
    tensions_n: tuple[float, ...]
    spring_force_n: float
    condition: float


def spring_force(model, lift_m: float) -> float:
    return model.spring_rate_n_per_m * (model.free_length_m - (model.d1_m + lift_m))


def _system(model, pose: Pose, st: CableState):
    """Rows of the scaled equilibrium matrix A (4x4) and right-hand side b."""
    inv_p = 1.0 / model.geo.p_m
    n = st.n
    cols = []
    for (Qx, Qy, Qz), (ux, uy, uz) in zip(st.points, st.units):
        cols.append(((Qy * uz - Qz * uy) * inv_p, (Qz * ux - Qx * uz) * inv_p,
                     (Qx * uy - Qy * ux) * inv_p, n[0] * ux + n[1] * uy + n[2] * uz))
    A = [[cols[0][r], cols[1][r], cols[2][r], cols[3][r]] for r in range(4)]
    m = model.mass_kg
    gx, gy, gz = model.gravity_m_s2
    Fx, Fy, Fz = m * gx, m * gy, m * gz
    rg = pose[3] + model.com_along_shaft_m
    Gx, Gy, Gz = rg * n[0], rg * n[1], rg * n[2]
    b = [-(Gy * Fz - Gz * Fy) * inv_p, -(Gz * Fx - Gx * Fz) * inv_p, -(Gx * Fy - Gy * Fx) * inv_p,
         -(spring_force(model, pose[3]) + Fx * n[0] + Fy * n[1] + Fz * n[2])]
    return A, b


def _solve_with_condition(A: list[list[float]], b: list[float]):
    norm_a = max(abs(A[0][c]) + abs(A[1][c]) + abs(A[2][c]) + abs(A[3][c]) for c in range(4))
    lu = lu4(A)
    if lu is None:
        return None, math.inf
    LU, perm = lu
    x = lu_solve(LU, perm, b)
    norm_inv = 0.0
    for c in range(4):
        e = [0.0, 0.0, 0.0, 0.0]
        e[c] = 1.0
        col = lu_solve(LU, perm, e)
        s = abs(col[0]) + abs(col[1]) + abs(col[2]) + abs(col[3])
        if s > norm_inv:
            norm_inv = s
    return x, norm_a * norm_inv


def solve_statics(model, pose: Pose) -> StaticsResult:
    """IK + statics at ``pose``: lengths, the four tensions solving A T = b, spring force and
    condition number. The hot-path call of the control cycle (plain floats)."""
    st = cable_vectors(model.geo, pose)
    A, b = _system(model, pose, st)
    x, cond = _solve_with_condition(A, b)
    fk = spring_force(model, pose[3])
    if x is None:
        return StaticsResult(st.lengths, (math.nan,) * 4, fk, math.inf)
    return StaticsResult(st.lengths, tuple(x), fk, cond)
