"""The closed loop at rest (four CSP servos + cables + platform, drivers/sim) is stable over the
workspace: every eigenvalue of the linearised plant has a negative real part, and the
nonlinear plant's oscillation about a rest pose decays.

The soft edge of the workspace is the test: at tilt 16 deg, yaw 39 deg the joint's softest
mode (drums locked) is 14 Hz instead of 30 Hz at home, and a servo whose sqrt(Kp/Ti) lies
above a mode's frequency feeds it negative damping (docs/plant.md, "Servo tuning against the load")."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from plant_linear import RestLinearisation

from controller.config import load_config, model_from_joint
from controller.model.kinematics import Pose
from controller.model.statics import PretensionError, auto_lift, solve_statics, stability
from controller.sim_truth import truth_from_config
from drivers.sim.plant import Plant

CFG = load_config()
MODEL = model_from_joint(CFG.joint)
TRUTH = truth_from_config(CFG)
LIM = CFG.limits
# where the closed loop oscillated (tests/test_fuzz_moves.py): pitch 0.2796, yaw 0.674, auto lift
PITCH, YAW = 0.2796, 0.674


def _auto(roll: float, pitch: float, yaw: float) -> Pose:
    return Pose(roll, pitch, yaw, auto_lift(MODEL, roll, pitch, yaw, CFG.joint.pretension_n,
                                            LIM.lift_min_m, LIM.lift_max_m))


def _accepted(pose: Pose) -> bool:
    """A pose the controller would plan to: tensions inside the window, statics stable."""
    t = solve_statics(MODEL, pose).tensions_n
    margin = LIM.planning_margin_n
    return (min(t) >= LIM.tension_floor_n + margin and max(t) <= LIM.tension_ceiling_n - margin
            and stability(MODEL, pose).stable)


def edge_poses() -> list[Pose]:
    """Home, the oscillating pose, level at both ends of the lift range, and the workspace edge: max tilt in 8 directions at yaw
    -45, 0, +45 deg, each at the auto lift and at the lift range's ends (where the controller
    accepts them)."""
    out = [MODEL.home, _auto(0.0, PITCH, YAW)]
    for yaw in (LIM.yaw_min_rad, 0.0, LIM.yaw_max_rad):       # the lift range, level
        out += [p for p in (Pose(0.0, 0.0, yaw, LIM.lift_min_m), Pose(0.0, 0.0, yaw, LIM.lift_max_m))
                if _accepted(p)]
    tilt = LIM.max_tilt_rad
    for k in range(8):
        az = k * math.pi / 4
        roll, pitch = -tilt * math.sin(az), tilt * math.cos(az)
        for yaw in (LIM.yaw_min_rad, 0.0, LIM.yaw_max_rad):
            lifts = [LIM.lift_min_m, LIM.lift_max_m]
            try:
                lifts.append(_auto(roll, pitch, yaw).lift_m)
            except PretensionError:                 # min tension < pretension at every lift
                pass
            for lift in lifts:
                p = Pose(roll, pitch, yaw, lift)
                if _accepted(p):
                    out.append(p)
    return out


def test_edge_grid_covers_the_workspace_corners():
    poses = edge_poses()
    assert len(poses) >= 20
    assert max(math.hypot(p.roll_rad, p.pitch_rad) for p in poses) == pytest.approx(LIM.max_tilt_rad)
    assert {round(p.yaw_rad, 6) for p in poses} >= {round(LIM.yaw_min_rad, 6), round(LIM.yaw_max_rad, 6)}
    lifts = [p.lift_m for p in poses]
    assert min(lifts) == LIM.lift_min_m and max(lifts) == LIM.lift_max_m


def test_closed_loop_eigenvalues_at_rest_have_negative_real_parts():
    """Linearised plant + servos at rest (tests/plant_linear.py): the least damped eigenvalue
    at every edge pose decays at least at 1/s (the oscillating pose had +0.74/s at 13.3 Hz)."""
    worst = []
    for pose in edge_poses():
        lin = RestLinearisation(TRUTH, MODEL, pose)
        assert lin.residual < 1e-12, pose                      # linearised at the plant's rest
        s = lin.eigenvalues()[0]
        worst.append((s.real, abs(s.imag) / (2 * math.pi), pose))
    bad = [w for w in worst if not w[0] < -1.0]
    assert not bad, "\n".join(f"Re {r:+.2f}/s at {f:.1f} Hz, pose {tuple(round(v, 4) for v in p)}"
                              for r, f, p in bad)


def test_locked_drums_are_conservative_at_the_oscillating_pose():
    """Sanity of the linearisation (and of the plant's equations at large yaw + tilt): drums
    locked, no damping, the platform's four modes are undamped oscillations (purely imaginary
    eigenvalues: an energy-conserving linearisation) whose frequencies are those of the
    statics' stiffness with the rigid body's mass matrix."""
    lossless = replace(TRUTH, cables=tuple(replace(c, damping_s=0.0) for c in TRUTH.cables))
    pose = _auto(0.0, PITCH, YAW)
    lin = RestLinearisation(lossless, MODEL, pose)
    lin.plant.dyn.locked = [True] * 4
    J = lin.jacobian(lin.x0)[:8, :8]                         # platform states only
    s = np.log(np.linalg.eigvals(J).astype(complex)) / lin.plant.h
    assert np.max(np.abs(s.real)) < 1e-3 * np.max(np.abs(s.imag))
    assert min(abs(s.imag)) / (2 * math.pi) == pytest.approx(14.45, abs=0.1)


def test_oscillation_about_the_oscillating_pose_decays_in_simulation():
    """The nonlinear plant (quantised encoders, friction), drums at the rest lengths of
    pitch 0.2796 / yaw 0.674, released 2 mrad off: the platform's swing in the last 0.1 s of
    0.8 s is below a tenth of the first 0.1 s's (it used to grow into a limit cycle)."""
    pose = _auto(0.0, PITCH, YAW)
    lin = RestLinearisation(TRUTH, MODEL, pose)
    p = Plant(TRUTH)
    p.dyn.th = list(lin.plant.dyn.th)
    for i, s in enumerate(p.servos):
        s.set_target(p.counts(i), 0.0)
        s.counts = p.counts(i)
        s.preload(lin.plant.servos[i].integ)
    p.dyn.set_pose(pose.roll_rad + 2e-3, pose.pitch_rad - 2e-3, pose.yaw_rad, pose.lift_m)
    swing = []
    for _ in range(400):
        p.step(0.002)
        q = p.pose
        swing.append((q.roll_rad - pose.roll_rad, q.pitch_rad - pose.pitch_rad))
    first, last = swing[:50], swing[-50:]
    amp = [max(max(abs(a) for a in w) for w in zip(*part)) for part in (first, last)]
    assert amp[0] > 1e-3
    assert amp[1] < 0.1 * amp[0], amp
