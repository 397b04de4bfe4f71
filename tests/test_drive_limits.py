"""controller.control.drive_limits: every pose of the workspace box stays inside the drive limits."""
from __future__ import annotations

import math
import random

from controller.config import load_config, model_from_joint
from controller.control.drive_limits import rest_length_ranges
from controller.model.joint import rest_length_m
from controller.model.kinematics import Pose, cable_lengths
from controller.model.statics import solve_statics


def test_random_poses_of_the_box_stay_inside_with_margin():
    cfg = load_config()
    model = model_from_joint(cfg.joint)
    lim = cfg.limits
    dl = rest_length_ranges(model, lim, trim_m=0.0)
    assert dl.max_tension_n == lim.tension_ceiling_n
    rng = random.Random(13)
    ea = model.axial_rigidity_n
    for _ in range(400):
        r, a = lim.max_tilt_rad * math.sqrt(rng.random()), rng.uniform(0, 2 * math.pi)
        pose = Pose(r * math.cos(a), r * math.sin(a), rng.uniform(lim.yaw_min_rad, lim.yaw_max_rad),
                    rng.uniform(lim.lift_min_m, lim.lift_max_m))
        for i, L in enumerate(cable_lengths(model.geo, pose)):
            lo, hi = dl.rest_ranges_m[i]
            for t in (0.0, lim.tension_floor_n, lim.tension_ceiling_n):
                # off-grid poses may exceed the grid hull by a little: far less than the 2 mm trim
                assert lo - 2e-4 <= rest_length_m(L, t, ea[i]) <= hi + 2e-4, (pose, i, t)
    # the home pose at pretension is well inside, and the trim widens both ends
    home = solve_statics(model, model.home)
    trimmed = rest_length_ranges(model, lim)
    for i in range(4):
        rest = rest_length_m(home.lengths_m[i], home.tensions_n[i], ea[i])
        lo, hi = dl.rest_ranges_m[i]
        assert lo + 1e-3 < rest < hi - 1e-3
        assert trimmed.rest_ranges_m[i] == (lo - 2e-3, hi + 2e-3)


def test_a_lift_beyond_the_limit_leaves_the_range():
    cfg = load_config()
    model = model_from_joint(cfg.joint)
    dl = rest_length_ranges(model, cfg.limits, trim_m=0.0)
    lim = cfg.limits
    far = cable_lengths(model.geo, Pose(0.0, 0.0, lim.yaw_max_rad + 0.3, lim.lift_max_m + 0.010))
    assert any(not lo <= L <= hi for L, (lo, hi) in zip(far, dl.rest_ranges_m))
