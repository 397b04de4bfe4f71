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
    m2 = free_length_from_pretension(model, lift, pt)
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
