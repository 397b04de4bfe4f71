"""controller.model.friction: the capstan rule between a drum reading and the span tension, and
the travel direction that picks its side. Oracle: the capstan equation written out here
(T_drum = T_span e^(+-mu beta)) and the wrap angle from the hole coordinates of docs/model.md."""

from __future__ import annotations

import math

import pytest

from controller.config import load_config, model_from_joint
from controller.model.friction import ApproachSigns, drum_from_span, span_from_drum, wrap_angles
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


def test_approach_signs_follow_the_travel_beyond_the_step():
    a = ApproachSigns(step_m=5e-6)
    a.update([0.1] * 4)
    assert a.signs == [0, 0, 0, 0]
    a.update([0.1 - 1e-5, 0.1 + 1e-5, 0.1 + 2e-6, 0.1])   # in, out, inside the step, still
    assert a.signs == [1, -1, 0, 0]
    a.update([0.1 - 2e-5, 0.1 + 2e-5, 0.1 + 2e-6, 0.1])   # on the same way: unchanged
    assert a.signs == [1, -1, 0, 0]
    a.update([0.1 - 1.7e-5, 0.1 + 1.7e-5, 0.1, 0.1])      # 3 um back: inside the step, kept
    assert a.signs == [1, -1, 0, 0]
    a.update([0.1 - 1e-5, 0.1 + 1e-5, 0.1, 0.1])          # 10 um back from the turning point: reversed
    assert a.signs == [-1, 1, 0, 0]
