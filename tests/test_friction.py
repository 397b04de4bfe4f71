"""controller.model.friction: the capstan rule between a drum reading and the span tension, and
the travel direction that picks its side. Oracle: the capstan equation written out here
(T_drum = T_span e^(+-mu beta)) and the wrap angle from the hole coordinates of docs/model.md;
the plausibility check's band around the statics written out by hand."""

from __future__ import annotations

import math

import pytest

from controller.config import load_config, model_from_joint
from controller.model.friction import drum_from_span, span_from_drum, wrap_angles
from controller.model.kinematics import Pose


def test_capstan_rule_both_ways():
    mu, beta = 0.03, 0.81
    assert drum_from_span(20.0, 1, mu, beta) == pytest.approx(20.0 * math.exp(mu * beta))   # wound in: drum higher
    assert drum_from_span(20.0, -1, mu, beta) == pytest.approx(20.0 * math.exp(-mu * beta))
    assert drum_from_span(20.0, 0, mu, beta) == 20.0
    for s in (-1, 0, 1):
        assert span_from_drum(drum_from_span(23.5, s, mu, beta), s, mu, beta) == pytest.approx(23.5)


def test_wrap_angle_at_home_from_the_hole_coordinates():
    m = model_from_joint(load_config().joint)
    p, q, d1, d = 0.074, 0.074, 0.050, m.home.lift_m
    want = math.acos((d1 + d) / math.sqrt(p * p + q * q + (d1 + d) ** 2))   # +Z against the span P -> Q
    assert wrap_angles(m.geo, m.home) == pytest.approx([want] * 4, abs=1e-9)
    assert wrap_angles(m.geo, Pose(0.0, 0.0, 0.0, d)) == pytest.approx([want] * 4, abs=1e-9)


def test_the_plausibility_counts_only_what_lies_beyond_the_capstan_band(model):
    from controller.control.plausibility import TensionPlausibility
    from controller.model.statics import solve_statics
    pose = Pose(0.0, 0.0, math.radians(30.0), 0.05)
    T = solve_statics(model, pose).tensions_n
    mb = [0.03 * b for b in wrap_angles(model.geo, pose)]
    chk = TensionPlausibility(model, 0.5, 2.0, window=1, names=("1", "2", "3", "4"))
    # inside the band (one cable at each edge, two inside): no excess
    inside = [T[0] * math.exp(mb[0]), T[1] * math.exp(-mb[1]), T[2], T[3] * math.exp(0.5 * mb[3])]
    chk.step(pose, inside, mu_beta=mb)
    assert max(abs(x) for x in chk.excess_n) < 1e-9
    # 1 N beyond the upper edge on cable 1: 1 N; judged without the band it would be more
    out = [T[0] * math.exp(mb[0]) + 1.0, T[1], T[2], T[3]]
    chk.step(pose, out, mu_beta=mb)
    assert chk.excess_n[0] == pytest.approx(1.0, abs=1e-9)
    chk.step(pose, out)
    assert chk.excess_n[0] == pytest.approx(T[0] * (math.exp(mb[0]) - 1.0) + 1.0, abs=1e-9)
