"""Equations of motion of the simulated joint: platform, elastic cables, hole friction, drums.

Plain floats, no I/O, no clock (docs/plant.md gives the derivation). Frames of docs/model.md: global
O at the universal joint, Z up; base holes P1 = (0, -p, -d1), P2 = (0, +p, -d1); platform holes
Q1 = (-q, 0, 0), Q2 = (+q, 0, 0) in the platform frame, whose origin o sits at ``lift`` along
the upper shaft.

- Platform: a rigid body on a spherical joint at O (universal joint + rotation bearing) that
  also slides along its own z axis (the shaft). Configuration (R, d): R platform -> global,
  d = lift; a body point s (platform frame) is at R (d e_z + s). Generalised velocity: the body
  angular velocity w and d'. With the centres of mass on the shaft the mass matrix is
  diag(Ixx(d), Ixx(d), Izz, m), Ixx(d) = Ixx_p + sum m_k (d + c_k)^2, and Lagrange's equations
  on SO(3) x R are
      Ixx w'x = tx - I' d' wx - (Izz - Ixx) wy wz,   I' = dIxx/dd = 2 M1, M1 = sum m_k (d + c_k)
      Ixx w'y = ty - I' d' wy + (Izz - Ixx) wz wx
      Izz w'z = tz
      m d''   = f + M1 (wx^2 + wy^2)
  with (t, f) the generalised forces (moment about O in the platform frame, force along the
  shaft) of the cables, gravity, the spring K (l0 - d1 - d) (+ damping) and the end stops.
- Cable i: span from P to Q carrying T_s along u = (P - Q)/|P - Q|; routing from the drum to
  P (stretched length ``routing_length`` at the pretension, fixed path). Unstretched material
  between drum and Q: u_t = u_0 + theta r/gear (theta: motor angle, + pays out). Without hole
  friction one tension T = EA ((L + L_R)/u_t - 1) (+ Kelvin-Voigt EA eta eps'); with friction
  the material in the span u_s is a state: stuck while T_r / T_s lies in [e^-mu beta, e^mu beta]
  (beta: the wrap angle at P between the routing, arriving along +Z, and the span), otherwise
  it slips so that the ratio sits on the bound (capstan; an exact return mapping each step, no
  regularisation). mu = stiction_ratio * mu_k when the cable was not slipping that way.
  Tension is never negative (a slack cable carries nothing).
- Motor i: J theta'' = tau_m + T_r r/gear - b theta' - tau_c sat(theta'/w_c) (theta + pays
  out; the cable's tension pulls it out). Coulomb friction is linear below ``w_c`` (a
  documented regularisation), and friction is integrated implicitly.

Integrator: semi-implicit (symplectic) Euler with a fixed step h: velocities from the forces
at the current state, then positions from the new velocities; the rotation is advanced by
R <- R expm(h [w]x). Energy error stays bounded (no drift) for h * w_max << 1.
"""

from __future__ import annotations

import math

from .truth import Truth, home_geometry

__all__ = ["Dynamics", "pose_of_rotation", "REPAIR_SLACK_M", "REPAIR_SPEED_M_S"]

REPAIR_SLACK_M = 1e-3
"""Slack with which a replacement cable is fitted (m of rest length beyond the path): fitted
by hand at the geometry the platform is in, so it carries nothing when attached."""

REPAIR_SPEED_M_S = 0.2
"""Speed (m/s of rest length, plant time) at which the fitter then draws the replacement cable
in to its commissioned length (the mark the encoders were zeroed with): a hand pull, which the
platform follows through the dynamics (no jump of the state)."""


def pose_of_rotation(R: list[float], d: float) -> tuple[float, float, float, float]:
    """(roll, pitch, yaw, lift) of a rotation (row-major 3x3, platform -> global) and a lift."""
    nx, ny, nz = R[2], R[5], R[8]
    nz = 1.0 if nz > 1.0 else (-1.0 if nz < -1.0 else nz)
    tb = math.acos(nz)
    s = math.hypot(nx, ny)
    if s < 1e-12:
        roll = pitch = 0.0
        yaw = math.atan2(R[3], R[0])
        return roll, pitch, yaw, d
    tm = math.atan2(ny, nx)
    roll, pitch = -tb * math.sin(tm), tb * math.cos(tm)
    # R = R_h Rz(yaw): yaw from R_h^T R, with R_h = Rodrigues(i, tb), i = (-sin tm, cos tm, 0)
    ix, iy = -math.sin(tm), math.cos(tm)
    c, sn = math.cos(tb), math.sin(tb)
    C = 1.0 - c
    h00, h01 = c + ix * ix * C, ix * iy * C
    h10, h11 = ix * iy * C, c + iy * iy * C
    h20, h21 = -iy * sn, ix * sn
    # first column of R_h^T R = (Rz(yaw))[:, 0] = (cos, sin, 0)
    cy = h00 * R[0] + h10 * R[3] + h20 * R[6]
    sy = h01 * R[0] + h11 * R[3] + h21 * R[6]
    return roll, pitch, math.atan2(sy, cy), d


def rotation_of_pose(roll: float, pitch: float, yaw: float) -> list[float]:
    """Row-major R = expm(skew([roll, pitch, 0])) Rz(yaw) (docs/model.md's chart)."""
    t = math.hypot(roll, pitch)
    if t < 1e-15:
        h = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    else:
        kx, ky = roll / t, pitch / t
        c, s = math.cos(t), math.sin(t)
        C = 1.0 - c
        h = [c + kx * kx * C, kx * ky * C, ky * s,
             kx * ky * C, c + ky * ky * C, -kx * s,
             -ky * s, kx * s, c]
    cy, sy = math.cos(yaw), math.sin(yaw)
    return [h[0] * cy + h[1] * sy, -h[0] * sy + h[1] * cy, h[2],
            h[3] * cy + h[4] * sy, -h[3] * sy + h[4] * cy, h[5],
            h[6] * cy + h[7] * sy, -h[6] * sy + h[7] * cy, h[8]]


class Dynamics:
    """State and one-step integrator of platform + 4 cables + 4 drums (SI, see module doc).

    Inputs: ``tau_m[i]`` motor torque (N*m, + toward paying out), ``snapped[i]``, ``locked[i]``
    (a stalled motor: its shaft does not turn). Outputs after :meth:`step`: ``tension_span[i]``
    (true tension in the span, N), ``tension_drum[i]`` (at the drum, what the motor feels),
    ``lengths[i]`` (span length, m), the state (``R``, ``d``, ``w``, ``vd``, ``th``, ``om``).
    """

    def __init__(self, truth: Truth) -> None:
        j = truth.joint
        self.truth = truth
        cables, drives = truth.cables, truth.drives
        self.Px, self.Py, self.Pz, self.qx = [], [], [], []
        for c in cables:
            self.Px.append(0.0)
            self.Py.append(-j.p_m if c.base_hole == "P1" else j.p_m)
            self.Pz.append(-j.d1_m)
            self.qx.append(-j.q_m if c.platform_hole == "Q1" else j.q_m)
        self.ea = [c.axial_rigidity_n for c in cables]
        self.eta = [c.damping_s for c in cables]
        self.LR = [c.routing_length_m for c in cables]
        self.mu = [c.hole_friction for c in cables]
        self.mu_s = [c.hole_friction * c.stiction_ratio for c in cables]
        self.friction = any(m > 0.0 for m in self.mu)
        self.rg = [c.drum_radius_m / d.gear_ratio for c, d in zip(cables, drives)]
        self.J = [d.inertia_kg_m2 for d in drives]
        self.visc = [d.viscous_nm_s for d in drives]
        self.coul = [d.coulomb_nm for d in drives]
        self.wc = [d.coulomb_transition_rad_s for d in drives]
        # masses on the shaft: platform (with its own inertia) and payload (a point)
        self.m = j.platform_mass_kg + j.payload_mass_kg
        self.mp, self.cp = j.platform_mass_kg, j.platform_com_m
        self.ml, self.cl = j.payload_mass_kg, j.payload_com_m
        self.Ixx0, self.Izz = j.platform_inertia_xx_kg_m2, j.platform_inertia_zz_kg_m2
        self.g = j.gravity_m_s2
        self.K, self.l0, self.d1, self.cs = (j.spring_rate_n_per_m, j.free_length_m, j.d1_m,
                                             j.spring_damping_n_s_per_m)
        self.lift_lo, self.lift_hi = j.lift_stop_m
        self.k_lift = j.stop_stiffness_n_per_m
        self.c_lift = 2.0 * j.stop_damping_ratio * math.sqrt(self.k_lift * self.m)
        self.tilt_stop = j.tilt_stop_rad
        self.k_tilt = j.stop_stiffness_n_per_m * j.q_m ** 2
        self.c_tilt = 2.0 * j.stop_damping_ratio * math.sqrt(self.k_tilt * (self.Ixx0 + self.m * j.home_lift_m ** 2))
        # material: u_t = u0 + theta rg; the routing holds L_R/(1 + T_pre/EA) of it at the
        # pretension (the encoders were zeroed with the cables at the pretension)
        self.ur0 = [c.routing_length_m / (1.0 + j.pretension_n / c.axial_rigidity_n) for c in cables]
        self.u0 = [self.ur0[i] + drives[i].zero_length_m for i in range(4)]
        # state: home pose, drums at the span rest length that carries the pretension at home
        self.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        self.d = j.home_lift_m
        self.w = [0.0, 0.0, 0.0]
        self.vd = 0.0
        self.th, self.om = [0.0] * 4, [0.0] * 4
        self.us = [0.0] * 4
        self.slip = [0] * 4          # -1 | 0 | +1: the direction the span material slipped last step
        for i, c in enumerate(cables):
            L = home_geometry(j, c.base_hole, c.platform_hole)[0]
            s0 = L / (1.0 + j.pretension_n / c.axial_rigidity_n)
            self.th[i] = (s0 - drives[i].zero_length_m) / self.rg[i]
            self.us[i] = s0
        self.tau_m = [-j.pretension_n * rg for rg in self.rg]
        self.u0_commissioned = list(self.u0)
        self.repairing = [False] * 4     # a replacement cable being drawn in (see reattach)
        self._any_repair = False
        self.snapped = [False] * 4
        self.locked = [False] * 4
        self.lengths = [0.0] * 4
        self.tension_span = [0.0] * 4
        self.tension_drum = [0.0] * 4
        self.time_s = 0.0
        self.steps = 0
        self.stop_active = False
        self._forces()

    # ------------------------------------------------------------------ helpers
    def u_total(self, i: int) -> float:
        """Unstretched cable between drum and platform hole (m)."""
        return self.u0[i] + self.th[i] * self.rg[i]

    def pose(self) -> tuple[float, float, float, float]:
        return pose_of_rotation(self.R, self.d)

    def set_pose(self, roll: float, pitch: float, yaw: float, lift: float) -> None:
        """Place the platform (at rest) at a pose; tensions follow at the next step."""
        self.R = rotation_of_pose(roll, pitch, yaw)
        self.d = lift
        self.w = [0.0, 0.0, 0.0]
        self.vd = 0.0
        self._forces()

    def reattach(self, i: int) -> None:
        """Cable ``i`` replaced after a snap (the fault cleared): a new cable of the commissioned
        length is fitted at the current geometry with :data:`REPAIR_SLACK_M` of slack (the
        attachment does no work: it carries nothing and the energy is unchanged), then drawn in
        at :data:`REPAIR_SPEED_M_S` to its commissioned length, pulling the platform back
        through the dynamics. Never re-attaches the old rest length where the platform swung
        away from it (that would be a cable stretched by the swing, i.e. a pre-load)."""
        if not self.snapped[i]:
            return
        self._forces()                                 # current span length
        path = self.lengths[i] + self.LR[i]
        fit = path + REPAIR_SLACK_M
        ut = self.u_total(i)
        if fit > ut:                                   # the commissioned length would be taut
            self.u0[i] += fit - ut
            ut = fit
            self.repairing[i] = True
            self._any_repair = True
        if self.friction:                              # both parts equally slack, nothing slipping
            self.us[i] = ut * self.lengths[i] / path
            self.slip[i] = 0
        self.snapped[i] = False
        self._forces()

    def _draw_in(self, h: float) -> None:
        """One step of the replacement cables' draw-in toward their commissioned length."""
        busy = False
        for i in range(4):
            if not self.repairing[i]:
                continue
            if self.snapped[i]:                        # snapped again before it was drawn in
                self.repairing[i] = False
                continue
            du = min(REPAIR_SPEED_M_S * h, self.u0[i] - self.u0_commissioned[i])
            self.u0[i] -= du
            if self.friction:                          # the fitter pulls the span's end
                self.us[i] -= du
            if self.u0[i] <= self.u0_commissioned[i]:
                self.u0[i] = self.u0_commissioned[i]
                self.repairing[i] = False
            else:
                busy = True
        self._any_repair = busy

    def energy(self) -> float:
        """Kinetic + potential energy (J) of the closed system: platform, drums, cable strain,
        spring, gravity (the stops excluded). Exact for no hole friction."""
        d = self.d
        zp, zl = d + self.cp, d + self.cl
        Ixx = self.Ixx0 + self.mp * zp * zp + self.ml * zl * zl
        w = self.w
        ke = 0.5 * (Ixx * (w[0] ** 2 + w[1] ** 2) + self.Izz * w[2] ** 2 + self.m * self.vd ** 2)
        ke += sum(0.5 * self.J[i] * self.om[i] ** 2 for i in range(4))
        R, g = self.R, self.g
        # z of the mass centres: global position R (0, 0, z) -> dot with g
        pe = -(self.mp * zp + self.ml * zl) * (R[2] * g[0] + R[5] * g[1] + R[8] * g[2])
        ls = self.d1 + d
        pe += 0.5 * self.K * (self.l0 - ls) ** 2
        for i in range(4):
            if self.snapped[i]:
                continue
            ut = self.u_total(i)
            ea = self.ea[i]
            if self.friction:
                us, ur = self.us[i], ut - self.us[i]
                es = self.lengths[i] / us - 1.0
                pe += 0.5 * ea * us * es * es if es > 0 else 0.0
                if self.LR[i] > 0.0:
                    er = self.LR[i] / ur - 1.0
                    pe += 0.5 * ea * ur * er * er if er > 0 else 0.0
            else:
                e = (self.lengths[i] + self.LR[i]) / ut - 1.0
                pe += 0.5 * ea * ut * e * e if e > 0 else 0.0
        return ke + pe

    # ------------------------------------------------------------------ forces
    def _forces(self) -> tuple[float, float, float, float]:
        """Cable tensions and the generalised forces (tx, ty, tz, f) of the current state."""
        R = self.R
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        d, vd = self.d, self.vd
        wx, wy, wz = self.w
        tx = ty = tz = 0.0
        f = 0.0
        fr = self.friction
        for i in range(4):
            Px, Py, Pz = self.Px[i], self.Py[i], self.Pz[i]
            qx = self.qx[i]
            # span vector P - Q in the platform frame
            vx = r00 * Px + r10 * Py + r20 * Pz - qx
            vy = r01 * Px + r11 * Py + r21 * Pz
            vz = r02 * Px + r12 * Py + r22 * Pz - d
            L = math.sqrt(vx * vx + vy * vy + vz * vz)
            self.lengths[i] = L
            if self.snapped[i]:
                self.tension_span[i] = self.tension_drum[i] = 0.0
                continue
            ex, ey, ez = vx / L, vy / L, vz / L
            # dL/dt = -e . (w x Q + d' e_z), Q = (qx, 0, d)
            Ldot = -(ex * wy * d + ey * (wz * qx - wx * d) + ez * (vd - wy * qx))
            ea = self.ea[i]
            ut = self.u0[i] + self.th[i] * self.rg[i]
            utd = self.om[i] * self.rg[i]
            if not fr:
                LR = self.LR[i]
                Lt = L + LR
                T = ea * (Lt / ut - 1.0)
                if T > 0.0:
                    T += ea * self.eta[i] * (Ldot / ut - Lt * utd / (ut * ut))
                    if T < 0.0:
                        T = 0.0
                else:
                    T = 0.0
                Ts = Tr = T
            else:
                Ts, Tr = self._friction_tensions(i, L, Ldot, ut, utd, ex, ey, ez)
            self.tension_span[i] = Ts
            self.tension_drum[i] = Tr
            if Ts > 0.0:
                # moment of T e at Q = (qx, 0, d): Q x e = (-d ey, d ex - qx ez, qx ey)
                tx -= Ts * d * ey
                ty += Ts * (d * ex - qx * ez)
                tz += Ts * qx * ey
                f += Ts * ez
        g = self.g
        gbx = r00 * g[0] + r10 * g[1] + r20 * g[2]
        gby = r01 * g[0] + r11 * g[1] + r21 * g[2]
        gbz = r02 * g[0] + r12 * g[1] + r22 * g[2]
        M1 = self.mp * (d + self.cp) + self.ml * (d + self.cl)
        tx -= M1 * gby
        ty += M1 * gbx
        f += self.m * gbz + self.K * (self.l0 - self.d1 - d) - self.cs * vd
        # end stops (mechanical limits, stiff springs with damping)
        stop = False
        if d < self.lift_lo:
            f += self.k_lift * (self.lift_lo - d) - self.c_lift * vd
            stop = True
        elif d > self.lift_hi:
            f -= self.k_lift * (d - self.lift_hi) + self.c_lift * vd
            stop = True
        if r22 < math.cos(self.tilt_stop):
            tilt = math.acos(max(-1.0, r22))
            s = math.hypot(r02, r12)
            ax, ay = r12 / s, -r02 / s           # global axis n x e_z
            bx, by, bz = r00 * ax + r10 * ay, r01 * ax + r11 * ay, r02 * ax + r12 * ay
            mag = self.k_tilt * (tilt - self.tilt_stop) - self.c_tilt * (wx * bx + wy * by + wz * bz)
            tx += mag * bx
            ty += mag * by
            tz += mag * bz
            stop = True
        self.stop_active = stop
        return tx, ty, tz, f

    def _friction_tensions(self, i, L, Ldot, ut, utd, ex, ey, ez):
        """(span, drum) tensions with capstan friction at the base hole: return mapping of the
        span material u_s (see module doc)."""
        ea, LR = self.ea[i], self.LR[i]
        us = self.us[i]
        Ts = ea * (L / us - 1.0)
        Tr = ea * (LR / (ut - us) - 1.0)
        # wrap angle at P: the routing arrives along +Z; the span leaves toward Q
        R = self.R
        vgz = -(R[6] * (ex * L) + R[7] * (ey * L) + R[8] * (ez * L))   # (Q - P)_z
        cb = vgz / L
        beta = math.acos(1.0 if cb > 1.0 else (-1.0 if cb < -1.0 else cb))
        prev = self.slip[i]
        slip = 0
        if Tr > 0.0 or Ts > 0.0:
            mu_in = self.mu[i] if prev == -1 else self.mu_s[i]     # drum winds in: u_s falls
            mu_out = self.mu[i] if prev == 1 else self.mu_s[i]
            k_in, k_out = math.exp(mu_in * beta), math.exp(-mu_out * beta)
            k = 0.0
            if Tr > k_in * max(Ts, 0.0) and Tr > 0.0:
                k, slip = k_in, -1
            elif Ts > 0.0 and Tr < k_out * Ts:
                k, slip = k_out, 1
            if slip:
                # solve LR/(ut - us) - 1 = k (L/us - 1) for us (Newton, monotone)
                x = us
                for _ in range(8):
                    a = ut - x
                    fx = LR / a - 1.0 - k * (L / x - 1.0)
                    dfx = LR / (a * a) + k * L / (x * x)
                    dx = fx / dfx
                    x -= dx
                    if abs(dx) < 1e-15:
                        break
                self.us[i] = us = x
                Ts = ea * (L / us - 1.0)
                Tr = ea * (LR / (ut - us) - 1.0)
        self.slip[i] = slip
        eta = self.eta[i]
        if Ts > 0.0:
            Ts += ea * eta * Ldot / us
            Ts = Ts if Ts > 0.0 else 0.0
        else:
            Ts = 0.0
        if Tr > 0.0:
            Tr -= ea * eta * LR * utd / ((ut - us) ** 2)
            Tr = Tr if Tr > 0.0 else 0.0
        else:
            Tr = 0.0
        return Ts, Tr

    # ------------------------------------------------------------------ step
    def step(self, h: float) -> None:
        """One semi-implicit Euler step of ``h`` seconds with the current motor torques."""
        tx, ty, tz, f = self._forces()
        d = self.d
        zp, zl = d + self.cp, d + self.cl
        Ixx = self.Ixx0 + self.mp * zp * zp + self.ml * zl * zl
        M1 = self.mp * zp + self.ml * zl
        Ip = 2.0 * M1
        wx, wy, wz = self.w
        vd = self.vd
        dI = self.Izz - Ixx
        wx_n = wx + h * (tx - Ip * vd * wx - dI * wy * wz) / Ixx
        wy_n = wy + h * (ty - Ip * vd * wy + dI * wz * wx) / Ixx
        wz_n = wz + h * tz / self.Izz
        vd_n = vd + h * (f + M1 * (wx * wx + wy * wy)) / self.m
        self.w = [wx_n, wy_n, wz_n]
        self.vd = vd_n
        self.d = d + h * vd_n
        self._rotate(wx_n * h, wy_n * h, wz_n * h)
        # drums: J om' = tau + T_r rg - b om - coulomb; friction implicit
        for i in range(4):
            if self.locked[i]:
                self.om[i] = 0.0
                continue
            J = self.J[i]
            om = self.om[i]
            drive = self.tau_m[i] + self.tension_drum[i] * self.rg[i]
            wc, tc, b = self.wc[i], self.coul[i], self.visc[i]
            # linear zone: om_n (J + h (b + tc/wc)) = J om + h drive
            om_n = (J * om + h * drive) / (J + h * (b + tc / wc))
            if om_n > wc or om_n < -wc:
                sgn = 1.0 if om_n > 0.0 else -1.0
                om_n = (J * om + h * (drive - sgn * tc)) / (J + h * b)
                if om_n * sgn < wc:       # friction cannot reverse the motion: it stops in the zone
                    om_n = sgn * wc
            self.om[i] = om_n
            self.th[i] += h * om_n
        if self._any_repair:
            self._draw_in(h)
        self.time_s += h
        self.steps += 1
        if self.steps % 1000 == 0:
            self._orthonormalise()

    def _rotate(self, ax: float, ay: float, az: float) -> None:
        """R <- R expm([a]x) (Rodrigues)."""
        t2 = ax * ax + ay * ay + az * az
        if t2 < 1e-8:
            a = 1.0 - t2 / 6.0
            b = 0.5 - t2 / 24.0
        else:
            t = math.sqrt(t2)
            a = math.sin(t) / t
            b = (1.0 - math.cos(t)) / t2
        # E = I + a K + b K^2, K = [a]x
        e00 = 1.0 - b * (ay * ay + az * az)
        e11 = 1.0 - b * (ax * ax + az * az)
        e22 = 1.0 - b * (ax * ax + ay * ay)
        bxy, bxz, byz = b * ax * ay, b * ax * az, b * ay * az
        e01, e10 = bxy - a * az, bxy + a * az
        e02, e20 = bxz + a * ay, bxz - a * ay
        e12, e21 = byz - a * ax, byz + a * ax
        r = self.R
        self.R = [r[0] * e00 + r[1] * e10 + r[2] * e20, r[0] * e01 + r[1] * e11 + r[2] * e21,
                  r[0] * e02 + r[1] * e12 + r[2] * e22,
                  r[3] * e00 + r[4] * e10 + r[5] * e20, r[3] * e01 + r[4] * e11 + r[5] * e21,
                  r[3] * e02 + r[4] * e12 + r[5] * e22,
                  r[6] * e00 + r[7] * e10 + r[8] * e20, r[6] * e01 + r[7] * e11 + r[8] * e21,
                  r[6] * e02 + r[7] * e12 + r[8] * e22]

    def _orthonormalise(self) -> None:
        r = self.R
        c0 = [r[0], r[3], r[6]]
        n = math.sqrt(sum(x * x for x in c0))
        c0 = [x / n for x in c0]
        c1 = [r[1], r[4], r[7]]
        dp = sum(a * b for a, b in zip(c0, c1))
        c1 = [b - dp * a for a, b in zip(c0, c1)]
        n = math.sqrt(sum(x * x for x in c1))
        c1 = [x / n for x in c1]
        c2 = [c0[1] * c1[2] - c0[2] * c1[1], c0[2] * c1[0] - c0[0] * c1[2], c0[0] * c1[1] - c0[1] * c1[0]]
        self.R = [c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2]]
