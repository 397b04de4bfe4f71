"""Random moves, inside and outside the workspace, run in-process on the simulated clock
(Controller.run_cycles) against the CiA 402 master and the simulated drives on a virtual bus.

Properties, checked on the recorded telemetry (the ring: every cycle) of each example:
- accepted moves (and retargets) never leave a limit along the executed trajectory: planned
  tilt/yaw/lift inside limits.*, measured pose inside them up to the tracking error, planned and
  measured tensions inside [tension_floor, tension_ceiling], planned lengths = IK of the planned
  pose, rest-length setpoints inside the workspace-derived range with per-cycle steps inside the
  velocity bound, torque feed-forward inside [0, ceiling * r / gear]; they end at their target
  and no fault occurs;
- rejected moves never move: submitted at rest, the commanded rest lengths and the planned pose
  stay exactly as they were; rejected as a retarget, the running move continues to its target.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sim_rig import sim_controller, wait

from controller.config import load_config
from controller.control import commands as C
from controller.model.kinematics import Pose, cable_lengths

D = math.radians
CFG0 = load_config()
LIM = CFG0.limits
MEAS_POSE_TOL_RAD = D(0.3)     # measured vs limit: the drives' tracking error at full speed
MEAS_LIFT_TOL_M = 0.3e-3
_chan = itertools.count()


# "default": config/joint.yaml; "tight": a narrow tension window (floor 12 N, ceiling 32 N) so
# that the planned-move check (sampled every trajectory.check_step) works near its limits and
# accepted moves graze them
VARIANTS = {"default": {}, "tight": {"tension_floor_n": 12.0, "tension_ceiling_n": 32.0}}


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def rig(request, tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzzmoves")
    lim = replace(CFG0.limits, **VARIANTS[request.param])
    c = replace(CFG0, limits=lim, telemetry=replace(CFG0.telemetry, postmortem_dir=str(d / "pm"), ring_s=40.0))
    with sim_controller(c, "fuzzmoves", boot_timeout_s=3.0) as (ctl, _, _m, _c):
        res = wait(ctl, ctl.submit(C.Pretension()))
        assert res.ok, res.error
        assert ctl.state.value == "READY"
        ctl.home_pose = tuple(ctl.planner.state.pose)
        ctl.variant = request.param
        yield ctl


def run_until(ctl, pred, max_cycles=20000):
    for _ in range(max_cycles):
        if pred():
            return
        ctl.run_cycles(1)
    raise AssertionError("condition never met")


def idle(ctl) -> bool:
    return ctl.state.value != "MOVING" and ctl.planner.mode == "idle" and ctl._pending is None


# ----------------------------------------------------------------------------- moves
def maybe(s):
    return st.one_of(st.none(), s)


TILT = LIM.max_tilt_rad
axis_moves = st.builds(
    C.Move,
    roll_rad=maybe(st.floats(-1.6 * TILT, 1.6 * TILT)),
    pitch_rad=maybe(st.floats(-1.6 * TILT, 1.6 * TILT)),
    yaw_rad=maybe(st.floats(1.5 * LIM.yaw_min_rad, 1.5 * LIM.yaw_max_rad)),
    lift_m=maybe(st.floats(LIM.lift_min_m - 0.01, LIM.lift_max_m + 0.01)),
    relative=st.booleans(),
    speed=st.floats(0.35, 1.0),
)
# targets on and around the tilt/yaw limits (absolute, auto-lift or a lift near its limits)
edge_moves = st.builds(
    lambda tilt, az, yaw, lift, speed: C.Move(roll_rad=-tilt * math.sin(az), pitch_rad=tilt * math.cos(az),
                                              yaw_rad=yaw, lift_m=lift, speed=speed),
    tilt=st.floats(0.85 * TILT, 1.05 * TILT),
    az=st.floats(-math.pi, math.pi),
    yaw=st.one_of(st.just(0.0), st.floats(0.9 * LIM.yaw_min_rad, 0.9 * LIM.yaw_max_rad),
                  st.sampled_from([LIM.yaw_min_rad, LIM.yaw_max_rad])),
    lift=maybe(st.floats(LIM.lift_min_m, LIM.lift_max_m)),
    speed=st.floats(0.35, 1.0),
)
moves = st.one_of(axis_moves, edge_moves)
# a step of the script: the move and how many cycles to run before the next step (0: until rest)
steps = st.lists(st.tuples(moves, st.one_of(st.just(0), st.integers(20, 400))), min_size=1, max_size=3)


def columns(ctl, count0: int) -> dict:
    snap = ctl.ring.snapshot(ctl.ring.count - count0)
    return {n: snap.column(n) for n in snap.columns}


def check_trajectory(ctl, cols: dict, what: str) -> dict:
    LIM = ctl.cfg.limits
    """Every recorded cycle against the limits; returns the worst margins (for the report)."""
    b = ctl.bounds
    n = len(cols["t_s"])
    worst = {"tilt_meas_over_rad": -math.inf, "tension_planned_max": 0.0, "tension_planned_min": math.inf,
             "tension_gap_max": 0.0}
    prev = None
    for r in range(n):
        assert cols["state"][r] in (4.0, 5.0), f"{what}: state code {cols['state'][r]} at row {r} (a fault?)"
        pr, pp, py, pl = (cols[f"planned_{k}"][r] for k in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m"))
        tilt = math.hypot(pr, pp)
        assert tilt <= LIM.max_tilt_rad + 1e-9, f"{what}: planned tilt {math.degrees(tilt):.4f} deg"
        assert LIM.yaw_min_rad - 1e-9 <= py <= LIM.yaw_max_rad + 1e-9, f"{what}: planned yaw {math.degrees(py)}"
        assert LIM.lift_min_m - 1e-9 <= pl <= LIM.lift_max_m + 1e-9, f"{what}: planned lift {pl}"
        mr, mp, my, ml = (cols[f"measured_{k}"][r] for k in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m"))
        assert not math.isnan(mr), f"{what}: no measured pose at row {r}"
        mt = math.hypot(mr, mp)
        worst["tilt_meas_over_rad"] = max(worst["tilt_meas_over_rad"], mt - LIM.max_tilt_rad)
        assert mt <= LIM.max_tilt_rad + MEAS_POSE_TOL_RAD, f"{what}: measured tilt {math.degrees(mt):.3f} deg"
        assert LIM.yaw_min_rad - MEAS_POSE_TOL_RAD <= my <= LIM.yaw_max_rad + MEAS_POSE_TOL_RAD, what
        assert LIM.lift_min_m - MEAS_LIFT_TOL_M <= ml <= LIM.lift_max_m + MEAS_LIFT_TOL_M, what
        L = cable_lengths(ctl.model.geo, Pose(pr, pp, py, pl))
        rest = []
        for i in range(4):
            c = i + 1
            tp = cols[f"tension_planned_{c}_N"][r]
            tm = cols[f"tension_meas_{c}_N"][r]
            worst["tension_planned_max"] = max(worst["tension_planned_max"], tp)
            worst["tension_planned_min"] = min(worst["tension_planned_min"], tp)
            worst["tension_gap_max"] = max(worst["tension_gap_max"], abs(tm - tp))
            assert LIM.tension_floor_n - 1e-6 <= tp <= LIM.tension_ceiling_n + 1e-6, \
                f"{what}: cable {c} planned tension {tp:.3f} N at row {r}"
            assert LIM.tension_floor_n <= tm <= LIM.tension_ceiling_n, \
                f"{what}: cable {c} measured tension {tm:.3f} N at row {r}"
            assert cols[f"length_planned_{c}_m"][r] == pytest.approx(L[i], abs=1e-9), f"{what}: cable {c} length"
            x = cols[f"rest_cmd_{c}_m"][r]
            assert b.rest_min_m[i] <= x <= b.rest_max_m[i], f"{what}: cable {c} rest setpoint {x}"
            tq = cols[f"torque_ff_{c}_Nm"][r]
            assert -1e-9 <= tq <= b.torque_max_nm[i], f"{what}: cable {c} torque {tq}"
            rest.append(x)
        if prev is not None:
            for i in range(4):
                assert abs(rest[i] - prev[i]) <= b.step_max_m[i], \
                    f"{what}: cable {i + 1} setpoint step {(rest[i] - prev[i]) * 1e6:.2f} um at row {r}"
        prev = rest
    return worst


def go_home(ctl) -> None:
    """Back to the pretension's pose (itself a validated move), at rest."""
    run_until(ctl, lambda: idle(ctl))
    h = ctl.home_pose
    if max(abs(a - b) for a, b in zip(ctl.planner.state.pose, h)) > 1e-9:
        res = wait(ctl, ctl.submit(C.Move(*h)))
        assert res.ok, res.error
        run_until(ctl, lambda: idle(ctl))
    ctl.run_cycles(25)
    assert ctl.state.value == "READY", ctl.history.active


@settings(max_examples=35, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(steps)
def test_random_moves_respect_every_limit_or_never_move(rig, script):
    ctl = rig
    assert ctl.state.value == "READY", ctl.history.active
    go_home(ctl)
    count0 = ctl.ring.count
    faults0 = len(ctl.history.snapshot())
    for k, (mv, gap) in enumerate(script):
        assert ctl.state.value in ("READY", "MOVING"), (k, ctl.history.active)
        at_rest = idle(ctl)
        rest0 = list(ctl._cmd_rest)
        pose0 = tuple(ctl.planner.state.pose)
        running_target = ctl.planner.target if ctl.planner.mode == "move" else None
        res = wait(ctl, ctl.submit(mv))
        what = f"step {k} {mv}"
        if res.ok:
            tgt = res.data["target"]
            assert math.hypot(tgt["roll_rad"], tgt["pitch_rad"]) <= LIM.max_tilt_rad + 1e-12, what
        elif at_rest:
            assert "refused" in res.error or "outside" in res.error, res.error
            c0 = ctl.ring.count
            ctl.run_cycles(30)
            cols = columns(ctl, c0)
            for i in range(4):
                col = cols[f"rest_cmd_{i + 1}_m"]
                assert all(x == rest0[i] for x in col), f"{what}: refused ({res.error}) but cable {i + 1} moved"
            assert tuple(ctl.planner.state.pose) == pose0, what
            assert ctl.state.value == "READY", what
        else:
            if running_target is not None and ctl.planner.mode == "move":
                assert ctl.planner.target == running_target, f"{what}: a refused retarget changed the move"
        if gap:
            ctl.run_cycles(gap)
        else:
            run_until(ctl, lambda: idle(ctl))
            if res.ok:
                fin = ctl.planner.state.pose
                t = res.data["target"]
                assert fin == pytest.approx((t["roll_rad"], t["pitch_rad"], t["yaw_rad"], t["lift_m"]), abs=1e-9), what
    run_until(ctl, lambda: idle(ctl))
    ctl.run_cycles(50)                       # settle: the measured pose must stay inside too
    assert len(ctl.history.snapshot()) == faults0, ctl.history.snapshot()[-1]
    check_trajectory(ctl, columns(ctl, count0), f"script {script}")


def test_both_outcomes_on_known_moves(rig):
    """Independent of what hypothesis generated: an accepted move keeps every limit along the
    executed trajectory and ends on target; a refused one never moves a cable."""
    ctl = rig
    go_home(ctl)
    count0 = ctl.ring.count
    res = wait(ctl, ctl.submit(C.Move(roll_rad=math.radians(4), pitch_rad=math.radians(-2))))
    assert res.ok, res.error
    run_until(ctl, lambda: idle(ctl))
    ctl.run_cycles(50)
    check_trajectory(ctl, columns(ctl, count0), "known accepted move")
    assert ctl.planner.state.pose[0] == pytest.approx(math.radians(4), abs=1e-9)
    rest0 = list(ctl._cmd_rest)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=math.radians(17), pitch_rad=math.radians(10))))
    assert not res.ok and "max_tilt" in res.error, res.error
    c0 = ctl.ring.count
    ctl.run_cycles(30)
    cols = columns(ctl, c0)
    for i in range(4):
        assert all(x == rest0[i] for x in cols[f"rest_cmd_{i + 1}_m"])
