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
from dataclasses import replace
from typing import NamedTuple, Sequence

from controller.model.kinematics import CableState, Pose, cable_vectors, jacobian_from_state, rotation_rates
from controller.model.linalg4 import lu4 as _lu4
from controller.model.linalg4 import lu_solve as _lu_solve
from controller.model.linalg4 import solve4
from controller.model.joint import JointModel, model_from_joint

__all__ = [
    "StaticsResult", "Verdict", "PretensionError", "solve_statics", "check_tensions",
    "auto_lift", "solve_free_length", "potential", "potential_gradient", "stiffness_matrix",
    "stability", "stability_steps", "elastic_equilibrium", "complete_joint_config", "home_lengths",
    "spring_force",
]


class StaticsResult(NamedTuple):
    """Cable lengths (m), tensions (N) and spring force (N, + compression) at a pose, and the
    1-norm condition number of the scaled 4x4 system (inf when singular)."""

    lengths_m: tuple[float, ...]
    tensions_n: tuple[float, ...]
    spring_force_n: float
    condition: float


class Verdict(NamedTuple):
    """Feasibility: ok, and when not, the reason, the cable index (0-3, or -1) and the value."""

    ok: bool
    reason: str = ""
    cable: int = -1
    value: float = math.nan


class PretensionError(ValueError):
    """The requested pretension cannot be reached inside the lift range."""


def spring_force(model: JointModel, lift_m: float) -> float:
    """F_k = K (l0 - (d1 + d2)) in N, positive in compression (pushes the platform along +n)."""
    return model.spring_rate_n_per_m * (model.free_length_m - (model.d1_m + lift_m))


def _system(model: JointModel, pose: Pose, st: CableState):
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
    lu = _lu4(A)
    if lu is None:
        return None, math.inf
    LU, perm = lu
    x = _lu_solve(LU, perm, b)
    norm_inv = 0.0
    for c in range(4):
        e = [0.0, 0.0, 0.0, 0.0]
        e[c] = 1.0
        col = _lu_solve(LU, perm, e)
        s = abs(col[0]) + abs(col[1]) + abs(col[2]) + abs(col[3])
        if s > norm_inv:
            norm_inv = s
    return x, norm_a * norm_inv


def solve_statics(model: JointModel, pose: Pose) -> StaticsResult:
    """IK + statics at ``pose``: lengths, the four tensions solving A T = b, spring force and
    condition number. The hot-path call of the control cycle (plain floats)."""
    st = cable_vectors(model.geo, pose)
    A, b = _system(model, pose, st)
    x, cond = _solve_with_condition(A, b)
    fk = spring_force(model, pose[3])
    if x is None:
        return StaticsResult(st.lengths, (math.nan,) * 4, fk, math.inf)
    return StaticsResult(st.lengths, tuple(x), fk, cond)


def check_tensions(res: StaticsResult, floor_n: float, ceiling_n: float,
                   max_condition: float = math.inf) -> Verdict:
    """Feasibility of a statics result: condition number, then each tension in [floor, ceiling]."""
    if not res.condition <= max_condition:
        return Verdict(False, f"statics ill-conditioned (condition {res.condition:.3g} > "
                              f"{max_condition:.3g}): cables nearly coplanar", -1, res.condition)
    for i, t in enumerate(res.tensions_n):
        if not t >= floor_n:
            return Verdict(False, f"cable {i + 1} tension {t:.2f} N below the slack floor "
                                  f"{floor_n:.2f} N", i, t)
        if not t <= ceiling_n:
            return Verdict(False, f"cable {i + 1} tension {t:.2f} N above the ceiling "
                                  f"{ceiling_n:.2f} N", i, t)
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
    l = model.d1_m + pose[3]
    rg = pose[3] + model.com_along_shaft_m
    g = model.gravity_m_s2
    return (0.5 * model.spring_rate_n_per_m * (model.free_length_m - l) ** 2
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
    return [L[i] / (1.0 + tensions_n[i] / model.axial_rigidity_n[i]) for i in range(4)]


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


# ----------------------------------------------------------------------------- config glue
def complete_joint_config(joint, limits):
    """Solve l0 from the home pretension (or check a given l0 reaches it inside the lift
    range), and check the home statics are well conditioned. Returns the completed JointConfig."""
    from controller.config import ConfigError, Payload

    model = model_from_joint(replace(joint, free_length_m=1.0), Payload())
    home = Pose(0.0, 0.0, 0.0, joint.home_lift_m)
    if joint.free_length_solved:
        try:
            l0 = solve_free_length(model, home, joint.pretension_n)
        except PretensionError as e:
            raise ConfigError("joint.pretension", joint.pretension_n, str(e)) from None
        joint = replace(joint, free_length_m=l0)
    else:
        m = model.with_free_length(joint.free_length_m)
        try:
            lift = auto_lift(m, 0.0, 0.0, 0.0, joint.pretension_n, limits.lift_min_m, limits.lift_max_m)
        except PretensionError as e:
            raise ConfigError("joint.spring.free_length", f"{joint.free_length_m * 1e3:g} mm",
                              f"a free length whose home pretension is reachable inside "
                              f"limits.lift [{limits.lift_min_m*1e3:g}, {limits.lift_max_m*1e3:g}] mm "
                              f"({e})") from None
        if abs(lift - joint.home_lift_m) > 1e-4:
            raise ConfigError("joint.spring.free_length", f"{joint.free_length_m * 1e3:g} mm",
                              f"a free length giving {joint.pretension_n:g} N at joint.home_lift "
                              f"{joint.home_lift_m*1e3:g} mm (it gives it at {lift*1e3:.2f} mm); "
                              "or 'solve'")
    m = model_from_joint(joint, Payload())
    res = solve_statics(m, home)
    if not res.condition <= limits.max_condition:
        raise ConfigError("limits.max_condition", limits.max_condition,
                          f"a bound above the home pose's condition number {res.condition:.3g}")
    for i, t in enumerate(res.tensions_n):
        if not t > 0:
            raise ConfigError(f"cables[{i}]", joint.cables[i].name, "a topology that is taut at home")
    return joint


def home_lengths(joint) -> tuple[float, ...]:
    """Cable lengths (m) at the home pose."""
    from controller.config import Payload

    model = model_from_joint(joint, Payload())
    return cable_vectors(model.geo, model.home).lengths
