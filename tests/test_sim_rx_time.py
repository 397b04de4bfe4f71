"""The sim's drives judge the master's heartbeat by when it was on the bus (the kernel's receive
stamp), not by when a late-scheduled sim process got to it (a real drive's consumer heartbeat
sees the frame on the wire): drivers.sim.network.SimNetwork in thread mode."""

from __future__ import annotations

import time

import can
import pytest

from controller.config import load_config
from controller.sim_truth import truth_from_config
from drivers.sim.network import SimNetwork

TRUTH = truth_from_config(load_config())
MASTER = 100


@pytest.fixture
def net():
    bus = can.Bus(interface="virtual", channel="rx-time")
    n = SimNetwork(TRUTH, bus)                     # the default clock: time.monotonic
    n.power_on()
    for s in n.slaves:
        s.consumer_node, s.consumer_timeout_s = MASTER, 0.3
    yield n
    bus.shutdown()


def hb(wall_s: float) -> can.Message:
    return can.Message(arbitration_id=0x700 + MASTER, data=b"\x05", is_extended_id=False, timestamp=wall_s)


def test_a_heartbeat_is_stamped_with_its_bus_time(net: SimNetwork) -> None:
    now = time.monotonic()
    late = hb(time.time() - 0.4)                   # on the bus 0.4 s before the sim handles it
    rx = net._rx_time(late, now)
    assert rx == pytest.approx(now - 0.4, abs=0.05)
    net.handle(late, now, rx)
    assert all(s._consumer_last_s == rx for s in net.slaves)
    # implausible stamps (none, in the future, older than 10 s) fall back to the handling time
    for ts in (0.0, time.time() + 5.0, time.time() - 60.0):
        assert net._rx_time(hb(ts), now) == now


def test_another_clock_never_mixes_with_the_kernel_stamps() -> None:
    bus = can.Bus(interface="virtual", channel="rx-time-2")
    try:
        n = SimNetwork(TRUTH, bus, clock=lambda: 5.0)      # stepped tests' own time base
        assert n._rx_time(hb(time.time() - 0.4), 5.0) == 5.0
    finally:
        bus.shutdown()
