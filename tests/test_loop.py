"""The control loop run without real time (run_cycles) against a fake drive set and against
the CiA 402 master + simulated drives on a python-can virtual bus."""

import math
import os
from dataclasses import replace

import pytest
from fake_drives import FakeDrives
from sim_rig import sim_controller

from controller.config import load_config, model_from_joint
from controller.control import commands as C
from controller.model.kinematics import forward_kinematics
from controller.runtime.loop import Controller
from controller.runtime.telemetry import read_csv

D = math.radians


@pytest.fixture
def cfg(tmp_path):
    c = load_config()
    return replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm"), ring_s=20.0))


_made = []


@pytest.fixture(autouse=True)
def _shutdown_controllers():
    yield
    while _made:
        _made.pop().shutdown()


def make(cfg, **kw):
    model = model_from_joint(cfg.joint)
    drives = FakeDrives(cfg, model, **kw)
    ctl = Controller(cfg, drives, realtime=False)
    _made.append(ctl)
    assert ctl.connect()
    ctl.run_cycles(2)
    assert ctl.state.value == "DISABLED"
    return ctl, drives


def wait(ctl, reply, max_cycles=5000):
    for _ in range(max_cycles):
        if reply.done():
            return reply.wait(0)
        ctl.run_cycles(1)
    raise AssertionError("no reply")


def run_until(ctl, pred, max_cycles=20000):
    for _ in range(max_cycles):
        if pred():
            return
        ctl.run_cycles(1)
    raise AssertionError("condition never met")


def pretension(ctl):
    r = ctl.submit(C.Pretension())
    res = wait(ctl, r)
    assert res.ok, res.error
    assert ctl.state.value == "READY" and ctl.pretensioned
    return res


def test_move_refused_before_pretension_and_pretension_then_move(cfg):
    ctl, dr = make(cfg)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(5))))
    assert not res.ok and "cdpsctl pretension" in res.error
    res = pretension(ctl)
    assert all(abs(t - 23.5) <= 1.0 for t in res.data["tensions_n"])
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(5))))
    assert res.ok, res.error
    assert ctl.state.value == "MOVING" and res.data["duration_s"] > 0.1
    run_until(ctl, lambda: ctl.state.value == "READY")
    st = ctl.status()
    assert st.move["result"] == "arrived" and not st.move["active"]
    # measured by FK on the reported positions (L0 (1 + T/EA))
    assert abs(st.pose_measured[0] - D(5)) < D(0.05)
    assert st.pose_planned[0] == pytest.approx(D(5))
    # auto-lift: min tension stays at the pretension
    assert min(st.tensions_planned_n) == pytest.approx(23.5, abs=1e-6)
    assert st.pose_planned[3] < 0.05
    d = st.to_dict()
    assert d["state"] == "READY" and set(d["pose_measured"]) == {"roll_rad", "pitch_rad", "yaw_rad", "lift_m"}
    assert len(d["tensions_measured_n"]) == 4 and d["faults"] == []


def test_refusals_name_the_limit(cfg):
    ctl, dr = make(cfg)
    pretension(ctl)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(40))))
    assert not res.ok and "limits.max_tilt 18.00 deg" in res.error and "tilt 40.00 deg" in res.error
    res = wait(ctl, ctl.submit(C.Move(lift_m=0.08)))
    assert not res.ok and "limits.lift max 70.00 mm" in res.error
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(5), speed=1.5)))
    assert not res.ok and "speed" in res.error
    # a tension limit along the move, with the time
    ctl2, _ = make(replace(cfg, limits=replace(cfg.limits, tension_ceiling_n=30.0)))
    pretension(ctl2)
    res = wait(ctl2, ctl2.submit(C.Move(roll_rad=D(12))))
    assert not res.ok and "limits.tension_ceiling 30.00 N" in res.error and "at t=" in res.error
    assert ctl2.state.value == "READY" and ctl2.planner.mode == "idle"


def test_stop_mid_move_and_retarget(cfg):
    ctl, dr = make(cfg)
    pretension(ctl)
    assert wait(ctl, ctl.submit(C.Move(roll_rad=D(15)))).ok
    ctl.run_cycles(150)
    assert ctl.state.value == "MOVING"
    res = wait(ctl, ctl.submit(C.Stop()))
    assert res.ok
    run_until(ctl, lambda: ctl.state.value == "READY")
    roll = ctl.status().pose_planned[0]
    assert D(1) < roll < D(15) and ctl.status().move["result"] == "stopped"
    # retarget while moving: starts from the planned state, ends at the new target
    assert wait(ctl, ctl.submit(C.Move(pitch_rad=D(8)))).ok
    ctl.run_cycles(100)
    r = ctl.submit(C.Move(pitch_rad=D(-4)))
    res = wait(ctl, r)
    assert res.ok, res.error
    run_until(ctl, lambda: ctl.state.value == "READY")
    assert ctl.status().pose_planned[1] == pytest.approx(D(-4))
    # every step that left the process respected the output bounds
    steps = [max(abs(a - b) for a, b in zip(s1[1], s0[1])) for s0, s1 in zip(dr.sent, dr.sent[1:])
             if s0[3] == s1[3] == "enabled"]
    assert max(steps) <= max(ctl.bounds.step_max_m)


def test_relative_move_and_disable(cfg):
    ctl, dr = make(cfg)
    pretension(ctl)
    assert wait(ctl, ctl.submit(C.Move(yaw_rad=D(3)))).ok
    run_until(ctl, lambda: ctl.state.value == "READY")
    assert wait(ctl, ctl.submit(C.Move(yaw_rad=D(2), relative=True))).ok
    run_until(ctl, lambda: ctl.state.value == "READY")
    assert ctl.status().pose_planned[2] == pytest.approx(D(5))
    res = wait(ctl, ctl.submit(C.Disable()))
    assert res.ok and ctl.state.value == "DISABLED" and not ctl.pretensioned
    res = wait(ctl, ctl.submit(C.Move(yaw_rad=0.0)))
    assert not res.ok and "pretension" in res.error


def test_pretension_trims_an_offset_cable_and_fails_naming_it(cfg):
    ctl, dr = make(cfg, zero_offset_m=(0.0, 0.002, 0.0, 0.0))
    res = pretension(ctl)
    assert all(abs(t - 23.5) <= 1.0 for t in res.data["tensions_n"])
    assert abs(res.data["trims_m"][1]) > 1e-4
    ctl2, _ = make(replace(cfg, interlocks=replace(cfg.interlocks, pretension_max_trim_m=1e-4)),
                   zero_offset_m=(0.0, 0.0, 0.0, -0.004))
    r = wait(ctl2, ctl2.submit(C.Pretension()))
    assert not r.ok and ctl2.state.value == "DISABLED", r
    assert "needs a trim of" in r.error and "interlocks.pretension_max_trim 0.10 mm" in r.error, r.error
    # one cable's zero error is, as tensions see it, a twist of the platform (+ - - + on cables
    # 1..4, which pretension leaves alone: 7x softer, friction noise) plus a correctable part; the
    # failure names the cable of the largest correctable error: the one whose measured tension is
    # furthest from the target (here cable 1, the diagonal of the offset cable 4)
    measured = ctl2.status().tensions_measured_n
    far = max(range(4), key=lambda i: abs(measured[i] - 23.5))
    assert f"cable {ctl2.names[far]} needs a trim" in r.error, (r.error, measured)


def test_pretension_lift_correction_is_validated_and_its_refusal_named(cfg):
    """Issue 11 defect 8: a 1.5 kg payload 100 mm above o lowers the home tension to 18.2 N (the
    statics, below), so pretension corrects the lift downward; with a 22 N tension ceiling that
    correction (to ~45 mm, 23.5 N) must be refused before it moves, naming the correction and the
    limit. Before: the correction was executed unvalidated and the cables rose above the ceiling."""
    from controller.model.joint import Payload
    from controller.model.kinematics import Pose
    from controller.model.statics import solve_statics
    c = replace(cfg, joint=replace(cfg.joint, payload=Payload(1.5, 0.100)),
                limits=replace(cfg.limits, tension_ceiling_n=22.0))
    home = solve_statics(model_from_joint(c.joint), Pose(0.0, 0.0, 0.0, c.joint.home_lift_m)).tensions_n
    assert all(17.0 < t < 19.0 for t in home)          # the approach home itself stays inside
    ctl, dr = make(c)
    r = ctl.submit(C.Pretension())
    peak = 0.0
    for _ in range(20000):
        if r.done():
            break
        ctl.run_cycles(1)
        peak = max(peak, max(dr.tens))
    res = r.wait(0)
    assert not res.ok
    assert "lift correction to" in res.error and "refused" in res.error, res.error
    assert "limits.tension_ceiling 22.00 N" in res.error, res.error
    assert peak < 22.0 - 1.0 and abs(dr.pose.lift_m - c.joint.home_lift_m) < 1e-6   # it never moved
    assert ctl.state.value != "FAULT" and not ctl.pretensioned


@pytest.mark.parametrize("inject,code,cls", [
    (lambda d: d.spike.__setitem__(2, 200.0), "tension_high", "hard"),
    (lambda d: d.missing_tpdo.__setitem__(1, True), "tpdo_timeout", "hard"),
    (lambda d: d.hb_lost.__setitem__(3, True), "heartbeat_lost", "hard"),
    (lambda d: d.emcy(0), "emcy", "hard"),
    (lambda d: d.stall.__setitem__(0, True), "following_error", "hard"),
])
def test_faults_detected_while_moving(cfg, inject, code, cls):
    ctl, dr = make(cfg)
    pretension(ctl)
    assert wait(ctl, ctl.submit(C.Move(roll_rad=D(10)))).ok
    ctl.run_cycles(50)
    inject(dr)
    run_until(ctl, lambda: ctl.state.value == "FAULT", 2000)
    st = ctl.status()
    codes = [f.code for f in st.faults]
    assert code in codes
    f = st.faults[0]
    assert f.cls.value == cls and f.state == "MOVING"
    if cls == "hard":
        assert dr.target == "quick_stop"
        held = dr.sent[-1][1]
        ctl.run_cycles(20)
        assert dr.sent[-1][1] == held           # the last safe setpoint is held
    # refusals in FAULT; the fault does not clear itself
    assert not wait(ctl, ctl.submit(C.Move(roll_rad=0.0))).ok
    ctl.run_cycles(300)
    ctl.drain_workers()
    ctl.run_cycles(2)
    st = ctl.status()
    assert st.state == "FAULT"
    pm = st.faults[0].postmortem
    assert pm and os.path.exists(pm)
    meta, cols = read_csv(pm)
    assert meta["fault"] == f.code and len(cols["t_s"]) > 100
    # reset -> DISABLED; clear the fake's fault; pretension brings it back
    for lst in (dr.spike, ):
        lst[2] = 0.0
    dr.missing_tpdo[1] = dr.hb_lost[3] = dr.stall[0] = False
    assert wait(ctl, ctl.submit(C.Reset())).ok and ctl.state.value == "DISABLED"
    pretension(ctl)


def test_soft_fault_deadline_misses_holds_with_tension(cfg):
    ctl, dr = make(cfg)
    pretension(ctl)
    assert wait(ctl, ctl.submit(C.Move(roll_rad=D(10)))).ok
    ctl.run_cycles(50)
    for _ in range(cfg.control.deadline_miss_limit):
        ctl._account(0.0, 1.0)             # cycles that overran their deadline
    ctl.run_cycles(1)
    assert ctl.state.value == "FAULT" and ctl.history.active.code == "deadline_misses"
    assert ctl.history.active.cls.value == "soft"
    assert dr.target == "enabled" and ctl.planner.mode == "stop"
    run_until(ctl, lambda: ctl.planner.mode == "idle")
    assert min(ctl.status().tensions_measured_n) > cfg.limits.tension_floor_n


def test_output_check_holds_last_safe_setpoint(cfg):
    ctl, dr = make(cfg)
    pretension(ctl)
    safe = list(ctl._last_safe)
    ctl.trims[0] += 0.01                    # a corrupted trim: a 10 mm step
    ctl.run_cycles(1)
    assert ctl.state.value == "FAULT" and ctl.history.active.code == "output_check"
    assert "cable 1" in ctl.history.active.cause
    assert all(abs(a - b) < 1e-6 for a, b in zip(dr.sent[-1][1], safe))


def test_record_and_queue_bounds(cfg, tmp_path):
    ctl, dr = make(cfg)
    ctl.run_cycles(100)
    p = str(tmp_path / "rec.csv")
    res = wait(ctl, ctl.submit(C.Record(0.1, p)))
    ctl.drain_workers()
    ctl.run_cycles(1)
    assert res.ok and res.data["rows"] == 50
    meta, cols = read_csv(p)
    assert "tension_meas_1_N [N]" in meta["units"] and len(cols["t_s"]) == 50
    assert not wait(ctl, ctl.submit(C.Record(1000.0, p))).ok
    bad = ctl.submit(C.Move(roll_rad=math.inf))
    assert bad.done() and "finite" in bad.wait(0).error
    replies = [ctl.submit(C.Stop()) for _ in range(cfg.control.command_queue + 3)]
    full = [r for r in replies if r.done()]
    assert len(full) == 3 and "queue full" in full[0].wait(0).error
    assert full[0].wait(0).code == "busy" and bad.wait(0).code == "bad_request"


def test_rate_refused_by_bus_budget(cfg):
    c = replace(cfg, control=replace(cfg.control, rate_hz=2000.0, busy_wait_s=1e-4, status_rate_hz=50.0))
    ctl = Controller(c, FakeDrives(c, model_from_joint(c.joint)), realtime=False)
    _made.append(ctl)
    assert not ctl.connect()
    assert ctl.state.value == "FAULT" and ctl.history.active.code == "rate_refused"
    assert "2000 Hz" in ctl.history.active.cause and "bus.load_ceiling" in ctl.history.active.cause


# ============================================================================ master + sim
import itertools  # noqa: E402

_chan = itertools.count()


@pytest.fixture
def sim_rig(cfg):
    with sim_controller(cfg, "loop") as (ctl, sim, master, _):
        yield ctl, sim, master


def test_sim_pretension_move_5deg_lands_by_fk_on_reported_positions(sim_rig):
    ctl, sim, master = sim_rig
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(5))))
    assert not res.ok and "cdpsctl pretension" in res.error
    res = pretension(ctl)
    assert all(abs(t - 23.5) <= 1.0 for t in res.data["tensions_n"]), res.data
    assert all(fb.state == "Operation enabled" for fb in master.feedback)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(5))))
    assert res.ok, res.error
    run_until(ctl, lambda: ctl.state.value == "READY")
    ctl.run_cycles(150)                       # settle (drives' 20 Hz position loop)
    # FK on the drives' reported positions (rest length + tension from torque actual)
    L = [fb.rest_length_m * (1 + max(fb.tension_n, 0) / ea)
         for fb, ea in zip(master.feedback, ctl.ea)]
    pose = forward_kinematics(ctl.model.geo, L, ctl.model.home).pose
    print("pretension", res.data, "roll by FK", math.degrees(pose.roll_rad))
    assert abs(math.degrees(pose.roll_rad) - 5.0) < 0.05, math.degrees(pose.roll_rad)
    st = ctl.status()
    assert abs(math.degrees(st.pose_measured[0]) - 5.0) < 0.05
    assert min(st.tensions_measured_n) > ctl.cfg.limits.tension_floor_n
    assert st.faults == ()


def test_sim_stop_mid_move_refusal_and_snap_fault(sim_rig):
    ctl, sim, master = sim_rig
    pretension(ctl)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(40))))
    assert not res.ok and "limits.max_tilt 18.00 deg" in res.error
    assert wait(ctl, ctl.submit(C.Move(pitch_rad=D(12)))).ok
    ctl.run_cycles(120)
    assert ctl.state.value == "MOVING"
    assert wait(ctl, ctl.submit(C.Stop())).ok
    run_until(ctl, lambda: ctl.state.value == "READY")
    pitch = ctl.status().pose_planned[1]
    assert D(1) < pitch < D(12) and ctl.status().move["result"] == "stopped"
    # a cable snaps: slack-floor interlock, hard fault (quick stop), cable named
    assert "snap" in sim.faults.inject("snap", master.feedback[2].node_id)
    run_until(ctl, lambda: ctl.state.value == "FAULT", 500)
    f = ctl.history.active
    assert f.code == "tension_low" and f.cable == "3" and f.cls.value == "hard"
    ctl.run_cycles(50)
    # the quick stop is both requested and reached: every drive, the snapped cable's too (its
    # drive is healthy), is in CiA 402 Quick stop active
    assert master.power_state().target == "quick_stop"
    assert [fb.state for fb in master.feedback] == ["Quick stop active"] * 4, [fb.state for fb in master.feedback]


def test_sim_emcy_fault_reset_waits_for_drives_then_pretension_recovers(sim_rig):
    """Reset closes the episode only once the faulted drive has left CiA 402 Fault; the
    EMCY 0x0000 that ends the error is no new fault; pretension brings the joint back."""
    ctl, sim, master = sim_rig
    pretension(ctl)
    node = master.feedback[1].node_id
    assert "emcy" in sim.faults.inject("emcy", node)
    run_until(ctl, lambda: ctl.state.value == "FAULT", 500)
    assert ctl.history.active.drive == node
    r = ctl.submit(C.Reset())
    ctl.run_cycles(1)
    assert ctl.state.value == "FAULT"  # not before the drive has left Fault
    res = wait(ctl, r)
    assert res.ok, res.error
    assert ctl.state.value == "DISABLED" and ctl.history.active is None
    ctl.run_cycles(100)
    assert ctl.state.value == "DISABLED", ctl.history.active
    pretension(ctl)
    assert ctl.state.value == "READY"


def test_sim_reset_waits_for_a_lost_heartbeat_and_names_it(sim_rig):
    """A reset while a cause is still present (heartbeat lost) does not close the episode:
    it fails naming the drive; once the heartbeat is back, reset succeeds and stays DISABLED."""
    ctl, sim, master = sim_rig
    pretension(ctl)
    node = master.feedback[1].node_id
    assert "heartbeat_stop" in sim.faults.inject("heartbeat_stop", node)
    run_until(ctl, lambda: ctl.state.value == "FAULT", 2000)
    assert ctl.history.active.code == "heartbeat_lost"
    res = wait(ctl, ctl.submit(C.Reset()), 5000)
    assert not res.ok and f"drive {node} (cable 2) heartbeat lost" in res.error and ctl.state.value == "FAULT"
    assert "cleared" in sim.faults.clear()
    res = wait(ctl, ctl.submit(C.Reset()), 5000)
    assert res.ok, res.error
    ctl.run_cycles(200)
    assert ctl.state.value == "DISABLED", ctl.history.active


def test_reset_refused_outside_fault(cfg):
    ctl, drives = make(cfg)
    res = wait(ctl, ctl.submit(C.Reset()))
    assert not res.ok and "only for the FAULT state" in res.error


def test_abandoned_move_never_starts(cfg):
    """A move whose requester gave up (API deadline) before it started is dropped, not started."""
    ctl, drives = make(cfg)
    pretension(ctl)
    before = ctl.status().pose_planned
    r = ctl.submit(C.Move(roll_rad=D(5)))
    assert r.abandon("move abandoned: test")
    ctl.run_cycles(400)
    assert ctl.state.value == "READY"
    assert ctl.status().pose_planned == pytest.approx(before, abs=1e-12)
    assert not r.wait(0).ok and "abandoned" in r.wait(0).error
    # a move that is not abandoned still runs
    assert wait(ctl, ctl.submit(C.Move(roll_rad=D(5)))).ok


# ============================================================================ real thread
def test_real_time_thread_with_fake_drives(cfg):
    import time as _t
    # without SCHED_FIFO on a loaded test host consecutive misses may happen: not under test here
    cfg = replace(cfg, control=replace(cfg.control, deadline_miss_limit=1000))
    drives = FakeDrives(cfg, model_from_joint(cfg.joint))
    ctl = Controller(cfg, drives, realtime=False)
    ctl.start()
    try:
        assert ctl.wait_state({"DISABLED", "FAULT"}, 5.0) == "DISABLED"
        res = ctl.submit(C.Pretension()).wait(10.0)
        assert res is not None and res.ok, res
        res = ctl.submit(C.Move(roll_rad=D(5))).wait(5.0)
        assert res is not None and res.ok, res
        end = _t.monotonic() + 5.0
        while ctl.status().state != "READY" and _t.monotonic() < end:
            _t.sleep(0.01)
        st = ctl.status()
        assert st.state == "READY" and abs(st.pose_measured[0] - D(5)) < D(0.05), st.faults
        assert ctl.cycle_count > 100 and st.cycle.rate_hz == 500.0 and "real-time settings off" in ctl.realtime_text
    finally:
        assert ctl.shutdown(5.0)
    assert drives.closed and drives.target == "disabled" and ctl.state.value == "OFF"


def test_connect_failure_stays_fault(cfg):
    class Broken(FakeDrives):
        def start(self):
            from drivers.base import DriveError
            raise DriveError("node 3: no boot-up within 3 s", node_id=3, step="boot")
    ctl = Controller(cfg, Broken(cfg, model_from_joint(cfg.joint)), realtime=False)
    ctl.start()
    assert ctl.wait_state({"FAULT"}, 5.0) == "FAULT"
    assert ctl.shutdown(5.0)
    f = ctl.history.active
    assert ctl.state.value == "FAULT" and f.code == "connect_failed" and f.drive == 3
    assert "no boot-up" in f.cause and f.cls.value == "disable"


def test_realtime_settings_never_crash():
    import gc

    from controller.config import RealtimeConfig
    from controller.runtime.rt import apply_realtime, gc_frozen
    rs = apply_realtime(RealtimeConfig(sched_fifo_priority=0, lock_memory=False, cpus=(999,),
                                       cpu_wakeup_latency_s=None))
    assert "not permitted" in rs.text and "cpus [999]" in rs.text and "wake-up" not in rs.text
    rs.close()
    assert rs.latency_fd is None
    was = gc.isenabled()
    with gc_frozen():
        assert not gc.isenabled()
    assert gc.isenabled() == was


def test_cpu_latency_request_held_and_released(tmp_path):
    """The PM QoS request writes the latency as a 32-bit count of us and lasts while the fd is
    open; a device that cannot be opened is a reason in the text, never an exception."""
    import os
    import struct

    from controller.config import RealtimeConfig
    from controller.runtime.rt import apply_realtime, request_cpu_latency
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    fd, err = request_cpu_latency(25e-6, str(dev))
    assert err is None and fd is not None
    os.close(fd)
    assert struct.unpack("=i", dev.read_bytes()) == (25,)
    fd, err = request_cpu_latency(0.0, str(tmp_path / "missing" / "dev"))
    assert fd is None and "needs root or write access" in err
    rs = apply_realtime(RealtimeConfig(sched_fifo_priority=0, lock_memory=False, cpus=(),
                                       cpu_wakeup_latency_s=0.0))
    assert "cpu wake-up latency 0 us" in rs.text
    rs.close()
    rs.close()
    assert rs.latency_fd is None


def test_unstable_move_refused_by_the_budgeted_stability_check(cfg, monkeypatch):
    """The in-loop validation runs the stability check in steps (statics.stability_steps): an
    unstable sample refuses the move naming the eigenvalue and the time along the move."""
    import controller.control.interlocks as L
    from controller.model.statics import Stability

    def unstable(model, pose, tensions_n=None):
        yield
        return Stability(abs(pose[0]) < D(2), (-3.0 if abs(pose[0]) >= D(2) else 1.0,), [])

    ctl, _ = make(cfg)
    pretension(ctl)
    monkeypatch.setattr(L, "stability_steps", unstable)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(4))))
    assert not res.ok and "equilibrium unstable (stiffness eigenvalue -3 <= 0)" in res.error, res.error
    assert "s of the move" in res.error
    assert ctl.state.value == "READY"
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(1))))
    assert res.ok, res.error


def test_warm_up_makes_the_first_calls_before_the_loop(cfg, caplog):
    import logging
    ctl, _ = make(cfg)
    with caplog.at_level(logging.INFO, logger="controller.runtime.loop"):
        ctl._warm_up()
    assert any("warm-up" in r.message and r.levelno == logging.INFO for r in caplog.records)
    assert not any(r.levelno >= logging.WARNING for r in caplog.records), caplog.text


def test_an_accepted_move_is_visible_before_its_requester_wakes(cfg):
    """When a move's reply wakes the requester, the status already says MOVING with the move
    active (a client polling the status right after the reply never sees the READY of before)."""
    import threading
    ctl, _ = make(cfg)
    pretension(ctl)
    reply = ctl.submit(C.Move(roll_rad=D(3)))
    seen = []

    class Recorder(threading.Event):
        def set(self):
            st = ctl.status()
            seen.append((st.state, st.move["active"], st.move["id"]))
            super().set()

    reply._event = Recorder()
    res = wait(ctl, reply)
    assert res.ok, res.error
    assert seen == [("MOVING", True, res.data["move_id"])], seen


def _logged(caplog, needle):
    return [r.getMessage() for r in caplog.records if needle in r.getMessage()]


def _deg_mm(text):
    """(roll, pitch, yaw in rad, lift in m) read back from a log text's ``roll 2.62 deg, ...``."""
    import re
    m = re.search(r"roll (-?[\d.]+) deg, pitch (-?[\d.]+) deg, yaw (-?[\d.]+) deg, lift (-?[\d.]+) mm", text)
    assert m, text
    return [D(float(m.group(i))) for i in (1, 2, 3)] + [float(m.group(4)) * 1e-3]


def test_a_stopped_move_is_logged_and_reported_as_stopped_where_it_ended(cfg, caplog):
    """The log and the status say "stopped" (not "arrived"), where the joint came to rest in
    deg and mm (read back and compared with the planned pose of the status), and the move's
    time counts from its start across the braking (the braking's own plan restarts at 0)."""
    import logging
    caplog.set_level(logging.INFO, logger="controller.runtime.loop")
    ctl, dr = make(cfg)
    pretension(ctl)
    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(15))))
    planned = res.data["duration_s"]
    ctl.run_cycles(150)
    before = ctl.status().move["elapsed_s"]   # published every few cycles
    assert before >= 130 * ctl.period_s
    assert wait(ctl, ctl.submit(C.Stop())).ok
    ctl.run_cycles(20)
    assert ctl.status().move["elapsed_s"] > before           # not restarted by the braking plan
    run_until(ctl, lambda: ctl.state.value == "READY")
    st = ctl.status()
    mid = st.move["id"]
    assert st.move["result"] == "stopped" and st.move["planned_s"] == planned
    assert before < st.move["elapsed_s"] == st.move["duration_s"] < planned
    assert not _logged(caplog, f"move {mid} arrived")
    (line,) = _logged(caplog, f"move {mid} stopped at")
    assert _deg_mm(line) == pytest.approx(list(st.pose_planned), abs=D(0.006))
    assert "target roll 15.00 deg" in line and f"{planned:.2f} s planned" in line
    assert st.state_reason.startswith(f"move {mid} stopped at roll ")
    # an arrival says so, with where
    assert wait(ctl, ctl.submit(C.Move(pitch_rad=D(4)))).ok
    run_until(ctl, lambda: ctl.state.value == "READY")
    (line,) = _logged(caplog, f"move {mid + 1} arrived at")
    assert _deg_mm(line) == pytest.approx(list(ctl.status().pose_planned), abs=D(0.006))
    assert abs(_deg_mm(line)[1] - D(4)) < D(0.006)


def test_a_retarget_logs_the_superseded_move_and_where_it_was(cfg, caplog):
    import logging
    caplog.set_level(logging.INFO, logger="controller.runtime.loop")
    ctl, dr = make(cfg)
    pretension(ctl)
    first = wait(ctl, ctl.submit(C.Move(pitch_rad=D(8)))).data["move_id"]
    ctl.run_cycles(100)
    second = wait(ctl, ctl.submit(C.Move(pitch_rad=D(-4)))).data["move_id"]
    (line,) = _logged(caplog, f"move {first} superseded by move {second} at ")
    assert 0 < _deg_mm(line)[1] < D(8)
    run_until(ctl, lambda: ctl.state.value == "READY")
    assert not _logged(caplog, f"move {first} arrived") and _logged(caplog, f"move {second} arrived at ")


def test_shutdown_mid_move_logs_the_move_as_stopped(cfg, caplog):
    """SIGTERM during a move brakes it: the log says stopped, never arrived."""
    import logging
    import time as _t
    caplog.set_level(logging.INFO, logger="controller.runtime.loop")
    cfg = replace(cfg, control=replace(cfg.control, deadline_miss_limit=1000, max_stall_s=5.0))
    drives = FakeDrives(cfg, model_from_joint(cfg.joint))
    ctl = Controller(cfg, drives, realtime=False)
    ctl.start()
    try:
        assert ctl.wait_state({"DISABLED", "FAULT"}, 5.0) == "DISABLED"
        res = ctl.submit(C.Pretension()).wait(10.0)
        assert res is not None and res.ok, res
        res = ctl.submit(C.Move(roll_rad=D(15), speed=0.3)).wait(5.0)
        assert res is not None and res.ok, res
        _t.sleep(0.5)
        assert ctl.status().state == "MOVING"
    finally:
        assert ctl.shutdown(5.0)
    mid = res.data["move_id"]
    assert not _logged(caplog, f"move {mid} arrived"), caplog.text
    assert _logged(caplog, f"move {mid} stopped at roll "), caplog.text
