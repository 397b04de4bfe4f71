"""Online/offline ruckig planner in (roll, pitch, yaw, lift)."""

import math

import pytest

from controller.config import load_config
from controller.control.trajectory import MotionState, PlanError, Planner, plan_offline, sample_poses, scaled_limits
from controller.model.kinematics import Pose

CFG = load_config()
TR = CFG.trajectory
DT = 1.0 / CFG.control.rate_hz
HOME = Pose(0.0, 0.0, 0.0, 0.05)


def run(pl, n_max=100000):
    states = [pl.state]
    for _ in range(n_max):
        states.append(pl.step())
        if pl.mode == "idle":
            return states
    raise AssertionError("did not finish")


def test_move_lands_exactly_and_respects_limits():
    pl = Planner(TR, DT, HOME)
    target = Pose(math.radians(5), math.radians(-2), math.radians(3), 0.048)
    pl.set_target(target)
    states = run(pl)
    assert states[-1].pose == target and states[-1].at_rest_now
    for s in states:
        for k, ax in enumerate(TR.axes):
            assert abs(s.velocity[k]) <= ax.velocity * (1 + 1e-9)
            assert abs(s.acceleration[k]) <= ax.acceleration * (1 + 1e-9)
    # jerk from acceleration differences
    for a, b in zip(states, states[1:]):
        for k, ax in enumerate(TR.axes):
            assert abs(b.acceleration[k] - a.acceleration[k]) / DT <= ax.jerk * (1 + 1e-6)


def test_offline_matches_online():
    target = Pose(math.radians(5), 0.0, 0.0, 0.05)
    traj = plan_offline(TR, MotionState.at_rest(HOME), target)
    pl = Planner(TR, DT, HOME)
    pl.set_target(target)
    states = run(pl)
    assert abs(traj.duration - (len(states) - 1) * DT) <= DT
    for k in (10, 50, len(states) // 2):
        p = traj.at_time(k * DT)[0]
        assert max(abs(a - b) for a, b in zip(p, states[k].pose)) < 1e-9


def test_speed_scale_slows_the_move_and_still_brakes():
    target = Pose(math.radians(5), 0.0, 0.0, 0.05)
    d1 = plan_offline(TR, MotionState.at_rest(HOME), target, 1.0).duration
    d2 = plan_offline(TR, MotionState.at_rest(HOME), target, 0.5).duration
    assert 1.2 * d1 < d2 < 2.5 * d1
    v, a, j = scaled_limits(TR, 0.5)
    assert v[0] == pytest.approx(TR.roll.velocity * 0.5) and a[0] == pytest.approx(TR.roll.acceleration * 0.5)
    assert j[3] == pytest.approx(TR.lift.jerk * 0.5)
    # a slow retarget from a full-speed motion brakes in bounded time (with s^3 jerk scaling
    # ruckig returned ErrorTrajectoryDuration here: the soak found it)
    fast = plan_offline(TR, MotionState.at_rest(HOME), Pose(math.radians(15), 0.0, 0.0, 0.05), 1.0)
    mid = fast.at_time(fast.duration / 2)
    st = MotionState(Pose(*mid[0]), tuple(mid[1]), tuple(mid[2]))
    slow = plan_offline(TR, st, Pose(0.0, math.radians(5), 0.0, 0.05), 0.155)
    assert slow.duration < 20.0
    for bad in (0.0, -1.0, 1.5, math.nan, True):
        with pytest.raises(PlanError, match="speed"):
            scaled_limits(TR, bad)


def test_retarget_is_continuous_from_planned_state():
    pl = Planner(TR, DT, HOME)
    pl.set_target(Pose(math.radians(10), 0.0, 0.0, 0.05))
    for _ in range(100):
        pl.step()
    before = pl.state
    assert before.velocity[0] > 0.1
    pl.set_target(Pose(math.radians(-3), 0.0, 0.0, 0.05))
    after = pl.step()
    # no jump in position, velocity continuous, acceleration change bounded by jerk*dt
    assert abs(after.pose[0] - (before.pose[0] + before.velocity[0] * DT)) < 1e-4
    assert abs(after.velocity[0] - before.velocity[0]) <= TR.roll.acceleration * DT * 1.01
    assert abs(after.acceleration[0] - before.acceleration[0]) <= TR.roll.jerk * DT * 1.01
    states = run(pl)
    assert states[-1].pose[0] == pytest.approx(math.radians(-3))


def test_stop_brakes_jerk_limited_to_rest():
    pl = Planner(TR, DT, HOME)
    pl.set_target(Pose(math.radians(15), 0.0, 0.0, 0.05))
    for _ in range(120):
        pl.step()
    v0 = pl.state.velocity[0]
    assert v0 > 0.2
    prev = pl.state
    pl.stop()
    states = run(pl)
    end = states[-1]
    assert end.at_rest_now and pl.mode == "idle"
    assert end.pose[0] < math.radians(15)          # stopped short of the target
    # braking along the path: continuous, acceleration and jerk within twice the limits
    # (trajectory.Planner.stop), the speed never above the move's own limit
    for a, b in zip([prev] + states, states):
        assert abs(b.acceleration[0] - a.acceleration[0]) <= 2 * TR.roll.jerk * DT * 1.01
        assert abs(b.acceleration[0]) <= 2 * TR.roll.acceleration * 1.01
        assert abs(b.velocity[0]) <= TR.roll.velocity + 1e-12
    # and the poses are those of the move itself: roll only, between the start and the target
    assert all(s.pose[1] == s.pose[2] == 0.0 and prev.pose[0] <= s.pose[0] for s in states)
    # stops within twice the time a braking from v0 at the acceleration limit needs, plus jerk phases
    assert (len(states) - 1) * DT < 2 * (v0 / TR.roll.acceleration + 2 * TR.roll.acceleration / TR.roll.jerk)


def test_predicted_state_and_sampling():
    pl = Planner(TR, DT, HOME)
    target = Pose(math.radians(5), 0.0, 0.0, 0.05)
    pl.set_target(target)
    pl.step()
    pred = pl.predicted(20)
    for _ in range(20):
        pl.step()
    assert pred == pl.state            # exactly the state the steps reach
    traj = plan_offline(TR, MotionState.at_rest(HOME), target)
    s = sample_poses(traj, 0.01)
    assert s[0][0] == 0.0 and s[-1][0] == pytest.approx(traj.duration)
    assert s[-1][1][0] == pytest.approx(target[0])
    with pytest.raises(PlanError):
        plan_offline(TR, MotionState.at_rest(HOME), (0.0, math.nan, 0.0, 0.05))


def test_stops_at_random_times_of_moves_inside_the_tilt_limit_brake_inside_it():
    """Issue 11 defect 3: braking of a move whose every sample is inside limits.max_tilt stays
    inside it. The tilt is the rotation angle of R_h = expm(skew(roll, pitch, 0)), i.e.
    sqrt(roll^2 + pitch^2) (docs/model.md), computed here, not by the workspace code. 400 moves
    at full speed to the tilt limit, from rest and from moving states (retargets), stopped at a
    random cycle. Before: a velocity-interface stop at full limits overshot 4 of 400 (18.09 deg)."""
    import random
    lim = CFG.limits.max_tilt_rad
    rng = random.Random(11)
    period = 1.0 / CFG.control.rate_hz
    n_cases = n_stopped = 0
    worst = 0.0
    while n_cases < 400:
        a0 = rng.uniform(0, 2 * math.pi)
        start = MotionState.at_rest((0.0, 0.0, 0.0, CFG.joint.home_lift_m))
        if rng.random() < 0.5:                       # a retarget: start from a moving state
            pre = plan_offline(CFG.trajectory, start, (0.7 * lim * math.cos(a0), 0.7 * lim * math.sin(a0),
                                                       0.0, CFG.joint.home_lift_m))
            p, v, a = pre.at_time(rng.uniform(0.1, 0.9) * pre.duration)
            start = MotionState(Pose(*p), v, a)
        az = rng.uniform(0, 2 * math.pi)
        target = (lim * math.cos(az), lim * math.sin(az), 0.0, CFG.joint.home_lift_m)
        plan = plan_offline(CFG.trajectory, start, target)
        path = sample_poses(plan, period)
        if max(math.hypot(q[0], q[1]) for _, q in path) > lim + 1e-12:
            continue                                  # the move would be refused: not a case
        n_cases += 1
        pl = Planner(CFG.trajectory, period, start.pose)
        pl.state = start
        pl.follow(plan, target)
        for _ in range(rng.randrange(1, max(2, int(plan.duration / period)))):
            pl.step()
        pl.stop()
        n_stopped += pl.mode == "stop"
        for _ in range(200000):
            if pl.mode == "idle":
                break
            q = pl.step().pose
            worst = max(worst, math.hypot(q[0], q[1]))
        assert pl.mode == "idle"
    assert n_stopped > 200                            # most stops really braked (not ran to the end)
    assert worst <= lim + 1e-12, (math.degrees(worst), math.degrees(lim))
