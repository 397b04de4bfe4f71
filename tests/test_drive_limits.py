"""controller.control.drive_limits: every pose of the workspace box stays inside the drive limits;
cdpsd gives them to the drives (0x607D, 0x6072)."""
from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest
from sim_rig import sim_controller, wait

from controller.config import drive_scales, load_config, model_from_joint
from controller.control import commands as C
from controller.control.drive_limits import rest_length_ranges
from controller.daemon import set_drive_limits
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


def test_cdpsd_gives_the_limits_to_the_drives_and_the_workspace_fits_inside(tmp_path):
    """controller.daemon.set_drive_limits on the master, against the simulated drives: 0x607D and
    0x6072 hold the workspace's range plus the trims (read back), and a roll to the tilt limit
    lands by the simulator's own pose (the drive did not clamp it)."""
    cfg = load_config()
    cfg = replace(cfg, telemetry=replace(cfg.telemetry, postmortem_dir=str(tmp_path / "pm")))
    given = {}
    with sim_controller(cfg, "dlim", prepare_master=lambda m: given.update(lim=set_drive_limits(m, cfg))) as (
            ctl, sim, master, c):
        lim = given["lim"]
        trim = cfg.interlocks.pretension_max_trim_m
        for i, (s, sc) in enumerate(zip(sim.slaves, drive_scales(c))):
            lo, hi = lim.rest_ranges_m[i]
            # the range covers the largest trim beyond the workspace's own hull (trim_m = 0)
            lo0, hi0 = rest_length_ranges(model_from_joint(c.joint), c.limits, trim_m=0.0).rest_ranges_m[i]
            assert lo <= lo0 - trim and hi >= hi0 + trim
            assert s.position_limits == tuple(sorted((sc.counts_from_length(lo), sc.counts_from_length(hi))))
            assert s.max_torque_permille == round(c.limits.tension_ceiling_n * sc.drum_radius_m / sc.gear_ratio
                                                  / sc.rated_torque_nm * 1000)
            assert master.feedback[i].drive_limits
        assert all(d["drive_limits"] for d in ctl.status().to_dict()["drives"])
        res = wait(ctl, ctl.submit(C.Pretension()), 20000)
        assert res.ok, res.error
        tilt = c.limits.max_tilt_rad
        res = wait(ctl, ctl.submit(C.Move(roll_rad=tilt)), 20000)
        assert res.ok, res.error
        for _ in range(8000):
            ctl.run_cycles(1)
            if ctl.state.value == "READY":
                break
        ctl.run_cycles(500)
        assert ctl.state.value == "READY", ctl.history.active
        assert math.degrees(sim.plant.pose.roll_rad) == pytest.approx(math.degrees(tilt), abs=0.05)
        for s in sim.slaves:            # the drives' own positions, inside their limits
            lo_c, hi_c = s.position_limits
            assert lo_c < s.position_counts() < hi_c
