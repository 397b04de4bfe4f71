"""Simulated CiA 402 drives (drivers/sim/slave.py, network.py, faults.py) on python-can's
virtual bus, driven by a scripted test master (stepped, deterministic)."""

from __future__ import annotations

import itertools
import math
import struct
import time

import can
import canopen
import pytest

from controller.config import load_config, master_settings, model_from_joint
from controller.model.statics import solve_statics
from controller.sim_truth import truth_from_config
from drivers.sim.faults import CommandError, FaultSwitches, parse_command
from drivers.sim.network import SimNetwork
from drivers.sim.slave import (
    FAULT,
    OPERATION_ENABLED,
    QUICK_STOP_ACTIVE,
    READY_TO_SWITCH_ON,
    SWITCH_ON_DISABLED,
    SWITCHED_ON,
)

CFG = load_config()
TRUTH = truth_from_config(CFG)
MODEL = model_from_joint(CFG.joint)
NODES = (1, 2, 3, 4)
MASTER_HB = 0x700 + CFG.drives.master_node_id
_channels = itertools.count()

ABORT_READ_ONLY = 0x06010002
ABORT_NOT_IN_OD = 0x06020000
ABORT_VALUE_RANGE = 0x06090030
ABORT_INCOMPATIBLE = 0x06040043


class Master:
    """A scripted master on a virtual bus, stepping the sim network explicitly."""

    def __init__(self) -> None:
        channel = f"sim-test-{next(_channels)}-{time.monotonic_ns()}"
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.sim_bus = can.Bus(interface="virtual", channel=channel)
        self.net = SimNetwork(TRUTH, self.sim_bus)
        self.t = 0.0
        self.net.power_on(self.t)

    def close(self) -> None:
        self.bus.shutdown()
        self.sim_bus.shutdown()

    def send(self, cid: int, data: bytes = b"", **kw) -> None:
        self.bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=kw.pop("ext", False),
                                  check=True, **kw))

    def step(self, dt: float = 0.0) -> list[can.Message]:
        """Advance time by dt, let the sim process everything, return what it sent."""
        self.t += dt
        self.net.poll(self.t)
        out = []
        while (m := self.bus.recv(0.0)) is not None:
            out.append(m)
        return out

    def frames(self, msgs, cid: int) -> list[bytes]:
        return [bytes(m.data) for m in msgs if m.arbitration_id == cid]

    def sdo_write(self, node: int, index: int, sub: int, value: int, size: int) -> int:
        """Expedited download; returns 0 on success, else the abort code."""
        cmd = 0x23 | ((4 - size) << 2)
        raw = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little") + bytes(4 - size)
        self.send(0x600 + node, struct.pack("<BHB", cmd, index, sub) + raw)
        (resp,) = self.frames(self.step(), 0x580 + node)
        if resp[0] == 0x80:
            return struct.unpack_from("<I", resp, 4)[0]
        assert resp[0] == 0x60 and struct.unpack_from("<HB", resp, 1) == (index, sub)
        return 0

    def sdo_read(self, node: int, index: int, sub: int = 0, signed: bool = False) -> int:
        """Expedited upload; returns the value, raises AssertionError on an abort."""
        self.send(0x600 + node, struct.pack("<BHB", 0x40, index, sub) + bytes(4))
        (resp,) = self.frames(self.step(), 0x580 + node)
        assert resp[0] & 0xE0 == 0x40, f"abort 0x{struct.unpack_from('<I', resp, 4)[0]:08X}"
        n = 4 - ((resp[0] >> 2) & 3) if resp[0] & 0x01 else 4
        return int.from_bytes(resp[4:4 + n], "little", signed=signed)

    def sdo_abort_code(self, node: int, index: int, sub: int = 0) -> int:
        self.send(0x600 + node, struct.pack("<BHB", 0x40, index, sub) + bytes(4))
        (resp,) = self.frames(self.step(), 0x580 + node)
        assert resp[0] == 0x80
        return struct.unpack_from("<I", resp, 4)[0]

    def configure(self, interpolation_ms: int = 10) -> None:
        for n in NODES:
            assert self.sdo_write(n, 0x6060, 0, 8, 1) == 0
            assert self.sdo_write(n, 0x60C2, 1, interpolation_ms, 1) == 0
            assert self.sdo_write(n, 0x60C2, 2, -3, 1) == 0
            assert self.sdo_write(n, 0x1017, 0, 50, 2) == 0
            assert self.sdo_write(n, 0x1016, 1, (CFG.drives.master_node_id << 16) | 300, 4) == 0

    def cycle(self, cw: int, targets: dict[int, int] | None = None, dt: float = 0.01,
              heartbeat: bool = True, offset: int = 0) -> list[can.Message]:
        """One cycle: (master heartbeat) + SYNC + RPDO1 to every node."""
        out = self.step(dt)
        if heartbeat:
            self.send(MASTER_HB, b"\x05")
        self.send(0x080)
        for n in NODES:
            tgt = targets[n] if targets and n in targets else self.net.slaves[n - 1].position_counts()
            self.send(0x200 + n, struct.pack("<Hih", cw, tgt, offset))
        return out + self.step()

    def enable(self) -> None:
        self.configure()
        self.send(0x000, bytes([0x01, 0]))
        self.step()
        for cw in (0x06, 0x07, 0x0F, 0x0F):
            self.cycle(cw)
        self.cycle(0x0F)
        assert [s.state for s in self.net.slaves] == [OPERATION_ENABLED] * 4

    def tpdos(self, msgs) -> dict[int, tuple[int, int, int]]:
        return {m.arbitration_id - 0x180: struct.unpack("<Hih", bytes(m.data))
                for m in msgs if 0x181 <= m.arbitration_id <= 0x184 and len(m.data) == 8}


@pytest.fixture
def m():
    master = Master()
    yield master
    master.close()


def state_of(sw: int) -> str:
    for mask, value, name in ((0x4F, 0x40, SWITCH_ON_DISABLED), (0x6F, 0x21, READY_TO_SWITCH_ON),
                              (0x6F, 0x23, SWITCHED_ON), (0x6F, 0x27, OPERATION_ENABLED),
                              (0x6F, 0x07, QUICK_STOP_ACTIVE), (0x4F, 0x08, FAULT)):
        if sw & mask == value:
            return name
    return "?"


# ---------------------------------------------------------------------------- NMT
def test_power_on_and_nmt_resets_send_boot_up(m: Master) -> None:
    # power_on already ran in the fixture: the boot-ups are on the bus
    boot = m.step()
    assert [(f.arbitration_id, bytes(f.data)) for f in boot] == [(0x700 + n, b"\x00") for n in NODES]
    m.send(0x000, bytes([0x82, 0]))       # reset communication, all nodes
    assert sorted(f.arbitration_id for f in m.step() if bytes(f.data) == b"\x00") == [0x701, 0x702, 0x703, 0x704]
    m.send(0x000, bytes([0x81, 2]))       # reset node 2 only
    out = m.step()
    assert [(f.arbitration_id, bytes(f.data)) for f in out] == [(0x702, b"\x00")]
    assert all(s.nmt_name == "pre-operational" for s in m.net.slaves)


def test_nmt_start_stop_and_heartbeat_state(m: Master) -> None:
    m.step()
    assert m.sdo_write(1, 0x1017, 0, 50, 2) == 0
    assert m.sdo_read(1, 0x1017) == 50
    hb = m.frames(m.step(0.051), 0x701)
    assert hb == [b"\x7f"]                  # pre-operational
    m.send(0x000, bytes([0x01, 1]))
    hb = m.frames(m.step(0.05), 0x701)
    assert hb == [b"\x05"]
    assert m.net.slaves[1].nmt_name == "pre-operational"  # only node 1 started
    m.send(0x000, bytes([0x02, 0]))
    m.send(0x080)
    out = m.step(0.05)
    assert m.frames(out, 0x701) == [b"\x04"]
    assert not m.tpdos(out)                 # no PDO when stopped
    m.send(0x601, struct.pack("<BHB", 0x40, 0x1000, 0) + bytes(4))
    assert m.frames(m.step(), 0x581) == []  # no SDO when stopped
    # reset communication brings 0x1017 back to its default (0 = no heartbeat)
    m.send(0x000, bytes([0x82, 1]))
    m.step()
    assert m.sdo_read(1, 0x1017) == 0
    assert m.frames(m.step(0.2), 0x701) == []


# ---------------------------------------------------------------------------- SDO
def test_sdo_reads_of_the_contract_objects(m: Master) -> None:
    m.step()
    s = m.net.slaves[0]
    assert m.sdo_read(1, 0x1000) == 0x00020192
    assert m.sdo_read(1, 0x1001) == 0
    assert m.sdo_read(1, 0x1018, 2) == 0x402
    assert m.sdo_read(1, 0x6076) == 2120
    assert m.sdo_read(1, 0x6072) == 1000
    assert m.sdo_read(1, 0x6065) == 6554
    assert m.sdo_read(1, 0x1400, 1) == 0x201 and m.sdo_read(3, 0x1800, 1) == 0x183
    assert m.sdo_read(1, 0x1600, 0) == 3 and m.sdo_read(1, 0x1600, 2) == 0x607A0020
    assert m.sdo_read(1, 0x1A00, 3) == 0x60770010
    assert state_of(m.sdo_read(1, 0x6041)) == SWITCH_ON_DISABLED
    # at power-on the plant holds the home pose at the pretension: rest length L/(1 + T/EA),
    # L = |(74, -74, -100) mm| the home span (docs/model.md), counts from the zero at L
    L = math.sqrt(0.074 ** 2 + 0.074 ** 2 + 0.100 ** 2)
    rest = L / (1.0 + 23.5 / 4700.0)
    expect = round(-(rest - L) / (2 * math.pi * 0.010) * 65536)
    assert m.sdo_read(2, 0x6064, signed=True) == expect > 0    # direction -1: positive counts
    assert m.sdo_read(1, 0x6064, signed=True) == -expect
    # CiA 402 sign: + toward increasing counts. Node 1 (direction 1) pays out with increasing
    # counts, the way the cable pulls: holding it is -111 per mille; node 2 (direction -1) +111
    assert m.sdo_read(1, 0x6077, signed=True) == -round(23.5 * 0.01 / 2.12 * 1000)
    assert m.sdo_read(2, 0x6077, signed=True) == round(23.5 * 0.01 / 2.12 * 1000)
    assert m.sdo_read(1, 0x603F) == 0 and m.sdo_read(1, 0x6061) == 0
    assert s.garbage_frames == 0


def test_sdo_writes_are_validated_and_applied(m: Master) -> None:
    m.step()
    s = m.net.slaves[2]
    assert m.sdo_write(3, 0x6060, 0, 1, 1) == ABORT_VALUE_RANGE    # profile position: not supported
    assert m.sdo_read(3, 0x6060) == 0
    assert m.sdo_write(3, 0x6060, 0, 8, 1) == 0
    assert m.sdo_read(3, 0x6061) == 8
    assert m.sdo_write(3, 0x60C2, 1, 4, 1) == 0 and m.sdo_write(3, 0x60C2, 2, -3, 1) == 0
    assert s.interpolation_s == pytest.approx(0.004)
    assert m.sdo_write(3, 0x60C2, 2, 3, 1) == ABORT_VALUE_RANGE
    assert s.interpolation_s == pytest.approx(0.004)
    assert m.sdo_write(3, 0x1016, 1, (100 << 16) | 300, 4) == 0
    assert (s.consumer_node, s.consumer_timeout_s) == (100, pytest.approx(0.3))
    assert m.sdo_write(3, 0x1800, 2, 0xFF, 1) == ABORT_VALUE_RANGE  # only synchronous
    assert m.sdo_write(3, 0x1400, 1, 0x255, 4) == ABORT_VALUE_RANGE  # other COB-ID
    assert m.sdo_write(3, 0x6041, 0, 0, 2) == ABORT_READ_ONLY
    assert m.sdo_write(3, 0x2345, 0, 0, 2) == ABORT_NOT_IN_OD
    assert m.sdo_abort_code(3, 0x2345) == ABORT_NOT_IN_OD
    assert m.sdo_write(3, 0x6072, 0, 500, 2) == 0                  # max torque 50 %
    assert m.net.plant.servos[2].torque_limit_nm == pytest.approx(1.06)
    assert m.sdo_write(3, 0x6076, 0, 0, 4) == ABORT_VALUE_RANGE
    # the CiA 301 mapping sequence, with the contract mapping: accepted
    assert m.sdo_write(3, 0x1600, 1, 0x60400010, 4) != 0            # sub0 must be 0 first
    assert m.sdo_write(3, 0x1400, 1, 0x80000203, 4) == 0
    assert m.sdo_write(3, 0x1600, 0, 0, 1) == 0
    assert m.sdo_write(3, 0x1600, 2, 0x60640020, 4) == 0x06040041   # not an RPDO object
    for k, v in enumerate((0x60400010, 0x607A0020, 0x60B20010), 1):
        assert m.sdo_write(3, 0x1600, k, v, 4) == 0
    assert m.sdo_write(3, 0x1600, 0, 3, 1) == 0
    assert m.sdo_write(3, 0x1400, 1, 0x203, 4) == 0
    assert s.rpdo_valid
    assert m.sdo_read(3, 0x1600, 0) == 3


def test_sdo_server_talks_to_the_canopen_client_in_thread_mode() -> None:
    channel = f"sim-thread-{time.monotonic_ns()}"
    sim_bus = can.Bus(interface="virtual", channel=channel)
    net = SimNetwork(TRUTH, sim_bus)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        net.start_thread()
        node = network.add_node(2, CFG.drives.nodes[1].eds_path)
        node.sdo.RESPONSE_TIMEOUT = 2.0
        assert node.sdo[0x1000].raw == 0x00020192
        node.sdo[0x1017].raw = 20
        assert node.sdo[0x1017].raw == 20
        node.sdo[0x6060].raw = 8
        assert node.sdo[0x6061].raw == 8
        with pytest.raises(canopen.SdoAbortedError):
            node.sdo[0x6060].raw = 3
        # heartbeat produced in real time by the sim thread, without busy waiting
        hb = []
        network.subscribe(0x702, lambda cid, data, ts: hb.append(time.monotonic()))
        cpu0 = time.process_time()
        time.sleep(0.5)
        cpu = time.process_time() - cpu0
        assert 15 <= len(hb) <= 35, len(hb)       # 20 ms period over 0.5 s
        assert cpu < 0.25, f"the sim thread used {cpu:.2f} s CPU in 0.5 s"
    finally:
        net.stop_thread()
        network.disconnect()
        sim_bus.shutdown()


# ---------------------------------------------------------------------------- PDO / CiA 402
def test_tpdo_on_every_sync_only_when_operational(m: Master) -> None:
    m.step()
    m.send(0x080)
    assert not m.tpdos(m.step(0.01))
    m.send(0x000, bytes([0x01, 0]))
    m.step()
    for _ in range(3):
        m.send(0x080)
        t = m.tpdos(m.step(0.01))
        assert sorted(t) == list(NODES)
        for n, (sw, pos, torque) in t.items():
            assert state_of(sw) == SWITCH_ON_DISABLED
            assert pos == m.net.slaves[n - 1].position_counts()
            # CiA 402 sign of the holding torque: -direction (the prototype's directions)
            assert torque == -TRUTH.drives[n - 1].direction * 111
    assert all(s.tpdo_count == 3 for s in m.net.slaves)


def test_power_state_machine_transitions(m: Master) -> None:
    m.step()
    m.configure()
    m.send(0x000, bytes([0x01, 0]))
    m.step()

    def states(cw: int) -> set[str]:
        m.cycle(cw)                    # RPDO k arrives ...
        out = m.cycle(cw)              # ... is actuated at SYNC k+1, reported at SYNC k+2
        return {state_of(sw) for sw, _, _ in m.tpdos(m.cycle(cw) + out).values()}

    assert states(0x0F) == {SWITCH_ON_DISABLED}          # enable from SOD: refused
    assert states(0x06) == {READY_TO_SWITCH_ON}          # 2
    assert states(0x07) == {SWITCHED_ON}                 # 3
    assert states(0x0F) == {OPERATION_ENABLED}           # 4
    assert states(0x07) == {SWITCHED_ON}                 # 5
    assert states(0x0F) == {OPERATION_ENABLED}
    assert states(0x02) == {QUICK_STOP_ACTIVE}           # 11
    assert states(0x0F) == {QUICK_STOP_ACTIVE}           # no way back without disabling
    assert states(0x00) == {SWITCH_ON_DISABLED}          # 12
    assert states(0x06) == {READY_TO_SWITCH_ON}
    assert states(0x02) == {SWITCH_ON_DISABLED}          # 7
    # the controlword written by SDO drives it too
    assert m.sdo_write(1, 0x6040, 0, 0x06, 2) == 0
    assert state_of(m.sdo_read(1, 0x6041)) == READY_TO_SWITCH_ON
    assert m.sdo_read(1, 0x6040) == 0x06


def test_csp_follows_the_target_and_reports_the_tension(m: Master) -> None:
    m.enable()
    s = m.net.slaves[0]
    start = s.position_counts()
    # a smooth 2000-count move of node 1 over 1 s, at 100 Hz
    for k in range(1, 101):
        tgt = start - round(1000 * (1 - math.cos(math.pi * k / 100)))
        m.cycle(0x0F, {1: tgt})
    for _ in range(30):
        out = m.cycle(0x0F, {1: start - 2000})
    sw, pos, torque = m.tpdos(out)[1]
    assert state_of(sw) == OPERATION_ENABLED and sw & 0x1000  # CSP: following the command
    assert pos == start - 2000
    assert s.max_following_error_counts < 200                 # 2 % of the move at most
    plant = m.net.plant
    assert plant.pose_status == "ok" and abs(plant.pose.yaw_rad) + plant.pose.tilt_rad > 1e-4  # it moved
    t1 = plant.tensions_n[0]
    # at rest the dynamic plant sits in the controller's static equilibrium of its pose
    statics = solve_statics(MODEL, plant.pose).tensions_n
    assert t1 == pytest.approx(statics[0], abs=0.05)
    assert abs(t1 - 23.5) > 0.1
    assert abs(torque + t1 * 0.01 / 2.12 * 1000) <= 1.0       # node 1 holds: negative torque
    # with 0x6060 = 0 the drive does not follow (but a change of mode is refused while enabled)
    assert m.sdo_write(1, 0x6060, 0, 0, 1) != 0


def test_consumer_heartbeat_timeout_quick_stops_and_emcy(m: Master) -> None:
    m.enable()
    out = []
    for _ in range(20):                                   # 200 ms of cycles without heartbeat
        out += m.cycle(0x0F, heartbeat=False)
    assert not any(0x81 <= f.arbitration_id <= 0x84 for f in out)  # 300 ms not yet exceeded
    for _ in range(15):
        out += m.cycle(0x0F, heartbeat=False)
    emcy = {f.arbitration_id - 0x80: bytes(f.data) for f in out if 0x81 <= f.arbitration_id <= 0x84}
    assert sorted(emcy) == list(NODES)
    for data in emcy.values():
        code, reg, drive_code = struct.unpack_from("<HBH", data)
        assert code == 0x8130 and reg & 0x10 and drive_code == 0
    assert {s.state for s in m.net.slaves} == {QUICK_STOP_ACTIVE}
    assert {state_of(sw) for sw, _, _ in m.tpdos(m.cycle(0x0F, heartbeat=False)).values()} == {QUICK_STOP_ACTIVE}
    # the master is back: EMCY 0x0000, but the drives stay stopped until re-enabled
    out = m.cycle(0x0F)
    assert {bytes(f.data)[:2] for f in out if 0x81 <= f.arbitration_id <= 0x84} == {b"\x00\x00"}
    assert {s.state for s in m.net.slaves} == {QUICK_STOP_ACTIVE}
    for cw in (0x00, 0x06, 0x07, 0x0F, 0x0F, 0x0F):
        m.cycle(cw)
    assert {s.state for s in m.net.slaves} == {OPERATION_ENABLED}


def test_no_consumer_timeout_before_the_first_master_heartbeat(m: Master) -> None:
    m.step()
    m.configure()
    out = m.step(1.0)
    assert not any(0x81 <= f.arbitration_id <= 0x84 for f in out)


def test_following_error_faults_and_fault_reset(m: Master) -> None:
    m.enable()
    s = m.net.slaves[3]
    start = s.position_counts()
    m.net.faults.inject("stall", 4)
    out = []
    for k in range(1, 60):                               # the target runs away from the stalled motor
        out += m.cycle(0x0F, {4: start + 200 * k})
    emcy = [bytes(f.data) for f in out if f.arbitration_id == 0x84]
    assert emcy and struct.unpack_from("<HBH", emcy[0]) == (0x8611, 0x21, 0x8611)
    assert s.state == FAULT
    sw = m.tpdos(m.cycle(0x0F))[4][0]
    assert state_of(sw) == FAULT and sw & 0x2000
    assert m.sdo_read(4, 0x603F) == 0x8611 and m.sdo_read(4, 0x1001) == 0x21
    assert [x.state for x in m.net.slaves[:3]] == [OPERATION_ENABLED] * 3
    m.net.faults.clear("stall", 4)
    out = m.cycle(0x80) + m.cycle(0x80) + m.cycle(0x00)          # fault reset (rising edge of bit 7)
    assert [bytes(f.data)[:2] for f in out if f.arbitration_id == 0x84] == [b"\x00\x00"]
    assert m.net.slaves[3].state == SWITCH_ON_DISABLED
    assert m.sdo_read(4, 0x603F) == 0


def test_garbage_frames_are_ignored_and_counted(m: Master) -> None:
    m.step()
    m.send(0x000, bytes([0x01, 0]))
    m.step()
    s = m.net.slaves[0]
    before = s.state
    m.send(0x201, b"\x0f\x00\x10")                       # RPDO too short
    m.send(0x201, b"", is_remote_frame=True, dlc=8)       # RTR on the RPDO
    m.send(0x601, b"\x40\x00\x10")                       # SDO request too short
    m.send(0x601, b"\xe0" + bytes(7))                    # invalid command specifier: aborted
    m.send(0x000, b"\x01")                               # NMT of one byte
    m.send(0x080, b"\x01\x02")                           # SYNC with data
    m.send(0x201, bytes(8), ext=True)                    # extended id: not ours
    out = m.step()
    assert [bytes(f.data)[0] for f in out if f.arbitration_id == 0x581] == [0x80]  # one abort
    assert s.garbage_frames == 5                          # + 1 SYNC counted by every drive
    assert m.net.slaves[1].garbage_frames == 2            # NMT and SYNC
    assert m.net.foreign_frames == 1
    assert s.state == before and s.rpdo_count == 0
    assert m.sdo_read(1, 0x1000) == 0x00020192            # still answering


# ---------------------------------------------------------------------------- fault switches
def test_fault_heartbeat_stop(m: Master) -> None:
    m.step()
    m.configure()
    m.net.faults.inject("heartbeat_stop", 3)
    out = m.step(0.2) + m.step(0.2)
    assert m.frames(out, 0x703) == []
    assert len(m.frames(out, 0x701)) == 2
    m.net.faults.clear("heartbeat_stop", 3)
    assert m.frames(m.step(0.06), 0x703) == [b"\x7f"]


def test_fault_emcy(m: Master) -> None:
    m.enable()
    m.net.faults.inject("emcy", 2, 0x4310)
    out = m.cycle(0x0F)
    (data,) = m.frames(out, 0x82)
    assert struct.unpack_from("<HBH", data) == (0x4310, 0x01, 0x4310)
    assert m.net.slaves[1].state == FAULT
    assert m.net.faults.drive(2).emcy_pending is None    # one shot


def test_fault_snap_and_spike_show_in_torque_actual(m: Master) -> None:
    m.enable()
    hold = {n: -TRUTH.drives[n - 1].direction * 111 for n in NODES}   # 23.5 N, CiA 402 sign
    assert {n: v[2] for n, v in m.tpdos(m.cycle(0x0F)).items()} == hold
    # a spike is added to the reported torque as a tension: 80 N = 377 per mille, same sign
    m.net.faults.inject("spike", 3, 80.0)
    m.cycle(0x0F)
    t = m.tpdos(m.cycle(0x0F))
    assert t[3][2] == -TRUTH.drives[2].direction * round((23.5 + 80.0) * 0.01 / 2.12 * 1000)
    assert {n: t[n][2] for n in (1, 2, 4)} == {n: hold[n] for n in (1, 2, 4)}   # mechanics unchanged
    m.net.faults.clear()
    # a snapped cable: the drum carries nothing; once its servo has settled on the demand
    # (integral time 20 ms) the motor torque is zero within the 1 per mille resolution
    m.net.faults.inject("snap", 2)
    for _ in range(30):
        t = m.tpdos(m.cycle(0x0F))
    assert abs(t[2][2]) <= 1 and m.net.plant.tensions_n[1] == 0.0
    # the platform, held by three cables, moved: the others' tensions changed
    assert max(abs(t[n][2] - hold[n]) for n in (1, 3, 4)) > 5
    m.net.faults.clear()


def test_fault_garbage_frames_on_the_drive_cob_ids(m: Master) -> None:
    m.enable()
    m.net.faults.inject("garbage", 1)
    out = []
    for _ in range(4):
        out += m.cycle(0x0F)
    bad = sorted((f.arbitration_id, len(f.data)) for f in out
                 if f.arbitration_id in (0x181, 0x081, 0x701, 0x581) and len(f.data) not in (8, 1)
                 or f.arbitration_id == 0x701 and len(f.data) != 1)
    assert bad == [(0x081, 2), (0x181, 3), (0x581, 3), (0x701, 4)]
    assert len(m.tpdos(out)) == 4


def test_fault_bus_silent(m: Master) -> None:
    m.enable()
    m.net.faults.inject("silent")
    out = []
    for _ in range(10):
        out += m.cycle(0x0F)
    m.send(0x601, struct.pack("<BHB", 0x40, 0x1000, 0) + bytes(4))
    out += m.step(0.1)
    assert out == []
    assert m.net.tx_suppressed > 40
    assert {s.state for s in m.net.slaves} == {OPERATION_ENABLED}  # still running inside
    m.net.faults.clear("silent")
    assert len(m.tpdos(m.cycle(0x0F))) == 4


def test_fault_commands_are_parsed_and_bad_ones_refused() -> None:
    f = FaultSwitches(NODES)
    assert f.execute("inject snap 2") == "inject snap nodes=2"
    assert f.drive(2).snap
    assert f.execute("inject spike all 50") == "inject spike nodes=1,2,3,4 50"
    assert all(f.drive(n).spike_n == 50.0 for n in NODES)
    assert f.execute("inject emcy 1 0x8611").endswith("0x8611")
    assert f.take_emcy(1) == 0x8611 and f.take_emcy(1) is None
    assert f.execute("inject silent") == "inject silent" and f.silent
    assert "2:snap+spike=50N" in f.execute("status")
    assert f.execute("clear spike 3") == "clear spike nodes=3"
    assert f.drive(3).spike_n == 0.0 and f.drive(4).spike_n == 50.0
    assert f.execute("clear") == "cleared all faults"
    assert not f.silent and not f.drive(2).snap
    assert f.execute("  # comment") == ""
    for line, words in [("inject", "needs a fault"), ("inject melt 2", "fault must be one of"),
                        ("inject snap 9", "node must be one of 1,2,3,4"), ("inject snap", "needs a node"),
                        ("inject spike 1 lots", "spike must be a number"),
                        ("inject emcy 1 0x10000", "emcy code"), ("inject silent 2", "whole bus"),
                        ("explode", "command must be"), ("status now", "takes no arguments"),
                        ("inject stall 1 2", "takes only a node")]:
        with pytest.raises(CommandError, match=words):
            parse_command(line, NODES)
    assert f.describe() == "faults silent=0 1:- 2:- 3:- 4:-"


# ---------------------------------------------------------------------------- process entry
def test_cli_answers_every_command_line_and_stops_cleanly() -> None:
    import subprocess
    import sys

    script = "status\ninject snap 2\ninject melt 1\ninject spike all 30\nclear\nquit\n"
    proc = subprocess.run([sys.executable, "-m", "drivers.sim", "--channel", f"cli-{time.monotonic_ns()}",
                           "--interface", "virtual", "--fault", "stall 3"],
                          input=script, capture_output=True, text=True, timeout=60)
    out = proc.stdout.splitlines()
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out[0].startswith("READY nodes=1,2,3,4 ") and "3:stall" in out[0]
    answers = [line for line in out if line.startswith(("OK", "ERROR"))]
    assert answers[0].startswith("OK faults") and len([x for x in out if x.startswith("STATUS node")]) == 4
    assert answers[1:] == ["OK inject snap nodes=2",
                           "ERROR fault must be one of heartbeat_stop, emcy, snap, spike, stall, tpdo_stop, garbage, reboot, "
                           "silent, got 'melt'",
                           "OK inject spike nodes=1,2,3,4 30", "OK cleared all faults", "OK bye"]
    assert out[-1].startswith("STOPPED ")


def test_cli_refuses_bad_arguments() -> None:
    import subprocess
    import sys

    bad = subprocess.run([sys.executable, "-m", "drivers.sim", "--channel", "x", "--interface", "virtual",
                          "--fault", "snap 7"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "node must be one of 1,2,3,4" in bad.stdout
    bad = subprocess.run([sys.executable, "-m", "drivers.sim", "--channel", "x", "--config", "/nonexistent.yaml"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stdout.startswith("ERROR config")
    assert bad.stderr.startswith("cdps-drive-sim: ERROR config")  # errors on stderr too (issue 12)


# ---------------------------------------------------------------------------- with the real master
def test_cia402_master_boots_enables_and_streams_against_the_sim() -> None:
    """The master of drivers/cia402.py against the sim in thread mode on the virtual bus."""
    from drivers import power as pw
    from drivers.cia402 import Cia402Master

    channel = f"sim-master-{time.monotonic_ns()}"
    sim_bus = can.Bus(interface="virtual", channel=channel)
    master_bus = can.Bus(interface="virtual", channel=channel)
    net = SimNetwork(TRUTH, sim_bus)
    net.start_thread()
    m = Cia402Master(master_settings(CFG), 0.01, bus=master_bus)
    try:
        m.start()
        m.request_power("enabled")
        period = 0.01
        t_next = time.monotonic()
        fb = m.poll(t_next)
        for _ in range(100):
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
            now = time.monotonic()
            fb = m.poll(now)
            m.send(now, [f.rest_length_m for f in fb], [0.0] * 4)
            if m.power_state().reached:
                break
        assert m.power_state().reached, m.power_state()
        start = [f.rest_length_m for f in fb]
        goal = [s - 0.5e-3 * (1 if i % 2 else -1) for i, s in enumerate(start)]  # +-0.5 mm
        for k in range(1, 101):           # 0.4 s move, 0.6 s settle (integral time 20 ms)
            w = 0.5 - 0.5 * math.cos(math.pi * min(k, 40) / 40)
            cmd = [s + w * (g - s) for s, g in zip(start, goal)]
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
            now = time.monotonic()
            fb = m.poll(now)
            m.send(now, cmd, [0.0] * 4)
        assert [f.state for f in fb] == [pw.OPERATION_ENABLED] * 4
        for f, g in zip(fb, goal):
            assert f.rest_length_m == pytest.approx(g, abs=2e-6)          # on target (1 count ~ 1 um)
        statics = solve_statics(MODEL, net.plant.pose).tensions_n
        for f, t in zip(fb, statics):                                   # the model's tensions
            assert f.tension_n == pytest.approx(t, abs=0.25)
        assert max(f.missed_total for f in fb) <= 3
    finally:
        m.close()
        net.stop_thread()
        sim_bus.shutdown()
        master_bus.shutdown()


def test_stepped_poll_reads_past_frames_dropped_by_software_filters() -> None:
    from drivers.sim.network import sim_can_filters

    channel = f"sim-filter-{time.monotonic_ns()}"
    sim_bus = can.Bus(interface="virtual", channel=channel, can_filters=sim_can_filters(TRUTH.node_ids))
    master = can.Bus(interface="virtual", channel=channel)
    try:
        net = SimNetwork(TRUTH, sim_bus)
        net.power_on(0.0)
        while master.recv(0.0) is not None:
            pass
        master.send(can.Message(arbitration_id=0x000, data=bytes([0x01, 0]), is_extended_id=False, check=True))
        for cid in (0x185, 0x3A0, 0x7E5):        # other devices' frames: filtered out
            master.send(can.Message(arbitration_id=cid, data=b"\x01", is_extended_id=False, check=True))
        master.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False, check=True))
        assert net.poll(0.01) == 2               # NMT start and SYNC, in one poll
        assert sorted(m.arbitration_id for m in iter(lambda: master.recv(0.0), None)) == [0x181, 0x182, 0x183, 0x184]
    finally:
        sim_bus.shutdown()
        master.shutdown()


def test_fault_switch_tpdo_stop_and_clear_one_drive():
    """tpdo_stop silences one drive's TPDOs only; 'clear <node>' clears that drive's faults."""
    from drivers.sim.faults import CommandError, FaultSwitches
    fs = FaultSwitches((1, 2, 3, 4))
    fs.inject("tpdo_stop", 2)
    fs.inject("garbage", 3)
    assert fs.drive(2).tpdo_stop and not fs.drive(1).tpdo_stop
    fs.clear(None, 2)
    assert not fs.drive(2).tpdo_stop and fs.drive(3).garbage
    fs.inject("stall")  # no node: every drive
    assert all(fs.drive(n).stall for n in (1, 2, 3, 4))
    with pytest.raises(CommandError, match="node"):
        fs.execute("clear 9")


def test_tpdo_stop_silences_only_that_drives_tpdos(m: Master) -> None:
    m.step()
    m.send(0x000, bytes([0x01, 0]))
    m.step()
    m.net.faults.inject("tpdo_stop", 2)
    m.send(0x080)
    t = m.tpdos(m.step(0.01))
    assert sorted(t) == [n for n in NODES if n != 2]
    m.net.faults.clear("tpdo_stop", 2)
    m.send(0x080)
    assert sorted(m.tpdos(m.step(0.01))) == list(NODES)
