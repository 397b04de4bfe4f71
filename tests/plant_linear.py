"""The simulated plant (drivers/sim) linearised about a rest pose, servos closed: test support.

The state of one internal step of :class:`drivers.sim.plant.Plant` is x = (platform rotation
increment about the rest attitude (body frame), lift, body angular velocity, lift rate, motor
angles, motor rates, and per servo: the last encoder reading, the filtered velocity and the
integrator). One internal step is a map x -> F(x); its Jacobian at the rest state (central
differences, encoder *not* quantised, so that F is smooth) has eigenvalues mu, and the
closed loop's continuous-time eigenvalues are s = ln(mu)/h. The rest state is placed from the
controller's statics (drums at the rest lengths that hold the pose, integrators holding the
cables' torque, demand = position) and then polished by Newton on F(x) = x, so that the
linearisation point is the plant's own equilibrium.
"""

from __future__ import annotations

import math

import numpy as np

from controller.model.statics import solve_statics
from drivers.sim.plant import Plant

__all__ = ["RestLinearisation"]

# central-difference steps per state block (SI): rotation, lift, angular rate, lift rate,
# motor angle, motor rate, encoder reading (counts), filtered velocity, integrator
_STEPS = [1e-7] * 3 + [1e-8] + [1e-5] * 3 + [1e-6] + [1e-6] * 4 + [1e-4] * 4 + [1e-2] * 4 + \
         [1e-4] * 4 + [1e-6] * 4


def _expm_skew(a) -> np.ndarray:
    ax, ay, az = a
    t2 = ax * ax + ay * ay + az * az
    if t2 < 1e-16:
        A, B = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        A, B = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    K = np.array([[0.0, -az, ay], [az, 0.0, -ax], [-ay, ax, 0.0]])
    return np.eye(3) + A * K + B * (K @ K)


class RestLinearisation:
    """``truth``'s plant at rest at ``pose`` (the controller's statics for ``model`` place it)."""

    def __init__(self, truth, model, pose) -> None:
        self.plant = p = Plant(truth)
        dyn = p.dyn
        st = solve_statics(model, pose)
        self.planned_tensions_n = st.tensions_n
        for i in range(4):
            rest = st.lengths_m[i] / (1.0 + st.tensions_n[i] / model.axial_rigidity_n[i])
            dyn.th[i] = (rest - dyn.u0[i]) / dyn.rg[i]
        dyn.set_pose(*pose)
        for i, s in enumerate(p.servos):
            c = dyn.th[i] * p.count_per_rad[i]
            s.set_target(0, 0.0)
            s.demand = s.target = s.counts = c
            s.v_f, s.offset_nm = 0.0, 0.0
            s.integ = p.dirs[i] * -st.tensions_n[i] * dyn.rg[i]     # holding its cable
        self.R0 = np.array(dyn.R).reshape(3, 3)
        x = self._pack()
        for _ in range(10):                                          # Newton on F(x) = x
            r = self.step_map(x) - x
            if np.max(np.abs(r)) < 1e-15:
                break
            x = x + np.linalg.lstsq(self.jacobian(x) - np.eye(len(x)), -r, rcond=None)[0]
        self.residual = float(np.max(np.abs(self.step_map(x) - x)))
        self.x0 = x

    def _pack(self) -> np.ndarray:
        p, d = self.plant, self.plant.dyn
        dR = self.R0.T @ np.array(d.R).reshape(3, 3)
        rot = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        sv = p.servos
        return np.concatenate([rot, [d.d], d.w, [d.vd], d.th, d.om, [s.counts for s in sv],
                               [s.v_f for s in sv], [s.integ for s in sv]])

    def _unpack(self, x: np.ndarray) -> None:
        p, d = self.plant, self.plant.dyn
        d.R = list((self.R0 @ _expm_skew(x[0:3])).ravel())
        d.d, d.w, d.vd = float(x[3]), [float(v) for v in x[4:7]], float(x[7])
        d.th, d.om = [float(v) for v in x[8:12]], [float(v) for v in x[12:16]]
        for i, s in enumerate(p.servos):
            s.counts, s.v_f, s.integ = float(x[16 + i]), float(x[20 + i]), float(x[24 + i])

    def step_map(self, x: np.ndarray) -> np.ndarray:
        """One internal step (servos then dynamics, as Plant.step does) from state ``x``."""
        self._unpack(x)
        p, dyn, h = self.plant, self.plant.dyn, self.plant.h
        for i, s in enumerate(p.servos):
            dyn.tau_m[i] = p.dirs[i] * s.step(dyn.th[i] * p.count_per_rad[i], h)
        dyn.step(h)
        return self._pack()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        J = np.zeros((len(x), len(x)))
        for k, e in enumerate(_STEPS):
            xp, xm = x.copy(), x.copy()
            xp[k] += e
            xm[k] -= e
            J[:, k] = (self.step_map(xp) - self.step_map(xm)) / (2.0 * e)
        return J

    def eigenvalues(self) -> np.ndarray:
        """Continuous-time closed-loop eigenvalues (1/s), least damped (largest real part) first."""
        mu = np.linalg.eigvals(self.jacobian(self.x0)).astype(complex)
        s = np.log(mu) / self.plant.h
        return s[np.argsort(-s.real)]
