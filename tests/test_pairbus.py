"""drivers.pairbus (a python-can bus over a Unix socket pair) and drivers.sim.process (the
simulated drives in their own process on it)."""
from __future__ import annotations

import math
import socket
import time
from dataclasses import replace

import can
import pytest

from controller.config import load_config, master_settings
from drivers import power as P
from drivers.cia402 import Cia402Master
from drivers.pairbus import FRAME_BYTES, PairBus, socket_pair
from drivers.sim.process import SimProcess, SimProcessError


@pytest.fixture
def pair():
    a, b = socket_pair()
    ba, bb = PairBus(sock=a), PairBus(sock=b)
    yield ba, bb
    ba.shutdown()
    bb.shutdown()


def _msg(cid, data=b"", **kw):
    return can.Message(arbitration_id=cid, data=data, is_extended_id=kw.pop("ext", False), check=True, **kw)


def test_frames_round_trip_in_order(pair):
    a, b = pair
    sent = [_msg(0x080), _msg(0x181, bytes(range(8))), _msg(0x1ABCDEF, b"\x01\x02", ext=True),
            _msg(0x701, is_remote_frame=True, dlc=1)]
    for m in sent:
        a.send(m)
    got = [b.recv(1.0) for _ in sent]
    for m, g in zip(sent, got):
        assert g is not None
        assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame, g.dlc, bytes(g.data)) == \
            (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
        assert g.timestamp > 0
    assert b.recv(0.0) is None


def test_recv_timeout_and_zero(pair):
    a, b = pair
    t0 = time.monotonic()
    assert b.recv(0.05) is None
    assert 0.04 <= time.monotonic() - t0 < 1.0
    assert b.recv(0) is None


def test_filters_skip_non_matching_frames_without_giving_up(pair):
    a, b = pair
    b.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    for cid in (0x100, 0x200, 0x181, 0x300, 0x181):
        a.send(_msg(cid, b"\x00"))
    # recv(0) returns the matching frame behind two foreign ones (python-can's virtual bus
    # would give up at the first non-matching frame)
    assert b.recv(0).arbitration_id == 0x181
    assert b.recv(0).arbitration_id == 0x181
    assert b.recv(0) is None


def test_full_buffer_and_closed_peer_are_can_errors(pair):
    a, b = pair
    with pytest.raises(can.CanOperationError, match="buffer full"):
        for _ in range(100000):          # nobody reads b: the socket buffer fills, send never blocks
            a.send(_msg(0x080))
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(_msg(0x080))
    a2, b2 = socket_pair()
    pa = PairBus(sock=a2)
    b2.close()
    with pytest.raises(can.CanOperationError, match="closed"):
        pa.recv(0.1)
    pa.shutdown()


def test_bad_channel_and_frames_refused(pair):
    a, _ = pair
    with pytest.raises(ValueError, match="file descriptor"):
        PairBus(channel="vcan0")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with pytest.raises(ValueError, match="SOCK_SEQPACKET"):
            PairBus(channel=s.fileno())
    finally:
        s.close()
    with pytest.raises(can.CanOperationError, match="classic CAN"):
        a.send(can.Message(arbitration_id=0x100, data=bytes(12), is_fd=True))
    assert FRAME_BYTES == 24


def test_sim_process_boots_enables_and_follows_over_the_pair_bus():
    """The master drives the four simulated drives running in a child process: boot-up, SDO
    configuration, enable, CSP streaming with TPDO feedback (tensions at the pretension)."""
    c = load_config()
    cfg = replace(c, drives=replace(c.drives, boot_timeout_s=10.0, state_timeout_s=2.0))
    sp = SimProcess.start(cfg.source if cfg.source != "<memory>" else None)
    try:
        assert sp.ready_line.startswith("READY nodes=1,2,3,4") and "interface=pair" in sp.ready_line
        m = Cia402Master(master_settings(cfg), 0.002, bus=sp.bus)
        m.start()
        m.request_power("enabled")
        nxt = time.monotonic()
        for _ in range(3000):
            now = time.monotonic()
            fbs = m.poll(now)
            if m.power_state().reached and all(fb.tpdo_count > 50 for fb in fbs):
                break
            lengths = [fb.rest_length_m if not math.isnan(fb.rest_length_m) else 0.14 for fb in fbs]
            m.send(now, lengths, [0.0] * 4)
            nxt += 0.002
            time.sleep(max(0.0, nxt - time.monotonic()))
        assert m.power_state().states == (P.OPERATION_ENABLED,) * 4, m.power_state()
        assert [fb.tension_n for fb in m.feedback] == pytest.approx([23.5] * 4, abs=1.0)
        assert "OK" in sp.command("inject snap 2")
        m.close()
    finally:
        rc = sp.stop()
    assert rc == 0 and sp.proc.poll() == 0


def test_sim_process_start_failure_is_explained(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("joint: {}\n")
    with pytest.raises(SimProcessError, match="config"):
        SimProcess.start(str(bad), timeout_s=30.0)


def test_sim_process_exits_when_the_master_side_closes():
    sp = SimProcess.start(None)
    sp.bus.shutdown()
    try:
        assert sp.proc.wait(10) == 0
        assert "ERROR bus: PairBus: " in sp.proc.stdout.read()    # EOF or reset, by timing
    finally:
        sp.stop()
