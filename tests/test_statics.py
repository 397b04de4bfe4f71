"""Statics: the four equilibrium equations, virtual work, pretension, auto-lift, stability."""

from __future__ import annotations

import math
import random

import pytest

from controller.model.kinematics import Pose, jacobian, pose_from_paper
from controller.model.statics import (
    PretensionError,
    auto_lift,
    check_tensions,
    elastic_equilibrium,
    potential,
    potential_gradient,
    solve_free_length,
    solve_statics,
    stability,
    stiffness_matrix,
)


def _feasible_poses(model, rng, n):
    out = []
    while len(out) < n:
        th, az = rng.uniform(0, math.radians(18)), rng.uniform(-math.pi, math.pi)
        x = Pose(th * math.cos(az), th * math.sin(az), rng.uniform(-0.7, 0.7), rng.uniform(0.03, 0.07))
        r = solve_statics(model, x)
        if min(r.tensions_n) > 0 and r.condition < 1e3:
            out.append((x, r))
    return out


@pytest.mark.parametrize("variant", ["plain", "payload", "offset_com", "tilted_gravity", "all"])
def test_virtual_work(model, variant):
    """J^T T = -grad V to <= 1e-6 N over random feasible poses (docs/model.md's sign check)."""
    m = model
    if variant in ("payload", "all"):
        m = m.with_payload(0.8, 0.0)
    if variant in ("offset_com", "all"):
        m = m.with_payload(0.6, 0.045)
    if variant in ("tilted_gravity", "all"):
        m = m.with_gravity((2.5, -1.5, -9.4))
    rng = random.Random(hash(variant) & 0xFFFF)
    for x, r in _feasible_poses(m, rng, 80):
        J = jacobian(m.geo, x)
        gv = potential_gradient(m, x)
        for k in range(4):
            assert sum(J[i][k] * r.tensions_n[i] for i in range(4)) == pytest.approx(-gv[k], abs=1e-6)


def test_potential_gradient_is_the_gradient(model):
    m = model.with_payload(0.4, 0.03).with_gravity((1.0, 2.0, -9.5))
    rng = random.Random(7)
    h = 1e-6
    for _ in range(50):
        x = Pose(rng.uniform(-.3, .3), rng.uniform(-.3, .3), rng.uniform(-1, 1), rng.uniform(.03, .07))
        g = potential_gradient(m, x)
        for k in range(4):
            xp, xm = list(x), list(x)
            xp[k] += h
            xm[k] -= h
            assert g[k] == pytest.approx((potential(m, Pose(*xp)) - potential(m, Pose(*xm))) / (2 * h), abs=1e-7)


def test_wrong_sign_would_fail_virtual_work(model):
    """The test above can fail: flipping the sign of the spring force breaks it by newtons."""
    x = Pose(0.1, -0.05, 0.2, 0.05)
    r = solve_statics(model, x)
    J = jacobian(model.geo, x)
    gv = potential_gradient(model, x)
    fk = r.spring_force_n
    # lift row with the spring force sign flipped:
    lhs = sum(J[i][3] * r.tensions_n[i] for i in range(4))
    assert abs(lhs - (-(gv[3] + 2 * fk))) > 1.0


def test_home_pretension_exact(cfg, model):
    r = solve_statics(model, model.home)
    assert r.tensions_n == pytest.approx((23.5,) * 4, abs=1e-9)
    # l0 derived at load, not hard-coded: re-solving reproduces it
    assert cfg.joint.free_length_solved
    assert solve_free_length(model, model.home, 23.5) == pytest.approx(cfg.joint.free_length_m, abs=1e-12)
    assert r.spring_force_n == pytest.approx(model.spring_rate_n_per_m * (cfg.joint.free_length_m - 0.1))


def test_payload_does_not_resolve_l0(model):
    m = model.with_payload(0.5, 0.0)
    assert m.free_length_m == model.free_length_m
    r = solve_statics(m, m.home)
    assert min(r.tensions_n) < 23.5  # extra weight unloads the cables at the same lift


def test_min_tension_falls_with_lift_and_autolift(model):
    x = (0.08, -0.04, 0.1)
    prev = math.inf
    for lift in [0.03 + 0.004 * i for i in range(11)]:
        t = min(solve_statics(model, Pose(*x, lift)).tensions_n)
        assert t < prev
        prev = t
    lift = auto_lift(model, *x, 23.5, 0.03, 0.07)
    assert min(solve_statics(model, Pose(*x, lift)).tensions_n) == pytest.approx(23.5, abs=1e-8)
    # raising the pretension means lowering lift
    assert auto_lift(model, *x, 30.0, 0.03, 0.07) < lift
    assert auto_lift(model, 0, 0, 0, 23.5, 0.03, 0.07) == pytest.approx(0.05, abs=1e-10)


def test_autolift_unreachable(model):
    with pytest.raises(PretensionError, match="unreachable"):
        auto_lift(model, 0, 0, 0, 500.0, 0.03, 0.07)
    with pytest.raises(PretensionError, match="unreachable"):
        auto_lift(model, 0, 0, 0, 0.01, 0.03, 0.07)


def test_feasibility_verdict_names_cable(model, cfg):
    r = solve_statics(model, Pose(0.0, 0.3, 0.0, 0.069))
    lo, hi = min(r.tensions_n), max(r.tensions_n)
    v = check_tensions(r, lo + 0.5, 150.0)
    assert not v.ok and v.cable in (0, 2) and "cable" in v.reason and "floor" in v.reason
    v = check_tensions(r, 1.0, hi - 0.5)
    assert not v.ok and v.cable in (1, 3) and "ceiling" in v.reason
    assert check_tensions(solve_statics(model, model.home), 5, 150, 1e3).ok


def test_condition_guard_near_yaw_90(model):
    conds = [solve_statics(model, Pose(0, 0, math.radians(a), 0.05)).condition for a in (0, 45, 80, 89, 89.9)]
    assert conds == sorted(conds)
    assert conds[-1] > 1e3 > conds[0]
    v = check_tensions(solve_statics(model, Pose(0, 0, math.radians(89.9), 0.05)), 5, 150, 1e3)
    assert not v.ok and "condition" in v.reason


def test_fig6_trend(model):
    """theta_m = 0, theta_b 0 -> pi/10: cables 2 and 4 rise (convex), 1 and 3 fall."""
    tbs = [math.pi / 10 * i / 20 for i in range(21)]
    T = [solve_statics(model, pose_from_paper(0.0, tb, 0.0, 0.05)).tensions_n for tb in tbs]
    for i in range(1, 21):
        assert T[i][1] > T[i - 1][1] and T[i][3] > T[i - 1][3]
        assert T[i][0] < T[i - 1][0] and T[i][2] < T[i - 1][2]
    for i in range(1, 20):  # convex rise
        assert T[i + 1][1] - 2 * T[i][1] + T[i - 1][1] > 0


def test_fig5_periodic(model):
    """theta_b = pi/30, theta_m 0 -> 2 pi: tensions are 2 pi periodic and swap by symmetry."""
    def f(tm):
        return solve_statics(model, pose_from_paper(tm, math.pi / 30, 0.0, 0.05)).tensions_n

    assert f(0.0) == pytest.approx(f(2 * math.pi), abs=1e-9)
    assert f(0.3) == pytest.approx(f(0.3 + 2 * math.pi), abs=1e-9)
    a, b = f(0.4), f(0.4 + math.pi)  # half a turn swaps Q1 <-> Q2 and P1 <-> P2: 1<->4, 2<->3
    assert b == pytest.approx((a[3], a[2], a[1], a[0]), abs=1e-9)
    vals = [f(2 * math.pi * i / 36)[0] for i in range(36)]
    assert max(vals) - min(vals) > 1.0  # really varies


def test_fig7_pairs(model):
    """theta_b = 0, theta_r 0 -> pi/4: tensions pair up by symmetry (1 = 4, 2 = 3)."""
    for k in range(1, 10):
        T = solve_statics(model, Pose(0, 0, math.pi / 4 * k / 9, 0.05)).tensions_n
        assert T[0] == pytest.approx(T[3], abs=1e-9)
        assert T[1] == pytest.approx(T[2], abs=1e-9)
        assert abs(T[0] - T[1]) > 0.1


def test_stability_at_home_and_stiffness_symmetry(model):
    s = stability(model, model.home)
    assert s.stable and min(s.eigenvalues) > 0
    K = stiffness_matrix(model, Pose(0.1, 0.05, 0.2, 0.05))
    for r in range(4):
        for c in range(4):
            assert K[r][c] == pytest.approx(K[c][r], rel=1e-9, abs=1e-9)


def test_rigid_cables_tilt_negative_geometric_stiffness(model):
    """docs/model.md: with equal tensions tilt has negative geometric stiffness; the elastic cables
    are what make it stable. With nearly inextensible cords stiffness is dominated by E*A."""
    from dataclasses import replace
    soft = replace(model, axial_rigidity_n=(1e-3,) * 4)
    assert not stability(soft, model.home).stable
    assert stability(model, model.home).stable


def test_elastic_equilibrium_recovers_pose(model):
    x = Pose(0.07, -0.03, 0.15, 0.052)
    r = solve_statics(model, x)
    rest = [L / (1 + T / ea) for L, T, ea in zip(r.lengths_m, r.tensions_n, model.axial_rigidity_n)]
    pose, tens, _ = elastic_equilibrium(model, rest, model.home)
    assert pose == pytest.approx(x, abs=1e-8)
    assert tens == pytest.approx(r.tensions_n, abs=1e-5)


def test_stability_steps_is_stability_in_short_steps(model):
    """The loop's budgeted form gives exactly stability's verdict, eigenvalues and stiffness,
    in six steps (five yields)."""
    from dataclasses import replace

    from controller.model.statics import stability_steps
    for mdl, pose in ((model, model.home), (model, Pose(0.1, 0.05, 0.2, 0.05)),
                      (replace(model, axial_rigidity_n=(1e-3,) * 4), model.home)):
        gen = stability_steps(mdl, pose)
        yields = 0
        try:
            while True:
                next(gen)
                yields += 1
        except StopIteration as stop:
            st = stop.value
        ref = stability(mdl, pose)
        assert yields == 5
        assert st.stable == ref.stable and st.eigenvalues == ref.eigenvalues and st.stiffness == ref.stiffness
    assert not st.stable
