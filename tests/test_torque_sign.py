"""Torque sign on real drives (issue 13): CiA 402 0x6077 torque actual and 0x60B2 torque offset
are motor torques positive toward increasing counts. The tension and the feed-forward signs come
from `direction` and the per-node `torque_polarity`; the simulated drives follow CiA 402 (or
a profile's `torque_reversed` nodes the other way round); a drive whose measured torque sign
contradicts the configuration is refused at start-up naming the cable and the reading.

Oracles: the CiA 402 sign rule stated from the physics (a taut cable pulls its drum toward
paying out, which is increasing counts for direction +1, so the holding torque is toward
decreasing counts), and the simulator's truth (its tensions, its servos' applied torques).
"""
from __future__ import annotations

import copy
import math
from dataclasses import replace

import pytest
import yaml
from sim_rig import sim_controller, wait

from controller.config import DEFAULT_CONFIG_PATH, drive_scales, load_config, parse_config
from controller.control import commands as C
from controller.control.plausibility import TorqueSignCheck
from drivers.pdo import DriveScale
from drivers.sim.profile import DriveProfile, ProfileError, parse_profile

BASE = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())


def config(tmp_path, polarity: dict | None = None):
    data = copy.deepcopy(BASE)
    for i, p in (polarity or {}).items():
        data["drives"]["nodes"][i]["torque_polarity"] = p
    c = parse_config(data, base_dir=DEFAULT_CONFIG_PATH.parent)
    return replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm")))


def scale(direction: int, polarity: int = 1) -> DriveScale:
    return DriveScale(node_id=1, direction=direction, counts_per_rev=65536, gear_ratio=1.0, drum_radius_m=0.010,
                      zero_length_m=0.1447, rated_torque_nm=2.12, torque_polarity=polarity)


@pytest.mark.parametrize("direction, polarity", [(1, 1), (-1, 1), (1, -1), (-1, -1)])
def test_holding_torque_on_the_wire_has_the_cia402_sign(direction, polarity):
    s = scale(direction, polarity)
    hold = 23.5 * 0.010                           # N*m holding 23.5 N on a 10 mm drum
    # CiA 402: the holding torque points to decreasing counts when +counts pay out (direction 1)
    expected = -direction * polarity * round(hold * 1000 / 2.12)
    assert s.permille_from_torque(hold) == expected
    assert s.tension_from_permille(expected) == pytest.approx(23.5, abs=0.11)   # 1 per mille = 0.212 N


def test_config_torque_polarity_reaches_the_drive_scale(tmp_path):
    scales = drive_scales(config(tmp_path, {1: -1}))
    assert [s.torque_polarity for s in scales] == [1, -1, 1, 1]
    # node 2 (direction -1) wired the other way: its holding torque is negative on the wire
    assert [s.wire_sign for s in scales] == [-1, -1, -1, 1]


def test_profile_torque_reversed_is_validated():
    assert parse_profile({"torque_reversed": [2, 4]}).torque_reversed == (2, 4)
    for bad in ([0], "2", [True], [200]):
        with pytest.raises(ProfileError, match="torque_reversed"):
            parse_profile({"torque_reversed": bad})


def test_simulated_drives_report_the_cia402_sign(tmp_path):
    cfg = config(tmp_path)
    with sim_controller(cfg, "tsign", profile=DriveProfile(torque_reversed=(3,))) as (ctl, sim, _, c):
        ctl.run_cycles(10)
        for i, s in enumerate(sim.slaves):
            d = c.drives.nodes[i].direction
            truth_hold = sim.plant.tensions_n[i] * c.joint.cables[i].drum_radius_m   # N*m, > 0
            reported = s.torque_permille() * s.rated_torque_nm / 1000.0
            sign = -1 if s.node_id == 3 else 1                   # node 3 is wired the other way
            assert reported == pytest.approx(sign * -d * truth_hold, abs=0.003), (s.node_id, reported)


def test_a_drive_wired_the_other_way_is_refused_naming_the_cable(tmp_path):
    cfg = config(tmp_path)
    with sim_controller(cfg, "tsign", profile=DriveProfile(torque_reversed=(2,))) as (ctl, sim, _, c):
        ctl.run_cycles(20)
        af = ctl.history.active
        assert ctl.state.value == "FAULT" and af is not None and af.code == "torque_polarity", af
        truth = sim.plant.tensions_n[1]
        assert f"cable 2 reads {-truth:.1f} N: torque polarity?" in af.cause, af.cause
        assert "drives.nodes[1]" in af.cause and af.cable == "2" and af.drive == 2
        res = wait(ctl, ctl.submit(C.Pretension()))
        assert not res.ok and "reset" in res.error
        assert ctl.status().to_dict()["plausibility"]["torque_sign_confirmed"][1] is False


def test_the_override_commissions_that_drive_and_the_roll_lands(tmp_path):
    cfg = config(tmp_path, {1: -1})
    with sim_controller(cfg, "tsign", profile=DriveProfile(torque_reversed=(2,))) as (ctl, sim, _, c):
        ctl.run_cycles(20)
        assert ctl.state.value == "DISABLED", ctl.history.active
        res = wait(ctl, ctl.submit(C.Pretension()), 20000)
        assert res.ok, res.error
        ctl.run_cycles(100)
        for i in range(4):
            assert ctl._meas.tensions_n[i] == pytest.approx(sim.plant.tensions_n[i], abs=0.3)
            # the feed-forward the motor really gets holds the cable: toward decreasing counts
            # for direction +1 (CiA 402, the servo's frame), magnitude T*r/gear
            d = c.drives.nodes[i].direction
            off = sim.plant.servos[i].offset_nm
            assert off * -d > 0 and abs(off) == pytest.approx(sim.plant.tensions_n[i] * 0.010, rel=0.05)
        res = wait(ctl, ctl.submit(C.Move(roll_rad=math.radians(5.0))), 20000)
        assert res.ok, res.error
        for _ in range(4000):
            ctl.run_cycles(1)
            if ctl.state.value == "READY":
                break
        ctl.run_cycles(500)
        assert ctl.state.value == "READY", ctl.history.active
        assert math.degrees(sim.plant.pose.roll_rad) == pytest.approx(5.0, abs=0.05)


def test_sign_check_waits_for_torque_and_ignores_a_single_sample():
    chk = TorqueSignCheck(5.0, ("1", "2", "3", "4"), (1, 2, 3, 4), ["direction +1, torque_polarity +1"] * 4)
    fresh = [True] * 4
    for _ in range(50):                       # disabled drives with a brake: no torque, no verdict
        assert chk.step([0.0, 0.3, -0.4, 0.0], fresh) is None
    assert not any(chk.confirmed)
    assert chk.step([0.0, -20.0, 0.0, 0.0], fresh) is None          # one sample is not a verdict
    assert chk.step([0.0, 0.0, 0.0, 0.0], fresh) is None
    for _ in range(4):
        assert chk.step([23.0, -20.0, 23.0, 23.0], [True, False, True, True]) is None   # stale: not judged
    v = None
    for _ in range(5):
        v = v or chk.step([23.0, -20.0, 23.0, 23.0], fresh)
    assert v is not None and v.code == "torque_polarity" and v.cable == 1
    assert chk.confirmed == [True, False, True, True]
    chk.reset()
    assert not any(chk.confirmed)


def test_default_layout_is_confirmed_at_connection(tmp_path):
    with sim_controller(config(tmp_path), "tsign") as (ctl, sim, _, c):
        ctl.run_cycles(20)
        assert ctl.state.value == "DISABLED" and ctl.plaus.sign.done
        assert load_config().drives.nodes[1].direction == -1      # the mixed 1/-1/1/-1 layout


def test_behind_a_brake_the_sign_is_judged_at_enable_and_named_first(tmp_path):
    """Drives that report no torque while disabled (a brake holds the load): undecided in
    DISABLED; at enable the reversed drive is refused as a torque-polarity fault, before the
    wrong-sign feed-forward shows as anything else (following error)."""
    assert parse_profile({"brake": True}).brake is True
    with pytest.raises(ProfileError, match="brake"):
        parse_profile({"brake": "yes"})
    prof = DriveProfile(torque_reversed=(2,), brake=True)
    with sim_controller(config(tmp_path), "tsign", profile=prof) as (ctl, sim, _, c):
        ctl.run_cycles(50)
        assert ctl.state.value == "DISABLED" and ctl._meas.tensions_n == [0.0] * 4
        assert not any(ctl.plaus.sign.confirmed)
        assert wait(ctl, ctl.submit(C.Enable()), 5000).ok
        ctl.run_cycles(300)
        codes = [f.code for f in ctl.history.snapshot()]
        assert codes[:1] == ["torque_polarity"], codes
        assert "cable 2 reads -" in ctl.history.active.cause
    with sim_controller(config(tmp_path), "tsign", profile=DriveProfile(brake=True)) as (ctl, sim, _, c):
        assert wait(ctl, ctl.submit(C.Enable()), 5000).ok
        ctl.run_cycles(300)
        assert ctl.state.value == "HOLDING" and ctl.plaus.sign.done, ctl.history.active
