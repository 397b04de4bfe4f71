"""Plausibility between tensions and pose (issue 13): with 4 cables and 4 DOF a zero error
becomes a pose error at zero FK residual; the measured tensions against the statics of the
measured pose catch it, as a warning (interlocks.plausibility_warn) then a soft fault
(interlocks.plausibility_fault), shown in the status.

Oracle: the simulator's truth with a zero error injected (every drive's count 0 moved by the
same rest length, 0.72 mm: the "zeroed at home under pretension" case of the issue), against
the same run without it; the pure check against excesses set by hand.
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from sim_rig import sim_controller, wait

from controller.config import drive_scales, load_config
from controller.control import commands as C
from controller.control.plausibility import TensionPlausibility
from controller.model.kinematics import Pose
from controller.model.statics import solve_statics

ZERO_ERROR_M = 0.72e-3


def config(tmp_path, **interlocks):
    c = load_config()
    return replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm")),
                   interlocks=replace(c.interlocks, **interlocks))


def zero_error(cfg, delta_m: float):
    """prepare(sim): every drive reads a rest length ``delta_m`` shorter than the truth (its
    counter moved by delta in its own direction)."""
    def prepare(sim):
        for s, sc in zip(sim.slaves, drive_scales(cfg)):
            s.encoder_offset_counts = round(-delta_m * sc.counts_per_m)
    return prepare


def pretension_and_rest(ctl, cycles: int = 600):
    res = wait(ctl, ctl.submit(C.Pretension()), 20000)
    assert res.ok, res.error
    ctl.run_cycles(cycles)
    return ctl.status().to_dict()["plausibility"]


def test_pure_check_warns_then_faults(model):
    chk = TensionPlausibility(model, 0.5, 2.0, window=10, names=("1", "2", "3", "4"))
    pose = Pose(math.radians(3.0), 0.0, 0.0, 0.049)
    T = solve_statics(model, pose).tensions_n
    states = []
    for excess in ([0.05] * 4, [1.0] * 4, [3.0, 2.5, 2.8, 2.9]):
        v = None
        for _ in range(10):
            state, v1 = chk.step(pose, [t + e for t, e in zip(T, excess)])
            v = v or v1
        states.append((state, v))
    assert states[0] == ("ok", None)
    assert states[1][0] == "warning" and states[1][1].code == "implausible_tensions"
    assert "same sign on every cable" in states[1][1].message and "plausibility_warn 0.5 N" in states[1][1].message
    assert chk.excess_n == pytest.approx((3.0, 2.5, 2.8, 2.9), abs=1e-9)
    assert states[2][0] == "fault" and "plausibility_fault 2 N" in states[2][1].message
    chk.clear()
    for _ in range(10):
        state, v = chk.step(pose, [t - 1.0 if i == 2 else t for i, t in enumerate(T)])
    assert state == "warning" and "cable 3 most" in v.message


def test_no_error_is_ok_and_in_the_status(tmp_path):
    cfg = config(tmp_path)
    with sim_controller(cfg, "plaus") as (ctl, sim, _, c):
        p = pretension_and_rest(ctl)
        assert p["state"] == "ok", p
        assert max(abs(x) for x in p["excess_n"]) < 0.2
        assert p["warn_n"] == 0.5 and p["fault_n"] == 2.0


def test_a_zero_error_is_a_warning_naming_zero_or_spring(tmp_path, caplog):
    cfg = config(tmp_path)
    with sim_controller(cfg, "plaus", prepare=zero_error(cfg, ZERO_ERROR_M)) as (ctl, sim, _, c):
        p = pretension_and_rest(ctl)
        assert ctl.state.value == "READY"
        assert p["state"] == "warning", p
        ex = p["excess_n"]
        assert all(x > 0.5 for x in ex) or all(x < -0.5 for x in ex), ex    # consistent on all cables
        assert any("zero (homing) or spring" in r.getMessage() for r in caplog.records)
        # the joint is not where the master believes (the FK residual cannot show it)
        believed = ctl.pose_measured[3]
        assert abs(believed - sim.plant.pose.lift_m) > 0.5e-3
        assert ctl._meas.fk_residual_m < 1e-6


def test_beyond_the_fault_bound_it_is_a_soft_fault(tmp_path):
    cfg = config(tmp_path, plausibility_warn_n=0.3, plausibility_fault_n=0.6)
    with sim_controller(cfg, "plaus", prepare=zero_error(cfg, ZERO_ERROR_M)) as (ctl, sim, _, c):
        pretension_and_rest(ctl)
        af = ctl.history.active
        assert ctl.state.value == "FAULT" and af is not None and af.code == "implausible_tensions", af
        assert af.cls.value == "soft" and "interlocks.plausibility_fault 0.6 N" in af.cause
        assert ctl.status().to_dict()["plausibility"]["state"] == "fault"


def test_pure_check_warns_only_in_a_calibration_session(model):
    chk = TensionPlausibility(model, 0.5, 2.0, window=10, names=("1", "2", "3", "4"))
    pose = Pose(0.0, math.radians(4.0), 0.0, 0.05)
    T = solve_statics(model, pose).tensions_n
    got = []
    for warn_only in (True, True, False):
        v = None
        for _ in range(10):
            state, v1 = chk.step(pose, [t + 3.0 for t in T], warn_only=warn_only)
            v = v or v1
        got.append((state, v))
    # the fault bound exceeded in a session: a warning that names the fault bound, said once
    assert got[0][0] == "warning" and "plausibility_fault 2 N" in got[0][1].message
    assert "calibration session is open" in got[0][1].message
    assert got[1] == ("warning", None)
    # the session closed: the same excess is the fault
    assert got[2][0] == "fault" and "calibration" not in got[2][1].message


def test_a_calibration_session_holds_the_fault_back_and_the_drift_recommends(tmp_path):
    cfg = config(tmp_path, plausibility_warn_n=0.3, plausibility_fault_n=0.6)
    with sim_controller(cfg, "plaus", prepare=zero_error(cfg, ZERO_ERROR_M)) as (ctl, sim, _, c):
        r = wait(ctl, ctl.submit(C.Calibration(active=True, timeout_s=60.0)), 100)
        assert r.ok and r.data["calibrating"] is True
        p = pretension_and_rest(ctl, 6000)   # past the drift warm-up (10 s at rest)
        assert ctl.state.value == "READY" and p["state"] == "warning" and p["calibrating"] is True, p
        # the residuals' slow mean (drift tracker) is in the status, beyond 0.75 x 0.6 N: recalibrate
        d = p["drift"]
        assert d["bound_n"] == pytest.approx(0.45) and d["rest_s"] > 10.0, d
        assert d["recalibrate"] is True and "cdpsctl calibrate" in d["reason"], d
        assert all(abs(m - x) < 0.2 for m, x in zip(d["mean_n"], p["excess_n"])), d
        r = wait(ctl, ctl.submit(C.Calibration(active=False)), 100)
        assert r.ok and r.data["calibrating"] is False
        ctl.run_cycles(600)
        af = ctl.history.active
        assert ctl.state.value == "FAULT" and af is not None and af.code == "implausible_tensions", af


def test_a_calibration_session_times_out(tmp_path):
    cfg = config(tmp_path, plausibility_warn_n=0.3, plausibility_fault_n=0.6)
    with sim_controller(cfg, "plaus", prepare=zero_error(cfg, ZERO_ERROR_M)) as (ctl, sim, _, c):
        assert wait(ctl, ctl.submit(C.Calibration(active=True, timeout_s=0.5)), 100).ok
        pretension_and_rest(ctl)
        assert ctl.state.value == "FAULT" and ctl.status().to_dict()["plausibility"]["calibrating"] is False
    assert C.validate(C.Calibration(active=True, timeout_s=0.0)) is not None
    assert C.validate(C.Calibration(active="yes")) is not None


def test_status_text_shows_the_drift():
    from controller.cli.text import format_status
    st = {"state": "READY", "plausibility": {"state": "ok", "excess_n": [0.1, 0.2, 0.1, 0.0], "warn_n": 0.5,
                                             "fault_n": 2.0, "calibrating": True,
                                             "drift": {"mean_n": [1.6, 0.1, 0.0, 0.0], "bound_n": 1.5,
                                                       "recalibrate": True, "rest_s": 42.0,
                                                       "reason": "cable 1: tension residual mean +1.60 N"}}}
    text = format_status(st)
    assert "calibration session open: warns only" in text
    assert "drift        tension residual mean +1.60 +0.10 +0.00 +0.00 N over 42 s at rest (bound 1.5 N)" in text
    assert "RECALIBRATE: cable 1" in text


def test_status_text_shows_the_plausibility():
    from controller.cli.text import format_status
    st = {"state": "READY", "plausibility": {"state": "warning", "excess_n": [0.81, 0.8, 0.82, None],
                                             "warn_n": 0.5, "fault_n": 2.0}}
    text = format_status(st)
    assert "plausibility warning: measured - statics of the measured pose +0.81 +0.80 +0.82 - N" in text
    assert "(warn 0.5 N, fault 2 N)" in text
    assert "plausibility" not in format_status({"state": "DISABLED", "plausibility": {"state": "inactive"}})


def test_the_plausibility_keys_are_optional_with_their_defaults(raw_config, parse):
    for k in ("plausibility_warn", "plausibility_fault"):
        del raw_config["interlocks"][k]
    ist = parse(raw_config).interlocks
    assert (ist.plausibility_warn_n, ist.plausibility_fault_n) == (0.5, 2.0)
    raw_config["interlocks"]["plausibility_warn"] = "3 N"          # above the default fault bound
    with pytest.raises(Exception, match="interlocks.plausibility_fault"):
        parse(raw_config)
