"""State machine, fault classes, fault history."""

import pytest

from controller.control.states import (
    EVENTS,
    FAULT_CLASSES,
    FaultClass,
    FaultHistory,
    FaultRecord,
    State,
    escalate,
    fault_class,
    reaction,
    transition,
)

S = State


def walk(*events, start=S.OFF):
    s = start
    for e in events:
        t = transition(s, e)
        assert t.ok, t.reason
        s = t.state
    return s


def test_nominal_path():
    assert walk("connect", "connected", "pretension_start", "pretension_done",
                "move_start", "move_start", "move_end") is S.READY


@pytest.mark.parametrize("state", [s for s in State if s is not S.OFF])
def test_any_state_faults_and_fault_never_clears_itself(state):
    t = transition(state, "fault", "cable 2 tension 3 N below floor")
    assert t.ok and t.state is S.FAULT and "cable 2" in t.reason
    for e in EVENTS:
        if e in ("reset", "shutdown", "fault", "disable"):
            continue
        r = transition(S.FAULT, e)
        assert not r.ok and r.state is S.FAULT and "reset" in r.reason
    assert transition(S.FAULT, "disable").state is S.FAULT
    assert transition(S.FAULT, "fault").state is S.FAULT
    r = transition(S.FAULT, "reset", "operator reset")
    assert r.ok and r.state is S.DISABLED and r.reason == "operator reset"


def test_move_refused_until_pretensioned():
    for s in (S.DISABLED, S.PRETENSIONING):
        r = transition(s, "move_start")
        assert not r.ok and r.state is s and "cdpsctl pretension" in r.reason
    r = transition(S.CONNECTING, "move_start")
    assert not r.ok and "not connected" in r.reason
    # pretension failure goes back to DISABLED, never READY
    assert transition(S.PRETENSIONING, "pretension_failed").state is S.DISABLED
    assert not transition(S.DISABLED, "pretension_done").ok
    assert not transition(S.DISABLED, "reset").ok
    assert not transition(S.READY, "bogus").ok


def test_disable_and_shutdown():
    for s in (S.READY, S.MOVING, S.PRETENSIONING):
        assert transition(s, "disable").state is S.DISABLED
    for s in State:
        assert transition(s, "shutdown").state is S.OFF
    assert not transition(S.OFF, "fault").ok


def test_classes_and_escalation():
    assert fault_class("deadline_misses") is FaultClass.SOFT
    assert fault_class("tension_low") is FaultClass.HARD
    assert fault_class("connect_failed") is FaultClass.DISABLE
    assert fault_class("never-heard-of") is FaultClass.HARD
    assert {reaction(c) for c in FaultClass} == {"hold", "quick_stop", "disable"}
    assert escalate(None, FaultClass.SOFT) is FaultClass.SOFT
    assert escalate(FaultClass.SOFT, FaultClass.HARD) is FaultClass.HARD
    assert escalate(FaultClass.HARD, FaultClass.SOFT) is FaultClass.HARD
    assert escalate(FaultClass.DISABLE, FaultClass.HARD) is FaultClass.DISABLE
    assert set(FAULT_CLASSES.values()) == set(FaultClass)


def rec(code, t=1.0, cable=None, drive=None):
    return FaultRecord(t, 1e9 + t, fault_class(code), code, f"{code} cause", cable, drive, "MOVING",
                       (0.1, 0, 0, 0.05), None, (20.0,) * 4)


def test_history_episode_dedup_escalation_and_bound():
    h = FaultHistory(capacity=3)
    a = rec("deadline_misses")
    assert h.add(a) and h.active is a and h.active_class is FaultClass.SOFT
    assert not h.add(rec("deadline_misses", t=2.0))          # same cause once per episode
    assert h.add(rec("tension_low", cable="2"))
    assert h.add(rec("tension_low", cable="3"))
    assert h.active is a and h.active_class is FaultClass.HARD   # first fault stays the cause
    assert h.add(rec("emcy", drive=4))
    assert len(h.snapshot()) == 3 and h.snapshot()[0].code == "tension_low"
    new = h.set_postmortem(h.snapshot()[-1], "/tmp/pm.csv")
    assert h.snapshot()[-1].postmortem == "/tmp/pm.csv" and new.code == "emcy"
    h.reset()
    assert h.active is None and h.active_class is None and len(h.snapshot()) == 3
    assert h.add(rec("deadline_misses"))                      # new episode: recorded again
    d = h.snapshot()[-1].to_dict()
    assert d["class"] == "soft" and d["pose_planned"]["roll_rad"] == 0.1 and d["state"] == "MOVING"
