"""Smoke test of the real kernel's SocketCAN on vcan (run by tools/hil, see conftest.py).

Negative checks ("frame X is NOT received") do not rely on a long timeout: frames on one
vcan interface reach each socket in send order, so after X we send a valid sentinel frame
and require the sentinel to be the first frame that arrives.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import struct
from pathlib import Path

import can
import pytest

from .conftest import ARPHRD_CAN, TIME_SCALE, HilProcessError

RECV_TIMEOUT_S = 2.0 * TIME_SCALE  # generous: a frame that should arrive arrives in us
CAN_FRAME_FMT = "=IB3x8s"  # struct can_frame, 16 bytes (CAN_MTU)
CAN_MTU = struct.calcsize(CAN_FRAME_FMT)
CANFD_MTU = 72
SENTINEL_ID = 0x7EF


def _recv_or_fail(bus: can.BusABC, what: str) -> can.Message:
    msg = bus.recv(RECV_TIMEOUT_S)
    assert msg is not None, f"{what}: no frame received within {RECV_TIMEOUT_S:.0f} s"
    return msg


def _send_sentinel(bus: can.BusABC) -> None:
    bus.send(can.Message(arbitration_id=SENTINEL_ID, is_extended_id=False, data=b"\xa5", check=True))


def _raw_socket(channel: str) -> socket.socket:
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    sock.bind((channel,))
    return sock


def _raw_recv(sock: socket.socket, timeout_s: float) -> tuple[int, bytes]:
    ready, _, _ = select.select([sock], [], [], timeout_s)
    assert ready, f"raw socket: no frame within {timeout_s:.0f} s"
    can_id, length, data = struct.unpack(CAN_FRAME_FMT, sock.recv(CANFD_MTU))
    return can_id, data[:length]


def test_interface_is_a_kernel_can_device(can_channel: str, hil_trace_dir: Path) -> None:
    sysdir = Path("/sys/class/net") / can_channel
    assert int((sysdir / "type").read_text()) == ARPHRD_CAN
    # vcan's default MTU is CANFD_MTU (72): it accepts classic and FD frame structs.
    assert int((sysdir / "mtu").read_text()) in (CAN_MTU, CANFD_MTU)
    (hil_trace_dir / "kernel.txt").write_text(f"{os.uname().release}\n")
    assert list(hil_trace_dir.iterdir()) == [hil_trace_dir / "kernel.txt"]


def test_frames_cross_between_two_socketcan_buses(socketcan_bus_factory, can_channel: str) -> None:
    tx = socketcan_bus_factory()
    rx = socketcan_bus_factory()
    sent = [
        can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(range(1, 9)), check=True),
        can.Message(arbitration_id=0x1ABCDE0F, is_extended_id=True, data=b"\x00\xff", check=True),
        can.Message(arbitration_id=0x000, is_extended_id=False, data=b"", check=True),
        can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=4, check=True),
    ]
    for msg in sent:
        tx.send(msg)
    for msg in sent:
        got = _recv_or_fail(rx, f"frame 0x{msg.arbitration_id:X}")
        assert got.arbitration_id == msg.arbitration_id
        assert got.is_extended_id == msg.is_extended_id
        assert got.is_remote_frame == msg.is_remote_frame
        assert got.dlc == msg.dlc
        assert bytes(got.data) == (b"" if msg.is_remote_frame else bytes(msg.data))
        assert got.channel == can_channel
        assert got.timestamp > 0


def test_own_frames_are_looped_back_only_on_request(socketcan_bus_factory) -> None:
    quiet = socketcan_bus_factory()  # default: CAN_RAW_RECV_OWN_MSGS off
    echo = socketcan_bus_factory(receive_own_messages=True)
    other = socketcan_bus_factory()
    quiet.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b"q", check=True))
    echo.send(can.Message(arbitration_id=0x102, is_extended_id=False, data=b"e", check=True))
    _send_sentinel(other)
    first_quiet = _recv_or_fail(quiet, "quiet bus")
    assert first_quiet.arbitration_id == 0x102, "quiet bus must not see its own 0x101"
    assert _recv_or_fail(quiet, "quiet bus").arbitration_id == SENTINEL_ID
    echo_ids = [_recv_or_fail(echo, "echo bus").arbitration_id for _ in range(3)]
    assert echo_ids == [0x101, 0x102, SENTINEL_ID]


def test_kernel_receive_filter_drops_other_ids(socketcan_bus_factory, can_channel: str) -> None:
    tx = socketcan_bus_factory()
    filtered = socketcan_bus_factory(
        can_filters=[{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]
    )
    # A raw socket with a kernel CAN_RAW_FILTER for extended ID 0x18FF0001 only.
    raw = _raw_socket(can_channel)
    try:
        eff_id = 0x18FF0001 | socket.CAN_EFF_FLAG
        raw.setsockopt(
            socket.SOL_CAN_RAW,
            socket.CAN_RAW_FILTER,
            struct.pack("=II", eff_id, socket.CAN_EFF_MASK | socket.CAN_EFF_FLAG),
        )
        tx.send(can.Message(arbitration_id=0x124, is_extended_id=False, data=b"\x01", check=True))
        tx.send(can.Message(arbitration_id=0x18FF0002, is_extended_id=True, data=b"\x02", check=True))
        tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x03", check=True))
        tx.send(can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=b"\x04", check=True))

        # Read the bus's socket directly, bypassing python-can's software filter: what
        # arrives there passed the kernel filter.
        ready, _, _ = select.select([filtered.socket], [], [], RECV_TIMEOUT_S)
        assert ready, "filtered bus: 0x123 did not arrive"
        can_id, length, data = struct.unpack(CAN_FRAME_FMT, filtered.socket.recv(CANFD_MTU))
        assert (can_id, data[:length]) == (0x123, b"\x03"), "kernel filter let 0x124/EFF through"
        ready, _, _ = select.select([filtered.socket], [], [], 0.2 * TIME_SCALE)
        assert not ready, "kernel filter let a second frame through (expected only 0x123)"

        assert _raw_recv(raw, RECV_TIMEOUT_S) == (eff_id, b"\x04")
        ready, _, _ = select.select([raw], [], [], 0.2 * TIME_SCALE)
        assert not ready, "raw socket received a frame its filter excludes"
    finally:
        raw.close()


def test_python_can_filtered_bus_receives_only_matching_id(socketcan_bus_factory) -> None:
    tx = socketcan_bus_factory()
    rx = socketcan_bus_factory(can_filters=[{"can_id": 0x200, "can_mask": 0x7F0, "extended": False}])
    for arb_id in (0x1FF, 0x20A, 0x210, 0x205):
        tx.send(can.Message(arbitration_id=arb_id, is_extended_id=False, data=b"x", check=True))
    assert _recv_or_fail(rx, "0x20A").arbitration_id == 0x20A
    assert _recv_or_fail(rx, "0x205").arbitration_id == 0x205


def test_kernel_rejects_invalid_frames(socketcan_bus_factory, can_channel: str) -> None:
    tx = socketcan_bus_factory()  # classic CAN socket (no CAN_RAW_FD_FRAMES)
    rx = socketcan_bus_factory()

    # python-can itself refuses DLC 9 on classic CAN when check=True ...
    with pytest.raises(ValueError):
        can.Message(arbitration_id=0x100, data=bytes(8), dlc=9, check=True)
    # ... and the kernel refuses 9 data bytes on a classic socket when that check is
    # bypassed (python-can then writes a 17-byte struct, not CAN_MTU).
    bad = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(9), check=False)
    with pytest.raises(can.CanOperationError) as excinfo:
        tx.send(bad)
    assert excinfo.value.error_code == errno.EINVAL
    # Gotcha: dlc=9 with 8 data bytes and check=False is NOT rejected: python-can sends
    # len=8 with len8_dlc=9 (a valid ISO 11898-1 DLC code), the kernel forwards 8 bytes.
    odd = can.Message(arbitration_id=0x103, is_extended_id=False, data=bytes(range(8)), check=False)
    odd.dlc = 9
    tx.send(odd)
    got = _recv_or_fail(rx, "len8_dlc frame")
    assert (got.arbitration_id, bytes(got.data)) == (0x103, bytes(range(8)))

    raw = _raw_socket(can_channel)
    try:
        frame_len9 = struct.pack(CAN_FRAME_FMT, 0x101, 9, bytes(8))
        with pytest.raises(OSError) as raw_exc:
            raw.send(frame_len9)
        assert raw_exc.value.errno == errno.EINVAL
        # A CAN FD sized write on a socket without CAN_RAW_FD_FRAMES is rejected too.
        with pytest.raises(OSError) as fd_exc:
            raw.send(struct.pack("=IBBxx64s", 0x102, 12, 0, bytes(64)))
        assert fd_exc.value.errno == errno.EINVAL
        # A truncated write (not CAN_MTU) is rejected.
        with pytest.raises(OSError) as short_exc:
            raw.send(frame_len9[:12])
        assert short_exc.value.errno == errno.EINVAL
    finally:
        raw.close()

    _send_sentinel(tx)
    first = _recv_or_fail(rx, "sentinel")
    assert first.arbitration_id == SENTINEL_ID, f"a rejected frame reached the bus: {first}"


def test_start_process_helper_talks_to_a_child_over_vcan(
    start_process, socketcan_bus_factory, can_channel: str, hil_trace_dir: Path
) -> None:
    # A stdlib-only child (fast start in the guest): echo one frame back with id + 1.
    child = (
        "import socket, struct, sys\n"
        "s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)\n"
        "s.bind((sys.argv[1],))\n"
        "print('ECHO READY on', sys.argv[1], flush=True)\n"
        "cid, n, d = struct.unpack('=IB3x8s', s.recv(16))\n"
        "s.send(struct.pack('=IB3x8s', cid + 1, n, d[:n][::-1]))\n"
        "print('echoed', hex(cid), flush=True)\n"
    )
    bus = socketcan_bus_factory()
    proc = start_process(["-c", child, can_channel], ready=r"^ECHO READY on ", name="echo")
    assert proc.returncode is None
    bus.send(can.Message(arbitration_id=0x321, is_extended_id=False, data=b"\x01\x02\x03", check=True))
    reply = _recv_or_fail(bus, "echo reply")
    assert reply.arbitration_id == 0x322
    assert bytes(reply.data) == b"\x03\x02\x01"
    proc.wait_for_line(r"^echoed 0x321$", RECV_TIMEOUT_S)
    assert proc.wait(RECV_TIMEOUT_S) == 0
    log = (hil_trace_dir / "echo.log").read_text()
    assert "ECHO READY on" in log and "echoed 0x321" in log


def test_start_process_helper_reports_early_exit(start_process) -> None:
    with pytest.raises(HilProcessError, match=r"exited with code 3(.|\n)*boom"):
        start_process(["-c", "import sys; print('boom'); sys.exit(3)"], ready="READY", name="dies")


def test_start_process_helper_times_out_then_stops_the_child(start_process) -> None:
    with pytest.raises(HilProcessError, match=r"within 0\.5 s"):
        start_process(["-c", "import time; time.sleep(600)"], ready="READY", timeout_s=0.5)
    proc = start_process(["-c", "import time; time.sleep(600)"], ready=None, name="sleeper")
    with pytest.raises(HilProcessError, match=r"printed no line matching"):
        proc.wait_for_line("never", timeout_s=0.2)
    assert proc.returncode is None  # still running: the helper does not kill on a timeout
    assert proc.stop(grace_s=5.0 * TIME_SCALE) == -15  # SIGTERM ends it
