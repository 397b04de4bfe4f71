"""Each interlock as a pure decision."""

import math
from dataclasses import replace

import pytest

from controller.config import load_config, model_from_joint
from controller.control.interlocks import (
    MeasuredInput,
    auto_lift_target,
    check_measured,
    check_output,
    check_planned_move,
    estimate_pose,
    geometric_lengths,
    output_bounds,
    pretension_step,
    rest_length_compliance,
    rest_lengths,
    workspace_violation,
)
from controller.control.trajectory import MotionState, plan_offline, sample_poses
from controller.model.kinematics import Pose, cable_lengths, jacobian
from controller.model.statics import solve_statics

CFG = load_config()
LIM = CFG.limits
M = model_from_joint(CFG.joint)
NAMES = [c.name for c in CFG.joint.cables]
HOME = M.home
D = math.radians


def samples(target, start=HOME, speed=1.0):
    traj = plan_offline(CFG.trajectory, MotionState.at_rest(start), target, speed)
    return traj, sample_poses(traj, CFG.trajectory.check_step_s)


# ----------------------------------------------------------------------------- workspace
@pytest.mark.parametrize("pose,needle", [
    (Pose(D(19), 0, 0, 0.05), "tilt 19.00 deg exceeds limits.max_tilt 18.00 deg"),
    (Pose(D(13), D(13), 0, 0.05), "tilt 18.38 deg"),
    (Pose(0, 0, D(-46), 0.05), "yaw -46.00 deg below limits.yaw min -45.00 deg"),
    (Pose(0, 0, D(50), 0.05), "yaw 50.00 deg above limits.yaw max 45.00 deg"),
    (Pose(0, 0, 0, 0.029), "lift 29.00 mm below limits.lift min 30.00 mm"),
    (Pose(0, 0, 0, 0.071), "lift 71.00 mm above limits.lift max 70.00 mm"),
])
def test_workspace_violation_names_axis_value_limit(pose, needle):
    v = workspace_violation(pose, LIM)
    assert v is not None and needle in v.message


def test_workspace_inside():
    assert workspace_violation(Pose(D(12), D(-12), D(44), 0.069), LIM) is None
    assert workspace_violation(Pose(math.nan, 0, 0, 0.05), LIM) is not None


# ----------------------------------------------------------------------------- planned move
def test_planned_move_ok_and_tilt_refusal_with_time():
    _, s = samples(Pose(D(5), 0, 0, 0.05))
    assert check_planned_move(M, s, LIM, NAMES, stability_every_s=0.1) is None
    traj, s = samples(Pose(D(40), 0, 0, 0.05))
    v = check_planned_move(M, s, LIM, NAMES, stability_every_s=0.1)
    assert v.code == "workspace" and "limits.max_tilt 18.00 deg" in v.message
    assert 0 < v.time_s < traj.duration and f"at t={v.time_s:.3f} s of the move" in v.message


def test_planned_move_tension_refusal_names_cable():
    low = replace(LIM, tension_ceiling_n=26.0)
    _, s = samples(Pose(D(10), 0, 0, 0.05))
    v = check_planned_move(M, s, low, NAMES)
    assert v.code == "tension_high" and v.cable in (2, 3)
    assert f"cable {NAMES[v.cable]} tension" in v.message and "limits.tension_ceiling 26.00 N" in v.message
    high_floor = replace(LIM, tension_floor_n=21.0)
    v = check_planned_move(M, s, high_floor, NAMES)
    assert v.code == "tension_low" and v.cable in (0, 1) and "limits.tension_floor 21.00 N" in v.message


def test_planned_move_condition_and_lift():
    _, s = samples(Pose(0, 0, 0, 0.05))
    strict = replace(LIM, max_condition=2.0)
    v = check_planned_move(M, s, strict, NAMES)
    assert v.code == "ill_conditioned" and "limits.max_condition" in v.message and v.time_s == 0.0
    traj, s = samples(Pose(0, 0, 0, 0.0705))
    v = check_planned_move(M, s, LIM, NAMES)
    assert v.code == "workspace" and "lift" in v.message and v.time_s > 0


def test_planned_move_stability(monkeypatch):
    import controller.control.interlocks as il
    from controller.model.statics import Stability
    _, s = samples(Pose(D(5), 0, 0, 0.05))
    calls = []

    def fake(model, pose, t=None):   # statics.stability_steps: a generator returning the verdict
        calls.append(pose)
        yield
        return Stability(pose[0] < D(3), (-1.0 if pose[0] >= D(3) else 1.0,), [])
    monkeypatch.setattr(il, "stability_steps", fake)
    v = check_planned_move(M, s, LIM, NAMES, stability_every_s=0.1)
    assert v.code == "unstable" and "unstable" in v.message and v.time_s > 0
    assert len(calls) < len(s) / 5     # sampled more sparsely than the statics
    assert check_planned_move(M, s, LIM, NAMES, stability_every_s=None) is None


def test_auto_lift_target_keeps_min_tension_at_pretension():
    lift, v = auto_lift_target(M, D(8), 0, 0, CFG.joint.pretension_n, LIM)
    assert v is None and lift < HOME.lift_m
    t = solve_statics(M, Pose(D(8), 0, 0, lift)).tensions_n
    assert min(t) == pytest.approx(CFG.joint.pretension_n, abs=1e-6)
    lift, v = auto_lift_target(M, 0, 0, 0, 200.0, LIM)
    assert lift is None and "unreachable" in v.message


# ----------------------------------------------------------------------------- elastic, FK
def test_rest_geometric_roundtrip_and_fk():
    L = cable_lengths(M.geo, Pose(D(3), D(-1), D(2), 0.051))
    T = (20.0, 30.0, 25.0, 22.0)
    L0 = rest_lengths(L, T, M.axial_rigidity_n)
    assert L0[1] == pytest.approx(L[1] / (1 + 30.0 / 4700.0))
    back = geometric_lengths(L0, T, M.axial_rigidity_n)
    assert max(abs(a - b) for a, b in zip(back, L)) < 1e-15
    pose, resid = estimate_pose(M, back, HOME)
    assert abs(pose[0] - D(3)) < 1e-9 and resid < 1e-9
    pose, msg = estimate_pose(M, (0.1, 0.3, 0.1, 0.3), HOME)
    assert pose is None and "inconsistent" in msg


# ----------------------------------------------------------------------------- measured
def meas(**kw):
    m = MeasuredInput(tensions_n=[23.5] * 4, rest_m=[0.144] * 4, commanded_rest_m=[0.144] * 4,
                      drive_fault=[False] * 4, emcy=[None] * 4, heartbeat_ok=[True] * 4,
                      missed_tpdo=[0] * 4, node_ids=[1, 2, 3, 4], enabled=True, taut=True)
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def check(m):
    return check_measured(m, LIM, following_error_m=CFG.interlocks.following_error_m,
                          tpdo_timeout_cycles=CFG.interlocks.tpdo_timeout_cycles,
                          deadline_miss_limit=CFG.control.deadline_miss_limit,
                          fk_residual_m=CFG.interlocks.fk_residual_m, names=NAMES)


def test_measured_all_ok():
    assert check(meas()) is None


@pytest.mark.parametrize("kw,code,needle", [
    (dict(tensions_n=[23.5, 3.0, 23.5, 23.5]), "tension_low",
     "cable 2 measured tension 3.00 N below limits.tension_floor 5.00 N"),
    (dict(tensions_n=[23.5, 23.5, 160.0, 23.5]), "tension_high",
     "cable 3 measured tension 160.00 N above limits.tension_ceiling 150.00 N"),
    (dict(rest_m=[0.144, 0.144, 0.144, 0.1455]), "following_error",
     "cable 4 following error 1.500 mm beyond interlocks.following_error 1.000 mm"),
    (dict(drive_fault=[True, False, False, False]), "drive_fault", "drive 1 (cable 1) in CiA 402 Fault"),
    (dict(emcy=[None, "0x8611 following error", None, None]), "emcy", "drive 2 (cable 2) EMCY: 0x8611"),
    (dict(heartbeat_ok=[True, True, False, True]), "heartbeat_lost", "drive 3 (cable 3) heartbeat lost"),
    (dict(missed_tpdo=[0, 0, 0, 3]), "tpdo_timeout", "drive 4 (cable 4) missed 3 consecutive TPDOs"),
    (dict(consecutive_misses=5), "deadline_misses", "5 consecutive deadline misses"),
    (dict(fk_error="inconsistent cable lengths"), "fk_failed", "forward kinematics failed"),
    (dict(fk_residual_m=2e-4), "fk_failed", "residual 0.2000 mm above interlocks.fk_residual"),
])
def test_measured_each_interlock(kw, code, needle):
    out = check(meas(**kw))
    assert out is not None and len(out) == 1
    assert out[0].code == code and needle in out[0].message


def test_measured_gating():
    # drives off: no tension / following / fk checks, but drive health still checked
    assert check(meas(enabled=False, tensions_n=[0.0] * 4, rest_m=[0.2] * 4, fk_error="x")) is None
    assert check(meas(enabled=False, heartbeat_ok=[False] * 4)) is not None
    # not yet taut (pretension running): the floor does not apply, the ceiling does
    assert check(meas(taut=False, tensions_n=[1.0] * 4)) is None
    assert check(meas(taut=False, tensions_n=[151.0] * 4))[0].code == "tension_high"
    assert check(meas(missed_tpdo=[2, 0, 0, 0])) is None       # 2 < 3 cycles
    assert len(check(meas(tensions_n=[math.nan] * 4))) == 4    # NaN never passes


# ----------------------------------------------------------------------------- output
B = output_bounds(CFG, M, 1.0 / CFG.control.rate_hz)


def test_output_bounds_cover_workspace():
    for pose in (HOME, Pose(D(18), 0, 0, 0.03), Pose(0, D(-18), D(45), 0.07), Pose(D(-12), D(12), D(-45), 0.05)):
        L0 = rest_lengths(cable_lengths(M.geo, pose), [23.5] * 4, M.axial_rigidity_n)
        assert check_output(L0, L0, [0.235] * 4, B, NAMES) is None
    # the step bound allows a full-speed move on every axis
    J = jacobian(M.geo, HOME)
    v = [a.velocity for a in CFG.trajectory.axes]
    for i in range(4):
        assert B.step_max_m[i] >= sum(abs(J[i][k]) * v[k] for k in range(4)) / CFG.control.rate_hz


def test_output_violations():
    L0 = list(rest_lengths(cable_lengths(M.geo, HOME), [23.5] * 4, M.axial_rigidity_n))
    bad = L0.copy()
    bad[2] = 0.5
    v = check_output(bad, None, [0.2] * 4, B, NAMES)
    assert v.code == "output_check" and "cable 3 rest-length setpoint 500.000 mm outside" in v.message
    step = L0.copy()
    step[1] += 2 * B.step_max_m[1]
    v = check_output(step, L0, [0.2] * 4, B, NAMES)
    assert "cable 2 setpoint step" in v.message and "velocity limit" in v.message
    assert check_output(step, None, [0.2] * 4, B, NAMES) is None
    v = check_output(L0, L0, [0.2, 0.2, 0.2, 1.6], B, NAMES)
    assert "cable 4 torque offset 1.6000 N*m" in v.message and "tension ceiling" in v.message
    assert check_output(L0, L0, [0.2, -0.1, 0.2, 0.2], B, NAMES) is not None
    nanv = L0.copy()
    nanv[0] = math.nan
    assert check_output(nanv, L0, [0.2] * 4, B, NAMES) is not None


# ----------------------------------------------------------------------------- pretension
CMP = rest_length_compliance(M, HOME)
J3 = [jacobian(M.geo, HOME)[i][3] for i in range(4)]


def pstep(t, trims=(0.0,) * 4, lift=0.05, elapsed=0.0, **kw):
    args = dict(compliance_m_per_n=CMP, dlength_dlift=J3,
                max_trim_m=CFG.interlocks.pretension_max_trim_m, lift_min_m=LIM.lift_min_m,
                lift_max_m=LIM.lift_max_m, elapsed_s=elapsed,
                timeout_s=CFG.interlocks.pretension_timeout_s, names=NAMES)
    args.update(kw)
    return pretension_step(t, 23.5, 1.0, trims, lift, **args)


def test_compliance_inverts_the_elastic_response():
    from controller.model.statics import elastic_equilibrium
    res = solve_statics(M, HOME)
    L0 = [res.lengths_m[i] / (1 + res.tensions_n[i] / M.axial_rigidity_n[i]) for i in range(4)]
    want = [0.5, -0.3, 0.2, 0.1]                    # N
    dl = [sum(CMP[i][j] * want[j] for j in range(4)) for i in range(4)]
    t = elastic_equilibrium(M, [L0[i] + dl[i] for i in range(4)], HOME, tol=1e-12)[1]
    for i in range(4):
        assert t[i] - res.tensions_n[i] == pytest.approx(want[i], abs=0.02)


def test_pretension_done_within_tolerance():
    d = pstep([23.0, 24.4, 23.5, 22.6])
    assert d.done and d.failed is None and d.lift_m == 0.05


def test_pretension_common_mode_goes_to_lift():
    d = pstep([30.0] * 4)                         # all too tight -> raise the lift
    assert not d.done and d.failed is None and d.lift_m > 0.05
    assert max(abs(x) for x in d.trims_m) < 1e-12
    d = pstep([25.0, 23.5, 23.5, 23.5])
    assert sum(d.trims_m) == pytest.approx(0.0, abs=1e-15) and max(abs(x) for x in d.trims_m) > 1e-4


def test_pretension_converges_on_the_elastic_plant():
    from controller.model.statics import elastic_equilibrium
    res = solve_statics(M, HOME)
    L0 = [res.lengths_m[i] / (1 + res.tensions_n[i] / M.axial_rigidity_n[i]) for i in range(4)]
    off = [0.0, 0.0015, -0.0005, 0.0]              # unknown zero errors of the cables (m)
    trims, lift = (0.0,) * 4, 0.05
    for it in range(30):  # noqa: B007 (the count is checked after the loop)
        true = [L0[i] + off[i] + trims[i] + J3[i] * (lift - 0.05) for i in range(4)]
        t = elastic_equilibrium(M, true, HOME)[1]
        d = pstep(t, trims, lift)
        assert d.failed is None, d.failed
        if d.done:
            break
        trims, lift = d.trims_m, d.lift_m
    assert d.done and it < 10


def test_pretension_failures_name_the_cable():
    d = pstep([23.5, 23.5, 30.0, 23.5], max_trim_m=1e-4)
    assert d.failed and "needs a trim" in d.failed.message and "interlocks.pretension_max_trim" in d.failed.message
    assert d.failed.message.startswith(f"pretension failed: cable {NAMES[d.failed.cable]}")
    d = pstep([23.5, 30.0, 23.5, 23.5], elapsed=10.0)
    assert d.failed and "cable 2 at 30.00 N" in d.failed.message and "pretension_timeout" in d.failed.message
    d = pstep([60.0] * 4, lift=0.0699)
    assert d.failed and "outside limits.lift" in d.failed.message


def test_resetting_defers_drive_health_and_reset_blockers_name_the_cause():
    from controller.control.interlocks import MeasuredInput, check_measured, reset_blockers
    m = MeasuredInput(tensions_n=[23.5] * 4, rest_m=[0.144] * 4, commanded_rest_m=[0.144] * 4,
                      drive_fault=[False, True, False, False], emcy=[None, "EMCY 0x2310", None, None],
                      heartbeat_ok=[True, True, False, True], missed_tpdo=[0, 0, 0, 12],
                      node_ids=[1, 2, 3, 4])
    kw = dict(following_error_m=1e-3, tpdo_timeout_cycles=10, deadline_miss_limit=5, fk_residual_m=1e-6,
              names=["1", "2", "3", "4"])
    codes = {v.code for v in check_measured(m, LIM, **kw)}
    assert codes == {"drive_fault", "emcy", "heartbeat_lost", "tpdo_timeout"}
    m.resetting = True
    assert check_measured(m, LIM, **kw) is None
    assert reset_blockers(m, 10, kw["names"]) == [
        "drive 2 (cable 2) in CiA 402 Fault", "drive 3 (cable 3) heartbeat lost",
        "drive 4 (cable 4) missed 12 consecutive TPDOs (limit interlocks.tpdo_timeout_cycles 10)"]


def test_deadline_miss_limit_zero_counts_without_faulting():
    """0 (cdpsd --sim on a desktop): any number of consecutive misses is no violation; 1 faults at
    the first."""
    kw = dict(following_error_m=CFG.interlocks.following_error_m,
              tpdo_timeout_cycles=CFG.interlocks.tpdo_timeout_cycles,
              fk_residual_m=CFG.interlocks.fk_residual_m, names=NAMES)
    assert check_measured(meas(consecutive_misses=10**6), LIM, deadline_miss_limit=0, **kw) is None
    out = check_measured(meas(consecutive_misses=1), LIM, deadline_miss_limit=1, **kw)
    assert out is not None and [v.code for v in out] == ["deadline_misses"]


def test_pretension_leaves_the_yaw_like_pattern_alone():
    # drum readings +-1.3 N in the pattern + - - + (hole friction / reading bias at home: the
    # platform would turn instead of the tensions changing): no trim along it, and done
    from controller.control.interlocks import pretension_compliance
    C, P = pretension_compliance(M, HOME)
    yaw = [23.5 + 1.3 * s for s in (1, -1, -1, 1)]
    assert pstep(yaw).done is False                               # judged as it is read, it would chase it
    d = pstep(yaw, compliance_m_per_n=C, correctable=P)
    assert d.done and max(abs(x) for x in d.trims_m) == 0.0
    # a tilt-like error is still corrected, as with the full compliance
    tilt = [25.0, 23.5, 23.5, 22.0]
    d_full, d_soft = pstep(tilt), pstep(tilt, compliance_m_per_n=C, correctable=P)
    assert not d_soft.done and d_soft.trims_m == pytest.approx(d_full.trims_m, rel=0.05, abs=2e-6)
