"""Bus opening (clear errors), kernel filter lists, and trace recording without a reader thread."""
import errno
import os
import threading
from dataclasses import replace

import can
import pytest

from drivers import bus as B
from drivers.bus import BusError, TracedBus, drive_filters, open_bus
from drivers.settings import BusSettings


def vcfg(channel, **kw):
    return replace(BusSettings("virtual", channel, 1_000_000, 0.7, None), **kw)


def test_filters_cover_exactly_the_drive_cob_ids():
    f = drive_filters([1, 4])
    ids = sorted(x["can_id"] for x in f)
    assert ids == sorted([0x181, 0x081, 0x701, 0x581, 0x184, 0x084, 0x704, 0x584])
    assert all(x["can_mask"] == 0x7FF and x["extended"] is False for x in f)
    assert 0x581 not in [x["can_id"] for x in drive_filters([1], sdo=False)]
    with pytest.raises(ValueError, match="1..127"):
        drive_filters([0])


def test_unknown_interface_named():
    with pytest.raises(BusError, match="bus.interface must be one of"):
        open_bus(replace(vcfg("x"), interface="pcan"))


def _raise(err):
    def bus(*a, **k):
        raise OSError(err, os.strerror(err))
    return bus


def test_socketcan_without_af_can_says_so(monkeypatch):
    monkeypatch.setattr(B.can, "Bus", _raise(errno.EAFNOSUPPORT))
    with pytest.raises(BusError) as e:
        open_bus(replace(vcfg("vcan0"), interface="socketcan"))
    msg = str(e.value)
    assert "no SocketCAN" in msg and "AF_CAN" in msg and "virtual" in msg
    assert "ip link add dev vcan0 type vcan && sudo ip link set up vcan0" in msg
    assert e.value.__cause__ is None and e.value.step == "bus"


def test_socketcan_missing_interface_says_how_to_create_it(monkeypatch):
    monkeypatch.setattr(B.can, "Bus", _raise(errno.ENODEV))
    with pytest.raises(BusError, match=r"'vcan7': no such CAN interface; create it with: "
                                       r"sudo ip link add dev vcan7 type vcan"):
        open_bus(replace(vcfg("vcan7"), interface="socketcan"))
    with pytest.raises(BusError, match=r"'can0': no such CAN interface.*bitrate"):
        open_bus(replace(vcfg("can0"), interface="socketcan"))


def test_socketcan_on_this_kernel_gives_a_bus_error_not_a_traceback():
    # Whatever this kernel offers (no AF_CAN here; a real kernel without vcan9 elsewhere),
    # opening a non-existent interface must give a BusError that says what to do.
    with pytest.raises(BusError, match="ip link"):
        open_bus(replace(vcfg("vcan9"), interface="socketcan"))


def _frames(i):
    return can.Message(arbitration_id=0x181, data=bytes([i] * 8), is_extended_id=False, check=True)


@pytest.mark.parametrize("ext", ["log", "asc"])
def test_trace_records_sent_and_received_without_a_thread(tmp_path, ext):
    path = str(tmp_path / f"t.{ext}")
    threads = threading.active_count()
    b = open_bus(vcfg(f"trace-{ext}"), [1], trace_path=path)
    peer = can.Bus(interface="virtual", channel=f"trace-{ext}")
    try:
        assert isinstance(b, TracedBus) and threading.active_count() == threads
        for i in range(3):
            peer.send(_frames(i))
        got = [b.recv(0.1) for _ in range(3)]
        assert [m.data[0] for m in got] == [0, 1, 2]
        b.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False, check=True))
        b.send(can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False, check=True))
        assert peer.recv(0.1).arbitration_id == 0x080
    finally:
        b.shutdown()
        peer.shutdown()
    read = list(can.LogReader(path))
    assert [m.arbitration_id for m in read] == [0x181, 0x181, 0x181, 0x080, 0x201]
    assert bytes(read[4].data) == bytes(range(8)) and read[3].dlc == 0
    stamps = [m.timestamp for m in read]
    assert stamps == sorted(stamps)
    if ext == "log":
        assert all(t > 1e9 for t in stamps)          # wall clock, also for the sent frames
        text = open(path).read().splitlines()
        assert text[0].endswith("181#0000000000000000 R") and text[3].endswith("080# T")


def test_trace_dir_from_config(tmp_path):
    b = open_bus(vcfg("trace-dir", trace_dir=str(tmp_path / "traces")), [1])
    try:
        assert isinstance(b, TracedBus) and b.path.endswith("-trace-dir.log")
        b.send(_frames(7))
    finally:
        b.shutdown()
    files = os.listdir(tmp_path / "traces")
    assert len(files) == 1 and "181#0707070707070707" in open(tmp_path / "traces" / files[0]).read()


def test_trace_unwritable_is_a_bus_error(tmp_path):
    with pytest.raises(BusError, match="cannot write trace"):
        open_bus(vcfg("trace-bad"), [1], trace_path=str(tmp_path / "missing" / "x.log"))


def test_trace_rejects_unknown_extension(tmp_path):
    with pytest.raises(ValueError, match=r"\.log"):
        open_bus(vcfg("trace-ext"), [1], trace_path=str(tmp_path / "x.txt"))


def test_virtual_bus_nonblocking_recv_sees_every_frame():
    # python-can's software filters make recv(0) give up at the first non-matching frame;
    # open_bus therefore puts no filters on a virtual bus (the master ignores foreign ids).
    b = open_bus(vcfg("nofilt"), [1])
    peer = can.Bus(interface="virtual", channel="nofilt")
    try:
        peer.send(can.Message(arbitration_id=0x123, data=b"x", is_extended_id=False))
        peer.send(_frames(1))
        import time
        time.sleep(0.01)
        ids = []
        while (m := b.recv(0)) is not None:
            ids.append(m.arbitration_id)
        assert ids == [0x123, 0x181]
    finally:
        b.shutdown()
        peer.shutdown()
