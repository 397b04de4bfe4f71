"""Homing (`cdpsctl home`, control.homing, runtime.homing_ops) against the simulated drives.

Oracles: the simulator's own truth (drivers.sim.plant: the rest length each drum really paid
out, the platform's true pose), never the controller's account of itself; the homing file's
identities against what the simulated drives' dictionaries hold.
"""
from __future__ import annotations

import itertools
import math
from contextlib import contextmanager
from dataclasses import replace

import can
import pytest
import yaml

from controller.config import load_config, master_settings
from controller.control import commands as C
from controller.control.homing import fixture_zero, zero_error_m
from controller.homing_file import read_homing
from controller.runtime.homing_ops import HomingSetup
from controller.runtime.loop import Controller
from controller.sim_truth import truth_from_config
from drivers.cia402 import Cia402Master
from drivers.sim.network import SimNetwork
from drivers.sim.profile import parse_profile
from drivers.sim.stepped import SteppedDrives
from tests.sim_rig import wait

_chan = itertools.count()
ROLL = math.radians(5.0)


@contextmanager
def homing_rig(tmp_path, profile=None, trusted=None, serials=None, offsets=None):
    """(ctl, sim) DISABLED on a fresh virtual channel; the homing file in tmp_path; ``serials``:
    node id -> the 0x1018 serial that simulated drive reports instead of its own; ``offsets``:
    node id -> counts added to that drive's encoder after its power-on (its counter restarted
    elsewhere), before the first position reaches the controller."""
    cfg = load_config()
    c = replace(cfg, bus=replace(cfg.bus, interface="virtual", channel=f"hm{next(_chan)}"),
                drives=replace(cfg.drives, boot_timeout_s=2.0))
    sim_bus = can.Bus(interface="virtual", channel=c.bus.channel)
    sim = SimNetwork(truth_from_config(c), sim_bus, profile=parse_profile(profile) if profile else None)
    for s in sim.slaves:
        if s.node_id in (serials or {}):
            s.od[0x1018][4].default = serials[s.node_id]
    ctl = Controller(c, SteppedDrives(Cia402Master(master_settings(c), 1.0 / c.control.rate_hz), sim),
                     realtime=False, homing=HomingSetup(tmp_path / "homing.yaml", trusted))
    try:
        assert ctl.connect(), ctl.history.active
        for s in sim.slaves:
            s.encoder_offset_counts += (offsets or {}).get(s.node_id, 0)
        ctl.run_cycles(5)
        yield ctl, sim
    finally:
        ctl.shutdown()
        sim_bus.shutdown()


def rest_errors_mm(ctl, sim) -> list[float]:
    """The controller's rest length of each cable minus the one the simulated drum paid out (mm)."""
    ctl.run_cycles(2)
    return [(ctl._meas.rest_m[i] - sim.plant.rest_length_m(i)) * 1e3 for i in range(4)]


def pretension_and_roll(ctl, sim) -> float:
    """Pretension, roll 5 deg and settle; the simulator's true roll (deg)."""
    r = wait(ctl, ctl.submit(C.Pretension()), 20000)
    assert r.ok, r.error
    r = wait(ctl, ctl.submit(C.Move(roll_rad=ROLL)), 3000)
    assert r.ok, r.error
    for _ in range(5000):
        ctl.run_cycles(1)
        if ctl.state.value == "READY":
            break
    ctl.run_cycles(500)
    return math.degrees(sim.plant.pose.roll_rad)


def test_fixture_zero_closed_form():
    # rest length = zero + counts / counts_per_m, so the zero is the home rest length less that
    z = fixture_zero([1000, -2000], [1e6, -2e6], [0.15, 0.16])
    assert z == pytest.approx((0.149, 0.159))
    assert zero_error_m(z, [500, 0], [1e6, -2e6], [0.1495, 0.159]) == pytest.approx((0.0, 0.0), abs=1e-15)


def test_not_homed_refuses_motion_and_pretension_naming_what_to_do(tmp_path):
    with homing_rig(tmp_path, {"encoder_offset": 30000}) as (ctl, sim):
        assert not ctl.homed and ctl.status().homing["homed"] is False
        r = wait(ctl, ctl.submit(C.Pretension()))
        assert not r.ok and r.code == "not_homed" and "cdpsctl home --fixture" in r.error, r
        assert ctl.state.value == "DISABLED" and [s.state for s in sim.slaves] != ["Operation enabled"] * 4


@pytest.mark.parametrize("offset", [30000, -45000])
def test_fixture_homing_from_an_arbitrary_offset_then_a_5deg_roll(tmp_path, offset):
    # 30000 counts = 28.8 mm of cable at 65536 counts per 62.8 mm drum turn
    with homing_rig(tmp_path, {"encoder_offset": offset}) as (ctl, sim):
        before = rest_errors_mm(ctl, sim)
        assert min(abs(e) for e in before) > 20.0                    # the zero really was off
        r = wait(ctl, ctl.submit(C.Home(fixture=True)))
        assert r.ok and r.data["method"] == "fixture-loaded", r
        errs = rest_errors_mm(ctl, sim)
        assert max(abs(e) for e in errs) < 0.05, errs
        roll = pretension_and_roll(ctl, sim)
        assert abs(roll - 5.0) < 0.05, roll
        doc, why = read_homing(tmp_path / "homing.yaml")
        assert doc is not None, why
        serials = [s._od_value(0x1018, 4) for s in sim.slaves]
        assert [d["serial"] for d in doc["drives"]] == serials and len(set(serials)) == 4


def test_fixture_unloaded_takes_the_geometric_home_length(tmp_path):
    # the simulated joint sits at home under the pretension: an "unloaded" fixture homing is
    # then wrong by each cable's stretch L T / (EA + T) (0.7 mm), which is what it must give
    with homing_rig(tmp_path, {"encoder_offset": 12345}) as (ctl, sim):
        r = wait(ctl, ctl.submit(C.Home(fixture=True, unloaded=True)))
        assert r.ok and r.data["method"] == "fixture-unloaded", r
        errs = rest_errors_mm(ctl, sim)
        j = ctl.cfg.joint
        for i, c in enumerate(j.cables):
            L = ctl._home_unloaded[i]
            stretch = L * j.pretension_n / (c.axial_rigidity_n + j.pretension_n)
            assert errs[i] == pytest.approx(stretch * 1e3, abs=0.01), (errs, stretch)


def test_tension_homing_after_the_zero_was_lost_away_from_home(tmp_path):
    with homing_rig(tmp_path, {"encoder_offset": 0}, trusted="the test's simulated absolute encoders") as (ctl, sim):
        assert ctl.homed
        assert abs(pretension_and_roll(ctl, sim) - 5.0) < 0.05
        r = wait(ctl, ctl.submit(C.Disable()))
        assert r.ok, r
        ctl.run_cycles(50)
        for s in sim.slaves:                     # the drives lose their zero (tens of mm)
            s.encoder_offset_counts += 37000
        r = wait(ctl, ctl.submit(C.Home()), 100000)
        assert r.ok and r.data["method"] == "tension", r
        errs = rest_errors_mm(ctl, sim)
        print("tension homing: errors (mm)", errs, r.data)
        assert max(abs(e) for e in errs) < 0.05, errs
        roll = pretension_and_roll(ctl, sim)
        assert abs(roll - 5.0) < 0.05, roll


def test_the_homing_file_is_used_only_for_the_same_drives_where_they_were_left(tmp_path):
    with homing_rig(tmp_path, {"encoder_offset": 30000}) as (ctl, sim):
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
    # the same drives, nothing moved (absolute counts): homed from the file, the zero right
    with homing_rig(tmp_path, {"encoder_offset": 30000}) as (ctl, sim):
        assert ctl.homed and "homing.yaml" in ctl.homed_how, ctl.homed_how
        assert max(abs(e) for e in rest_errors_mm(ctl, sim)) < 0.05
    # drive 3 replaced by another one (another serial): not homed, naming it
    cfg_serial = {}
    with homing_rig(tmp_path, {"encoder_offset": 30000}, serials={3: 0x77}) as (ctl, sim):
        cfg_serial = sim.slaves[2]._od_value(0x1018, 4)
        assert not ctl.homed and "drive node 3" in ctl.homed_how and "serial" in ctl.homed_how, ctl.homed_how
        r = wait(ctl, ctl.submit(C.Pretension()))
        assert r.code == "not_homed" and "drive node 3" in r.error
    assert cfg_serial == 0x77
    # the same drives, but their counters restarted (a power cycle of incremental encoders)
    with homing_rig(tmp_path, {"encoder_offset": 0}) as (ctl, sim):
        assert not ctl.homed and "power-cycled" in ctl.homed_how, ctl.homed_how


def test_a_drive_that_reboots_is_not_homed_any_more(tmp_path):
    with homing_rig(tmp_path, {"encoder_offset": 20000, "lose_zero_on_power_cycle": True}) as (ctl, sim):
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok and ctl.homed
        sim.slaves[1].power_on(ctl._now)         # drive 2 power-cycles: its counter restarts
        ctl.run_cycles(20)
        assert not ctl.homed and "drive node 2" in ctl.homed_how and "rebooted" in ctl.homed_how
        assert ctl.status().homing["homed"] is False
        assert abs(rest_errors_mm(ctl, sim)[1]) > 10.0            # its zero really is gone
        r = wait(ctl, ctl.submit(C.Pretension()))
        assert not r.ok and r.code in ("not_homed", "refused"), r


def test_reboot_then_restart_then_homed_again_and_a_5deg_roll(tmp_path):
    # the in-process twin of HIL (vi): home, roll, back home, off; drive 2 power-cycles (its
    # counter restarts); the next daemon finds it far from where the file left it; home again
    prof = {"encoder_offset": 30000, "lose_zero_on_power_cycle": True}
    with homing_rig(tmp_path, prof) as (ctl, sim):
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
        assert abs(pretension_and_roll(ctl, sim) - 5.0) < 0.05
        assert wait(ctl, ctl.submit(C.Move(roll_rad=0.0)), 3000).ok
        ctl.run_cycles(3000)
        assert wait(ctl, ctl.submit(C.Disable())).ok
        ctl.run_cycles(100)
        sim.faults.inject("reboot", 2)
        ctl.run_cycles(200)
        assert not ctl.homed and "rebooted" in ctl.homed_how
        pose = sim.plant.pose
        after = [pose.roll_rad, pose.pitch_rad, pose.yaw_rad]
    assert max(abs(math.degrees(x)) for x in after) < 0.05, after      # the joint stayed at home
    # the next daemon: same drives (the simulated joint powers on at home again), the file says
    # where they were: drive 2's restarted counter is not there
    assert read_homing(tmp_path / "homing.yaml")[0] is None        # marked invalid by the reboot
    doc = yaml.safe_load((tmp_path / "homing.yaml").read_text())
    assert "drive node 2" in doc["invalid"]
    with homing_rig(tmp_path, prof, offsets={2: 7000}) as (ctl, sim):   # drive 2 reads elsewhere
        # the reboot marked the file invalid (and drive 2 is away from where it was left)
        assert not ctl.homed and "drive node 2" in ctl.homed_how and "rebooted" in ctl.homed_how, ctl.homed_how
        assert "drive node 1" not in ctl.homed_how
        assert wait(ctl, ctl.submit(C.Home(fixture=True))).ok
        assert max(abs(e) for e in rest_errors_mm(ctl, sim)) < 0.05
        assert abs(pretension_and_roll(ctl, sim) - 5.0) < 0.05
    assert doc is not None and [d["serial"] for d in doc["drives"]] == [0x0CD50001 + k for k in range(4)]
