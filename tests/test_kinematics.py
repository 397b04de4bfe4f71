"""Kinematics: chart, lengths, analytic Jacobian, forward kinematics, symmetries."""

from __future__ import annotations

import math
import random

import pytest

from controller.model.kinematics import (
    FKError,
    Pose,
    cable_lengths,
    forward_kinematics,
    jacobian,
    paper_from_pose,
    platform_points,
    pose_from_paper,
    rotation_h,
    transform,
)


def _rand_pose(rng, tilt=math.radians(30), yaw=math.radians(70)):
    th, az = rng.uniform(0, tilt), rng.uniform(-math.pi, math.pi)
    return Pose(th * math.cos(az), th * math.sin(az), rng.uniform(-yaw, yaw), rng.uniform(0.02, 0.09))


def test_home_lengths_match_model_md(model):
    L = cable_lengths(model.geo, model.home)
    for x in L:
        assert x == pytest.approx(0.144748, abs=1e-6)


def test_chart_round_trip_and_paper_convention():
    rng = random.Random(1)
    for _ in range(200):
        tm, tb, tr, d2 = rng.uniform(-math.pi, math.pi), rng.uniform(1e-3, 0.6), rng.uniform(-1, 1), 0.05
        p = pose_from_paper(tm, tb, tr, d2)
        tm2, tb2, tr2, d22 = paper_from_pose(p)
        assert tb2 == pytest.approx(tb, abs=1e-12)
        assert math.remainder(tm2 - tm, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        # n = (sin tb cos tm, sin tb sin tm, cos tb) (docs/model.md)
        R = rotation_h(p.roll_rad, p.pitch_rad)
        n = (R[0][2], R[1][2], R[2][2])
        assert n == pytest.approx((math.sin(tb) * math.cos(tm), math.sin(tb) * math.sin(tm), math.cos(tb)), abs=1e-12)


def test_rotation_matches_rodrigues_of_the_paper():
    # R_h = I + i^ sin tb + i^2 (1 - cos tb), i = (-sin tm, cos tm, 0)
    rng = random.Random(2)
    for _ in range(100):
        tm, tb = rng.uniform(-3, 3), rng.uniform(0, 0.7)
        ix, iy = -math.sin(tm), math.cos(tm)
        K = ((0, 0, iy), (0, 0, -ix), (-iy, ix, 0))
        K2 = [[sum(K[r][k] * K[k][c] for k in range(3)) for c in range(3)] for r in range(3)]
        ref = [[(1.0 if r == c else 0.0) + K[r][c] * math.sin(tb) + K2[r][c] * (1 - math.cos(tb))
                for c in range(3)] for r in range(3)]
        p = pose_from_paper(tm, tb, 0.0, 0.05)
        R = rotation_h(p.roll_rad, p.pitch_rad)
        for r in range(3):
            assert R[r] == pytest.approx(ref[r], abs=1e-12)


def test_paper_s11_erratum(model):
    """docs/model.md erratum: s11 = cos tr (cos tb cos^2 tm + sin^2 tm) + cos tm sin tm sin tr (cos tb - 1)."""
    tm, tb, tr = 0.7, 0.3, 0.4
    T = transform(pose_from_paper(tm, tb, tr, 0.05))
    s11 = math.cos(tr) * (math.cos(tb) * math.cos(tm) ** 2 + math.sin(tm) ** 2) + \
        math.cos(tm) * math.sin(tm) * math.sin(tr) * (math.cos(tb) - 1)
    assert T[0][0] == pytest.approx(s11, abs=1e-12)
    # translation (a, b, c) = d2 (sin tb cos tm, sin tb sin tm, cos tb)
    assert (T[0][3], T[1][3], T[2][3]) == pytest.approx(
        (0.05 * math.sin(tb) * math.cos(tm), 0.05 * math.sin(tb) * math.sin(tm), 0.05 * math.cos(tb)), abs=1e-14)


def test_cable_topology_of_model_md(model):
    """Cable 1: P1-Q2, 2: P1-Q1, 3: P2-Q2, 4: P2-Q1."""
    p = 0.074
    assert model.geo.base == ((0, -p, -0.05), (0, -p, -0.05), (0, p, -0.05), (0, p, -0.05))
    assert model.geo.plat == ((p, 0, 0), (-p, 0, 0), (p, 0, 0), (-p, 0, 0))


def test_analytic_jacobian_matches_finite_differences(model):
    rng = random.Random(3)
    h = 1e-7
    for _ in range(200):
        x = _rand_pose(rng)
        J = jacobian(model.geo, x)
        for k in range(4):
            xp, xm = list(x), list(x)
            xp[k] += h
            xm[k] -= h
            Lp, Lm = cable_lengths(model.geo, Pose(*xp)), cable_lengths(model.geo, Pose(*xm))
            for i in range(4):
                assert J[i][k] == pytest.approx((Lp[i] - Lm[i]) / (2 * h), abs=2e-8)


def test_jacobian_at_exact_zero_tilt(model):
    J = jacobian(model.geo, Pose(0.0, 0.0, 0.3, 0.05))
    h = 1e-7
    for k in (0, 1):
        xp, xm = [0.0, 0.0, 0.3, 0.05], [0.0, 0.0, 0.3, 0.05]
        xp[k], xm[k] = h, -h
        Lp, Lm = cable_lengths(model.geo, Pose(*xp)), cable_lengths(model.geo, Pose(*xm))
        for i in range(4):
            assert J[i][k] == pytest.approx((Lp[i] - Lm[i]) / (2 * h), abs=1e-8)


def test_fk_ik_round_trip(model):
    rng = random.Random(4)
    worst = 0.0
    for _ in range(300):
        x = _rand_pose(rng, tilt=math.radians(35), yaw=math.radians(80))
        L = cable_lengths(model.geo, x)
        r = forward_kinematics(model.geo, L)
        L2 = cable_lengths(model.geo, r.pose)
        worst = max(worst, max(abs(a - b) for a, b in zip(L, L2)))
        assert r.pose == pytest.approx(x, abs=1e-8)
    assert worst <= 1e-9


def test_fk_rejects_mirror_root(model):
    # the mirror image of a valid pose through the base plane has the same cable lengths;
    # starting FK right at the mirror must still return the pose above the base
    x = Pose(0.05, -0.08, 0.2, 0.05)
    L = cable_lengths(model.geo, x)
    r = forward_kinematics(model.geo, L, guess=Pose(0.05, -0.08, 0.2, -0.15))
    assert r.pose.lift_m > 0
    assert all(q[2] > -model.d1_m for q in platform_points(model.geo, r.pose))
    assert r.pose == pytest.approx(x, abs=1e-8)


def test_fk_inconsistent_lengths_fail_clearly(model):
    with pytest.raises(FKError, match="inconsistent"):
        forward_kinematics(model.geo, [0.30, 0.05, 0.144, 0.144])
    with pytest.raises(FKError, match="positive"):
        forward_kinematics(model.geo, [0.1, -0.1, 0.1, 0.1])
    with pytest.raises(FKError):
        forward_kinematics(model.geo, [0.1, float("nan"), 0.1, 0.1])


def test_mirror_symmetry_at_theta_m_zero(model):
    """Tilting in the x-z plane (theta_m = 0, pure pitch) is mirrored by y -> -y: cables on P1
    and P2 with the same platform hole swap (1<->3, 2<->4), which are equal for pure pitch."""
    for tb in (0.05, 0.2, 0.3):
        L = cable_lengths(model.geo, pose_from_paper(0.0, tb, 0.0, 0.05))
        assert L[0] == pytest.approx(L[2], abs=1e-15)
        assert L[1] == pytest.approx(L[3], abs=1e-15)
        # and theta_m = pi gives the Q1/Q2 swap
        Lm = cable_lengths(model.geo, pose_from_paper(math.pi, tb, 0.0, 0.05))
        assert Lm[0] == pytest.approx(L[1], abs=1e-12)
        assert Lm[2] == pytest.approx(L[3], abs=1e-12)


def test_half_turn_under_pure_yaw(model):
    """Yaw by 180 deg swaps Q1 and Q2: lengths 1<->2 and 3<->4."""
    for yaw in (0.1, 0.4):
        a = cable_lengths(model.geo, Pose(0.0, 0.0, yaw, 0.05))
        b = cable_lengths(model.geo, Pose(0.0, 0.0, yaw + math.pi, 0.05))
        assert b == pytest.approx((a[1], a[0], a[3], a[2]), abs=1e-14)


def test_rest_length_rule_and_its_inverse():
    from controller.model.joint import rest_length_m, stretched_length_m
    # a 0.1 m cord of EA 4.7 kN under 47 N stretches by 1 % (Hooke, independent of the rule's form)
    assert abs(stretched_length_m(0.1, 47.0, 4700.0) - 0.101) < 1e-15
    assert abs(rest_length_m(0.101, 47.0, 4700.0) - 0.1) < 1e-15
    assert rest_length_m(0.1, -3.0, 4700.0) == 0.1      # slack: no stretch
