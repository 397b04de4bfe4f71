"""Commissioning (drivers.startup) of simulated drives with several drive profiles, in one process
on the python-can virtual bus; CAN-level failures (a bus that refuses frames, error frames).

Oracles: the simulated drive's own object dictionary and state (what it holds, what was
written to it, where its motor is), never the master's account of itself.
"""
from __future__ import annotations

import errno
import itertools
import math
import time
from dataclasses import replace

import can
import pytest

from controller.config import load_config, master_settings
from controller.sim_truth import truth_from_config
from drivers.base import DriveError
from drivers.canlink import LinkInfo, check_link, decode_error_frame, parse_link
from drivers.cia402 import Cia402Master
from drivers.sim.network import SimNetwork
from drivers.sim.profile import ProfileError, parse_profile

CYCLE_S = 0.002
_chan = itertools.count()

FIXED_EQUAL = {"name": "fixed-equal", "rpdo": {"mapping": [0x6040, 0x607A, 0x60B2], "fixed": True},
               "tpdo": {"mapping": [0x6041, 0x6064, 0x6077], "fixed": True}}
FIXED_VELOCITY = {"name": "fixed-differs", "rpdo": {"mapping": [0x6040, 0x60B2], "fixed": True},
                  "tpdo": {"mapping": [0x6041, 0x6064], "fixed": True}}
# matches none of the defaults: other frame orders, RPDO applied on receipt, no 0x60C2,
# a boot delay, an encoder offset
ODD = {"name": "odd", "rpdo": {"mapping": [0x607A, 0x6040], "fixed": True, "transmission": 255},
       "tpdo": {"mapping": [0x6064, 0x6077, 0x6041], "fixed": True},
       "absent": [0x60C2, 0x60B2], "boot_delay": "0.3 s", "encoder_offset": 4096}


def make_rig(profile_data, bus_wrapper=None, sdo_writes=()):
    c = load_config()
    nodes = tuple(replace(n, sdo_writes=tuple(sdo_writes)) for n in c.drives.nodes)
    cfg = replace(c, bus=replace(c.bus, interface="virtual", channel=f"cm{next(_chan)}"),
                  drives=replace(c.drives, boot_timeout_s=2.0, state_timeout_s=0.5, nodes=nodes))
    sim_bus = can.Bus(interface="virtual", channel=cfg.bus.channel)
    sim = SimNetwork(truth_from_config(cfg), sim_bus, profile=parse_profile(profile_data) if profile_data else None)
    sim.start_thread()
    bus = can.Bus(interface="virtual", channel=cfg.bus.channel)
    if bus_wrapper is not None:
        bus = bus_wrapper(bus)
    m = Cia402Master(master_settings(cfg), CYCLE_S, bus=bus)
    return cfg, sim, m, [sim, sim_bus, bus]


@pytest.fixture
def rig_factory():
    made = []

    def make(profile_data=None, bus_wrapper=None, sdo_writes=()):
        r = make_rig(profile_data, bus_wrapper, sdo_writes)
        made.append(r)
        return r[:3]
    yield make
    for _, sim, m, (_s, sim_bus, bus) in made:
        m.close()
        sim.stop_thread()
        sim_bus.shutdown()
        bus.shutdown()


def run(m, n, lengths=None, until=None):
    """The master's loop at CYCLE_S for n cycles (or until until())."""
    nxt = time.monotonic()
    for k in range(n):
        now = time.monotonic()
        fbs = m.poll(now)
        if until is not None and until():
            return True
        ls = lengths(k, fbs) if lengths is not None else [
            fb.rest_length_m if not math.isnan(fb.rest_length_m) else 0.14 for fb in fbs]
        m.send(now, ls, [0.05] * 4)
        nxt += CYCLE_S
        time.sleep(max(0.0, nxt - time.monotonic()))
    return False


def enable_and_step(m, sim, step_m=0.5e-3):
    """Enable, command +step_m on every cable and hold it; returns (wanted target counts,
    the targets the drives received, their positions). Targets must equal exactly (the codec);
    the positions follow within FOLLOW_COUNTS (the simulated servo under its load)."""
    m.request_power("enabled")
    assert run(m, 600, until=lambda: m.power_state().reached), m.power_state()
    base = [fb.rest_length_m for fb in m.feedback]
    run(m, 250, lengths=lambda k, fbs: [b + step_m * min(1.0, k / 50) for b in base])
    want = [m._scales[i].counts_from_length(base[i] + step_m) for i in range(4)]
    # a drive that left Operation enabled is sent its own position (hold): say so, not "codec"
    assert [s.state for s in sim.slaves] == ["Operation enabled"] * 4, (
        [s.state for s in sim.slaves], [s.emcy_sent[-3:] for s in sim.slaves], m.events()[-6:])
    return want, [s.target_counts for s in sim.slaves], [s.position_counts() for s in sim.slaves]


FOLLOW_COUNTS = 100        # 0.1 mm of cable at 65536 counts per 62.8 mm drum turn


def followed(res) -> bool:
    want, targets, pos = res
    return targets == want and all(abs(p - t) <= FOLLOW_COUNTS for p, t in zip(pos, targets))


def pdo_writes(slave) -> list[int]:
    """PDO objects the master wrote to this simulated drive (its SDO server's data store)."""
    return sorted(k for k in slave.node.data_store if 0x1400 <= k < 0x1C00)


def test_fixed_mapping_equal_to_the_wanted_one_is_not_written(rig_factory):
    cfg, sim, m = rig_factory(FIXED_EQUAL)
    m.start()
    for s, r in zip(sim.slaves, m.commissioning):
        assert pdo_writes(s) == [], (s.node_id, s.node.data_store.keys())
        assert r.problems == () and r.torque_ff and r.interpolation == "0x60C2"
        assert s.node.data_store[0x6060][0] == b"\x08"      # what differed was written
    res = enable_and_step(m, sim)
    assert followed(res), res


def test_fixed_mapping_that_differs_is_refused_listing_every_node(rig_factory):
    cfg, sim, m = rig_factory(FIXED_VELOCITY)
    with pytest.raises(DriveError) as ei:
        m.start()
    e = ei.value
    assert e.code == "E_COMMISSIONING" and e.step == "commissioning"
    assert len(e.problems) == 8, e.problems            # RPDO and TPDO on each of the 4 nodes
    for d in cfg.drives.nodes:
        mine = [p for p in e.problems if p.startswith(f"drive node {d.node_id} (cable {d.cable})")]
        assert len(mine) == 2, e.problems
        assert "RPDO1" in mine[0] and "read-only" in mine[0] and "missing 0x607A target position" in mine[0]
        assert "0x60B2:00/16 torque offset" in mine[0]       # what the drive holds is named
        assert "TPDO1" in mine[1] and "missing 0x6077 torque actual" in mine[1]
    assert all(s.nmt_name == "pre-operational" for s in sim.slaves)      # never started
    assert all(s._od_value(0x1600, 1) == 0x60400010 for s in sim.slaves)  # the drive's own mapping kept


def test_no_60c2_falls_back_to_1006_then_to_sync(rig_factory):
    cfg, sim, m = rig_factory({"absent": [0x60C2]})
    m.start()
    assert {r.interpolation for r in m.commissioning} == {"0x1006"}
    assert all(s.interpolation_s == pytest.approx(CYCLE_S) for s in sim.slaves)
    assert all(fb.interpolation == "0x1006" for fb in m.feedback)
    res = enable_and_step(m, sim)
    assert followed(res), res
    cfg, sim, m = rig_factory({"absent": [0x60C2, 0x1006]})
    m.start()
    assert {r.interpolation for r in m.commissioning} == {"SYNC"}
    res = enable_and_step(m, sim)
    # the drive measured the SYNC period it interpolates over (a loaded host stretches it)
    assert all(s.interpolation_s is None and 0 < s.sync_period_s < 50 * CYCLE_S for s in sim.slaves)
    assert followed(res), res


def test_no_60b2_means_no_torque_feed_forward_on_that_drive(rig_factory):
    cfg, sim, m = rig_factory({"absent": [0x60B2]})
    m.start()
    assert [fb.torque_ff for fb in m.feedback] == [False] * 4
    assert all(len(frame.data) == 6 for frame, _, _ in m._rpdo)  # controlword + target only (virtual bus)
    assert all(s.rpdo_objects == (0x6040, 0x607A) for s in sim.slaves)
    res = enable_and_step(m, sim)
    assert followed(res), res
    assert all(s.torque_offset_permille == 0 for s in sim.slaves)
    assert all(s.garbage_frames == 0 for s in sim.slaves)


def test_a_profile_matching_none_of_the_defaults(rig_factory):
    cfg, sim, m = rig_factory(ODD)
    t0 = time.monotonic()
    m.start()
    assert time.monotonic() - t0 >= 0.3                          # waited for the late boot-up
    for s, r in zip(sim.slaves, m.commissioning):
        # the remap was tried (PDO disabled, mapping refused read-only) and the PDO restored
        assert pdo_writes(s) == [0x1400, 0x1800]
        assert (s._od_value(0x1400, 1), s._od_value(0x1800, 1)) == (0x200 + s.node_id, 0x180 + s.node_id)
        assert r.rpdo.objects == (0x607A, 0x6040) and r.rpdo.transmission == 255
        assert r.tpdo.objects == (0x6064, 0x6077, 0x6041)
        assert not r.torque_ff and r.interpolation == "0x1006"
        assert any("adopted" in n for n in r.notes)
    res = enable_and_step(m, sim)
    assert followed(res), res
    # the master decodes the drive's own frame order: what it reports is the drive's position
    assert [fb.position_counts for fb in m.feedback] == pytest.approx(res[2], abs=FOLLOW_COUNTS)


def test_limited_mapping_keeps_the_drives_own(rig_factory):
    cfg, sim, m = rig_factory({"rpdo": {"mapping": [0x6040, 0x607A], "max_objects": 2}})
    m.start()
    assert all(r.rpdo.objects == (0x6040, 0x607A) and not r.torque_ff for r in m.commissioning)
    assert all(s._od_value(0x1400, 1) == 0x200 + s.node_id for s in sim.slaves)   # valid again
    res = enable_and_step(m, sim)
    assert followed(res), res


def test_drive_limits_written_verified_and_enforced_by_the_drive(rig_factory):
    cfg, sim, m = rig_factory()
    lo_hi = [(0.1440, 0.1452)] * 4
    m.set_drive_limits(lo_hi, 150.0)
    m.start()
    for i, s in enumerate(sim.slaves):
        sc = m._scales[i]
        a, b = sorted((sc.counts_from_length(0.1440), sc.counts_from_length(0.1452)))
        assert s.position_limits == (a, b)
        # 150 N on a 10 mm drum at gear 1 = 1.5 N*m = 707.5 per mille of 2.12 N*m
        assert s.max_torque_permille == round(150.0 * 0.010 / 2.12 * 1000)
        assert m.feedback[i].drive_limits
    m.request_power("enabled")
    assert run(m, 600, until=lambda: m.power_state().reached)
    # the master is wrong on purpose: 10 mm beyond the range; the drive stops at its limit
    base = [fb.rest_length_m for fb in m.feedback]
    run(m, 200, lengths=lambda k, fbs: [b + 0.010 * min(1.0, k / 100) for b in base])
    for s in sim.slaves:
        assert s.target_counts in s.position_limits
        assert min(s.position_limits) - 2 <= s.position_counts() <= max(s.position_limits) + 2


def test_extra_sdo_writes_are_written_once_and_verified(rig_factory):
    cfg, sim, m = rig_factory(sdo_writes=[(0x6085, 0, 123456, "quick-stop deceleration"),
                                          (0x605A, 0, 2, "quick-stop option code")])   # 2 = the default
    m.start()
    for s, r in zip(sim.slaves, m.commissioning):
        assert s._od_value(0x6085) == 123456
        assert 0x605A not in s.node.data_store                       # already held: not written
        assert any("0x6085:00" in w for w in r.written) and any("0x605A:00" in k for k in r.kept)
    cfg, sim, m = rig_factory({"absent": [0x6085]}, sdo_writes=[(0x6085, 0, 1, "quick-stop deceleration"),
                                                                (0x2345, 0, 1, "vendor gain")])
    with pytest.raises(DriveError) as ei:
        m.start()
    p = ei.value.problems
    assert len(p) == 8 and sum("0x6085:00" in x and "cannot be read" in x for x in p) == 4
    assert sum("0x2345:00 (vendor gain) is not in the drive's EDS/DCF" in x for x in p) == 4, p


def test_bad_profiles_name_the_key():
    for data, key in (({"absent": [0x6041]}, "absent"), ({"rpdo": {"mapping": [0x6064]}}, "rpdo.mapping"),
                      ({"boot_delay": 3}, "boot_delay"), ({"tpdo": {"transmission": 255}}, "tpdo.transmission"),
                      ({"colour": "red"}, "colour"), ({"rpdo": {"fixed": "yes"}}, "rpdo.fixed")):
        with pytest.raises(ProfileError, match=key.replace(".", r"\.")):
            parse_profile(data)


class RefusingBus(can.BusABC):
    """A virtual bus whose send() raises ENOBUFS (TX queue full) once armed."""

    def __init__(self, inner):
        self.inner, self.armed = inner, False
        super().__init__(channel=inner.channel_info)

    def send(self, msg, timeout=None):
        if self.armed:
            raise can.CanOperationError("Failed to transmit: No buffer space available", error_code=errno.ENOBUFS)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def test_a_bus_that_refuses_frames_is_a_named_fault(rig_factory):
    cfg, sim, m = rig_factory(bus_wrapper=RefusingBus)
    m.start()
    run(m, 20)
    m.bus.armed = True
    with pytest.raises(DriveError) as ei:
        m.send(time.monotonic(), [fb.rest_length_m for fb in m.feedback], [0.0] * 4)
    assert ei.value.code == "E_CAN_TX" and "TX queue full (ENOBUFS)" in str(ei.value)
    assert "SYNC" in str(ei.value)
    ev = [e for e in m.events() if e.kind == "send_failed"]
    assert len(ev) == 1 and "ENOBUFS" in ev[0].text and m.link.tx_errors == 1


def test_error_frames_become_events_and_bus_off_a_fault(rig_factory):
    cfg, sim, m = rig_factory()
    m.start()
    inj = can.Bus(interface="virtual", channel=cfg.bus.channel)
    try:
        # controller problem: TX error-passive (class 0x004, data[1] = 0x20); 0x084 is also
        # node 4's EMCY COB-ID: an error frame must not be read as one
        inj.send(can.Message(arbitration_id=0x004 | 0x080, is_error_frame=True, is_extended_id=False,
                             data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))
        time.sleep(0.05)
        m.poll(time.monotonic())
        ev = [e for e in m.events() if e.kind == "can_error"]
        assert len(ev) == 1 and "TX error-passive" in ev[0].text and "bus error" in ev[0].text
        assert m.feedback[3].emcy_count == 0 and m.feedback[3].garbage_frames == 0
        inj.send(can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False, data=bytes(8)))
        time.sleep(0.05)
        with pytest.raises(DriveError) as ei:
            m.poll(time.monotonic())
        assert ei.value.code == "E_CAN_BUS_OFF" and "bus-off" in str(ei.value)
        inj.send(can.Message(arbitration_id=0x100, is_error_frame=True, is_extended_id=False, data=bytes(8)))
        time.sleep(0.05)
        m.poll(time.monotonic())                              # restarted: no longer raises
        assert any("restarted" in e.text for e in m.events())
    finally:
        inj.shutdown()


def test_link_bitrate_checked_against_the_config():
    can_json = ('[{"ifname":"can0","operstate":"UP","linkinfo":{"info_kind":"can","info_data":'
                '{"state":"ERROR-ACTIVE","bittiming":{"bitrate":500000,"sample_point":"0.875"}}}}]')
    info = parse_link("can0", can_json)
    assert (info.kind, info.state, info.bitrate_bps) == ("can", "ERROR-ACTIVE", 500000)
    with pytest.raises(DriveError) as ei:
        check_link(info, 1_000_000)
    assert ei.value.code == "E_BITRATE" and "500000" in str(ei.value) and "bus.bitrate" in str(ei.value)
    assert "as configured" in check_link(info, 500_000)
    vcan = parse_link("vcan0", '[{"ifname":"vcan0","operstate":"UNKNOWN","linkinfo":{"info_kind":"vcan"}}]')
    assert "no bitrate" in check_link(vcan, 1_000_000)
    off = LinkInfo("can0", "can", "UP", "BUS-OFF", 1_000_000)
    with pytest.raises(DriveError, match="BUS-OFF"):
        check_link(off, 1_000_000)
    assert decode_error_frame(0x020, bytes(8))[1].endswith("no ACK on transmission")
