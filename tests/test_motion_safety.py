"""Safety at the edges of motion (issue 11), on the real Controller with fake drives:
a move executes exactly the trajectory that was validated or is refused; stops brake inside
the workspace and the tension window; a joint outside the workspace has a way back; a long
stall is a fault; enable reads HOLDING; move ownership between clients.

The oracle of "the validated trajectory" is the spec of validation itself: the whole
trajectory ruckig computes offline from the start state the validation was handed, to the
target the reply announces, at the move's speed, sampled at k periods. The workspace and the
tension window are checked by closed forms (hypot of roll and pitch) and the statics solve,
independently of the controller's interlock code.
"""

import math
import random
from dataclasses import replace

import pytest
from fake_drives import FakeDrives

from controller.config import load_config, model_from_joint
from controller.control import commands as C
from controller.control.trajectory import plan_offline
from controller.model.statics import solve_statics
from controller.runtime.loop import Controller

D = math.radians


@pytest.fixture
def cfg(tmp_path):
    c = load_config()
    return replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm"), ring_s=5.0))


_made = []


@pytest.fixture(autouse=True)
def _shutdown_controllers():
    yield
    while _made:
        _made.pop().shutdown()


class Rig:
    """A pretensioned Controller whose validations and executed planner states are recorded."""

    def __init__(self, cfg):
        self.cfg = cfg
        model = model_from_joint(cfg.joint)
        self.model = model
        self.drives = FakeDrives(cfg, model)
        self.ctl = ctl = Controller(cfg, self.drives, realtime=False)
        _made.append(ctl)
        assert ctl.connect()
        ctl.run_cycles(2)
        self.validated = {}          # job id -> (start MotionState, target, speed)
        gen = ctl.validator.generator

        def recording(job):
            self.validated[job.job_id] = (job.start, job.target, job.speed)
            return gen(job)
        ctl.validator.generator = recording
        self.trace = []              # (move id, planner mode, MotionState) after each cycle

    def cycles(self, n):
        for _ in range(n):
            self.ctl.run_cycles(1)
            pl = self.ctl.planner
            self.trace.append((self.ctl._move["id"], pl.mode, pl.state))

    def wait(self, reply, max_cycles=20000):
        for _ in range(max_cycles):
            if reply.done():
                return reply.wait(0)
            self.cycles(1)
        raise AssertionError("no reply")

    def until(self, pred, max_cycles=40000):
        for _ in range(max_cycles):
            if pred():
                return
            self.cycles(1)
        raise AssertionError("condition never met")

    def pretension(self):
        res = self.wait(self.ctl.submit(C.Pretension()))
        assert res.ok, res.error
        self.trace.clear()


def _inside(cfg, model, pose):
    """The closed-form workspace and the statics tension window with the planning margin."""
    lim = cfg.limits
    tilt = math.hypot(pose[0], pose[1])
    assert tilt <= lim.max_tilt_rad + 1e-9, f"tilt {math.degrees(tilt):.4f} deg beyond max_tilt"
    assert lim.yaw_min_rad - 1e-9 <= pose[2] <= lim.yaw_max_rad + 1e-9
    assert lim.lift_min_m - 1e-9 <= pose[3] <= lim.lift_max_m + 1e-9
    t = solve_statics(model, pose).tensions_n
    lo, hi = lim.tension_floor_n + lim.planning_margin_n, lim.tension_ceiling_n - lim.planning_margin_n
    assert all(lo - 1e-6 <= x <= hi + 1e-6 for x in t), f"tensions {t} outside [{lo}, {hi}] at {pose}"


def _check_executed(rig, accepted):
    """Every executed 'move' sample equals the validated trajectory at k periods (<= 1e-9)."""
    dt = rig.ctl.period_s
    by_id, first_row = {}, {}
    for row, (mid, mode, st) in enumerate(rig.trace):
        by_id.setdefault(mid, []).append((mode, st))
        first_row.setdefault(mid, row)
    checked = 0
    for mid, (target, speed) in accepted.items():
        start, _, vspeed = rig.validated[mid]
        assert vspeed == speed
        plan = plan_offline(rig.cfg.trajectory, start, target, speed)
        samples = by_id.get(mid, [])
        # a move from rest may start after the cycle's plan phase: its first row is then t = 0
        k = -1 if samples and tuple(samples[0][1].pose) == tuple(start.pose) else 0
        if k == 0 and samples:
            # it starts exactly where it was validated from: the state executed the cycle before
            # its first sample is its validated start (a retarget one cycle late jumps back)
            first = first_row[mid]
            assert first > 0, f"move {mid} has no executed state before it"
            prev = rig.trace[first - 1][2]
            assert max(abs(a - b) for a, b in zip(prev.pose, start.pose)) <= 1e-9, \
                f"move {mid} started from {tuple(prev.pose)}, validated from {tuple(start.pose)}"
            assert max(abs(a - b) for a, b in zip(prev.velocity, start.velocity)) <= 1e-9
        for mode, st in samples:
            if mode != "move":
                break
            k += 1
            p, v, _ = plan.at_time(min(k * dt, plan.duration))
            assert max(abs(a - b) for a, b in zip(st.pose, p)) <= 1e-9, \
                f"move {mid} sample {k}: executed {tuple(st.pose)} != validated {p}"
            assert max(abs(a - b) for a, b in zip(st.velocity, v)) <= 1e-9
            checked += 1
    return checked


@pytest.mark.parametrize("late", [False, True])
def test_retargets_and_stops_at_every_cycle_offset_execute_the_validated_trajectory(cfg, late):
    """Property: random moves, a retarget and a stop at random cycle offsets (all offsets
    0..N covered) after a start; every executed sample equals the validated trajectory (or
    the retarget was refused) and stays inside the workspace and the tension window.
    ``late``: a retarget's validation is made to finish in its switch cycle itself (a loaded
    host), after that cycle's start phase: it used to start one cycle late, from a state it was
    not validated from."""
    rig = Rig(cfg)
    rig.pretension()
    ctl = rig.ctl
    rng = random.Random(11 + late)
    if late:
        held = []
        real_done, real_due = ctl._validated, ctl._move_due

        def hold(job):
            if job.switch_cycle is None:
                return real_done(job)
            held.append((job, job.result))
            job.result = None                 # not finished yet, for the start phase too

        def due():
            # the switch cycle's start phase runs first, then the held validation finishes
            real_due()
            for job, result in [h for h in held if ctl.cycle_count >= h[0].switch_cycle]:
                held.remove((job, result))
                job.result = result
                real_done(job)
        ctl._validated, ctl._move_due = hold, due
    accepted, refused, checked = {}, 0, 0
    offsets = list(range(0, 12)) * 2 + [rng.randrange(12, 300) for _ in range(36)]
    for case, off in enumerate(offsets):
        lim = cfg.limits.max_tilt_rad
        r = ctl.submit(C.Move(roll_rad=rng.uniform(-0.7, 0.7) * lim, pitch_rad=rng.uniform(-0.7, 0.7) * lim,
                              yaw_rad=D(rng.uniform(-20, 20)), speed=rng.choice((1.0, 0.6, 0.3))))
        # the first answer comes once validated; the retarget is sent `off` cycles after the start
        res = rig.wait(r)
        assert res.ok, res.error
        accepted[res.data["move_id"]] = (tuple(res.data["target"].values()), None)
        rig.cycles(off)
        sp = rng.choice((1.0, 0.5))
        r2 = ctl.submit(C.Move(roll_rad=rng.uniform(-0.7, 0.7) * lim, pitch_rad=rng.uniform(-0.7, 0.7) * lim,
                               speed=sp))
        if case >= 12 and case % 3 == 0:          # and a stop at another random offset
            rig.cycles(rng.randrange(0, 40))
            assert rig.wait(ctl.submit(C.Stop())).ok
        res2 = rig.wait(r2)
        if res2.ok:
            accepted[res2.data["move_id"]] = (tuple(res2.data["target"].values()), sp)
        else:
            refused += 1
            assert res2.error, "a refusal names its reason"
        rig.until(lambda: ctl.planner.mode == "idle" and not ctl._pending)
        assert ctl.state.value == "READY", ctl.state_reason
    for mid, (tgt, sp) in list(accepted.items()):
        accepted[mid] = (tgt, rig.validated[mid][2] if sp is None else sp)
    checked = _check_executed(rig, accepted)
    for _, _, st in rig.trace:
        _inside(cfg, rig.model, st.pose)
    assert checked > 5000 and len(accepted) > 40


def test_stops_of_full_speed_moves_to_the_tilt_limit_stay_inside_and_home_is_accepted(cfg):
    rig = Rig(cfg)
    rig.pretension()
    ctl = rig.ctl
    rng = random.Random(3)
    lim = cfg.limits.max_tilt_rad
    for _case in range(30):
        ang = rng.uniform(0, 2 * math.pi)
        r = ctl.submit(C.Move(roll_rad=lim * math.cos(ang), pitch_rad=lim * math.sin(ang), speed=1.0))
        res = rig.wait(r)
        if not res.ok:
            continue
        rig.cycles(rng.randrange(0, int(res.data["duration_s"] / ctl.period_s)))
        assert rig.wait(ctl.submit(C.Stop())).ok
        rig.until(lambda: ctl.planner.mode == "idle")
        assert ctl.state.value == "READY"
        home = rig.wait(ctl.submit(C.Move(roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0)))
        assert home.ok, home.error
        rig.until(lambda: ctl.planner.mode == "idle")
    for _, _, st in rig.trace:
        _inside(cfg, rig.model, st.pose)


def test_a_joint_outside_the_workspace_has_a_way_back(cfg):
    """Disabled and pushed beyond max_tilt by hand: pretension (a move home) is accepted, a move
    further out is refused with what to do."""
    rig = Rig(cfg)
    ctl = rig.ctl
    rig.pretension()
    lim = cfg.limits.max_tilt_rad
    # drive to the limit, then the hand pushes the platform 0.5 deg further (by the drives' rest
    # lengths: the fake joint is the equilibrium of its rest lengths)
    assert rig.wait(ctl.submit(C.Move(roll_rad=lim, pitch_rad=0.0))).ok
    rig.until(lambda: ctl.planner.mode == "idle")
    assert rig.wait(ctl.submit(C.Disable())).ok
    rig.until(lambda: rig.drives.target == "disabled" and ctl.state.value == "DISABLED")
    rig.cycles(5)
    out = (lim + D(1.0), 0.0, 0.0, ctl.planner.state.pose[3])
    res = solve_statics(rig.model, out)
    ea = rig.model.axial_rigidity_n
    rig.drives.rest = [res.lengths_m[i] / (1 + res.tensions_n[i] / ea[i]) for i in range(4)]
    rig.drives._solve()
    rig.cycles(5 + int(cfg.control.rate_hz / cfg.control.status_rate_hz))  # a status published since
    assert math.hypot(*ctl.status().pose_measured[:2]) > lim
    res = rig.wait(ctl.submit(C.Pretension()))
    assert res.ok, res.error
    assert ctl.state.value == "READY"
    # left outside (as a braking overshoot would leave it): a move back is accepted
    assert rig.wait(ctl.submit(C.Move(roll_rad=lim, pitch_rad=0.0))).ok
    rig.until(lambda: ctl.planner.mode == "idle")
    ctl.planner.reset((lim + D(0.3), 0.0, 0.0, ctl.planner.state.pose[3]))
    good = rig.wait(ctl.submit(C.Move(roll_rad=D(5), pitch_rad=0.0)))
    assert good.ok, good.error


def test_the_way_back_check_refuses_a_path_further_out_saying_what_to_do(cfg):
    from controller.control.interlocks import check_move
    from controller.control.validation import drain
    from controller.model.kinematics import Pose
    model = model_from_joint(cfg.joint)
    lim, lift = cfg.limits.max_tilt_rad, 0.045
    names = tuple(c.name for c in cfg.joint.cables)
    back = [(0.01 * k, Pose(lim + D(0.5) - D(0.2) * k, 0.0, 0.0, lift)) for k in range(6)]
    assert drain(check_move(model, back, back[-1][0], cfg.limits, names, None)) is None
    out = back[:2] + [(0.02, Pose(lim + D(0.45), 0.0, 0.0, lift))] + back[3:]
    v = drain(check_move(model, out, out[-1][0], cfg.limits, names, None))
    assert v is not None and "max_tilt" in v.message and "toward home" in v.message, v
    # once back inside, it must stay inside
    reout = back + [(0.06, Pose(lim + D(0.1), 0.0, 0.0, lift))]
    v = drain(check_move(model, reout, reout[-1][0], cfg.limits, names, None))
    assert v is not None and "max_tilt" in v.message and "t=0.060" in v.message, v
    # a move starting inside is checked as always
    inside = [(0.0, Pose(0.0, 0.0, 0.0, lift)), (0.01, Pose(lim + D(0.1), 0.0, 0.0, lift))]
    assert drain(check_move(model, inside, 0.01, cfg.limits, names, None)).message.startswith("tilt")


def test_a_long_stall_is_a_fault_naming_it_and_the_joint_is_not_jerked(cfg):
    rig = Rig(cfg)
    ctl = rig.ctl
    rig.pretension()
    assert rig.wait(ctl.submit(C.Move(roll_rad=D(12)))).ok
    rig.cycles(150)
    assert ctl.state.value == "MOVING"
    before = ctl.planner.state.pose
    ctl._now += 0.25                  # the process was stopped for 250 ms (SIGSTOP) between cycles
    rig.cycles(1)
    assert ctl.state.value == "FAULT"
    f = ctl.history.active
    assert f.code == "stall" and "250 ms" in f.cause and "control.max_stall" in f.cause, f
    # the planner does not continue from its old velocity: it holds where the drives held
    rig.cycles(3)
    assert ctl.planner.mode == "idle"
    assert max(abs(a - b) for a, b in zip(ctl.planner.state.pose, before)) < D(0.2)


def test_a_short_late_cycle_is_not_a_stall(cfg):
    rig = Rig(cfg)
    ctl = rig.ctl
    rig.pretension()
    ctl._now += 0.01
    rig.cycles(2)
    assert ctl.state.value == "READY"


def test_enable_reads_holding_and_stop_at_rest_says_so(cfg):
    rig = Rig(cfg)
    ctl = rig.ctl
    res = rig.wait(ctl.submit(C.Enable()))
    assert res.ok
    rig.cycles(2)
    assert ctl.status().state == "HOLDING"
    stop = rig.wait(ctl.submit(C.Stop()))
    assert stop.ok and stop.data["moving"] is False and "nothing" in stop.data["text"]
    assert rig.wait(ctl.submit(C.Disable())).ok
    rig.cycles(2)
    assert ctl.status().state == "DISABLED"


def test_a_move_from_another_client_is_refused_naming_the_owner_unless_replace(cfg):
    rig = Rig(cfg)
    ctl = rig.ctl
    rig.pretension()
    a = rig.wait(ctl.submit(C.Move(roll_rad=D(-10), speed=0.2, client="A")))
    assert a.ok
    rig.cycles(20)
    b = rig.wait(ctl.submit(C.Move(pitch_rad=D(-5), client="B")))
    assert not b.ok and "A" in b.error and f"move {a.data['move_id']}" in b.error and "--replace" in b.error
    assert ctl.planner.target[0] == pytest.approx(D(-10))
    # stop from anyone works
    assert rig.wait(ctl.submit(C.Stop())).ok
    rig.until(lambda: ctl.planner.mode == "idle")
    assert rig.wait(ctl.submit(C.Move(roll_rad=D(-10), speed=0.2, client="A"))).ok
    rig.cycles(20)
    b = rig.wait(ctl.submit(C.Move(pitch_rad=D(-5), client="B", replace=True)))
    assert b.ok, b.error
    # the owner itself retargets its own move without --replace
    c = rig.wait(ctl.submit(C.Move(pitch_rad=D(-3), client="B")))
    assert c.ok, c.error
