"""A second, independent implementation of the joint's geometry and statics, for test oracles.

Written from the tables and equations of docs/model.md with numpy and scipy's rotations; it
imports nothing from ``controller.model`` or ``controller.control``, so a bug there (two cables
swapped, a sign, a looser bound) cannot also be here. Only plain numbers are read from the
loaded configuration (hole radii, d1, spring rate, masses, E*A, limits), never a derived value.

- Holes: P1 = (0, -p, -d1), P2 = (0, +p, -d1) (global); Q1 = (-q, 0, 0), Q2 = (+q, 0, 0) (platform).
- Cables: 1 = P1-Q2, 2 = P1-Q1, 3 = P2-Q2, 4 = P2-Q1.
- Pose (roll, pitch, yaw, lift): R_h = expm(skew(roll, pitch, 0)), Q = R_h (Rot_z(yaw) q + d2 e_z).
- Statics: sum T_i (Q_i x u_i) + r_G x m g = 0; sum T_i (u_i . n) + K (l0 - l) + m g . n = 0.
- l0 from the home pretension in closed form (the four cables are equal at home by symmetry):
  4 T0 (d1 + d2)/L_home = F_k - m g0, l0 = d1 + d2 + F_k / K.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

CABLE_HOLES = (("P1", "Q2"), ("P1", "Q1"), ("P2", "Q2"), ("P2", "Q1"))   # docs/model.md "Cables"


class Joint:
    """Geometry and statics of the default joint, from configuration numbers only (SI)."""

    def __init__(self, cfg):
        j = cfg.joint
        self.p, self.q, self.d1 = j.p_m, j.q_m, j.d1_m
        self.K = j.spring_rate_n_per_m
        self.m = j.platform_mass_kg + j.payload.mass_kg
        self.h = (j.payload.mass_kg * j.payload.com_along_shaft_m) / self.m if self.m else 0.0
        self.g = np.array(j.gravity_m_s2, dtype=float)
        self.ea = np.array([c.axial_rigidity_n for c in j.cables])
        self.drum_r = np.array([c.drum_radius_m for c in j.cables])
        base = {"P1": (0.0, -self.p, -self.d1), "P2": (0.0, self.p, -self.d1)}
        plat = {"Q1": (-self.q, 0.0, 0.0), "Q2": (self.q, 0.0, 0.0)}
        self.P = np.array([base[b] for b, _ in CABLE_HOLES])
        self.qp = np.array([plat[q] for _, q in CABLE_HOLES])
        # spring free length from the home pretension (platform mass only), closed form
        d2 = j.home_lift_m
        L_home = math.sqrt(self.p ** 2 + self.q ** 2 + (self.d1 + d2) ** 2)
        g0 = -float(self.g[2])
        fk = 4.0 * j.pretension_n * (self.d1 + d2) / L_home + j.platform_mass_kg * g0
        self.l0 = self.d1 + d2 + fk / self.K

    @staticmethod
    def rotation(roll: float, pitch: float, yaw: float = 0.0) -> np.ndarray:
        """Platform -> global rotation R_h Rot_z(yaw)."""
        rh = Rotation.from_rotvec([roll, pitch, 0.0]).as_matrix()
        return rh @ Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix()

    def points(self, pose) -> np.ndarray:
        """Q_i (global, m), rows per cable."""
        roll, pitch, yaw, lift = pose
        R = self.rotation(roll, pitch, yaw)
        return (R @ (self.qp + np.array([0.0, 0.0, lift])).T).T

    def lengths(self, pose) -> np.ndarray:
        return np.linalg.norm(self.P - self.points(pose), axis=1)

    def jacobian(self, pose, h: float = 1e-7) -> np.ndarray:
        """dL_i/dx_k by central differences of ``lengths`` (rows per cable)."""
        x = np.asarray(pose, dtype=float)
        J = np.zeros((4, 4))
        for k in range(4):
            a, b = x.copy(), x.copy()
            a[k] += h
            b[k] -= h
            J[:, k] = (self.lengths(a) - self.lengths(b)) / (2 * h)
        return J

    def tensions(self, pose) -> np.ndarray:
        """Cable tensions (N) of the four equilibrium equations at ``pose``."""
        roll, pitch, yaw, lift = pose
        Q = self.points(pose)
        u = (self.P - Q) / np.linalg.norm(self.P - Q, axis=1)[:, None]
        n = self.rotation(roll, pitch) @ np.array([0.0, 0.0, 1.0])
        A = np.zeros((4, 4))
        A[:3, :] = np.cross(Q, u).T
        A[3, :] = u @ n
        w = self.m * self.g
        rG = (lift + self.h) * n
        fk = self.K * (self.l0 - (self.d1 + lift))
        b = np.concatenate([-np.cross(rG, w), [-fk - w @ n]])
        return np.linalg.solve(A, b)


def roll_lengths(p: float, q: float, d1: float, roll: float, lift: float) -> tuple[float, ...]:
    """Closed form at pure roll (rotation about +X): Q = (+-q, -d2 sin, d2 cos)."""
    s, c = math.sin(roll), math.cos(roll)
    a = math.sqrt(q * q + (-p + lift * s) ** 2 + (d1 + lift * c) ** 2)   # P1 to either Q
    b = math.sqrt(q * q + (p + lift * s) ** 2 + (d1 + lift * c) ** 2)    # P2 to either Q
    return (a, a, b, b)


def pitch_lengths(p: float, q: float, d1: float, pitch: float, lift: float) -> tuple[float, ...]:
    """Closed form at pure pitch (rotation about +Y): Q1 = (-q c + d2 s, 0, q s + d2 c),
    Q2 = (q c + d2 s, 0, -q s + d2 c)."""
    s, c = math.sin(pitch), math.cos(pitch)
    q2 = math.sqrt((q * c + lift * s) ** 2 + p * p + (d1 - q * s + lift * c) ** 2)
    q1 = math.sqrt((-q * c + lift * s) ** 2 + p * p + (d1 + q * s + lift * c) ** 2)
    return (q2, q1, q2, q1)


def max_cable_speed_and_length(cfg, joint: Joint, grid: int = 5):
    """Max cable speed sum_k |dL_i/dx_k| v_k (m/s; the oracle's Jacobian, the trajectory
    velocity limits) and max length L_i (m) over the workspace box, sampled as the output
    bound specifies (tilt x 8 azimuths x yaw x lift, ``grid`` values each)."""
    lim = cfg.limits
    v = np.array([a.velocity for a in cfg.trajectory.axes])
    sp, hi = np.zeros(4), np.zeros(4)
    for a in range(grid):
        tilt = lim.max_tilt_rad * a / (grid - 1)
        for b in range(8 if a else 1):
            az = 2 * math.pi * b / 8
            for yaw in np.linspace(lim.yaw_min_rad, lim.yaw_max_rad, grid):
                for lift in np.linspace(lim.lift_min_m, lim.lift_max_m, grid):
                    pose = (-tilt * math.sin(az), tilt * math.cos(az), yaw, lift)
                    sp = np.maximum(sp, np.abs(joint.jacobian(pose, h=1e-6)) @ v)
                    hi = np.maximum(hi, joint.lengths(pose))
    return sp, hi


def step_bound(cfg, joint: Joint, period_s: float, speed_and_length=None) -> np.ndarray:
    """Largest rest-length step per cycle (m) a planned move can make: 1.5 x the max cable
    speed x period, plus the rest-length change of the whole tension window over 0.1 s."""
    sp, hi = speed_and_length or max_cable_speed_and_length(cfg, joint)
    lim = cfg.limits
    return 1.5 * sp * period_s + hi * (lim.tension_ceiling_n - lim.tension_floor_n) / joint.ea * period_s / 0.1
