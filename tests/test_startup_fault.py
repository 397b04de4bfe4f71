"""A start-up fault leaves the daemon serving (issue 13): state FAULT with the cause, `status` and
`faults` answer through the socket API, other commands are refused naming the cause, and `reset`
retries the drives' start-up: refused cleanly while the cause is there, DISABLED once it is gone.

The daemon's wiring (ApiServer + ControllerDispatcher + the threaded Controller on the CiA 402
master and the simulated drives); the start-up is made to fail by the simulator's `silent` fault
(no drive answers: no boot-up), the cause removed by `sim_clear` through the same API.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import replace

import can
import pytest

from controller.config import load_config, master_settings
from controller.daemon import sim_config
from controller.runtime.loop import Controller
from controller.service.client import Client, CommandFailed
from controller.service.dispatcher import ControllerDispatcher
from controller.service.server import ApiServer
from controller.sim_truth import truth_from_config
from drivers.cia402 import Cia402Master
from drivers.sim.faults import FAULT_NAMES
from drivers.sim.network import SimNetwork
from drivers.sim.stepped import SteppedDrives

_chan = itertools.count()


@pytest.fixture
def served(tmp_path):
    c = sim_config(load_config(), f"startfault{next(_chan)}")   # cdpsd --sim's desktop timing bounds
    c = replace(c, drives=replace(c.drives, boot_timeout_s=0.5),
                control=replace(c.control, max_stall_s=2.0),      # a loaded test host is not a stall
                telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm")))
    sim_bus = can.Bus(interface="virtual", channel=c.bus.channel)
    sim = SimNetwork(truth_from_config(c), sim_bus)
    sim.faults.inject("silent")                      # no drive answers: the start-up fails
    ctl = Controller(c, SteppedDrives(Cia402Master(master_settings(c), 1.0 / c.control.rate_hz), sim),
                     realtime=False)
    spool = tmp_path / "spool"
    spool.mkdir()
    srv = ApiServer(tmp_path / "cdpsd.sock", ControllerDispatcher(ctl, c, sim=sim.faults, sim_faults=FAULT_NAMES,
                                                                  spool_dir=spool))
    srv.bind()
    try:
        ctl.start()
        srv.start()
        yield ctl, srv.path
    finally:
        ctl.shutdown()
        srv.close()
        sim_bus.shutdown()


def wait_state(cl: Client, states: set, timeout_s: float = 20.0) -> dict:
    end = time.monotonic() + timeout_s
    while True:
        st = cl.call("status")
        if st["state"] in states or time.monotonic() > end:
            return st
        time.sleep(0.05)


def test_start_up_fault_serves_and_reset_retries(served):
    ctl, path = served
    with Client(path, timeout_s=30) as cl:
        st = wait_state(cl, {"FAULT"})
        assert st["state"] == "FAULT", st
        af = st["active_fault"]
        assert af["code"] == "connect_failed" and "boot" in af["cause"].lower(), af
        time.sleep(0.3)
        assert ctl.alive(), "the loop thread ended after the start-up fault"
        faults = cl.call("faults")["faults"]
        assert [f["code"] for f in faults] == ["connect_failed"]
        with pytest.raises(CommandFailed) as e:
            cl.call("pretension")
        assert "not connected" in e.value.message and "reset" in e.value.message
        assert cl.call("stop") is not None                      # stop works from any state
        # the cause is still there: the retry fails and says why, and the daemon still serves
        with pytest.raises(CommandFailed) as e:
            cl.call("reset")
        assert "start-up failed again" in e.value.message and "boot" in e.value.message.lower()
        assert cl.call("status")["state"] == "FAULT" and ctl.alive()
        # the cause removed: the retry commissions the drives
        cl.call("sim_clear", {"fault": "silent"})
        res = cl.call("reset")
        assert res["state"] == "DISABLED", res
        st = wait_state(cl, {"DISABLED"})
        assert st["state"] == "DISABLED" and st["active_fault"] is None
        end = time.monotonic() + 10
        while st["pose_measured"] is None and time.monotonic() < end:   # the cycles run again
            time.sleep(0.05)
            st = cl.call("status")
        assert st["pose_measured"] is not None
        assert all(d["drive_limits"] is False for d in st["drives"])   # no limits given in this rig
        cl.call("enable")
        assert wait_state(cl, {"HOLDING"})["state"] == "HOLDING"
