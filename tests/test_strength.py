"""Tests written against deliberate bugs that once left every unit test green (issue 14, "Test
strength"). Each expected value is independent of the code under test: a closed form, the
second implementation in tests/oracles.py, the CAN or CiA 402 specification decoded by hand.

  bug                                              caught by
  two cables swapped in the kinematics             test_lengths_*_closed_form, test_*_match_the_oracle
  feed-forward of cable i taken from cable i+1     test_loop_feed_forward_is_each_cables_own_tension
  the real-time loop never counting a miss         test_realtime_thread_counts_overruns_and_faults
  the output check's step bound 10x looser         test_step_bound_*
  the torque offset's sign inverted on the wire    test_master_rpdo_torque_offset_cia402_sign
  the bus-load guard 50 % too lenient              test_bus_load_guard_from_the_frame_format
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from fake_drives import FakeDrives
from oracles import Joint, max_cable_speed_and_length, pitch_lengths, roll_lengths

from controller.config import model_from_joint
from controller.model.kinematics import Pose, cable_lengths, forward_kinematics, jacobian
from controller.model.statics import StaticsSolver, solve_statics

D = math.radians
GENERAL = (Pose(D(7.0), D(-4.0), D(20.0), 0.046), Pose(D(-11.0), D(6.0), D(-33.0), 0.058),
           Pose(D(3.0), D(12.0), D(5.0), 0.041))


@pytest.fixture(scope="module")
def oracle(cfg):
    return Joint(cfg)


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("roll", [D(-15), D(-6), D(9), D(17)])
@pytest.mark.parametrize("lift", [0.035, 0.05, 0.065])
def test_lengths_at_pure_roll_closed_form(cfg, model, roll, lift):
    """Pure roll: cables 1, 2 (hole P1) and 3, 4 (P2) pair up; a positive roll leans the shaft
    toward -Y, so the P1 cables are the shorter. Catches any swap across the base holes."""
    j = cfg.joint
    want = roll_lengths(j.p_m, j.q_m, j.d1_m, roll, lift)
    got = cable_lengths(model.geo, Pose(roll, 0.0, 0.0, lift))
    assert got == pytest.approx(want, abs=1e-12)
    assert (got[0] < got[2]) == (roll > 0)
    assert solve_statics(model, Pose(roll, 0.0, 0.0, lift)).lengths_m == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("pitch", [D(-15), D(-6), D(9), D(17)])
@pytest.mark.parametrize("lift", [0.035, 0.05, 0.065])
def test_lengths_at_pure_pitch_closed_form(cfg, model, pitch, lift):
    """Pure pitch: cables 1, 3 (hole Q2) and 2, 4 (Q1) pair up; a positive pitch leans the
    shaft toward +X (Q2 sinks), so 1 and 3 are the shorter. Catches any swap across the
    platform holes."""
    j = cfg.joint
    want = pitch_lengths(j.p_m, j.q_m, j.d1_m, pitch, lift)
    got = cable_lengths(model.geo, Pose(0.0, pitch, 0.0, lift))
    assert got == pytest.approx(want, abs=1e-12)
    assert (got[0] < got[1]) == (pitch > 0)
    assert solve_statics(model, Pose(0.0, pitch, 0.0, lift)).lengths_m == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("pose", GENERAL)
def test_lengths_jacobian_statics_and_fk_match_the_oracle(model, oracle, pose):
    """A pose without symmetry: lengths, Jacobian, tensions (both statics paths) and FK
    against the numpy/scipy second implementation."""
    L = oracle.lengths(pose)
    assert cable_lengths(model.geo, pose) == pytest.approx(L, abs=1e-12)
    assert np.array(jacobian(model.geo, pose)) == pytest.approx(oracle.jacobian(pose), abs=1e-7)
    T = oracle.tensions(pose)
    assert len(set(np.round(T, 3))) == 4          # every cable differs: a swap shows
    assert solve_statics(model, pose).tensions_n == pytest.approx(T, abs=1e-6)
    s = StaticsSolver(model)
    s.solve(pose)
    assert s.tensions_n == pytest.approx(T, abs=1e-6) and s.lengths_m == pytest.approx(L, abs=1e-12)
    fk = forward_kinematics(model.geo, list(L))
    assert tuple(fk.pose) == pytest.approx(tuple(pose), abs=1e-9)


def test_free_length_matches_the_closed_form(cfg, oracle):
    assert cfg.joint.free_length_m == pytest.approx(oracle.l0, abs=1e-9)


# ----------------------------------------------------------------------------- the loop
def _loop_cfg(cfg, tmp_path, **control):
    return replace(cfg, telemetry=replace(cfg.telemetry, postmortem_dir=str(tmp_path / "pm")),
                   control=replace(cfg.control, **control))


def _run_until(ctl, pred, max_cycles=20000):
    for _ in range(max_cycles):
        if pred():
            return
        ctl.run_cycles(1)
    raise AssertionError("condition never met")


def _answer(ctl, reply):
    _run_until(ctl, reply.done, 5000)
    return reply.wait(0)


def test_loop_feed_forward_is_each_cables_own_tension(cfg, oracle, tmp_path):
    """Every torque feed-forward the loop sends, during a move to a pose without symmetry and
    holding there, is tension_i * r_i / gear_i with tension_i the oracle's statics of cable i
    at the planned pose (r, gear read from the configuration): a feed-forward taken from
    another cable differs by newtons."""
    from controller.control import commands as C
    from controller.runtime.loop import Controller
    c = _loop_cfg(cfg, tmp_path)
    drives = FakeDrives(c, model_from_joint(c.joint))
    ctl = Controller(c, drives, realtime=False)
    try:
        assert ctl.connect()
        ctl.run_cycles(2)
        assert _answer(ctl, ctl.submit(C.Pretension())).ok
        res = _answer(ctl, ctl.submit(C.Move(roll_rad=D(6), pitch_rad=D(-4), yaw_rad=D(15))))
        assert res.ok, res.error
        r_over_gear = [cab.drum_radius_m / node.gear_ratio for cab, node in zip(c.joint.cables, c.drives.nodes)]
        checked, spread = 0, 0.0
        while ctl.state.value == "MOVING" or checked < 10:
            ctl.run_cycles(1)
            pose = tuple(ctl.planner.state.pose)    # the pose this cycle's setpoint was mapped from
            tq = drives.sent[-1][2]
            want = oracle.tensions(pose) * r_over_gear
            assert tq == pytest.approx(want, abs=1e-7), (pose, tq, want)
            spread = max(spread, float(np.ptp(want)))
            checked += 1
        assert ctl.state.value == "READY" and checked > 50
        assert spread > 0.02       # >= 2 N between cables: a permuted feed-forward cannot pass
    finally:
        ctl.shutdown()


class _OverrunDrives(FakeDrives):
    """FakeDrives whose poll overruns the cycle on purpose, ``overruns`` times in a row."""

    overruns = 0
    overrun_s = 0.0

    def poll(self, now_s):
        if self.overruns > 0:
            self.overruns -= 1
            time.sleep(self.overrun_s)
        return super().poll(now_s)


def test_realtime_thread_counts_overruns_and_faults(cfg, tmp_path):
    """The real loop thread (start(): the deadline loop of runtime.shell) at 50 Hz; six cycles
    overrun by 2.5 periods each: the deadlines they pass are misses, and
    control.deadline_miss_limit (5) consecutive misses fault."""
    from controller.runtime.loop import Controller
    c = _loop_cfg(cfg, tmp_path, rate_hz=50.0)
    # a 50 ms cycle is also a stall beyond the default control.max_stall (20 ms): raised here so
    # that the deadline accounting, not the stall check, is what faults
    c = replace(c, control=replace(c.control, max_stall_s=1.0))
    period = 1.0 / 50.0
    drives = _OverrunDrives(c, model_from_joint(c.joint))
    ctl = Controller(c, drives, realtime=False)
    try:
        ctl.start()
        assert ctl.wait_state({"DISABLED"}, 20.0) == "DISABLED"
        n0 = ctl.cycle_count
        t_end = time.monotonic() + 5.0
        while ctl.cycle_count < n0 + 5 and time.monotonic() < t_end:
            time.sleep(0.01)
        m0 = ctl.misses_total
        drives.overrun_s = 2.5 * period
        drives.overruns = 6
        assert ctl.wait_state({"FAULT"}, 5.0) == "FAULT"
        f = ctl.history.active
        assert f.code == "deadline_misses", f
        # a 50 ms cycle started at deadline d0 ends past d0 + 20 and d0 + 40 ms: two deadlines
        # had no cycle start on time, the next one is d0 + 60 ms
        assert ctl.misses_total - m0 >= 6 * 2
    finally:
        ctl.shutdown()


# ----------------------------------------------------------------------------- output check
@pytest.fixture(scope="module")
def speed_and_length(cfg, oracle):
    return max_cable_speed_and_length(cfg, oracle)


def test_step_bound_from_the_trajectory_limits_and_geometry(cfg, model, oracle, speed_and_length):
    """step_max = 1.5 x (max cable speed) x period + the rest-length change of the whole tension
    window over 0.1 s: the cable speed from the oracle's Jacobian and the configured velocity
    limits, and a coarse closed-form ceiling on it (|dL/dangle| <= |Q| <= hypot(q, lift_max),
    |dL/dlift| <= 1) that holds whatever the sampling."""
    from controller.control.interlocks import output_bounds
    sp, hi = speed_and_length
    lim = cfg.limits
    for period in (1 / 500, 1 / 100):
        b = output_bounds(cfg, model, period)
        elastic = hi * (lim.tension_ceiling_n - lim.tension_floor_n) / oracle.ea * period / 0.1
        want = 1.5 * sp * period + elastic + 1e-6
        assert np.array(b.step_max_m) == pytest.approx(want, rel=0.02), (b.step_max_m, want)
        v = [a.velocity for a in cfg.trajectory.axes]
        ceiling = math.hypot(cfg.joint.q_m, lim.lift_max_m) * sum(v[:3]) + v[3]
        assert max(sp) < ceiling
        assert all(s <= 1.5 * ceiling * period + e + 1e-6 for s, e in zip(b.step_max_m, elastic))
    # by hand at 500 Hz: about 0.06-0.1 m/s of cable speed -> 0.2-0.3 mm per cycle
    b = output_bounds(cfg, model, 1 / 500)
    assert all(1.5e-4 < s < 4e-4 for s in b.step_max_m), b.step_max_m


def test_step_bound_enforced_by_check_output(cfg, model, oracle, speed_and_length):
    """check_output passes a step just under the independently derived bound and refuses one
    just over it, for each cable and either direction."""
    from controller.control.interlocks import check_output, output_bounds
    sp, hi = speed_and_length
    lim, period = cfg.limits, 1 / 500
    want = 1.5 * sp * period + hi * (lim.tension_ceiling_n - lim.tension_floor_n) / oracle.ea * period / 0.1
    b = output_bounds(cfg, model, period)
    base = [0.5 * (lo + up) for lo, up in zip(b.rest_min_m, b.rest_max_m)]
    tq = [0.2] * 4
    names = ("1", "2", "3", "4")
    assert check_output(base, base, tq, b, names) is None
    for i in range(4):
        for sign in (1, -1):
            near = list(base)
            near[i] += sign * 0.97 * want[i]
            assert check_output(near, base, tq, b, names) is None
            far = list(base)
            far[i] += sign * 1.05 * want[i]
            v = check_output(far, base, tq, b, names)
            assert v is not None and v.code == "output_check" and v.cable == i, v


# ----------------------------------------------------------------------------- bus load
def _stuffed_length(bits):
    """Bit stuffing (ISO 11898-1): after five equal bits a complementary bit is inserted."""
    out, run, last = 0, 0, None
    for b in bits:
        out += 1
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out += 1
            last, run = 1 - b, 1          # the stuff bit starts the next run
    return out


def _worst_case_frame_bits(n_bytes):
    """A CAN 2.0A data frame: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4, data 8n and
    CRC 15 are stuffed; CRC delimiter 1, ACK 2, EOF 7 and the intermission 3 are not. The worst
    case content repeats 00000 then 1111 0000 ... (each group of four plus the stuff bit before
    it makes a run of five)."""
    n = 1 + 11 + 1 + 1 + 1 + 4 + 8 * n_bytes + 15
    bits, b = [0] * 5, 1
    while len(bits) < n:
        bits += [b] * 4
        b = 1 - b
    return _stuffed_length(bits[:n]) + 1 + 2 + 7 + 3


def test_worst_case_frame_lengths_by_stuffing_simulation():
    from drivers.busload import frame_bits
    assert [_worst_case_frame_bits(n) for n in (0, 1, 8)] == [55, 65, 135]   # hand: 34+8 | 42+10 | 98+24, +13
    for n in range(9):
        assert frame_bits(n) == _worst_case_frame_bits(n)


def test_bus_load_guard_from_the_frame_format(cfg, tmp_path):
    """The configured cycle: SYNC + 4 RPDO + 4 TPDO (8 bytes) per cycle, heartbeats (1 byte) of
    the four drives and the master. The guard accepts 2 % under the hand-computed maximum rate
    and refuses 2 % over it; the load at 500 Hz is the hand value."""
    from drivers.busload import BusLoadError, bus_load, check_cycle_rate
    c, d = cfg.bus, cfg.drives
    cycle = _worst_case_frame_bits(0) + 4 * 2 * _worst_case_frame_bits(8)
    hb = _worst_case_frame_bits(1) * (4 / d.drive_heartbeat_period_s + 1 / d.master_heartbeat_period_s)
    kw = dict(drive_heartbeat_period_s=d.drive_heartbeat_period_s, master_heartbeat_period_s=d.master_heartbeat_period_s)
    assert bus_load(500.0, c.bitrate_bps, 4, **kw) == pytest.approx((500 * cycle + hb) / c.bitrate_bps, rel=1e-12)
    assert (500 * cycle + hb) / c.bitrate_bps == pytest.approx(0.5733, abs=1e-4)     # 1135 bits, 5850 bit/s
    max_rate = (c.load_ceiling * c.bitrate_bps - hb) / cycle                       # 611.6 Hz at 70 %
    b = check_cycle_rate(0.98 * max_rate, c.bitrate_bps, 4, c.load_ceiling, **kw)
    assert b.max_rate_hz == pytest.approx(max_rate, rel=1e-9)
    for rate in (1.02 * max_rate, 1.5 * max_rate):
        with pytest.raises(BusLoadError, match="bus.load_ceiling"):
            check_cycle_rate(rate, c.bitrate_bps, 4, c.load_ceiling, **kw)
    # the control loop's start-up refuses such a rate (as the master does)
    from controller.runtime.loop import Controller
    fast = _loop_cfg(cfg, tmp_path, rate_hz=1.02 * max_rate)
    ctl = Controller(fast, FakeDrives(fast, model_from_joint(fast.joint)), realtime=False)
    try:
        assert not ctl.connect()
        assert ctl.history.active.code == "rate_refused"
    finally:
        ctl.shutdown()
