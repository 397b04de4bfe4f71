"""Master + simulated drives (drivers.sim) in one process on the python-can virtual bus.

The sim runs in its own thread (blocking receive, no busy wait); the test is the loop thread
of the master: poll -> compute -> send every 2 ms.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import replace

import can
import pytest

from controller.config import load_config, master_settings, model_from_joint
from controller.model.statics import elastic_equilibrium
from controller.sim_truth import truth_from_config
from drivers import power as P
from drivers.cia402 import Cia402Master
from drivers.sim.network import SimNetwork

CYCLE_S = 0.002
_chan = itertools.count()


@pytest.fixture
def rig():
    c = load_config()
    cfg = replace(c, bus=replace(c.bus, interface="virtual", channel=f"ms{next(_chan)}"),
                  drives=replace(c.drives, boot_timeout_s=2.0, state_timeout_s=0.5))
    sim_bus = can.Bus(interface="virtual", channel=cfg.bus.channel)
    sim = SimNetwork(truth_from_config(cfg), sim_bus)
    sim.start_thread()
    m = Cia402Master(master_settings(cfg), CYCLE_S)
    try:
        yield cfg, sim, m
    finally:
        m.close()
        sim.stop_thread()
        sim_bus.shutdown()


class Loop:
    """The master's loop at CYCLE_S: poll, setpoints(k) -> (lengths, torques), send."""

    def __init__(self, m):
        self.m = m
        self.k = 0
        self.next_s = time.monotonic()

    def run(self, n, setpoints=None, until=None):
        m = self.m
        for _ in range(n):
            now = time.monotonic()
            fbs = m.poll(now)
            if until is not None and until():
                return True
            if setpoints is None:
                lengths = [fb.rest_length_m if not math.isnan(fb.rest_length_m) else 0.14 for fb in fbs]
                torques = [0.0] * 4
            else:
                lengths, torques = setpoints(self.k)
            m.send(now, lengths, torques)
            self.k += 1
            self.next_s += CYCLE_S
            delay = self.next_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                self.next_s = time.monotonic()
        return False


def started(rig):
    cfg, sim, m = rig
    m.start()
    loop = Loop(m)
    m.request_power("enabled")
    assert loop.run(400, until=lambda: m.power_state().reached), m.power_state()
    return loop


def test_boot_enable_stream_follow_and_tensions(rig):
    cfg, sim, m = rig
    loop = started(rig)
    assert m.power_state().states == (P.OPERATION_ENABLED,) * 4
    assert all(s.state == P.OPERATION_ENABLED and s.mode == 8 for s in sim.slaves)
    assert all(s.interpolation_s == pytest.approx(CYCLE_S) for s in sim.slaves)
    # hold 0.2 s where it is with the measured tension as torque offset (both frozen): the
    # servo's integrator hands the load over to the feed-forward (switching 0x60B2 on is a
    # torque step, its transient is not following)
    base = [fb.rest_length_m for fb in m.feedback]
    tq0 = [sc.torque_from_tension(fb.tension_n) for sc, fb in zip(m._scales, m.feedback)]
    loop.run(100, lambda k: (base, tq0))
    model = model_from_joint(cfg.joint)
    # at home the sim holds the home rest lengths: every cable near the 23.5 N pretension
    assert [fb.tension_n for fb in m.feedback] == pytest.approx([23.5] * 4, abs=1.0)
    amp, f_hz = 0.0002, 1.0       # 0.2 mm paid in/out together, 1 Hz
    commanded = []

    def profile(k):
        t = k * CYCLE_S
        d = amp * math.sin(2 * math.pi * f_hz * t)
        lengths = [b + d for b in base]
        commanded.append(lengths)
        torques = [sc.torque_from_tension(fb.tension_n) for sc, fb in zip(m._scales, m.feedback)]
        return lengths, torques

    loop.k = 0
    worst = 0.0
    for _ in range(600):          # >= 1 s of CSP streaming
        loop.run(1, profile)
        if len(commanded) > 10:
            # feedback after this poll reflects the setpoint of 2 cycles ago (SYNC-latched)
            ref = commanded[-3]
            worst = max(worst, max(abs(fb.rest_length_m - r) for fb, r in zip(m.feedback, ref)))
    assert worst < 40e-6, f"worst following {worst * 1e6:.1f} um"
    # The sim thread answers each SYNC within the 2 ms cycle unless this shared 2-core host is
    # busy; a late TPDO is counted missed at the next SYNC and then late when it arrives: the
    # sim answers every SYNC, so (almost) every miss must turn out to be late, not lost.
    assert all(fb.tpdo_count >= 600 and fb.missed_total - fb.late_total <= 2 for fb in m.feedback), \
        [(fb.tpdo_count, fb.missed_total, fb.late_total) for fb in m.feedback]
    assert all(s.following_error_fault is False for s in sim.slaves)
    hold = commanded[-1]
    loop.run(100, lambda k: (hold, [0.0] * 4))
    rest = [fb.rest_length_m for fb in m.feedback]
    _, tensions, _ = elastic_equilibrium(model, rest, model.home)
    assert [fb.tension_n for fb in m.feedback] == pytest.approx(list(tensions), abs=1.0)
    assert m.power_state().error is None


def test_heartbeat_loss_detected_within_timeout(rig):
    cfg, sim, m = rig
    loop = started(rig)
    m.events()
    sim.faults.inject("heartbeat_stop", 3)
    t0 = time.monotonic()
    timeout = cfg.drives.drive_heartbeat_timeout_s
    hit = []
    loop.run(int((timeout + 0.3) / CYCLE_S),
             until=lambda: hit.extend(e for e in m.events() if e.kind == "heartbeat_lost") or bool(hit))
    assert hit and hit[0].node_id == 3
    assert hit[0].time_s - t0 <= timeout + 0.05
    assert hit[0].time_s - m.feedback[2].last_heartbeat_s > timeout
    assert [fb.heartbeat_ok for fb in m.feedback] == [True, True, False, True]


def test_emcy_fault_named_then_reset(rig):
    cfg, sim, m = rig
    loop = started(rig)
    m.events()
    sim.faults.inject("emcy", 2, 0x2310)
    assert loop.run(200, until=lambda: m.feedback[1].fault)
    loop.run(5)
    e = m.feedback[1].last_emcy
    assert e.error_code == 0x2310 and e.name == "Continuous over-current"
    ev = m.events()
    assert any(x.kind == "emcy" and x.node_id == 2 and "Continuous over-current" in x.text for x in ev)
    st = m.power_state()
    assert "node 2" in st.error and not st.reached
    m.fault_reset()
    assert loop.run(200, until=lambda: m.power_state().reached)
    assert m.feedback[1].state == P.SWITCH_ON_DISABLED and not m.feedback[1].fault
    m.request_power("enabled")
    assert loop.run(400, until=lambda: m.power_state().reached)


def test_silent_master_makes_drives_quick_stop(rig):
    cfg, sim, m = rig
    loop = started(rig)
    t0 = time.monotonic()                                     # master silent from here
    while time.monotonic() - t0 < 1.5 and not all(s.state == P.QUICK_STOP_ACTIVE for s in sim.slaves):
        time.sleep(0.01)
    took = time.monotonic() - t0
    assert all(s.state == P.QUICK_STOP_ACTIVE for s in sim.slaves), \
        [(s.state, s._consumer_last_s, s.consumer_timeout_s, t0) for s in sim.slaves]
    # last master heartbeat <= 1 period before t0; the drives react after their 0x1016 timeout
    assert took <= cfg.drives.drive_consumer_timeout_s + 0.15, took
    loop.next_s = time.monotonic()
    assert loop.run(200, until=lambda: all(fb.state == P.QUICK_STOP_ACTIVE for fb in m.feedback)), \
        [fb.state for fb in m.feedback]
    loop.run(20)
    emcy = [e for e in m.events() if e.kind == "emcy" and "EMCY 0x8130" in e.text]
    assert {e.node_id for e in emcy} == {1, 2, 3, 4}
    assert all("heartbeat error" in e.text for e in emcy)
    st = m.power_state()
    assert "left Operation enabled by itself" in st.error
    assert all(s.state == P.QUICK_STOP_ACTIVE for s in sim.slaves)   # not re-enabled implicitly


def test_garbage_from_drives_counted_and_streaming_goes_on(rig):
    cfg, sim, m = rig
    loop = started(rig)
    sim.faults.inject("garbage", "all")
    loop.run(100)
    sim.faults.clear("garbage")
    loop.run(10)
    assert all(fb.garbage_frames > 10 for fb in m.feedback), [fb.garbage_frames for fb in m.feedback]
    assert m.power_state().reached and m.power_state().error is None
    assert any(e.kind == "garbage" for e in m.events())


def test_no_rpdo_before_the_drives_actual_position_is_known(rig):
    """Until a drive's first TPDO the master sends SYNC only for it: no target it cannot hold."""
    cfg, sim, m = rig
    spy = can.Bus(interface="virtual", channel=cfg.bus.channel, receive_own_messages=False)
    try:
        m.start()
        for _ in range(10000):
            if spy.recv(0) is None:
                break
        now = time.monotonic()
        m.poll(now)
        assert all(fb.tpdo_count == 0 for fb in m.feedback)
        m.send(now, [0.144] * 4, [0.0] * 4)
        frames = []
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            f = spy.recv(0.05)
            if f is not None:
                frames.append(f.arbitration_id)
        assert 0x080 in frames
        assert not [i for i in frames if 0x201 <= i <= 0x204], frames
        # once the TPDOs are in, every drive gets its RPDO (holding its actual position)
        time.sleep(0.05)
        m.poll(time.monotonic())
        assert all(fb.tpdo_count > 0 for fb in m.feedback)
        for _ in range(1000):
            if spy.recv(0) is None:
                break
        m.send(time.monotonic(), [0.144] * 4, [0.0] * 4)
        ids = []
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            f = spy.recv(0.05)
            if f is not None:
                ids.append(f.arbitration_id)
        assert sorted(i for i in ids if 0x201 <= i <= 0x204) == [0x201, 0x202, 0x203, 0x204]
    finally:
        spy.shutdown()
