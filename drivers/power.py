"""CiA 402 power state machine, master side: statusword decode and controlword choice.

Pure logic, no I/O. `decode_state(statusword)` gives the state name; `next_controlword(state,
target)` the controlword that moves a drive one transition toward a target; `PowerSequencer`
tracks one drive's target cycle by cycle with a per-transition timeout and records every
transition, refusal and timeout as (time_s, kind, text) tuples for the master to publish.

Targets: "enabled" (Operation enabled), "disabled" (Switch on disabled, power stage off) and
"quick_stop" (Quick stop active, or Switch on disabled when the drive was not enabled, or
Fault: every one of them has stopped following setpoints).
A drive in Fault is never re-enabled implicitly: `fault_reset()` sends a rising edge of bit 7
and then leaves the target at "disabled"; the caller must request "enabled" again.
"""
from __future__ import annotations

__all__ = [
    "NOT_READY", "SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON", "SWITCHED_ON", "OPERATION_ENABLED",
    "QUICK_STOP_ACTIVE", "FAULT_REACTION_ACTIVE", "FAULT", "UNKNOWN", "TARGETS",
    "CW_SHUTDOWN", "CW_SWITCH_ON", "CW_ENABLE_OPERATION", "CW_DISABLE_VOLTAGE", "CW_QUICK_STOP",
    "CW_DISABLE_OPERATION", "CW_FAULT_RESET", "decode_state", "next_controlword", "target_reached",
    "PowerSequencer",
]

NOT_READY = "Not ready to switch on"
SWITCH_ON_DISABLED = "Switch on disabled"
READY_TO_SWITCH_ON = "Ready to switch on"
SWITCHED_ON = "Switched on"
OPERATION_ENABLED = "Operation enabled"
QUICK_STOP_ACTIVE = "Quick stop active"
FAULT_REACTION_ACTIVE = "Fault reaction active"
FAULT = "Fault"
UNKNOWN = "Unknown"

CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_DISABLE_OPERATION = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

TARGETS = ("enabled", "disabled", "quick_stop")

# (mask, value, state) in the order of CiA 402 table "statusword bits"; 0x4F first for the
# states whose bit 5 (quick stop) is don't-care.
_DECODE = (
    (0x4F, 0x00, NOT_READY),
    (0x4F, 0x40, SWITCH_ON_DISABLED),
    (0x6F, 0x21, READY_TO_SWITCH_ON),
    (0x6F, 0x23, SWITCHED_ON),
    (0x6F, 0x27, OPERATION_ENABLED),
    (0x6F, 0x07, QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, FAULT),
)

_REACHED = {
    "enabled": (OPERATION_ENABLED,),
    "disabled": (SWITCH_ON_DISABLED,),
    "quick_stop": (QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED, FAULT),   # all: not following setpoints
}


# the controlword toward 'enabled' from each state next_controlword does not handle first
_TOWARD_ENABLED = {
    SWITCH_ON_DISABLED: CW_SHUTDOWN,          # transition 2
    READY_TO_SWITCH_ON: CW_SWITCH_ON,         # transition 3
    SWITCHED_ON: CW_ENABLE_OPERATION,         # transition 4
    OPERATION_ENABLED: CW_ENABLE_OPERATION,   # hold
    QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,    # transition 12, then 2-3-4
}


def decode_state(statusword: int) -> str:
    """CiA 402 state name of a statusword (UNKNOWN for a bit pattern of no state)."""
    for mask, value, name in _DECODE:
        if statusword & mask == value:
            return name
    return UNKNOWN


def target_reached(state: str, target: str) -> bool:
    """True if a drive in `state` satisfies the power target."""
    return state in _REACHED[target]


def next_controlword(state: str, target: str) -> tuple[int, str | None]:
    """(controlword, refusal) moving a drive in `state` one step toward `target`.

    refusal is None, or a text saying why the target cannot be approached from this state
    (Fault without a fault reset, Unknown statusword); the controlword is then safe
    (disable voltage, or quick stop while a quick stop is wanted).
    """
    if target not in _REACHED:
        raise ValueError(f"power target must be one of {TARGETS}, got {target!r}")
    if state == FAULT:
        if target == "enabled":
            return CW_DISABLE_VOLTAGE, "drive in Fault: call fault_reset() before enabling"
        return CW_DISABLE_VOLTAGE, None        # Fault already has the power stage off
    if state in (FAULT_REACTION_ACTIVE, NOT_READY):
        return CW_DISABLE_VOLTAGE, None        # automatic transitions; wait
    if state == UNKNOWN:
        return (CW_QUICK_STOP if target == "quick_stop" else CW_DISABLE_VOLTAGE,
                "statusword matches no CiA 402 state")
    if target == "enabled":
        return _TOWARD_ENABLED[state], None
    if target == "disabled":
        return CW_DISABLE_VOLTAGE, None               # transitions 7, 9, 10, 12 / hold
    # quick_stop
    if state == QUICK_STOP_ACTIVE:
        return CW_QUICK_STOP, None                    # hold
    if state == SWITCH_ON_DISABLED:
        return CW_DISABLE_VOLTAGE, None               # already not powered
    return CW_QUICK_STOP, None                        # transitions 11 (enabled) and 7, 10


class PowerSequencer:
    """One drive's power target, progressed by `step(now_s, statusword)` once per cycle.

    A timeout (`state_timeout_s`) runs from the last state change while the target is not
    reached; on expiry `error` is set (naming the node and the state) and kept until a new
    request. Events are (time_s, kind, text) appended to `events` (the caller drains it).
    """

    __slots__ = ("node_id", "state_timeout_s", "target", "state", "statusword", "since_s",
                 "error", "events", "_reset_phase", "_refused", "_reached_reported")

    def __init__(self, node_id: int, state_timeout_s: float, target: str = "disabled") -> None:
        if target not in _REACHED:
            raise ValueError(f"power target must be one of {TARGETS}, got {target!r}")
        if not state_timeout_s > 0:
            raise ValueError(f"state_timeout_s must be > 0 s, got {state_timeout_s!r}")
        self.node_id = node_id
        self.state_timeout_s = state_timeout_s
        self.target = target
        self.state = UNKNOWN
        self.statusword: int | None = None
        self.since_s: float | None = None
        self.error: str | None = None
        self.events: list[tuple[float, str, str]] = []
        self._reset_phase = 0          # fault reset: 0 idle, 1 bit 7 low sent, 2 bit 7 high sent
        self._refused: str | None = None
        self._reached_reported = False

    def request(self, target: str, now_s: float | None = None) -> None:
        """Set a new target (clears a previous timeout error). A fault reset in progress is
        not cancelled: its bit-7 edge is completed first (two cycles)."""
        if target not in _REACHED:
            raise ValueError(f"power target must be one of {TARGETS}, got {target!r}")
        self.target = target
        self.error = None
        self._refused = None
        self._reached_reported = False
        self.since_s = now_s

    def fault_reset(self, now_s: float | None = None) -> None:
        """Send bit 7 low for one cycle then high (rising edge); target becomes 'disabled'."""
        self.request("disabled", now_s)
        if self._reset_phase == 0:
            self._reset_phase = 1

    @property
    def reached(self) -> bool:
        return self._reset_phase == 0 and target_reached(self.state, self.target)

    def step(self, now_s: float, statusword: int | None) -> int:
        """Controlword for this cycle from the latest statusword (None: no TPDO seen yet)."""
        if statusword is not None and statusword != self.statusword:
            self.statusword = statusword
            new = decode_state(statusword)
            if new != self.state:
                self.events.append((now_s, "transition",
                                    f"node {self.node_id}: {self.state} -> {new} (target {self.target})"))
                self.state = new
                self.since_s = now_s
                if self.target == "enabled" and self._reached_reported and new != OPERATION_ENABLED:
                    # The drive left Operation enabled by itself (fault, its own quick stop on a
                    # heartbeat timeout, ...): never re-enable implicitly, hold it stopped.
                    self.error = (f"node {self.node_id}: left Operation enabled by itself ({new}); "
                                  f"target set to quick_stop, request 'enabled' again to re-enable")
                    self.events.append((now_s, "refusal", self.error))
                    self.target = "quick_stop"
                    self._reached_reported = False
        if self.since_s is None:
            self.since_s = now_s
        if self._reset_phase == 1:
            self._reset_phase = 2
            return CW_DISABLE_VOLTAGE
        if self._reset_phase == 2:
            self._reset_phase = 0
            self.since_s = now_s
            self.events.append((now_s, "fault_reset", f"node {self.node_id}: fault reset (bit 7 rising edge) "
                                f"sent in state {self.state}"))
            return CW_FAULT_RESET
        if self.statusword is None:        # no TPDO yet: keep the power stage off, say nothing
            return CW_QUICK_STOP if self.target == "quick_stop" else CW_DISABLE_VOLTAGE
        cw, refusal = next_controlword(self.state, self.target)
        if refusal != self._refused:
            self._refused = refusal
            if refusal is not None:
                self.events.append((now_s, "refusal", f"node {self.node_id}: target {self.target} refused "
                                    f"in state {self.state}: {refusal}"))
        if target_reached(self.state, self.target):
            if not self._reached_reported:
                self._reached_reported = True
                self.events.append((now_s, "reached", f"node {self.node_id}: {self.target} reached ({self.state})"))
        else:
            self._reached_reported = False
            if self.error is None and now_s - self.since_s > self.state_timeout_s:
                self.error = (f"node {self.node_id}: timeout {self.state_timeout_s:g} s waiting to leave "
                              f"{self.state} toward {self.target}")
                self.events.append((now_s, "timeout", self.error))
        return cw
