"""CiA 402 power state machine: statusword decode, controlword choice, sequencing, timeouts."""
import pytest

from drivers import power as P

# Representative statuswords (with voltage enabled bit 4 and remote bit 9 set where usual).
SW = {
    P.NOT_READY: 0x0000,
    P.SWITCH_ON_DISABLED: 0x0250,
    P.READY_TO_SWITCH_ON: 0x0231,
    P.SWITCHED_ON: 0x0233,
    P.OPERATION_ENABLED: 0x0237,
    P.QUICK_STOP_ACTIVE: 0x0217,
    P.FAULT_REACTION_ACTIVE: 0x021F,
    P.FAULT: 0x0218,
}


@pytest.mark.parametrize("state,sw", SW.items())
def test_decode(state, sw):
    assert P.decode_state(sw) == state


def test_decode_ignores_other_bits_and_flags_unknown():
    assert P.decode_state(0xFF00 | 0x27) == P.OPERATION_ENABLED
    assert P.decode_state(0x0020 | 0x08) == P.FAULT   # bit 5 is don't-care in Fault
    assert P.decode_state(0x0001) == P.UNKNOWN


def test_enable_path():
    assert P.next_controlword(P.SWITCH_ON_DISABLED, "enabled") == (P.CW_SHUTDOWN, None)
    assert P.next_controlword(P.READY_TO_SWITCH_ON, "enabled") == (P.CW_SWITCH_ON, None)
    assert P.next_controlword(P.SWITCHED_ON, "enabled") == (P.CW_ENABLE_OPERATION, None)
    assert P.next_controlword(P.OPERATION_ENABLED, "enabled") == (P.CW_ENABLE_OPERATION, None)


def test_fault_refuses_enable():
    cw, refusal = P.next_controlword(P.FAULT, "enabled")
    assert cw == P.CW_DISABLE_VOLTAGE and "fault_reset" in refusal


def test_quick_stop_and_disable():
    assert P.next_controlword(P.OPERATION_ENABLED, "quick_stop") == (P.CW_QUICK_STOP, None)
    assert P.next_controlword(P.QUICK_STOP_ACTIVE, "quick_stop") == (P.CW_QUICK_STOP, None)
    assert P.next_controlword(P.OPERATION_ENABLED, "disabled") == (P.CW_DISABLE_VOLTAGE, None)
    assert P.target_reached(P.SWITCH_ON_DISABLED, "quick_stop")
    assert not P.target_reached(P.OPERATION_ENABLED, "quick_stop")
    with pytest.raises(ValueError, match="enabled"):
        P.next_controlword(P.SWITCHED_ON, "on")


class FakeDrive:
    """Minimal CiA 402 slave transition table, for sequencing tests."""

    def __init__(self):
        self.state = P.SWITCH_ON_DISABLED
        self.last_cw = 0

    def apply(self, cw):
        s = self.state
        rising = (cw & 0x80) and not (self.last_cw & 0x80)
        self.last_cw = cw
        if s == P.FAULT:
            if rising:
                self.state = P.SWITCH_ON_DISABLED
            return
        if cw & 0x02 == 0:                       # disable voltage
            self.state = P.SWITCH_ON_DISABLED
        elif cw & 0x04 == 0:                     # quick stop
            self.state = P.QUICK_STOP_ACTIVE if s == P.OPERATION_ENABLED else (
                P.QUICK_STOP_ACTIVE if s == P.QUICK_STOP_ACTIVE else P.SWITCH_ON_DISABLED)
        elif cw & 0x0F == 0x06:
            if s in (P.SWITCH_ON_DISABLED, P.SWITCHED_ON, P.OPERATION_ENABLED):
                self.state = P.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07:
            if s in (P.READY_TO_SWITCH_ON, P.OPERATION_ENABLED):
                self.state = P.SWITCHED_ON
        elif cw & 0x0F == 0x0F:
            if s == P.READY_TO_SWITCH_ON:
                self.state = P.SWITCHED_ON
            elif s == P.SWITCHED_ON:
                self.state = P.OPERATION_ENABLED

    @property
    def sw(self):
        return SW[self.state]


def run(seq, drive, n, t0=0.0, dt=0.002):
    t = t0
    for _ in range(n):
        cw = seq.step(t, drive.sw)
        drive.apply(cw)
        t += dt
    return t


def test_sequencer_enables_in_three_steps_and_logs_transitions():
    seq, d = P.PowerSequencer(3, 1.0), FakeDrive()
    seq.request("enabled", 0.0)
    run(seq, d, 5)
    assert d.state == P.OPERATION_ENABLED and seq.reached and seq.error is None
    texts = [e[2] for e in seq.events if e[1] == "transition"]
    assert any("Ready to switch on -> Switched on" in t for t in texts)
    assert all("node 3" in t for t in texts)


def test_sequencer_timeout_names_node_and_state():
    seq = P.PowerSequencer(4, 0.1)
    seq.request("enabled", 0.0)
    t = 0.0
    for _ in range(100):                       # the drive ignores every controlword
        seq.step(t, SW[P.SWITCH_ON_DISABLED])
        t += 0.002
    assert not seq.reached
    assert "node 4" in seq.error and "Switch on disabled" in seq.error
    assert [e for e in seq.events if e[1] == "timeout"]


def test_fault_reset_rising_edge_then_disabled():
    seq, d = P.PowerSequencer(1, 1.0), FakeDrive()
    d.state = P.FAULT
    seq.request("enabled", 0.0)
    cws = [seq.step(0.0, d.sw) for _ in range(3)]
    assert all(cw & 0x80 == 0 for cw in cws)
    assert [e for e in seq.events if e[1] == "refusal"]
    seq.fault_reset(0.01)
    cws = []
    for i in range(4):
        cw = seq.step(0.01 + i * 0.002, d.sw)
        cws.append(cw)
        d.apply(cw)
    assert cws[0] & 0x80 == 0 and cws[1] & 0x80 == 0x80   # low, then high: the rising edge
    assert d.state == P.SWITCH_ON_DISABLED and seq.target == "disabled" and seq.reached


def test_spontaneous_quick_stop_is_not_re_enabled():
    seq, d = P.PowerSequencer(2, 1.0), FakeDrive()
    seq.request("enabled", 0.0)
    t = run(seq, d, 5)
    d.state = P.QUICK_STOP_ACTIVE               # the drive's own consumer-heartbeat reaction
    run(seq, d, 10, t0=t)
    assert d.state == P.QUICK_STOP_ACTIVE
    assert seq.target == "quick_stop" and "by itself" in seq.error
    seq.request("enabled", 1.0)
    run(seq, d, 6, t0=1.0)
    assert d.state == P.OPERATION_ENABLED


def test_quick_stop_then_disable():
    seq, d = P.PowerSequencer(2, 1.0), FakeDrive()
    seq.request("enabled", 0.0)
    t = run(seq, d, 5)
    seq.request("quick_stop", t)
    t = run(seq, d, 2, t0=t)
    assert d.state == P.QUICK_STOP_ACTIVE and seq.reached
    seq.request("disabled", t)
    run(seq, d, 2, t0=t)
    assert d.state == P.SWITCH_ON_DISABLED and seq.reached


def test_fault_reset_edge_survives_a_following_request():
    # The controller's fault reaction may request quick_stop right after fault_reset():
    # the bit-7 edge must still be sent, or the drive never leaves Fault.
    seq, d = P.PowerSequencer(2, 1.0), FakeDrive()
    d.state = P.FAULT
    seq.request("quick_stop", 0.0)
    d.apply(seq.step(0.0, d.sw))
    assert seq.reached                                   # Fault: not following setpoints
    seq.fault_reset(0.002)
    d.apply(seq.step(0.002, d.sw))                       # bit 7 low
    seq.request("quick_stop", 0.004)                     # e.g. the fault reaction again
    cw = seq.step(0.004, d.sw)
    assert cw & 0x80                                     # the edge was not cancelled
    d.apply(cw)
    d.apply(seq.step(0.006, d.sw))
    assert d.state == P.SWITCH_ON_DISABLED and seq.reached and seq.target == "quick_stop"
    assert seq.error is None
