"""CiA 402 homing mode (drivers.homing_mode, drivers.sim.homing): where the drives offer it, the
zero found by `cdpsctl home` is moved into the drives' own counters; where not, the master's own.

Oracles: the simulator's truth (the rest length each drum really paid out, metres per count from
its drum and encoder, the zero_length its drives were built with) and the simulated drives'
own dictionaries; CiA 402-2 for the homing semantics (statusword bits 10/12/13, the zero
position = home position + home offset), never the master's account of itself.
"""
from __future__ import annotations

import pytest

from controller.control import commands as C
from drivers.sim.profile import ProfileError, parse_profile
from drivers.sim.sdo_checks import ABORT_VALUE_RANGE, write_abort
from tests.sim_rig import wait
from tests.test_homing import pretension_and_roll, rest_errors_mm
from tests.test_recommission import limit_errors_mm, rig, run_until

OFFSET = 30000          # 28.8 mm of cable: the drives' counters far from the configured zero
HOMING = {"encoder_offset": OFFSET, "homing_methods": [37, 35]}


def counter_errors_mm(sim) -> list[float]:
    """Per drive: the rest length its own counter gives with the zero it was built with (the
    configured drives.units.zero_length) minus the true one (mm)."""
    out = []
    for i, s in enumerate(sim.slaves):
        per_count = sim.plant.dyn.rg[i] / sim.plant.count_per_rad[i]
        out.append((s.drive.zero_length_m + s.position_counts() * per_count - sim.plant.rest_length_m(i)) * 1e3)
    return out


def test_fixture_homing_moves_the_zero_into_drives_that_offer_homing_mode(tmp_path):
    with rig(tmp_path, HOMING) as (ctl, sim, lim):
        assert all(ctl.drives.drive_homing_offered())
        assert min(abs(e) for e in counter_errors_mm(sim)) > 20.0            # the counters really are off
        r = wait(ctl, ctl.submit(C.Home(fixture=True)), 5000)
        assert r.ok and len(r.data["drive_homing"]) == 4, r
        assert all("method 37" in t for t in r.data["drive_homing"]), r.data["drive_homing"]
        ctl.run_cycles(3)
        # the drives' own counters now give the true rest length with the configured zero
        cerr = counter_errors_mm(sim)
        assert max(abs(e) for e in cerr) < 0.05, cerr
        errs = rest_errors_mm(ctl, sim)
        assert max(abs(e) for e in errs) < 0.05, errs
        assert [s.mode for s in sim.slaves] == [8] * 4 and [s.homing.runs for s in sim.slaves] == [1] * 4
        assert all(s.state == "Switch on disabled" for s in sim.slaves)
        assert ctl.state.value == "DISABLED" and ctl.homed and "CiA 402 homing mode" in ctl.homed_how
        assert r.data["zero_lengths_m"] == pytest.approx([s.zero_length_m for s in ctl.scales], abs=2e-6)
        assert run_until(ctl, lambda: not ctl.drives.master.jobs_busy)
        assert max(abs(e) for e in limit_errors_mm(sim, lim)) < 0.05
        roll = pretension_and_roll(ctl, sim)
        print("fixture + CiA 402 homing: counter errors (mm)", cerr, "zero errors (mm)", errs, "roll", roll)
        assert abs(roll - 5.0) < 0.05, roll


def test_without_homing_mode_the_master_keeps_its_own_zero(tmp_path):
    with rig(tmp_path, {"encoder_offset": OFFSET}) as (ctl, sim, lim):
        assert not any(ctl.drives.drive_homing_offered())
        r = wait(ctl, ctl.submit(C.Home(fixture=True)))
        assert r.ok and "drive_homing" not in r.data, r
        assert min(abs(e) for e in counter_errors_mm(sim)) > 20.0            # the counters untouched
        assert max(abs(e) for e in rest_errors_mm(ctl, sim)) < 0.05
        assert [s.homing.runs for s in sim.slaves] == [0] * 4


def test_a_drive_with_only_method_35_and_drives_without_homing_mode_mixed(tmp_path):
    with rig(tmp_path, {"encoder_offset": OFFSET, "homing_methods": [35]}) as (ctl, sim, lim):
        # drive 3 without homing mode: its dictionary lost the objects (as another drive type)
        s3 = sim.slaves[2]
        s3.od[0x6502].default = 0x80
        master = ctl.drives.master
        master.feedback[2].homing_mode = False
        r = wait(ctl, ctl.submit(C.Home(fixture=True)), 5000)
        assert r.ok and len(r.data["drive_homing"]) == 3, r
        assert all("method 35" in t for t in r.data["drive_homing"])
        cerr = counter_errors_mm(sim)
        assert max(abs(cerr[k]) for k in (0, 1, 3)) < 0.05 and abs(cerr[2]) > 20.0, cerr
        assert max(abs(e) for e in rest_errors_mm(ctl, sim)) < 0.05


def test_a_drive_that_takes_the_home_offset_the_other_way_keeps_the_masters_zero(tmp_path):
    with rig(tmp_path, HOMING) as (ctl, sim, lim):
        sim.slaves[1].homing.offset_sign = 1      # not CiA 402: position actual = +home offset
        r = wait(ctl, ctl.submit(C.Home(fixture=True)), 5000)
        assert r.ok, r
        bad = [t for t in r.data["drive_homing"] if "failed" in t]
        assert len(bad) == 1 and "drive node 2" in bad[0] and "other way" in bad[0], r.data["drive_homing"]
        ctl.run_cycles(3)
        assert max(abs(e) for e in rest_errors_mm(ctl, sim)) < 0.05     # its zero: the master's, from its counts
        cerr = counter_errors_mm(sim)
        assert max(abs(cerr[k]) for k in (0, 2, 3)) < 0.05 and abs(cerr[1]) > 0.5, cerr


def test_tension_homing_then_the_zero_into_the_drives(tmp_path):
    with rig(tmp_path, {"encoder_offset": 0, "homing_methods": [37]}) as (ctl, sim, lim):
        for s in sim.slaves:                     # the drives lost their zero (tens of mm)
            s.encoder_offset_counts += 37000
        r = wait(ctl, ctl.submit(C.Home()), 100000)
        assert r.ok and r.data["method"] == "tension" and len(r.data["drive_homing"]) == 4, r
        ctl.run_cycles(3)
        cerr, errs = counter_errors_mm(sim), rest_errors_mm(ctl, sim)
        print("tension + CiA 402 homing: counter errors (mm)", cerr, "zero errors (mm)", errs)
        assert max(abs(e) for e in cerr) < 0.05, cerr
        assert max(abs(e) for e in errs) < 0.05, errs
        roll = pretension_and_roll(ctl, sim)
        print("roll", roll)
        assert abs(roll - 5.0) < 0.05, roll


def test_the_simulated_homing_mode_follows_cia402(tmp_path):
    with rig(tmp_path, HOMING) as (ctl, sim, lim):
        s = sim.slaves[0]
        assert s._od_value(0x6502) & 0x20 and s._od_value(0x6098) == 37
        assert write_abort(s, 0x6098, 0, 1) == ABORT_VALUE_RANGE             # a method it does not offer
        assert write_abort(s, 0x6060, 0, 6) is None and write_abort(s, 0x6060, 0, 3) == ABORT_VALUE_RANGE
        # by hand: mode 6, home offset 1234, enable, bit 4 -> position actual -1234 (zero = home + offset)
        s.node.data_store.setdefault(0x6060, {})[0] = bytes([6])
        s.node.data_store.setdefault(0x607C, {})[0] = (1234).to_bytes(4, "little", signed=True)
        s._cache_profile()
        for cw in (0x06, 0x07, 0x0F):
            s._controlword(0.0, cw)
        assert s.state == "Operation enabled" and not s.statusword() & 0x3400
        s._controlword(0.0, 0x1F)
        assert s.position_counts() == -1234 and s.statusword() & 0x3400 == 0x1400    # attained, reached
        s.node.data_store[0x6098] = {0: bytes([35])}
        s.node.data_store[0x607C] = {0: (1 << 31).to_bytes(5, "little")[:4]}      # INT32_MIN: -2^31
        s._controlword(0.0, 0x0F)
        s._controlword(0.0, 0x1F)                 # 2^31 does not fit the counter: homing error
        assert s.statusword() & 0x3400 == 0x2400 and s.position_counts() == -1234
    with rig(tmp_path, {"encoder_offset": OFFSET}) as (ctl, sim, lim):
        s = sim.slaves[0]
        assert 0x6098 not in s.od and not s._od_value(0x6502) & 0x20
        assert write_abort(s, 0x6060, 0, 6) == ABORT_VALUE_RANGE


@pytest.mark.parametrize("bad", [[1], [37, 37], "37", [True]])
def test_a_bad_homing_methods_key_is_refused_naming_it(bad):
    with pytest.raises(ProfileError, match="homing_methods"):
        parse_profile({"homing_methods": bad})
