"""A drive that reboots while cdpsd runs is re-commissioned (drivers.master_jobs); after homing the
software position limits 0x607D follow the homed zero; the cyclic SDO client (drivers.cyclic_sdo).

Oracles: the simulated drives' own dictionaries and counters, and the simulator's truth (the
rest length each drum really paid out, metres per count from its drum and encoder), never the
master's account of itself; the configured rest-length ranges (controller.control.drive_limits)
are the intent the drive's limits must express.
"""
from __future__ import annotations

import itertools
import math
import struct
import time
from contextlib import contextmanager
from dataclasses import replace

import can
import canopen
import pytest

from controller.config import load_config, master_settings
from controller.control import commands as C
from controller.daemon import set_drive_limits
from controller.runtime.homing_ops import HomingSetup
from controller.runtime.loop import Controller
from controller.sim_truth import truth_from_config
from drivers.cia402 import Cia402Master
from drivers.cyclic_sdo import CyclicSdo
from drivers.sim.network import SimNetwork
from drivers.sim.profile import parse_profile
from drivers.sim.stepped import SteppedDrives
from tests.sim_rig import wait
from tests.test_homing import pretension_and_roll, rest_errors_mm

_chan = itertools.count()
PROFILE = {"encoder_offset": 30000, "lose_zero_on_power_cycle": True}


@contextmanager
def rig(tmp_path, profile=PROFILE):
    """(ctl, sim, limits) DISABLED, not homed, with the daemon's drive limits (0x607D, 0x6072)."""
    cfg = load_config()
    c = replace(cfg, bus=replace(cfg.bus, interface="virtual", channel=f"rc{next(_chan)}"),
                drives=replace(cfg.drives, boot_timeout_s=2.0),
                telemetry=replace(cfg.telemetry, postmortem_dir=str(tmp_path)))
    sim_bus = can.Bus(interface="virtual", channel=c.bus.channel)
    sim = SimNetwork(truth_from_config(c), sim_bus, profile=parse_profile(profile))
    master = Cia402Master(master_settings(c), 1.0 / c.control.rate_hz)
    lim = set_drive_limits(master, c)
    ctl = Controller(c, SteppedDrives(master, sim), realtime=False, homing=HomingSetup(tmp_path / "homing.yaml"))
    try:
        assert ctl.connect(), ctl.history.active
        ctl.run_cycles(5)
        yield ctl, sim, lim
    finally:
        ctl.shutdown()
        sim_bus.shutdown()


def run_until(ctl, cond, cycles=3000):
    """Cycles (with a little wall time for the SDO worker thread) until cond() holds."""
    for _ in range(cycles):
        if cond():
            return True
        ctl.run_cycles(1)
        time.sleep(0.0005)
    return cond()


def limit_errors_mm(sim, lim) -> list[float]:
    """Per drive and end: the true rest length at the drive's 0x607D count minus the configured
    end of the range (mm); the true rest length from the simulator (drum travel per count)."""
    out = []
    for i, s in enumerate(sim.slaves):
        per_count = sim.plant.dyn.rg[i] / sim.plant.count_per_rad[i]          # m of rest length / count
        now_c, now_m = s.position_counts(), sim.plant.rest_length_m(i)
        ends = sorted(now_m + (c - now_c) * per_count for c in s.position_limits)
        out += [(ends[k] - lim.rest_ranges_m[i][k]) * 1e3 for k in (0, 1)]
    return out


def test_limits_follow_the_homed_zero(tmp_path):
    with rig(tmp_path) as (ctl, sim, lim):
        before = limit_errors_mm(sim, lim)
        assert min(abs(e) for e in before) > 20.0, before          # written from the configured zero: 28.8 mm off
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
        assert run_until(ctl, lambda: not ctl.drives.master.jobs_busy)
        after = limit_errors_mm(sim, lim)
        print("0x607D vs the configured range (mm): before", before, "after", after)
        assert max(abs(e) for e in after) < 0.05, after
        assert all(f.drive_limits for f in ctl.drives.feedback)


def test_a_rebooted_drive_is_recommissioned_then_reset_and_home_without_a_restart(tmp_path):
    with rig(tmp_path) as (ctl, sim, lim):
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
        assert abs(pretension_and_roll(ctl, sim) - 5.0) < 0.05
        assert wait(ctl, ctl.submit(C.Move(roll_rad=0.0)), 3000).ok       # back home: fixture homing later
        ctl.run_cycles(2000)
        assert ctl.state.value == "READY"                       # pretensioned, enabled: the drive reboots under load
        s2 = sim.slaves[1]
        master = ctl.drives.master
        sim.faults.inject("reboot", 2)                          # power cycle: every object to its default
        ctl.run_cycles(1)
        s2.encoder_offset_counts += 7000                        # ... and its counter restarted elsewhere
        assert run_until(ctl, lambda: master.recommissions[1] == 1 and not master.jobs_busy), \
            [f.nmt_state for f in ctl.drives.feedback]
        # the drive holds the start-up plan again (its own dictionary says so), operational,
        # but not powered and not homed: the loop faulted on its missing TPDOs
        ctl.run_cycles(3)                                       # the NMT start reaches it
        plan = master._plans[1]
        for en in plan.ensures:
            assert s2._od_value(en.index, en.sub) == en.value, en
        assert s2.nmt_name == "operational" and s2.state == "Switch on disabled"
        assert max(abs(e) for e in limit_errors_mm(sim, lim)[2:4]) > 1.0   # the configured zero, not the lost one
        assert ctl.state.value == "FAULT" and not ctl.homed and "rebooted" in ctl.homed_how
        assert abs(rest_errors_mm(ctl, sim)[1]) > 5.0                        # its zero really is gone (6.7 mm)
        r = wait(ctl, ctl.submit(C.Pretension()))
        assert not r.ok
        # the operator: reset, home, pretension, roll; no restart of the daemon
        r = wait(ctl, ctl.submit(C.Reset()), 5000)
        assert r.ok and ctl.state.value == "DISABLED", r
        assert wait(ctl, ctl.submit(C.Pretension())).code == "not_homed"
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
        errs = rest_errors_mm(ctl, sim)
        assert max(abs(e) for e in errs) < 0.05, errs
        assert run_until(ctl, lambda: not master.jobs_busy)
        assert max(abs(e) for e in limit_errors_mm(sim, lim)) < 0.05
        roll = pretension_and_roll(ctl, sim)
        print("after reboot + reset + home: zero errors (mm)", errs, "roll (deg)", roll)
        assert abs(roll - 5.0) < 0.05, roll


# ------------------------------------------------------------------------------ the SDO client
class _Server:
    """A scripted SDO server: the CiA 301 expedited answers, written independently of the client."""

    def __init__(self):
        self.sent: list[can.Message] = []

    def __call__(self, msg: can.Message) -> None:
        self.sent.append(msg)


def _run(fn):
    import threading
    out = {}

    def go():
        try:
            out["v"] = fn()
        except Exception as e:  # noqa: BLE001
            out["e"] = e

    t = threading.Thread(target=go)
    t.start()
    return t, out


def _wait_request(sdo, srv, now):
    for _ in range(2000):
        sdo.pump(now)
        if srv.sent:
            return srv.sent.pop()
        time.sleep(0.001)
    raise AssertionError("no request")


def test_cyclic_sdo_expedited_upload_download_abort_and_timeout():
    srv = _Server()
    sdo = CyclicSdo(3, srv, timeout_s=0.1)
    # upload 0x607D:01 -> 4 bytes -123456
    t, out = _run(lambda: sdo.upload(0x607D, 1))
    req = _wait_request(sdo, srv, 0.0)
    assert req.arbitration_id == 0x603 and bytes(req.data) == bytes([0x40, 0x7D, 0x60, 1, 0, 0, 0, 0])
    assert not sdo.on_response(bytes([0x43, 0x7D, 0x60, 2]) + bytes(4))   # another sub-index: not ours
    assert sdo.on_response(bytes([0x43, 0x7D, 0x60, 1]) + struct.pack("<i", -123456))
    t.join(2)
    assert struct.unpack("<i", out["v"])[0] == -123456
    # a 2-byte answer (size indicated: n = 2 unused bytes)
    t, out = _run(lambda: sdo.upload(0x6041, 0))
    _wait_request(sdo, srv, 0.0)
    assert sdo.on_response(bytes([0x4B, 0x41, 0x60, 0, 0x37, 0x02, 0, 0]))
    t.join(2)
    assert out["v"] == bytes([0x37, 0x02])
    # download 1 byte: command 0x2F, the value, answered 0x60
    t, out = _run(lambda: sdo.download(0x6060, 0, bytes([6])))
    req = _wait_request(sdo, srv, 0.0)
    assert bytes(req.data) == bytes([0x2F, 0x60, 0x60, 0, 6, 0, 0, 0])
    assert sdo.on_response(bytes([0x60, 0x60, 0x60, 0]) + bytes(4))
    t.join(2)
    assert "e" not in out
    # abort: canopen's SdoAbortedError with the code
    t, out = _run(lambda: sdo.download(0x1400, 1, struct.pack("<I", 0x201)))
    _wait_request(sdo, srv, 0.0)
    assert sdo.on_response(bytes([0x80, 0x00, 0x14, 1]) + struct.pack("<I", 0x06010002))
    t.join(2)
    assert isinstance(out["e"], canopen.SdoAbortedError) and out["e"].code == 0x06010002
    # segmented answer: refused, naming the object
    t, out = _run(lambda: sdo.upload(0x1008, 0))
    _wait_request(sdo, srv, 0.0)
    assert sdo.on_response(bytes([0x41, 0x08, 0x10, 0]) + struct.pack("<I", 20))
    t.join(2)
    assert isinstance(out["e"], canopen.SdoCommunicationError) and "0x1008:00" in str(out["e"])
    # timeout on the loop's clock
    t, out = _run(lambda: sdo.upload(0x6064, 0))
    _wait_request(sdo, srv, 1.0)
    sdo.pump(1.05)
    assert t.is_alive()
    sdo.pump(1.2)
    t.join(2)
    assert isinstance(out["e"], canopen.SdoCommunicationError) and "within 0.1 s" in str(out["e"])
    assert not sdo.on_response(bytes([0x43, 0x64, 0x60, 0]) + bytes(4))    # too late: ignored


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_cyclic_sdo_download_command_byte(n):
    srv = _Server()
    sdo = CyclicSdo(1, srv, timeout_s=1.0)
    t, out = _run(lambda: sdo.download(0x2000, 0, bytes(range(1, n + 1))))
    req = _wait_request(sdo, srv, 0.0)
    # CiA 301: ccs=1, n = 4 - size in bits 2-3, e=1, s=1
    assert req.data[0] == 0x20 | ((4 - n) << 2) | 0x03 and bytes(req.data[4:4 + n]) == bytes(range(1, n + 1))
    sdo.on_response(bytes([0x60, 0x00, 0x20, 0]) + bytes(4))
    t.join(2)
    assert "e" not in out and math.isfinite(n)
