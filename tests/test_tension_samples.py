"""interlocks.tension_samples: a measured tension faults only after N consecutive samples
outside [limits.tension_floor, limits.tension_ceiling] (issue 14: hole friction and torque
quantisation make single noisy samples; one must never trip a limit). Oracle: the rule as
documented in config/joint.yaml, counted by hand over sample sequences; and the loop on fake
drives, whose detection takes exactly N - 1 cycles more than one sample."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from fake_drives import FakeDrives

from controller.config import load_config, model_from_joint
from controller.control import commands as C
from controller.control.interlocks import MeasuredInput, check_measured
from controller.runtime.loop import Controller

CFG = load_config()
LIM = CFG.limits
NAMES = [c.name for c in CFG.joint.cables]
OK, LOW, HIGH = 23.5, 3.0, 160.0


def meas() -> MeasuredInput:
    return MeasuredInput(tensions_n=[OK] * 4, rest_m=[0.144] * 4, commanded_rest_m=[0.144] * 4,
                         drive_fault=[False] * 4, emcy=[None] * 4, heartbeat_ok=[True] * 4,
                         missed_tpdo=[0] * 4, node_ids=[1, 2, 3, 4], enabled=True, taut=True)


def run(seq, n, cable=1, m=None):
    """Feed cable ``cable`` the tensions ``seq`` (one call per sample); the codes per sample."""
    m = m or meas()
    out = []
    for t in seq:
        m.tensions_n[cable] = t
        vs = check_measured(m, LIM, following_error_m=1e-3, tpdo_timeout_cycles=3, deadline_miss_limit=5,
                            fk_residual_m=1e-4, names=NAMES, tension_samples=n)
        out.append([v.code for v in vs] if vs else [])
    return out


def test_the_shipped_configuration_requires_three_samples():
    assert CFG.interlocks.tension_samples == 3


@pytest.mark.parametrize("bad,code", [(LOW, "tension_low"), (HIGH, "tension_high"), (math.nan, "tension_low")])
def test_n_consecutive_samples_trip_fewer_do_not(bad, code):
    # isolated bad samples, and runs of two, never trip at N = 3
    assert run([bad, OK, bad, bad, OK, bad, OK, bad, bad, OK], 3) == [[]] * 10
    # the third consecutive one does, and every further one
    assert run([OK, bad, bad, bad, bad], 3) == [[], [], [], [code], [code]]
    # N = 1: the first sample, as without the filter
    assert run([bad], 1) == [[code]]


def test_a_run_is_broken_by_a_good_sample_the_other_limit_or_the_drives_off():
    assert run([LOW, LOW, HIGH, HIGH, LOW, LOW, HIGH], 3) == [[]] * 7
    m = meas()
    assert run([HIGH, HIGH], 3, m=m) == [[], []]
    m.enabled = False
    assert run([HIGH], 3, m=m) == [[]]         # drives off: no tension check, and the run is reset
    m.enabled = True
    assert run([HIGH, HIGH, HIGH], 3, m=m) == [[], [], ["tension_high"]]


def test_the_message_says_how_many_samples():
    m = meas()
    run([LOW, LOW], 3, m=m)
    m.tensions_n[1] = LOW
    v = check_measured(m, LIM, following_error_m=1e-3, tpdo_timeout_cycles=3, deadline_miss_limit=5,
                       fk_residual_m=1e-4, names=NAMES, tension_samples=3)[0]
    assert v.message == ("cable 2 measured tension 3.00 N below limits.tension_floor 5.00 N for 3 "
                         "consecutive samples (interlocks.tension_samples 3 samples)")
    assert v.cable == 1 and v.limit == LIM.tension_floor_n


# ----------------------------------------------------------------------------- the loop
@pytest.fixture
def ready(tmp_path):
    cfg = replace(CFG, telemetry=replace(CFG.telemetry, postmortem_dir=str(tmp_path / "pm"), ring_s=5.0))
    drives = FakeDrives(cfg, model_from_joint(cfg.joint))
    ctl = Controller(cfg, drives, realtime=False)
    assert ctl.connect()
    ctl.run_cycles(2)
    r = ctl.submit(C.Pretension())
    for _ in range(20000):
        if r.done():
            break
        ctl.run_cycles(1)
    assert r.wait(0).ok and ctl.state.value == "READY"
    yield ctl, drives, cfg
    ctl.shutdown()


def test_the_loop_ignores_a_spike_shorter_than_n_cycles(ready):
    ctl, dr, cfg = ready
    n = cfg.interlocks.tension_samples
    for _ in range(3):
        dr.spike[2] = 200.0
        ctl.run_cycles(n - 1)
        dr.spike[2] = 0.0
        ctl.run_cycles(5)
    assert ctl.state.value == "READY" and ctl.history.active is None


def test_the_loop_faults_on_the_nth_cycle_of_a_spike(ready):
    ctl, dr, cfg = ready
    n = cfg.interlocks.tension_samples
    dr.spike[2] = 200.0
    ctl.run_cycles(n - 1)
    assert ctl.state.value == "READY"
    ctl.run_cycles(1)
    assert ctl.state.value == "FAULT" and ctl.history.active.code == "tension_high"
    assert ctl.history.active.cable == "3"              # cable names: spike[2] is cable 3
