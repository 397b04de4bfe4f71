"""Random CAN frames into the CiA 402 master's receive path (Cia402Master.poll), on a python-can
virtual bus, after a successful start-up against the simulated drives.

Properties: no exception escapes poll(); every frame is counted (frames_rx; frames of other
devices and extended ids in frames_ignored; remote/wrong-length/undecodable frames on a
drive's COB-IDs in that drive's garbage_frames; error frames are the bus's, never a drive's,
whatever their class bits look like: counted by the link monitor, bus-off (class 0x040, until a
"restarted" 0x100) raised as DriveError E_CAN_BUS_OFF after the whole poll); a frame that is not a valid TPDO/heartbeat/EMCY
changes none of the decoded state; a valid one updates exactly what it carries. The oracle below
is written from docs/drives.md (frame layouts), independently of the master's code.
"""

from __future__ import annotations

import itertools
import math
import struct
import time
from dataclasses import replace

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.config import load_config, master_settings
from controller.sim_truth import truth_from_config
from drivers.base import DriveError
from drivers.cia402 import Cia402Master
from drivers.sim.network import SimNetwork, sim_can_filters

CFG0 = load_config()
NODES = tuple(n.node_id for n in CFG0.drives.nodes)
MASTER_IDS = {0x180 + n: ("tpdo", i) for i, n in enumerate(NODES)}
MASTER_IDS.update({0x080 + n: ("emcy", i) for i, n in enumerate(NODES)})
MASTER_IDS.update({0x700 + n: ("hb", i) for i, n in enumerate(NODES)})
DRIVE_IDS = sorted(MASTER_IDS) + [0x580 + n for n in NODES] + [0x600 + n for n in NODES] + \
    [0x200 + n for n in NODES]
NMT_STATES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
_chan = itertools.count()


# ----------------------------------------------------------------------------- rig
class Rig:
    """Master started against the simulated drives; afterwards the test's injector is the only
    sender (the simulator's endpoint is shut down so that it cannot answer)."""

    def __init__(self):
        cfg = replace(CFG0, bus=replace(CFG0.bus, interface="virtual", channel=f"fuzzcan{next(_chan)}"),
                      drives=replace(CFG0.drives, boot_timeout_s=3.0))
        self.cfg = cfg
        truth = truth_from_config(cfg)
        self.sim_bus = can.Bus(interface="virtual", channel=cfg.bus.channel,
                               can_filters=sim_can_filters(truth.node_ids))
        self.sim = SimNetwork(truth, self.sim_bus)
        self.master = Cia402Master(master_settings(cfg), 1.0 / cfg.control.rate_hz)
        self.sim.start_thread()
        try:
            self.master.start()
        finally:
            self.sim.stop_thread()
        # a few stepped cycles: valid TPDOs and heartbeats in the master's feedback
        self.now = time.monotonic()   # the simulator ran on the monotonic clock during start-up
        self.period = 1.0 / cfg.control.rate_hz
        self.injector = can.Bus(interface="virtual", channel=cfg.bus.channel)

    def cycles_with_sim(self, n: int) -> None:
        m = self.master
        for _ in range(n):
            self.now += self.period
            self.sim.poll(self.now)
            fb = m.poll(self.now)
            m.send(self.now, [f.rest_length_m for f in fb], [0.0] * 4)

    def close(self) -> None:
        self.master.close()
        self.injector.shutdown()
        self.sim_bus.shutdown()


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    r.cycles_with_sim(20)
    assert all(f.tpdo_count > 0 and f.heartbeat_ok and f.nmt_state == "operational" for f in r.master.feedback)
    # from here on the simulator is not polled: its endpoint is closed, the injector speaks alone
    r.sim_bus.shutdown()
    yield r
    r.master.close()
    r.injector.shutdown()


# ----------------------------------------------------------------------------- frames
@st.composite
def frames(draw):
    kind = draw(st.sampled_from(["drive", "drive", "drive", "any", "extended", "error", "remote"]))
    if kind == "extended":
        cid = draw(st.one_of(st.sampled_from(DRIVE_IDS), st.integers(0, 0x1FFFFFFF)))
    elif kind == "any":
        cid = draw(st.integers(0, 0x7FF))
    else:
        cid = draw(st.sampled_from(DRIVE_IDS))
    if kind == "remote":
        return can.Message(arbitration_id=cid, is_remote_frame=True, dlc=draw(st.integers(0, 8)),
                           is_extended_id=False, check=True)
    n = draw(st.integers(0, 8))
    # valid-looking payloads often enough that decodable frames are exercised too
    if draw(st.booleans()) and cid in MASTER_IDS and MASTER_IDS[cid][0] == "hb":
        data = bytes([draw(st.sampled_from(sorted(NMT_STATES) + [0x01, 0xFF]))])[:n] if n else b""
    else:
        data = draw(st.binary(min_size=n, max_size=n))
    return can.Message(arbitration_id=cid, data=data, is_extended_id=(kind == "extended"),
                       is_error_frame=(kind == "error"), check=True)


def snapshot(master):
    return [dict(statusword=f.statusword, position_counts=f.position_counts, torque_permille=f.torque_permille,
                 rest_length_m=f.rest_length_m, tension_n=f.tension_n, tpdo_count=f.tpdo_count,
                 nmt_state=f.nmt_state, heartbeat_ok=f.heartbeat_ok, last_heartbeat_s=f.last_heartbeat_s,
                 emcy_count=f.emcy_count, last_emcy=f.last_emcy, garbage_frames=f.garbage_frames,
                 fault=f.fault, state=f.state)
            for f in master.feedback]


def expected_after(before, msgs, now):
    """The oracle: the master's feedback after reading ``msgs`` (docs/drives.md layouts)."""
    exp = [dict(b) for b in before]
    ignored = 0
    errors, bus_off = 0, False
    for m in msgs:
        if m.is_error_frame:           # linux/can/error.h: the id carries error class bits
            errors += 1
            if m.arbitration_id & 0x100:
                bus_off = False
            if m.arbitration_id & 0x040:
                bus_off = True
            continue
        k = MASTER_IDS.get(m.arbitration_id)
        if k is None or m.is_extended_id:
            ignored += 1
            continue
        kind, i = k
        e = exp[i]
        d = bytes(m.data)
        if m.is_remote_frame:
            e["garbage_frames"] += 1
        elif kind == "tpdo":
            if len(d) != 8:
                e["garbage_frames"] += 1
            else:
                sw, pos, tq = struct.unpack("<Hih", d)
                e.update(statusword=sw, position_counts=pos, torque_permille=tq, tpdo_count=e["tpdo_count"] + 1,
                         _tpdo=True)
        elif kind == "hb":
            if len(d) != 1 or d[0] not in NMT_STATES:
                e["garbage_frames"] += 1
            else:
                e.update(nmt_state=NMT_STATES[d[0]], last_heartbeat_s=now, heartbeat_ok=True)
        else:  # emcy
            if len(d) != 8:
                e["garbage_frames"] += 1
            else:
                e["emcy_count"] += 1
                e["_emcy"] = struct.unpack("<HBH", d[:5])
    return exp, ignored, errors, bus_off


def _state_of(sw: int) -> str:
    """CiA 402 statusword -> state (masks 0x4F / 0x6F), from the contract."""
    for mask, val, name in ((0x4F, 0x00, "Not ready to switch on"), (0x4F, 0x40, "Switch on disabled"),
                            (0x6F, 0x21, "Ready to switch on"), (0x6F, 0x23, "Switched on"),
                            (0x6F, 0x27, "Operation enabled"), (0x6F, 0x07, "Quick stop active"),
                            (0x4F, 0x0F, "Fault reaction active"), (0x4F, 0x08, "Fault")):
        if sw & mask == val:
            return name
    return None


def same(x, y) -> bool:
    return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))


def inject_and_poll(rig, msgs):
    for m in msgs:
        rig.injector.send(m)
    rx0, ign0, err0 = rig.master.frames_rx, rig.master.frames_ignored, rig.master.link.error_frames
    raised = None
    try:
        rig.master.poll(rig.now)          # fixed time: no heartbeat timeout interferes
    except DriveError as e:
        raised = e.code
    rig.master.link.bus_off = False       # the next example starts on a working bus
    return (rig.master.frames_rx - rx0, rig.master.frames_ignored - ign0,
            rig.master.link.error_frames - err0, raised)


# ----------------------------------------------------------------------------- properties
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(frames(), min_size=1, max_size=25))
def test_random_frames_are_counted_and_decoded_exactly(rig, msgs):
    before = snapshot(rig.master)
    exp, ignored, errors, bus_off = expected_after(before, msgs, rig.now)
    rx, ign, err, raised = inject_and_poll(rig, msgs)
    assert rx == len(msgs)
    assert ign == ignored
    assert err == errors and raised == ("E_CAN_BUS_OFF" if bus_off else None)
    after = snapshot(rig.master)
    for i, (a, e, b) in enumerate(zip(after, exp, before)):
        who = f"node {NODES[i]}"
        assert a["garbage_frames"] == e["garbage_frames"], who
        assert a["tpdo_count"] == e["tpdo_count"], who
        assert (a["statusword"], a["position_counts"], a["torque_permille"]) == \
               (e["statusword"], e["position_counts"], e["torque_permille"]), who
        assert (a["nmt_state"], a["last_heartbeat_s"], a["heartbeat_ok"]) == \
               (e["nmt_state"], e["last_heartbeat_s"], e["heartbeat_ok"]), who
        assert a["emcy_count"] == e["emcy_count"], who
        if "_emcy" in e:
            code, reg, drive_code = e["_emcy"]
            assert (a["last_emcy"].error_code, a["last_emcy"].error_register,
                    a["last_emcy"].drive_error_code) == (code, reg, drive_code), who
        else:
            assert a["last_emcy"] is b["last_emcy"], who
        if e.get("_tpdo"):
            # units per the contract: counts -> rest length, per mille -> tension
            d = rig.cfg.drives.nodes[i]
            want_l = d.zero_length_m + a["position_counts"] / (
                d.direction * d.gear_ratio * d.counts_per_rev / (2 * math.pi * d.drum_radius_m))
            assert a["rest_length_m"] == pytest.approx(want_l, rel=1e-12, abs=1e-15)
            # CiA 402: + toward increasing counts; direction 1 pays out with increasing counts,
            # the way the cable pulls, so a holding (tension) torque is negative there
            want_t = -d.direction * a["torque_permille"] / 1000.0 * d.rated_torque_nm * d.gear_ratio / d.drum_radius_m
            assert a["tension_n"] == pytest.approx(want_t, rel=1e-12, abs=1e-12)
            want_state = _state_of(a["statusword"])
            if want_state is not None:
                assert a["state"] == want_state, (who, hex(a["statusword"]))
            assert a["fault"] == (a["state"] in ("Fault", "Fault reaction active")), who
        else:  # nothing decodable arrived: the decoded state is untouched
            for k in ("rest_length_m", "tension_n", "state", "fault"):
                assert same(a[k], b[k]), (who, k, a[k], b[k])


def test_a_flood_is_read_in_bounded_chunks_and_nothing_is_lost(rig):
    m = rig.master
    m.events()
    junk = [can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False, check=True)] * 2500
    rx0, g0 = m.frames_rx, m.feedback[0].garbage_frames
    for msg in junk:
        rig.injector.send(msg)
    m.poll(rig.now)
    first = m.frames_rx - rx0
    assert 0 < first < 2500                       # one poll is bounded
    assert any(e.kind == "overflow" for e in m.events())
    for _ in range(5):
        m.poll(rig.now)
    assert m.frames_rx - rx0 == 2500 and m.feedback[0].garbage_frames - g0 == 2500
    # garbage events are rate-limited, not one per frame
    assert len([e for e in m.events() if e.kind == "garbage"]) <= 2


# ----------------------------------------------------------------------------- with the sim running
@st.composite
def bad_frames(draw):
    """Frames on the drives' COB-IDs that must never change the decoded state: wrong length,
    remote, error, extended."""
    cid = draw(st.sampled_from(sorted(MASTER_IDS)))
    kind = MASTER_IDS[cid][0]
    how = draw(st.sampled_from(["length", "remote", "error", "extended"]))
    if how == "remote":
        return can.Message(arbitration_id=cid, is_remote_frame=True, dlc=draw(st.integers(0, 8)),
                           is_extended_id=False, check=True)
    good = {"tpdo": 8, "emcy": 8, "hb": 1}[kind]
    n = draw(st.integers(0, 8).filter(lambda k: k != good)) if how == "length" else good
    data = draw(st.binary(min_size=n, max_size=n))
    return can.Message(arbitration_id=cid, data=data, is_extended_id=(how == "extended"),
                       is_error_frame=(how == "error"), check=True)


@pytest.fixture(scope="module")
def live_rig():
    r = Rig()
    r.cycles_with_sim(20)
    yield r
    r.close()


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 3), st.lists(bad_frames(), min_size=1, max_size=6)),
                min_size=1, max_size=8))
def test_bad_frames_between_cycles_never_corrupt_the_feedback(live_rig, script):
    """The simulated drives keep streaming; garbage arrives between cycles. After every cycle the
    master's feedback equals what the simulated drive reports, heartbeats stay ok, and the
    garbage counters grew by exactly the frames on each drive's COB-IDs."""
    r = live_rig
    m = r.master
    g0 = [f.garbage_frames for f in m.feedback]
    ign0 = m.frames_ignored
    want_g = list(g0)
    want_ign = 0
    for gap, msgs in script:
        r.cycles_with_sim(gap)
        for msg in msgs:
            r.injector.send(msg)
            if msg.is_extended_id:
                want_ign += 1
            elif msg.is_error_frame:
                pass                               # the bus's, not the drive's (link monitor)
            else:
                want_g[MASTER_IDS[msg.arbitration_id][1]] += 1
        r.cycles_with_sim(1)
        for f, s in zip(m.feedback, r.sim.slaves):
            assert f.position_counts == s.position_counts(), f"node {f.node_id}"
            assert f.torque_permille == s.torque_permille(), f"node {f.node_id}"
            assert f.heartbeat_ok and f.nmt_state == "operational" and not f.fault, f"node {f.node_id}"
            assert f.state == "Switch on disabled", f"node {f.node_id}: {f.state}"
    assert [f.garbage_frames for f in m.feedback] == want_g
    assert m.frames_ignored - ign0 == want_ign      # the simulator sends only on the drives' own ids
