"""controller.control.residuals: the drift tracker and the pretension's free-length correction.

Oracles: the exponential mean's closed form (a step of residual r after t seconds at rest is
r (1 - exp(-t/tau)) from an established zero mean); the free length from the spring balance
worked by hand (a second implementation: the spring force at home equals the cables' vertical
pull plus the weight, every cable at the pretension)."""

from __future__ import annotations

import math

import pytest

from controller.config import load_config, model_from_joint
from controller.control.residuals import DriftParams, DriftTracker, free_length_from_pretension
from controller.model.kinematics import Pose, cable_vectors
from controller.model.statics import auto_lift, solve_statics


def test_the_mean_follows_the_closed_form_and_only_at_rest():
    t = DriftTracker(DriftParams(time_constant_s=10.0, bound_n=1.0, warmup_s=5.0))
    t.update(0.01, [0.0] * 4, True)
    for _ in range(1000):            # 10 s of a +2 N step on cable 3 at rest
        t.update(0.01, [0.0, 0.0, 2.0, 0.0], True)
    assert t.mean_n[2] == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-9)
    before = list(t.mean_n)
    for _ in range(500):             # moving: ignored (the servo's lag is no drift)
        t.update(0.01, [50.0] * 4, False)
    assert t.mean_n == before
    v = t.verdict()
    assert v["recalibrate"] and "cable 3" in v["reason"] and "+1.26 N" in v["reason"]


def test_no_recommendation_within_the_bound_or_before_the_warmup():
    t = DriftTracker(DriftParams(time_constant_s=1.0, bound_n=1.0, warmup_s=5.0))
    for _ in range(400):             # 4 s at rest, far beyond the bound: still warming up
        t.update(0.01, [3.0, 0.0, 0.0, 0.0], True)
    assert not t.verdict()["recalibrate"]
    for _ in range(200):
        t.update(0.01, [3.0, 0.0, 0.0, 0.0], True)
    assert t.verdict()["recalibrate"]
    for _ in range(2000):            # back within the bound
        t.update(0.01, [0.4, -0.4, 0.0, 0.0], True)
    assert not t.verdict()["recalibrate"] and t.verdict()["reason"] == ""


def test_bad_parameters_are_refused_naming_them():
    with pytest.raises(ValueError, match="bound_n"):
        DriftParams(bound_n=0.0)
    with pytest.raises(ValueError, match="time_constant_s"):
        DriftParams(time_constant_s=math.inf)


def test_the_pretension_lift_fixes_the_free_length_so_auto_lift_returns_there():
    model = model_from_joint(load_config().joint)
    pt = 23.5
    lift = 0.042                     # where pretension found 23.5 N: 8 mm below the belief's home
    m2 = free_length_from_pretension(model, lift, [pt + 0.3, pt - 0.3, pt + 0.1, pt - 0.1])  # mean: pt
    # by hand: spring force = 4 T (vertical share of each span at home) + weight along the shaft
    st = cable_vectors(model.geo, Pose(0.0, 0.0, 0.0, lift))
    down = sum(pt * -st.units[i][2] for i in range(4))
    res = solve_statics(m2, Pose(0.0, 0.0, 0.0, lift))
    assert min(res.tensions_n) == pytest.approx(pt, abs=1e-6)
    f_spring = m2.spring_rate_n_per_m * (m2.free_length_m - m2.d1_m - lift)
    assert f_spring == pytest.approx(down + m2.mass_kg * 9.81, rel=2e-3)
    # auto-lift on the corrected model goes back to where pretension ended (the belief did not)
    assert auto_lift(m2, 0.0, 0.0, 0.0, pt, 0.03, 0.07) == pytest.approx(lift, abs=1e-7)
    assert abs(auto_lift(model, 0.0, 0.0, 0.0, pt, 0.03, 0.07) - lift) > 5e-3


def test_pretension_on_a_shorter_spring_corrects_the_free_length_and_auto_lift_keeps_it(tmp_path):
    # the case: the real spring 10 mm shorter than believed (since the calibration). Oracle: the plant's own
    # tensions (drivers/sim), and the lift where pretension found them.
    from sim_rig import sim_controller, wait

    from controller.calibration_file import apply_calibration, calibration_document
    from controller.control import commands as C
    cfg = load_config()
    believed = model_from_joint(cfg.joint).free_length_m
    # a calibrated joint (its zeros known): at home only the spring can explain the lift
    params = [{"name": n, "value": v, "sigma": 1e-4, "fixed": False} for n, v in
              [("spring_free_length", believed)] + [(f"zero_offset_{i}", 0.0) for i in range(1, 5)]]
    cfg = apply_calibration(cfg, calibration_document(
        cfg, {"parameters": params, "residual_before_n": {}, "residual_after_n": {}}, [], {}), "cal.yaml")
    truth = tmp_path / "short-spring.yaml"
    truth.write_text(f"joint: {{spring: {{free_length: {(believed - 0.010) * 1e3:.3f} mm}}}}\n")
    with sim_controller(cfg, truth_file=truth) as (ctl, sim, _m, _c):
        res = wait(ctl, ctl.submit(C.Pretension()), 400000)
        assert res.ok, res.error
        lift_pt = ctl.status().pose_planned[3]
        assert lift_pt < cfg.joint.home_lift_m - 0.004          # pretension found it lower
        assert ctl.model.free_length_m == pytest.approx(believed - 0.010, abs=1.5e-3)
        assert res.data["free_length_m"] == ctl.model.free_length_m
        for roll in (0.0, math.radians(18.0) * 0.9):          # auto-lift moves: home and a tilt
            r = wait(ctl, ctl.submit(C.Move(roll_rad=roll, pitch_rad=0.0, yaw_rad=0.0, lift_m=None)))
            assert r.ok, r.error
            for _ in range(20000):
                if not ctl.status().move.get("active"):
                    break
                ctl.run_cycles(5)
            ctl.run_cycles(500)
            st = ctl.status()
            if roll == 0.0:
                # near where pretension ended (its readings: within the 1 N tolerance), not back at 50 mm
                assert st.pose_planned[3] == pytest.approx(lift_pt, abs=1.5e-3)
            # the plant's slackest cable carries the pretension the plan promised
            assert min(sim.plant.span_tensions_n) == pytest.approx(cfg.joint.pretension_n, abs=1.5)
            for t_plan, t_real in zip(st.tensions_planned_n, sim.plant.span_tensions_n):
                assert t_real == pytest.approx(t_plan, abs=2.0)
