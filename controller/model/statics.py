"""Statics of the CDPS wrist (docs/model.md): the four equilibrium equations, tensions, auto-lift,
the spring free length, potential energy, elastic-cable stiffness and equilibrium.

Equilibrium (global frame, SI):
  (1-3)  sum_i T_i (Q_i x u_i) + r_G x (m g) = 0        moment about O
  (4)    sum_i T_i (u_i . n) + F_k + (m g) . n = 0        force along the shaft
with F_k = K (l0 - (d1 + d2)) > 0 in compression. A T = b is solved with the moment rows
scaled by 1/p so that the 1-norm condition number is meaningful.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from math import cos, sin, sqrt
from typing import NamedTuple

from controller.model.joint import JointModel, rest_length_m
from controller.model.kinematics import CableState, Pose, cable_vectors, jacobian_from_state, rotation_rates
from controller.model.linalg4 import lu_solve4, solve4

__all__ = [
    "StaticsResult", "Verdict", "PretensionError", "solve_statics", "check_tensions",
    "StaticsSolver", "auto_lift", "solve_free_length", "potential", "potential_gradient", "stiffness_matrix",
    "stability", "stability_steps", "elastic_equilibrium", "spring_force",
]


class StaticsResult(NamedTuple):
    """Cable lengths (m), tensions (N) and spring force (N, + compression) at a pose, and the
    1-norm condition number of the scaled 4x4 system (inf when singular)."""

    lengths_m: tuple[float, ...]
    tensions_n: tuple[float, ...]
    spring_force_n: float
    condition: float


class Verdict(NamedTuple):
    """Feasibility: ok, and when not, the reason, the cable index (0-3, or -1), the value, the
    machine code ("ill_conditioned", "tension_low", "tension_high") and the limit broken."""

    ok: bool
    reason: str = ""
    cable: int = -1
    value: float = math.nan
    code: str = ""
    limit: float = math.nan


class PretensionError(ValueError):
    """The requested pretension cannot be reached inside the lift range."""


def spring_force(model: JointModel, lift_m: float) -> float:
    """F_k = K (l0 - (d1 + d2)) in N, positive in compression (pushes the platform along +n)."""
    return model.spring_rate_n_per_m * (model.free_length_m - (model.d1_m + lift_m))


def solve_statics(model: JointModel, pose: Pose) -> StaticsResult:
    """IK + statics at ``pose``: lengths, the four tensions solving A T = b (moment rows scaled
    by 1/p), spring force and condition number. The control cycle uses :class:`StaticsSolver`,
    the same numbers without allocating."""
    L = [0.0, 0.0, 0.0, 0.0]
    T = [0.0, 0.0, 0.0, 0.0]
    cond = _statics_into(_statics_constants(model), pose, L, T)
    return StaticsResult(tuple(L), tuple(T), spring_force(model, pose[3]), cond)


class StaticsSolver:
    """IK + statics for the control cycle: the numbers of :func:`solve_statics`, bit for bit,
    written into preallocated lists (no allocation per call).

    After ``solve(pose)``: ``lengths_m`` (m) and ``tensions_n`` (N), lists of four, overwritten
    by the next call (copy them to keep them); ``spring_force_n`` (N, + compression) and
    ``condition`` (inf and NaN tensions when singular), also returned by ``solve``.
    """

    __slots__ = ("model", "lengths_m", "tensions_n", "spring_force_n", "condition", "_c")

    def __init__(self, model: JointModel) -> None:
        self.model = model
        self.lengths_m = [math.nan] * 4
        self.tensions_n = [math.nan] * 4
        self.spring_force_n = math.nan
        self.condition = math.inf
        self._c = _statics_constants(model)

    def solve(self, pose: Sequence[float]) -> float:
        """Solve at ``pose`` (roll, pitch, yaw, lift; rad, m); returns the condition number."""
        c = self._c
        self.spring_force_n = c[7] * (c[8] - (c[9] + pose[3]))
        self.condition = cond = _statics_into(c, pose, self.lengths_m, self.tensions_n)
        return cond


def _statics_constants(model: JointModel) -> tuple:
    """What the statics needs of the model, in the order _statics_into unpacks it."""
    m = model.mass_kg
    gx, gy, gz = model.gravity_m_s2
    return (model.geo.holes, 1.0 / model.geo.p_m, m * gx, m * gy, m * gz, model.com_along_shaft_m,
            model.geo.p_m, model.spring_rate_n_per_m, model.free_length_m, model.d1_m)


def _statics_into(const: tuple, pose: Sequence[float], L: list, T: list) -> float:
    """The statics of docs/model.md unrolled over the four cables (the expressions and their
    order of cable_vectors, _system and lu_solve4): lengths into L, tensions into T; returns the
    condition number (inf, T all NaN, when singular). Each cable's column of A is built as soon
    as its unit vector is known: fewer floats alive than CPython's float free list holds (100),
    so no malloc."""
    holes, inv_p, Fx, Fy, Fz, com, _, K, l0, d1 = const
    (p0x, p0y, p0z, q0x, q0y, q0z, p1x, p1y, p1z, q1x, q1y, q1z,
     p2x, p2y, p2z, q2x, q2y, q2z, p3x, p3y, p3z, q3x, q3y, q3z) = holes
    r, p, yaw, d2 = pose
    t2 = r * r + p * p
    if t2 < 1e-4:
        f1 = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        f2 = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = sqrt(t2)
        f1, f2 = sin(t) / t, (1.0 - cos(t)) / t2
    a, b, c = 1.0 - f2 * p * p, f2 * r * p, f1 * p
    d, e, f_ = b, 1.0 - f2 * r * r, -f1 * r
    g, h, i_ = -c, -f_, 1.0 - f2 * t2
    cy, sy = cos(yaw), sin(yaw)
    sx = q0x * cy - q0y * sy
    sy_ = q0x * sy + q0y * cy
    sz = d2 + q0z
    Qx = a * sx + b * sy_ + c * sz
    Qy = d * sx + e * sy_ + f_ * sz
    Qz = g * sx + h * sy_ + i_ * sz
    dx = p0x - Qx
    dy = p0y - Qy
    dz = p0z - Qz
    L[0] = Li = sqrt(dx * dx + dy * dy + dz * dz)
    ux = dx / Li
    uy = dy / Li
    uz = dz / Li
    a00 = (Qy * uz - Qz * uy) * inv_p
    a10 = (Qz * ux - Qx * uz) * inv_p
    a20 = (Qx * uy - Qy * ux) * inv_p
    a30 = c * ux + f_ * uy + i_ * uz
    sx = q1x * cy - q1y * sy
    sy_ = q1x * sy + q1y * cy
    sz = d2 + q1z
    Qx = a * sx + b * sy_ + c * sz
    Qy = d * sx + e * sy_ + f_ * sz
    Qz = g * sx + h * sy_ + i_ * sz
    dx = p1x - Qx
    dy = p1y - Qy
    dz = p1z - Qz
    L[1] = Li = sqrt(dx * dx + dy * dy + dz * dz)
    ux = dx / Li
    uy = dy / Li
    uz = dz / Li
    a01 = (Qy * uz - Qz * uy) * inv_p
    a11 = (Qz * ux - Qx * uz) * inv_p
    a21 = (Qx * uy - Qy * ux) * inv_p
    a31 = c * ux + f_ * uy + i_ * uz
    sx = q2x * cy - q2y * sy
    sy_ = q2x * sy + q2y * cy
    sz = d2 + q2z
    Qx = a * sx + b * sy_ + c * sz
    Qy = d * sx + e * sy_ + f_ * sz
    Qz = g * sx + h * sy_ + i_ * sz
    dx = p2x - Qx
    dy = p2y - Qy
    dz = p2z - Qz
    L[2] = Li = sqrt(dx * dx + dy * dy + dz * dz)
    ux = dx / Li
    uy = dy / Li
    uz = dz / Li
    a02 = (Qy * uz - Qz * uy) * inv_p
    a12 = (Qz * ux - Qx * uz) * inv_p
    a22 = (Qx * uy - Qy * ux) * inv_p
    a32 = c * ux + f_ * uy + i_ * uz
    sx = q3x * cy - q3y * sy
    sy_ = q3x * sy + q3y * cy
    sz = d2 + q3z
    Qx = a * sx + b * sy_ + c * sz
    Qy = d * sx + e * sy_ + f_ * sz
    Qz = g * sx + h * sy_ + i_ * sz
    dx = p3x - Qx
    dy = p3y - Qy
    dz = p3z - Qz
    L[3] = Li = sqrt(dx * dx + dy * dy + dz * dz)
    ux = dx / Li
    uy = dy / Li
    uz = dz / Li
    a03 = (Qy * uz - Qz * uy) * inv_p
    a13 = (Qz * ux - Qx * uz) * inv_p
    a23 = (Qx * uy - Qy * ux) * inv_p
    a33 = c * ux + f_ * uy + i_ * uz

    rg = d2 + com
    Gx, Gy, Gz = rg * c, rg * f_, rg * i_
    b0, b1, b2 = -(Gy * Fz - Gz * Fy) * inv_p, -(Gz * Fx - Gx * Fz) * inv_p, -(Gx * Fy - Gy * Fx) * inv_p
    b3 = -(K * (l0 - (d1 + d2)) + Fx * c + Fy * f_ + Fz * i_)
    del sx, sy_, sz, Qx, Qy, Qz, dx, dy, dz, Li, ux, uy, uz, a, b, c, d, e, f_, g, h, i_
    del f1, f2, t2, cy, sy, rg, Gx, Gy, Gz
    cond = lu_solve4(a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33,
                     b0, b1, b2, b3, T, True)
    if cond == 0.0:
        T[0] = T[1] = T[2] = T[3] = math.nan
        return math.inf
    return cond


def check_tensions(res: StaticsResult, floor_n: float, ceiling_n: float,
                   max_condition: float = math.inf, *, names: Sequence[str] = ("1", "2", "3", "4"),
                   margin_n: float = 0.0) -> Verdict:
    """The tension window, the one rule: the condition number, then each tension inside
    [floor + margin, ceiling - margin] (N). ``names`` name the cables in the reason."""
    if not res.condition <= max_condition:
        return Verdict(False, f"statics ill-conditioned: condition {res.condition:.3g} above "
                              f"limits.max_condition {max_condition:.3g} (cables nearly coplanar)",
                       -1, res.condition, "ill_conditioned", max_condition)
    extra = f" (with the {margin_n:.2f} N planning margin)" if margin_n else ""
    for i, t in enumerate(res.tensions_n):
        if not t >= floor_n + margin_n:
            return Verdict(False, f"cable {names[i]} tension {t:.2f} N below "
                                  f"limits.tension_floor {floor_n:.2f} N{extra}", i, t, "tension_low",
                           floor_n + margin_n)
        if not t <= ceiling_n - margin_n:
            return Verdict(False, f"cable {names[i]} tension {t:.2f} N above "
                                  f"limits.tension_ceiling {ceiling_n:.2f} N{extra}", i, t, "tension_high",
                           ceiling_n - margin_n)
    return Verdict(True)


# ----------------------------------------------------------------------------- pretension
def _min_tension(model: JointModel, roll: float, pitch: float, yaw: float, lift: float) -> float:
    r = solve_statics(model, Pose(roll, pitch, yaw, lift))
    return min(r.tensions_n) if math.isfinite(r.condition) else -math.inf


def auto_lift(model: JointModel, roll: float, pitch: float, yaw: float, target_n: float,
              lift_min_m: float, lift_max_m: float, *, tol_n: float = 1e-9) -> float:
    """The lift (m) at which min_i T_i equals ``target_n`` for this attitude (min T falls
    monotonically as lift grows). Raises PretensionError if not inside [lift_min, lift_max]."""
    a, b = lift_min_m, lift_max_m
    fa = _min_tension(model, roll, pitch, yaw, a) - target_n
    fb = _min_tension(model, roll, pitch, yaw, b) - target_n
    if fa < 0.0:
        raise PretensionError(
            f"pretension {target_n:.2f} N unreachable: even at the lowest lift "
            f"{a * 1e3:.1f} mm the slackest cable carries only {fa + target_n:.2f} N")
    if fb > 0.0:
        raise PretensionError(
            f"pretension {target_n:.2f} N unreachable: even at the highest lift "
            f"{b * 1e3:.1f} mm the slackest cable carries {fb + target_n:.2f} N")
    # Illinois (modified regula falsi), bracketed
    side = 0
    for _ in range(60):
        c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        fc = _min_tension(model, roll, pitch, yaw, c) - target_n
        if abs(fc) <= tol_n or abs(b - a) < 1e-13:
            return c
        if fc * fb < 0.0:
            a, fa = b, fb
            side = 0
        else:
            if side == -1:
                fa *= 0.5
            side = -1
        b, fb = c, fc
    return b


def solve_free_length(model: JointModel, pose: Pose, target_n: float) -> float:
    """Spring free length l0 (m) such that min_i T_i = target_n at ``pose``.

    T is affine in F_k at a fixed pose: T = T0 + F_k * T1, so F_k = max_i (target - T0_i)/T1_i.
    """
    l_here = model.d1_m + pose[3]
    m0 = model.with_free_length(l_here)       # F_k = 0
    t0 = solve_statics(m0, pose).tensions_n
    k = model.spring_rate_n_per_m
    m1 = model.with_free_length(l_here + 1.0 / k)  # F_k = 1 N
    t1 = solve_statics(m1, pose).tensions_n
    need = []
    for a, b in zip(t0, t1):
        slope = b - a
        if slope <= 0.0:
            raise PretensionError("spring force does not raise every cable's tension at this pose")
        need.append((target_n - a) / slope)
    return l_here + max(need) / k


# ----------------------------------------------------------------------------- energy
def potential(model: JointModel, pose: Pose) -> float:
    """V = 1/2 K (l0 - l)^2 - m g . r_G (J), r_G = (d2 + h) n."""
    n = cable_vectors(model.geo, pose).n
    spring_len = model.d1_m + pose[3]
    rg = pose[3] + model.com_along_shaft_m
    g = model.gravity_m_s2
    return (0.5 * model.spring_rate_n_per_m * (model.free_length_m - spring_len) ** 2
            - model.mass_kg * rg * (g[0] * n[0] + g[1] * n[1] + g[2] * n[2]))


def _grad_v(model: JointModel, pose: Pose, st: CableState) -> list[float]:
    wx, wy = rotation_rates(pose[0], pose[1], st.f[1], st.f[2])
    n = st.n
    rg = pose[3] + model.com_along_shaft_m
    G = (rg * n[0], rg * n[1], rg * n[2])
    m = model.mass_kg
    F = (m * model.gravity_m_s2[0], m * model.gravity_m_s2[1], m * model.gravity_m_s2[2])
    GxF = (G[1] * F[2] - G[2] * F[1], G[2] * F[0] - G[0] * F[2], G[0] * F[1] - G[1] * F[0])
    # dV/dw_k = -F . (w_k x G) = -w_k . (G x F)
    return [-(wx[0] * GxF[0] + wx[1] * GxF[1] + wx[2] * GxF[2]),
            -(wy[0] * GxF[0] + wy[1] * GxF[1] + wy[2] * GxF[2]),
            -(n[0] * GxF[0] + n[1] * GxF[1] + n[2] * GxF[2]),
            -spring_force(model, pose[3]) - (F[0] * n[0] + F[1] * n[1] + F[2] * n[2])]


def potential_gradient(model: JointModel, pose: Pose) -> tuple[float, ...]:
    """Analytic dV/d(roll, pitch, yaw, lift) (N*m/rad, N)."""
    return tuple(_grad_v(model, pose, cable_vectors(model.geo, pose)))


def _elastic_gradient(model: JointModel, pose: Pose, rest: Sequence[float]):
    """dU/dx of U = V + sum 1/2 k_i (L_i - L0_i)^2 with k_i = EA_i / L0_i; slack cables
    (L < L0) carry nothing. Returns (gradient, tensions, state)."""
    st = cable_vectors(model.geo, pose)
    J = jacobian_from_state(pose, st)
    gv = _grad_v(model, pose, st)
    tens = []
    for i in range(4):
        stretch = st.lengths[i] - rest[i]
        t = model.axial_rigidity_n[i] * stretch / rest[i] if stretch > 0.0 else 0.0
        tens.append(t)
    grad = [gv[k] + sum(tens[i] * J[i][k] for i in range(4)) for k in range(4)]
    return grad, tens, st, J


def _rest_for(model: JointModel, pose: Pose, tensions_n: Sequence[float] | None) -> list[float]:
    if tensions_n is None:
        tensions_n = solve_statics(model, pose).tensions_n
    L = cable_vectors(model.geo, pose).lengths
    return [rest_length_m(L[i], tensions_n[i], model.axial_rigidity_n[i]) for i in range(4)]


def _stiffness_column(model: JointModel, pose: Pose, rest: Sequence[float], k: int, h: float) -> list[float]:
    xp, xm = list(pose), list(pose)
    xp[k] += h
    xm[k] -= h
    gp = _elastic_gradient(model, Pose(*xp), rest)[0]
    gm = _elastic_gradient(model, Pose(*xm), rest)[0]
    return [(gp[r] - gm[r]) / (2.0 * h) for r in range(4)]


def _symmetrised(cols: Sequence[Sequence[float]]) -> list[list[float]]:
    Kx = [[cols[c][r] for c in range(4)] for r in range(4)]
    for r in range(4):  # symmetrise the finite-difference round-off
        for c in range(r + 1, 4):
            s = 0.5 * (Kx[r][c] + Kx[c][r])
            Kx[r][c] = Kx[c][r] = s
    return Kx


def stiffness_matrix(model: JointModel, pose: Pose, tensions_n: Sequence[float] | None = None,
                     *, h: float = 1e-7) -> list[list[float]]:
    """4x4 stiffness d^2U/dx^2 of the equilibrium at ``pose`` with elastic cables (E*A from
    config) pretensioned to ``tensions_n`` (default: the statics solution). Units mix N/rad,
    N*m/rad, N/m per (roll, pitch, yaw, lift). Central differences of the analytic gradient."""
    rest = _rest_for(model, pose, tensions_n)
    return _symmetrised([_stiffness_column(model, pose, rest, k, h) for k in range(4)])


class Stability(NamedTuple):
    stable: bool
    eigenvalues: tuple[float, ...]   # of the unit-scaled stiffness (lift row/col scaled by p)
    stiffness: list[list[float]]


def _stability_of(model: JointModel, Kx: list[list[float]]) -> Stability:
    import numpy as np

    K = np.array(Kx)
    s = np.diag([1.0, 1.0, 1.0, model.geo.p_m])  # lift in units of p: comparable entries
    ev = np.linalg.eigvalsh(s @ K @ s)
    return Stability(bool(ev.min() > 0.0), tuple(float(v) for v in ev), Kx)


def stability(model: JointModel, pose: Pose, tensions_n: Sequence[float] | None = None) -> Stability:
    """Whether the elastic equilibrium is stable (stiffness positive definite)."""
    return _stability_of(model, stiffness_matrix(model, pose, tensions_n))


def stability_steps(model: JointModel, pose: Pose, tensions_n: Sequence[float] | None = None,
                    *, h: float = 1e-7):
    """``stability`` cut into six short steps (statics, one stiffness column each, the
    eigenvalues) for a caller that must stay inside a time budget: a generator that yields
    None between the steps and returns the Stability (``st = yield from stability_steps(..)``);
    the result is the same as ``stability``'s."""
    rest = _rest_for(model, pose, tensions_n)
    cols = []
    for k in range(4):
        yield
        cols.append(_stiffness_column(model, pose, rest, k, h))
    yield
    return _stability_of(model, _symmetrised(cols))


def elastic_equilibrium(model: JointModel, rest_lengths_m: Sequence[float], guess: Pose,
                        *, tol: float = 1e-9, max_iter: int = 40):
    """The pose where elastic cables of unstretched lengths ``rest_lengths_m`` (m) hold the
    platform: solves dU/dx = 0 by damped Newton with a Gauss-Newton cable Hessian.
    Returns (pose, tensions_n, iterations). Raises RuntimeError when it does not converge."""
    x = list(guess)
    for it in range(1, max_iter + 1):
        grad, tens, st, J = _elastic_gradient(model, Pose(*x), rest_lengths_m)
        gn = max(abs(grad[0]), abs(grad[1]), abs(grad[2]), abs(grad[3]) * model.geo.p_m)
        if gn <= tol:
            return Pose(*x), tuple(tens), it - 1
        H = [[0.0] * 4 for _ in range(4)]
        for i in range(4):
            if tens[i] > 0.0:
                k = model.axial_rigidity_n[i] / rest_lengths_m[i]
                Ji = J[i]
                for a in range(4):
                    for b in range(4):
                        H[a][b] += k * Ji[a] * Ji[b]
        H[3][3] += model.spring_rate_n_per_m
        for a in range(4):
            H[a][a] += 1e-6 + 1e-9 * abs(H[a][a])
        dx = solve4(H, [-g for g in grad])
        if dx is None:
            raise RuntimeError("elastic equilibrium: singular stiffness (all cables slack?)")
        scale = max(1.0, max(abs(dx[0]), abs(dx[1]), abs(dx[2])) / 0.1, abs(dx[3]) / 0.01)
        x = [x[k] + dx[k] / scale for k in range(4)]
    grad, tens, _, _ = _elastic_gradient(model, Pose(*x), rest_lengths_m)
    gn = max(abs(grad[0]), abs(grad[1]), abs(grad[2]), abs(grad[3]) * model.geo.p_m)
    if gn <= 1e-6:
        return Pose(*x), tuple(tens), max_iter
    raise RuntimeError(f"elastic equilibrium did not converge (residual {gn:.3g})")
