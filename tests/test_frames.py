"""The master's cyclic frame paths (drivers.frames): each raw path reads and writes exactly the
frames python-can's own code reads and writes on the same bus (the oracle: python-can's
PairBus / SocketCAN encoders and decoders, not drivers.frames)."""
from __future__ import annotations

import errno
import socket
import struct

import can
import pytest
from can.interfaces.socketcan.socketcan import build_can_frame

from drivers import frames as F
from drivers.pairbus import PairBus, socket_pair

MSGS = [
    can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False),
    can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False),
    can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False),
    can.Message(arbitration_id=0x12345, data=b"\x01\x02", is_extended_id=True),
    can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True, is_extended_id=False),
]


def _expect(m: can.Message, socketcan: bool = False):
    """(can_id with the SocketCAN flag bits, data) that python-can's message stands for (a remote
    frame read from SocketCAN carries its DLC's bytes, as python-can's capture_message gives)."""
    cid = m.arbitration_id | (F.EFF if m.is_extended_id else 0) | (F.RTR if m.is_remote_frame else 0) | \
        (F.ERR if m.is_error_frame else 0)
    return cid, bytes(m.dlc) if socketcan and m.is_remote_frame else bytes(m.data)


@pytest.fixture()
def pair():
    a, b = socket_pair()
    bus_a, bus_b = PairBus(sock=a), PairBus(sock=b)
    yield bus_a, bus_b
    bus_a.shutdown()
    bus_b.shutdown()


def test_pair_path_reads_what_pairbus_sends(pair):
    tx, rx = pair
    path = F.frame_path(rx)
    assert isinstance(path, F.PairPath)
    for m in MSGS:
        tx.send(m)
    got = [path.recv() for _ in MSGS]
    assert [(c, bytes(d)) for c, d in got] == [_expect(m) for m in MSGS]
    assert path.recv() is None                        # empty: never blocks


def test_pair_path_sends_what_pairbus_reads(pair):
    tx, rx = pair
    path = F.frame_path(tx)
    frame, buf, off = path.frame(0x201, 8)
    buf[off:off + 8] = bytes(range(10, 18))
    path.send(frame)
    sync = path.frame(0x080, 0)[0]
    path.send(sync)
    m1, m2 = rx.recv(1.0), rx.recv(1.0)
    assert (m1.arbitration_id, bytes(m1.data), m1.is_extended_id) == (0x201, bytes(range(10, 18)), False)
    assert (m2.arbitration_id, m2.dlc, bytes(m2.data)) == (0x080, 0, b"")
    assert m1.timestamp > 0                           # stamped at send, as PairBus.send does


def test_pair_path_full_buffer_and_closed_peer_are_can_errors(pair):
    tx, rx = pair
    path = F.frame_path(tx)
    frame = path.frame(0x201, 8)[0]
    with pytest.raises(can.CanOperationError) as ei:
        for _ in range(100000):
            path.send(frame)
    assert ei.value.error_code == errno.ENOBUFS
    rpath = F.frame_path(rx)
    tx.shutdown()
    while True:                                        # drain, then the close is seen
        try:
            if rpath.recv() is None:
                break
        except can.CanOperationError as e:
            assert "closed" in str(e)
            break


def test_filtered_pairbus_and_virtual_bus_take_the_generic_path(pair):
    tx, rx = pair
    rx.set_filters([{"can_id": 0x181, "can_mask": 0x7FF}])
    assert isinstance(F.frame_path(rx), F.GenericPath)
    v = can.Bus(interface="virtual", channel="frames-test")
    try:
        assert isinstance(F.frame_path(v), F.GenericPath)
    finally:
        v.shutdown()
    path = F.frame_path(rx)
    tx.send(MSGS[1])                                   # filtered out
    tx.send(MSGS[0])
    c, d = path.recv()
    assert (c, bytes(d)) == _expect(MSGS[0])


class _FakeSocketcan:
    """A raw CAN socket stood in for by a datagram socket pair: one datagram per struct can_frame."""

    def __init__(self):
        self.socket, self.peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


def test_socketcan_path_decodes_python_cans_frames():
    fake = _FakeSocketcan()
    try:
        path = F.SocketcanPath(fake.socket)
        for m in MSGS:
            fake.peer.send(build_can_frame(m))         # python-can's own encoder
        got = [path.recv() for _ in MSGS]
        assert [(c, bytes(d)) for c, d in got] == [_expect(m, socketcan=True) for m in MSGS]
        assert path.recv() is None
        # a standard-format frame's id is its low 11 bits (python-can's capture_message masks
        # can_id with 0x7FF unless EFF is set): stray bits above never reach the dispatch
        fake.peer.send(struct.pack("=IBxxB8s", F.ERR | 0x940, 8, 8, bytes(8)))
        assert path.recv()[0] == F.ERR | 0x140
    finally:
        fake.socket.close()
        fake.peer.close()


def test_socketcan_path_sends_python_cans_bytes():
    fake = _FakeSocketcan()
    try:
        path = F.SocketcanPath(fake.socket)
        frame, buf, off = path.frame(0x203, 8)
        buf[off:off + 8] = bytes(range(8))
        path.send(frame)
        assert fake.peer.recv(72) == build_can_frame(
            can.Message(arbitration_id=0x203, data=bytes(range(8)), is_extended_id=False))
        path.send(path.frame(0x080, 0)[0])
        assert fake.peer.recv(72) == build_can_frame(can.Message(arbitration_id=0x080, data=b"",
                                                                 is_extended_id=False))
    finally:
        fake.socket.close()
        fake.peer.close()


def test_socketcan_path_full_send_buffer_is_a_can_error_naming_it():
    fake = _FakeSocketcan()
    try:
        path = F.SocketcanPath(fake.socket)
        frame = path.frame(0x201, 8)[0]
        with pytest.raises(can.CanOperationError) as ei:
            for _ in range(100000):                     # the peer never reads: the buffer fills
                path.send(frame)
        assert ei.value.error_code == errno.ENOBUFS and "transmit buffer full" in str(ei.value)
    finally:
        fake.socket.close()
        fake.peer.close()
