"""CiA 402 master against scripted fake slaves on the python-can virtual bus.

The fake slaves (one thread, one bus) implement just enough CiA 301/402 to be scripted:
NMT, expedited SDO server over the EDS defaults, heartbeat producer, TPDO on SYNC, the power
state machine; knobs make a node not boot, lie in an SDO read-back, drop TPDOs, stop its
heartbeat, ignore controlwords, or send EMCY/garbage frames.
"""
from __future__ import annotations

import itertools
import math
import struct
import threading
import time
from dataclasses import replace

import can
import canopen
import pytest

from controller.config import load_config, master_settings
from drivers import power as P
from drivers.base import DriveError
from drivers.cia402 import Cia402Master
from drivers.pdo import RPDO, TPDO

_chan = itertools.count()
CYCLE_S = 0.002

SW = {P.SWITCH_ON_DISABLED: 0x0250, P.READY_TO_SWITCH_ON: 0x0231, P.SWITCHED_ON: 0x0233,
      P.OPERATION_ENABLED: 0x0237, P.QUICK_STOP_ACTIVE: 0x0217, P.FAULT: 0x0218}


class FakeNode:
    def __init__(self, node_id: int, od):
        self.id = node_id
        self.od = od
        self.values = {}
        for obj in od.values():
            subs = obj.values() if hasattr(obj, "subindices") else [obj]
            for v in subs:
                self.values[(v.index, v.subindex)] = v.default if v.default is not None else 0
        self.nmt = "initialising"
        self.boot = True
        self.heartbeat = True
        self.tpdo = True
        self.obey = True
        self.read_override = {}
        self.writes = []
        self.state = P.SWITCH_ON_DISABLED
        self.last_cw = 0
        self.cw = 0
        self.target = 0
        self.position = 1234
        self.torque = 111
        self.rpdos = 0
        self.last_rpdo = b""
        self.next_hb = 0.0

    def apply_cw(self, cw):
        s = self.state
        rising = (cw & 0x80) and not (self.last_cw & 0x80)
        self.last_cw = cw
        if not self.obey:
            return
        if s == P.FAULT:
            if rising:
                self.state = P.SWITCH_ON_DISABLED
        elif cw & 0x02 == 0:
            self.state = P.SWITCH_ON_DISABLED
        elif cw & 0x04 == 0:
            self.state = P.QUICK_STOP_ACTIVE if s in (P.OPERATION_ENABLED, P.QUICK_STOP_ACTIVE) \
                else P.SWITCH_ON_DISABLED
        elif cw & 0x0F == 0x06 and s in (P.SWITCH_ON_DISABLED, P.SWITCHED_ON, P.OPERATION_ENABLED):
            self.state = P.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07 and s in (P.READY_TO_SWITCH_ON, P.OPERATION_ENABLED):
            self.state = P.SWITCHED_ON
        elif cw & 0x0F == 0x0F and s == P.SWITCHED_ON:
            self.state = P.OPERATION_ENABLED


class FakeDrives:
    """Four scripted slaves served by one thread on their own virtual bus."""

    def __init__(self, channel: str, node_ids, eds_path: str):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.nodes = {n: FakeNode(n, canopen.import_od(eds_path, n)) for n in node_ids}
        self.nmt_log = []
        self.sync_count = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.bus.shutdown()

    def send(self, cob, data, **kw):
        self.bus.send(can.Message(arbitration_id=cob, data=bytes(data), is_extended_id=False, **kw))

    def _run(self):
        while not self._stop.is_set():
            msg = self.bus.recv(0.001)
            now = time.monotonic()
            with self._lock:
                if msg is not None:
                    self._handle(msg)
                for nd in self.nodes.values():
                    period_ms = self.values(nd, 0x1017, 0)
                    if nd.nmt != "initialising" and nd.heartbeat and period_ms and now >= nd.next_hb:
                        nd.next_hb = now + period_ms / 1000
                        state = {"pre-operational": 0x7F, "operational": 0x05, "stopped": 0x04}[nd.nmt]
                        self.send(0x700 + nd.id, [state])

    @staticmethod
    def values(nd, index, sub):
        return nd.values.get((index, sub), 0)

    def _handle(self, msg):
        cob, data = msg.arbitration_id, bytes(msg.data)
        if cob == 0x000:
            cs, target = data
            self.nmt_log.append((cs, target))
            for nd in self.nodes.values():
                if target not in (0, nd.id):
                    continue
                if cs in (0x81, 0x82):
                    nd.nmt = "initialising"
                    if nd.boot:
                        self.send(0x700 + nd.id, [0x00])
                        nd.nmt = "pre-operational"
                        nd.next_hb = time.monotonic() + 0.01
                elif cs == 0x01 and nd.nmt != "initialising":
                    nd.nmt = "operational"
                    nd.next_hb = 0.0
                elif cs == 0x80 and nd.nmt != "initialising":
                    nd.nmt = "pre-operational"
            return
        if cob == 0x080:
            self.sync_count += 1
            for nd in self.nodes.values():
                if nd.nmt != "operational":
                    continue
                nd.apply_cw(nd.cw)
                if nd.state == P.OPERATION_ENABLED and nd.obey:
                    nd.position = nd.target
                if nd.tpdo:
                    self.send(0x180 + nd.id, TPDO.pack(SW[nd.state], nd.position, nd.torque))
            return
        node_id = cob & 0x7F
        nd = self.nodes.get(node_id)
        if nd is None:
            return
        if cob - node_id == 0x200 and nd.nmt == "operational" and len(data) == 8:
            nd.cw, nd.target, _ = RPDO.unpack(data)
            nd.last_rpdo = bytes(data)
            nd.rpdos += 1
        elif cob - node_id == 0x600 and nd.nmt != "initialising":
            self._sdo(nd, data)

    def _sdo(self, nd, data):
        ccs = data[0] >> 5
        index, sub = struct.unpack_from("<HB", data, 1)
        key = (index, sub)
        resp = 0x580 + nd.id
        if key not in nd.values:
            self.send(resp, struct.pack("<BHBI", 0x80, index, sub, 0x06020000))
            return
        obj = nd.od[index] if not hasattr(nd.od[index], "subindices") else nd.od[index][sub]
        size = len(obj.encode_raw(0))
        if ccs == 1:      # download (write), expedited
            n = 4 - ((data[0] >> 2) & 3) if data[0] & 0x01 else size
            value = obj.decode_raw(data[4:4 + n])
            nd.values[key] = value
            nd.writes.append((index, sub, value))
            self.send(resp, struct.pack("<BHB4x", 0x60, index, sub))
        elif ccs == 2:    # upload (read), expedited
            value = nd.read_override.get(key, nd.values[key])
            raw = obj.encode_raw(value)
            self.send(resp, struct.pack("<BHB", 0x43 | ((4 - len(raw)) << 2), index, sub)
                      + raw.ljust(4, b"\0"))


@pytest.fixture
def cfg():
    c = load_config()
    d = replace(c.drives, boot_timeout_s=0.5, state_timeout_s=0.2, sdo_timeout_s=0.3)
    return replace(c, bus=replace(c.bus, interface="virtual", channel=f"tm{next(_chan)}"), drives=d)


@pytest.fixture
def rig(cfg):
    fakes = FakeDrives(cfg.bus.channel, [d.node_id for d in cfg.drives.nodes], cfg.drives.nodes[0].eds_path)
    masters = []

    def make(**kw):
        m = Cia402Master(master_settings(cfg), CYCLE_S, **kw)
        masters.append(m)
        return m
    yield cfg, fakes, make
    for m in masters:
        m.close()
    fakes.close()


def cycle(m, fakes, lengths=None, torques=(0.0,) * 4, expect=None):
    """One cycle: send, then poll until the expected drives' TPDOs are in (max 0.2 s)."""
    before = [fb.tpdo_count for fb in m.feedback]
    now = time.monotonic()
    if lengths is None:
        lengths = [fb.rest_length_m if not math.isnan(fb.rest_length_m) else 0.1447 for fb in m.feedback]
    m.send(now, lengths, torques)
    expect = range(4) if expect is None else expect
    deadline = time.monotonic() + 0.2
    while True:
        m.poll(time.monotonic())
        if all(m.feedback[i].tpdo_count > before[i] for i in expect) or time.monotonic() > deadline:
            return
        time.sleep(0.0002)


def enable(m, fakes, n=20):
    m.request_power("enabled")
    for _ in range(n):
        cycle(m, fakes)
        if m.power_state().reached:
            return
    raise AssertionError(f"not enabled: {m.power_state()}")


def test_startup_sequence_configures_and_starts(rig):
    cfg, fakes, make = rig
    # node 2 holds a different RPDO mapping and a TPDO disabled: remapped; the others hold the
    # wanted mapping already: read before write, so no PDO object of theirs is written
    fakes.nodes[2].values.update({(0x1600, 0): 2, (0x1600, 2): 0x60FF0020})
    fakes.nodes[2].values[(0x1800, 1)] |= 0x80000000
    m = make()
    m.start()
    nmt = fakes.nmt_log
    assert [cs for cs, _ in nmt[:4]] == [0x82] * 4 and [cs for cs, _ in nmt[4:8]] == [0x01] * 4
    for d in cfg.drives.nodes:
        nd = fakes.nodes[d.node_id]
        assert nd.nmt == "operational"
        v = nd.values
        assert v[(0x6060, 0)] == 8
        assert (v[(0x60C2, 1)], v[(0x60C2, 2)]) == (2, -3)
        assert v[(0x1016, 1)] == (100 << 16) | 300
        assert v[(0x1017, 0)] == 50
        assert v[(0x1400, 1)] == 0x200 + d.node_id and v[(0x1800, 1)] == 0x180 + d.node_id
        assert [v[(0x1600, k)] for k in range(4)] == [3, 0x60400010, 0x607A0020, 0x60B20010]
        assert [v[(0x1A00, k)] for k in range(4)] == [3, 0x60410010, 0x60640020, 0x60770010]
        pdo_writes = [w for w in nd.writes if 0x1400 <= w[0] < 0x1C00]
        if d.node_id != 2:
            assert pdo_writes == []
            continue
        # PDO disabled (bit 31) before its mapping was changed, enabled after
        idx = [i for i, w in enumerate(nd.writes) if w[:2] == (0x1400, 1)]
        assert nd.writes[idx[0]][2] & 0x80000000 and not nd.writes[idx[-1]][2] & 0x80000000
        assert (0x1800, 1, 0x182) in nd.writes and not any(w[0] == 0x1A00 for w in nd.writes)
    assert all(fb.heartbeat_ok and fb.nmt_state == "operational" for fb in m.feedback)
    ev = [e.text for e in m.events()]
    assert any("operational" in t for t in ev)


def test_sdo_verify_failure_names_node_and_object(rig):
    cfg, fakes, make = rig
    fakes.nodes[3].read_override[(0x1600, 2)] = 0
    m = make()
    with pytest.raises(DriveError) as e:
        m.start()
    assert "drive node 3" in str(e.value) and "0x1600" in str(e.value) and "read back" in str(e.value)
    assert e.value.node_id == 3 and e.value.step == "commissioning" and e.value.code == "E_COMMISSIONING"
    assert len(e.value.problems) == 1


def test_every_finding_on_every_node_in_one_error(rig):
    cfg, fakes, make = rig
    fakes.nodes[1].read_override[(0x6060, 0)] = 0           # mode never reads back as CSP
    fakes.nodes[4].read_override[(0x1A00, 3)] = 0x606C0020  # TPDO read back with velocity actual
    fakes.nodes[4].read_override[(0x1017, 0)] = 7
    with pytest.raises(DriveError) as e:
        make().start()
    probs = e.value.problems
    assert e.value.code == "E_COMMISSIONING"
    assert [p.split(":")[0] for p in probs] == ["drive node 1 (cable 1)", "drive node 4 (cable 4)",
                                                "drive node 4 (cable 4)"], probs
    assert "0x6060:00" in probs[0] and "0x1A00" in probs[1] and "0x1017:00" in probs[2]
    assert all(p in str(e.value) for p in probs)
    assert all(fakes.nodes[n].nmt == "pre-operational" for n in fakes.nodes)   # never started


def test_not_a_cia402_device_refused(rig):
    cfg, fakes, make = rig
    fakes.nodes[2].read_override[(0x1000, 0)] = 0x00000191
    with pytest.raises(DriveError, match=r"drive node 2 .*device type.*not a CiA 402"):
        make().start()


def test_boot_timeout_names_the_node(rig):
    cfg, fakes, make = rig
    fakes.nodes[2].boot = False
    m = make()
    t0 = time.monotonic()
    with pytest.raises(DriveError) as e:
        m.start()
    took = time.monotonic() - t0
    msg = str(e.value)
    assert "drive node 2 (cable 2)" in msg and "boot-up" in msg and "node 1" not in msg
    assert cfg.drives.boot_timeout_s <= took < cfg.drives.boot_timeout_s + 0.5


def test_enable_stream_and_follow(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    # before enabling, the drives are held at their actual position
    cycle(m, fakes)
    cycle(m, fakes)
    assert all(fakes.nodes[n].target == 1234 for n in fakes.nodes)
    # CiA 402: torque actual is motor torque, + toward increasing counts; a taut cable pulls
    # toward paying out, i.e. toward -direction (independent of the master's DriveScale)
    for d in cfg.drives.nodes:
        fakes.nodes[d.node_id].torque = -d.direction * 111
    enable(m, fakes)
    assert m.power_state().states == (P.OPERATION_ENABLED,) * 4
    sc = [m._scales[i] for i in range(4)]
    base = [fb.rest_length_m for fb in m.feedback]
    for k in range(50):
        lengths = [b + 1e-4 * k for b in base]
        cycle(m, fakes, lengths, torques=(0.235,) * 4)
    # SYNC goes out before the RPDOs: a setpoint is applied at the next SYNC (one cycle late)
    assert m.feedback[0].rest_length_m == pytest.approx(base[0] + 48e-4, abs=1e-6)
    cycle(m, fakes, lengths, torques=(0.235,) * 4)
    for i, fb in enumerate(m.feedback):
        assert fb.rest_length_m == pytest.approx(base[i] + 49e-4, abs=1e-6)
        assert fakes.nodes[fb.node_id].target == sc[i].counts_from_length(base[i] + 49e-4)
        assert fb.tension_n == pytest.approx(111 * 2.12 / 1000 / 0.010)
        assert fb.missed_total == 0
    ev = m.events()
    trans = [e for e in ev if e.kind == "transition"]
    assert {e.node_id for e in trans} == {1, 2, 3, 4}
    assert any("Switched on -> Operation enabled" in e.text for e in trans)


def test_master_rpdo_torque_offset_cia402_sign(rig):
    """The RPDO on the wire, decoded by hand from its mapping (0x6040 u16, 0x607A i32, 0x60B2
    i16, little endian), not with the codec: the torque offset that holds a 23.5 N tension is
    0.235 N*m = 111 per mille of 2.12 N*m, and (CiA 402: + toward increasing counts) its sign
    is opposite to the counts' direction of paying the cable out, on either drive direction."""
    cfg, fakes, make = rig
    m = make()
    m.start()
    cycle(m, fakes)
    cycle(m, fakes)
    enable(m, fakes)
    base = [fb.rest_length_m for fb in m.feedback]

    def wire(lengths):
        before = {d.node_id: fakes.nodes[d.node_id].rpdos for d in cfg.drives.nodes}
        cycle(m, fakes, lengths, torques=(0.235,) * 4)
        deadline = time.monotonic() + 2.0       # the fakes' thread takes the RPDOs off the bus
        while any(fakes.nodes[n].rpdos <= k for n, k in before.items()) and time.monotonic() < deadline:
            time.sleep(0.001)
        out = []
        for d in cfg.drives.nodes:
            data = fakes.nodes[d.node_id].last_rpdo
            assert len(data) == 8
            out.append((int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:6], "little", signed=True),
                        int.from_bytes(data[6:8], "little", signed=True)))
        return out

    at = wire(base)
    out = wire([b + 1e-3 for b in base])           # 1 mm more cable paid out
    directions = {d.direction for d in cfg.drives.nodes}
    assert directions == {1, -1}                   # the default configuration has both
    for d, (cw0, c0, tq0), (cw1, c1, tq1) in zip(cfg.drives.nodes, at, out):
        assert cw0 & 0x0F == 0x0F and cw1 & 0x0F == 0x0F
        payout = c1 - c0
        # 1 mm on a 10 mm drum, 65536 counts per turn: 1043 counts
        assert abs(payout) == pytest.approx(1e-3 / (2 * math.pi * 0.010) * 65536, abs=1)
        assert abs(tq1) == 111 and tq0 == tq1
        assert (tq1 > 0) == (payout < 0), (d.node_id, d.direction, payout, tq1)
        assert tq1 == (111 if d.direction == -1 else -111)


def test_power_timeout_names_drive_and_state(rig):
    cfg, fakes, make = rig
    fakes.nodes[4].obey = False
    m = make()
    m.start()
    m.request_power("enabled")
    t_end = time.monotonic() + cfg.drives.state_timeout_s + 0.2
    while time.monotonic() < t_end:
        cycle(m, fakes)
    st = m.power_state()
    assert not st.reached and "node 4" in st.error and "Switch on disabled" in st.error
    assert st.states[:3] == (P.OPERATION_ENABLED,) * 3


def test_quick_stop_and_fault_reset(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    enable(m, fakes)
    m.request_power("quick_stop")
    for _ in range(3):
        cycle(m, fakes)
    assert m.power_state().reached and all(n.state == P.QUICK_STOP_ACTIVE for n in fakes.nodes.values())
    fakes.nodes[1].state = P.FAULT
    cycle(m, fakes)
    assert m.feedback[0].fault
    m.fault_reset()
    for _ in range(4):
        cycle(m, fakes)
    assert fakes.nodes[1].state == P.SWITCH_ON_DISABLED and not m.feedback[0].fault
    assert m.power_state().reached and m.power_state().target == "disabled"
    assert any(e.kind == "fault_reset" and e.node_id == 1 for e in m.events())


def test_heartbeat_loss_detected_within_timeout(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    for _ in range(5):
        cycle(m, fakes)
    fakes.nodes[4].heartbeat = False
    timeout = cfg.drives.drive_heartbeat_timeout_s
    t_stop = time.monotonic()
    lost_at = None
    while time.monotonic() < t_stop + timeout + 0.3:
        cycle(m, fakes)
        ev = [e for e in m.events() if e.kind == "heartbeat_lost"]
        if ev:
            lost_at = ev[0].time_s
            assert ev[0].node_id == 4 and "drive node 4" in ev[0].text
            break
    assert lost_at is not None
    last = m.feedback[3].last_heartbeat_s
    assert timeout < lost_at - last <= timeout + 0.03
    assert lost_at - t_stop <= timeout + 0.03       # last heartbeat was before the stop
    assert [fb.heartbeat_ok for fb in m.feedback] == [True, True, True, False]
    fakes.nodes[4].heartbeat = True
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end and not m.feedback[3].heartbeat_ok:
        cycle(m, fakes)
    assert m.feedback[3].heartbeat_ok
    assert any(e.kind == "heartbeat_back" for e in m.events())


def test_master_heartbeat_produced(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    spy = can.Bus(interface="virtual", channel=cfg.bus.channel)
    try:
        t_end = time.monotonic() + 0.35
        while time.monotonic() < t_end:
            cycle(m, fakes)
            time.sleep(0.002)
        beats = []
        while (msg := spy.recv(0)) is not None:
            if msg.arbitration_id == 0x764:
                beats.append(msg)
    finally:
        spy.shutdown()
    assert 3 <= len(beats) <= 5 and all(bytes(b.data) == b"\x05" for b in beats)


def test_emcy_decoded(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    fakes.send(0x082, struct.pack("<HBH3x", 0x8611, 0x21, 0x8611))
    time.sleep(0.01)
    m.poll(time.monotonic())
    e = m.feedback[1].last_emcy
    assert e.error_code == 0x8611 and e.name == "Following error" and e.drive_error_code == 0x8611
    assert e.register_bits == ("generic", "device profile")
    ev = [x for x in m.events() if x.kind == "emcy"]
    assert ev and ev[0].node_id == 2 and "Following error" in ev[0].text and "0x603F = 0x8611" in ev[0].text


def test_garbage_frames_counted_never_raise(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    cycle(m, fakes)
    before = (m.feedback[0].statusword, m.feedback[0].position_counts)
    fakes.send(0x181, b"\x01\x02\x03\x04\x05")                 # short TPDO
    fakes.send(0x181, b"")                                      # empty TPDO
    fakes.send(0x701, b"\x05\x05\x05")                          # long heartbeat
    fakes.send(0x701, b"\x42")                                  # unknown NMT state
    fakes.send(0x081, b"\x11\x22")                              # short EMCY
    fakes.send(0x181, bytes(8))                                 # one well-formed TPDO (all zero)
    fakes.bus.send(can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False))
    time.sleep(0.01)
    m.poll(time.monotonic())
    fb = m.feedback[0]
    assert fb.garbage_frames == 6
    # the one well-formed TPDO in the burst was decoded; the garbage changed nothing else
    assert fb.position_counts == 0 and fb.statusword == 0
    assert before[1] == 1234
    assert [f.garbage_frames for f in m.feedback[1:]] == [0, 0, 0]
    assert any(e.kind == "garbage" and e.node_id == 1 for e in m.events())


def test_foreign_and_extended_frames_ignored(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    fakes.bus.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=True))
    fakes.send(0x123, bytes(8))                                  # another device: filtered
    time.sleep(0.01)
    m.poll(time.monotonic())
    assert m.feedback[0].tpdo_count == 0 and m.frames_ignored == 2
    assert m.feedback[0].garbage_frames == 0


def test_missed_tpdo_counted(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    for _ in range(3):
        cycle(m, fakes)
    fakes.nodes[1].tpdo = False
    for _ in range(5):
        cycle(m, fakes, expect=[1, 2, 3])
    fakes.nodes[1].tpdo = True
    cycle(m, fakes)       # counts the 5th miss at this SYNC
    cycle(m, fakes)
    fb = m.feedback[0]
    assert fb.missed_total == 5 and fb.missed_consecutive == 0
    assert [f.missed_total for f in m.feedback[1:]] == [0, 0, 0]
    assert any(e.kind == "tpdo_missed" and "back after 5" in e.text for e in m.events())


def test_bad_setpoint_refused_and_nothing_sent(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    enable(m, fakes)
    syncs = fakes.sync_count
    with pytest.raises(DriveError, match="node 3"):
        m.send(time.monotonic(), [0.14, 0.14, math.nan, 0.14], [0.0] * 4)
    with pytest.raises(DriveError, match="need 4"):
        m.send(time.monotonic(), [0.14] * 3, [0.0] * 4)
    time.sleep(0.01)
    assert fakes.sync_count == syncs


def test_bus_load_refused_before_opening(cfg):
    fast = replace(cfg, bus=replace(cfg.bus, bitrate_bps=250_000))
    with pytest.raises(DriveError) as e:
        Cia402Master(master_settings(fast), 0.002)
    assert e.value.step == "bus load" and "exceeds the ceiling 70 %" in str(e.value)


def test_close_disables_and_is_idempotent(rig):
    cfg, fakes, make = rig
    m = make()
    m.start()
    enable(m, fakes)
    m.close()
    m.close()
    time.sleep(0.02)
    assert all(n.state == P.SWITCH_ON_DISABLED and n.nmt == "pre-operational" for n in fakes.nodes.values())
    with pytest.raises(DriveError, match="not started"):
        m.send(time.monotonic(), [0.14] * 4, [0.0] * 4)


class _NullBus(can.BusABC):
    def __init__(self):
        super().__init__(channel="null")
        self.rx = []
        self.sent = 0
        self.channel_info = "null"

    def send(self, msg, timeout=None):
        self.sent += 1

    def _recv_internal(self, timeout):
        return (self.rx.pop() if self.rx else None), True


def test_cyclic_path_allocates_nothing_that_stays(cfg):
    import tracemalloc
    bus = _NullBus()
    m = Cia402Master(master_settings(cfg), CYCLE_S, bus=bus)
    m._start_unconfigured(0.0)
    m.request_power("enabled")
    frames = [can.Message(arbitration_id=0x180 + n, data=TPDO.pack(0x0237, 100 * n, 111),
                          is_extended_id=False) for n in (1, 2, 3, 4)]
    lengths, torques = [0.145] * 4, [0.1] * 4
    for k in range(200):                      # warm up (event queue, caches)
        bus.rx = list(frames)
        m.poll(k * CYCLE_S)
        m.send(k * CYCLE_S, lengths, torques)
    m.events()
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for k in range(200, 2200):
        bus.rx = list(frames)
        m.poll(k * CYCLE_S)
        m.send(k * CYCLE_S, lengths, torques)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert bus.sent >= 2200 * 5
    assert all(fb.state == P.OPERATION_ENABLED and fb.missed_total == 0 for fb in m.feedback)
    assert (after - before) / 2000 < 4            # bytes retained per cycle: none in practice
    assert peak - before < 4096                   # transient: a few floats, the rx list
    m.close()
    bus.shutdown()


def test_poll_before_start_reads_nothing(cfg):
    bus = _NullBus()
    bus.rx = [can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)]
    m = Cia402Master(master_settings(cfg), CYCLE_S, bus=bus)
    fbs = m.poll(0.0)
    assert len(bus.rx) == 1 and fbs[0].tpdo_count == 0 and not fbs[0].heartbeat_ok
    m.close()
    bus.shutdown()
