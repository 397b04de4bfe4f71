"""The joint's state machine, fault classes and fault history (pure, no I/O).

States: OFF -> CONNECTING -> DISABLED [-> HOLDING] -> PRETENSIONING -> READY <-> MOVING; any ->
FAULT -> (reset) -> DISABLED; DISABLED -> HOMING -> DISABLED (tension homing, control.homing).
HOLDING: the drives are enabled and hold position, the cables are not pretensioned (``enable``);
DISABLED: the drives are not powered.
``transition`` is a pure function (state, event) -> verdict with reason;
the loop applies it and logs every transition. A fault never clears itself: the only way out
of FAULT is the ``reset`` event (an operator command).

Fault classes and their reactions:
- soft    -> "hold": jerk-limited stop, drives stay enabled, tension kept.
- hard    -> "quick_stop": CiA 402 quick stop, the last safe setpoint held.
- disable -> "disable": drives powered off (nothing can be held: start-up, power failures).
A later fault in the same episode can only escalate the class (soft < hard < disable).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, NamedTuple

__all__ = ["State", "FaultClass", "Transition", "transition", "admit", "FAULT_CLASSES", "fault_class",
           "Reaction", "reaction", "escalate", "FaultRecord", "FaultHistory", "EVENTS"]


class State(str, Enum):
    OFF = "OFF"
    CONNECTING = "CONNECTING"
    DISABLED = "DISABLED"
    HOLDING = "HOLDING"
    HOMING = "HOMING"
    PRETENSIONING = "PRETENSIONING"
    READY = "READY"
    MOVING = "MOVING"
    FAULT = "FAULT"


class FaultClass(str, Enum):
    SOFT = "soft"
    HARD = "hard"
    DISABLE = "disable"


_RANK = {FaultClass.SOFT: 0, FaultClass.HARD: 1, FaultClass.DISABLE: 2}

# fault code -> class (the fault matrix of issue 5 asserts these)
FAULT_CLASSES: dict[str, FaultClass] = {
    "deadline_misses": FaultClass.SOFT,     # the loop still works: stop smoothly, hold
    "stall": FaultClass.SOFT,               # the loop stopped for longer than control.max_stall
    "plan_error": FaultClass.SOFT,          # ruckig failed: hold where we are
    "implausible_tensions": FaultClass.SOFT,  # tensions disagree with the statics of the pose (zero, spring)
    "tension_low": FaultClass.HARD,         # slack or snapped cable
    "tension_high": FaultClass.HARD,        # spike above the ceiling
    "following_error": FaultClass.HARD,     # stall / blocked motor
    "drive_fault": FaultClass.HARD,         # CiA 402 Fault state of a drive
    "emcy": FaultClass.HARD,                # EMCY received
    "heartbeat_lost": FaultClass.HARD,      # a drive's heartbeat is late
    "tpdo_timeout": FaultClass.HARD,        # a drive's TPDOs stopped
    "fk_failed": FaultClass.HARD,           # measured lengths match no pose
    "output_check": FaultClass.HARD,        # last line of defence tripped
    "power_timeout": FaultClass.DISABLE,    # drives did not reach the requested power state
    "connect_failed": FaultClass.DISABLE,   # start-up of the drives failed
    "rate_refused": FaultClass.DISABLE,     # bus budget does not allow the rate
    "torque_polarity": FaultClass.DISABLE,  # a drive's torque sign contradicts the configuration
    "internal": FaultClass.HARD,            # an exception in the cycle
}

EVENTS = ("connect", "connected", "enabled", "pretension_start", "pretension_done", "pretension_failed",
          "move_start", "move_end", "disable", "fault", "reset", "shutdown", "homing_start", "homed",
          "homing_failed")

S = State
_TABLE: dict[tuple[State, str], State] = {
    (S.OFF, "connect"): S.CONNECTING,
    (S.CONNECTING, "connected"): S.DISABLED,
    (S.DISABLED, "enabled"): S.HOLDING,
    (S.DISABLED, "pretension_start"): S.PRETENSIONING,
    (S.HOLDING, "pretension_start"): S.PRETENSIONING,
    (S.HOLDING, "disable"): S.DISABLED,
    (S.READY, "pretension_start"): S.PRETENSIONING,
    (S.PRETENSIONING, "pretension_done"): S.READY,
    (S.PRETENSIONING, "pretension_failed"): S.DISABLED,
    (S.READY, "move_start"): S.MOVING,
    (S.MOVING, "move_start"): S.MOVING,      # retarget
    (S.MOVING, "move_end"): S.READY,
    (S.DISABLED, "disable"): S.DISABLED,
    (S.PRETENSIONING, "disable"): S.DISABLED,
    (S.READY, "disable"): S.DISABLED,
    (S.MOVING, "disable"): S.DISABLED,
    (S.FAULT, "disable"): S.FAULT,           # powers off, but the fault stays
    (S.FAULT, "reset"): S.DISABLED,
    (S.DISABLED, "homed"): S.DISABLED,       # fixture homing: no motion
    (S.DISABLED, "homing_start"): S.HOMING,  # tension homing
    (S.HOMING, "homed"): S.DISABLED,
    (S.HOMING, "homing_failed"): S.DISABLED,
    (S.HOMING, "disable"): S.DISABLED,
}

_WHY_NOT = {
    "move_start": "not pretensioned: run `cdpsctl pretension`",
    "pretension_start": "pretension needs the drives connected and no fault",
    "reset": "reset is only for the FAULT state",
    "connected": "not connecting",
    "connect": "already started",
}


class Transition(NamedTuple):
    ok: bool
    state: State          # the new state (the old one when refused)
    reason: str           # why it happened, or why it was refused


def _refusal(state: State, event: str, name: str) -> str:
    """Why ``event`` (called ``name`` in the text) is not allowed in ``state``."""
    if state is S.FAULT:
        return f"{name} refused in FAULT: run `cdpsctl reset` first"
    why = _WHY_NOT.get(event, "not allowed")
    if event == "move_start" and state in (S.OFF, S.CONNECTING):
        why = f"not connected (state {state.value})"
    return f"{name} refused in {state.value}: {why}"


def transition(state: State, event: str, reason: str = "") -> Transition:
    """Pure transition function. ``fault`` from any state but OFF goes to FAULT; ``shutdown``
    from any state goes to OFF. Refusals carry an explanation."""
    if event not in EVENTS:
        return Transition(False, state, f"unknown event {event!r}")
    if event == "shutdown":
        return Transition(True, S.OFF, reason or "shutdown")
    if event == "fault":
        if state is S.OFF:
            return Transition(False, state, "no fault possible while OFF")
        return Transition(True, S.FAULT, reason or "fault")
    nxt = _TABLE.get((state, event))
    if nxt is None:
        return Transition(False, state, _refusal(state, event, event))
    return Transition(True, nxt, reason or event)


# operator command -> the event it starts (its admission is that event's transition), or the
# states it is admitted in; commands not listed (stop, disable, record) are admitted in every state
_COMMAND_EVENTS = {"pretension": "pretension_start", "move": "move_start", "reset": "reset"}
_COMMAND_STATES = {"enable": ((S.DISABLED, S.HOLDING, S.PRETENSIONING, S.READY, S.MOVING), "drives not connected")}


def admit(state: State, command: str) -> str | None:
    """None when the operator command may run in ``state``; else the refusal text."""
    event = _COMMAND_EVENTS.get(command)
    if event is not None:
        return None if (state, event) in _TABLE else _refusal(state, event, command)
    allowed = _COMMAND_STATES.get(command)
    if allowed is None or state in allowed[0]:
        return None
    if state is S.FAULT:
        return _refusal(state, "", command)
    return f"{command} refused in {state.value}: {allowed[1]}"


def fault_class(code: str) -> FaultClass:
    """The class of a fault code (unknown codes are hard)."""
    return FAULT_CLASSES.get(code, FaultClass.HARD)


class Reaction(str, Enum):
    """What the controller does on a fault of a class."""

    HOLD = "hold"                # jerk-limited stop, drives enabled, tension kept
    QUICK_STOP = "quick_stop"    # CiA 402 quick stop, the last safe setpoint held
    DISABLE = "disable"          # drives powered off


_REACTIONS = {FaultClass.SOFT: Reaction.HOLD, FaultClass.HARD: Reaction.QUICK_STOP,
              FaultClass.DISABLE: Reaction.DISABLE}


def reaction(cls: FaultClass) -> Reaction:
    """The one fault-class -> reaction table (the loop applies it)."""
    return _REACTIONS[cls]


def escalate(current: FaultClass | None, new: FaultClass) -> FaultClass:
    """The class after a new fault in the same episode: never de-escalates."""
    if current is None or _RANK[new] > _RANK[current]:
        return new
    return current


@dataclass(frozen=True, slots=True)
class FaultRecord:
    """One fault: monotonic and wall time (s), class, code, cause text, cable name / drive node
    when there is one, and the state at that moment."""

    time_s: float
    wall_time: float
    cls: FaultClass
    code: str
    cause: str
    cable: str | None = None
    drive: int | None = None
    state: str = ""
    pose_planned: tuple[float, ...] | None = None
    pose_measured: tuple[float, ...] | None = None
    tensions_measured_n: tuple[float, ...] | None = None
    postmortem: str | None = None

    def to_dict(self) -> dict[str, Any]:
        def pose(p):
            return None if p is None else dict(zip(("roll_rad", "pitch_rad", "yaw_rad", "lift_m"),
                                                   (float(x) for x in p)))
        return {"time_s": self.time_s, "wall_time": self.wall_time, "class": self.cls.value,
                "code": self.code, "cause": self.cause, "cable": self.cable, "drive": self.drive,
                "state": self.state, "pose_planned": pose(self.pose_planned),
                "pose_measured": pose(self.pose_measured),
                "tensions_measured_n": None if self.tensions_measured_n is None
                else [float(x) for x in self.tensions_measured_n],
                "postmortem": self.postmortem}


@dataclass(slots=True)
class FaultHistory:
    """Bounded history, oldest first; an episode starts at the first fault after a reset and
    collects each distinct (code, cable, drive) once."""

    capacity: int = 64
    entries: deque = field(default_factory=deque)
    active: FaultRecord | None = None
    active_class: FaultClass | None = None
    _seen: set = field(default_factory=set)

    def add(self, rec: FaultRecord) -> bool:
        """Record a fault; False when the same cause is already recorded in this episode."""
        key = (rec.code, rec.cable, rec.drive)
        if key in self._seen:
            return False
        self._seen.add(key)
        self.entries.append(rec)
        while len(self.entries) > self.capacity:
            self.entries.popleft()
        if self.active is None:
            self.active = rec
        self.active_class = escalate(self.active_class, rec.cls)
        return True

    def set_postmortem(self, rec: FaultRecord, path: str) -> FaultRecord:
        from dataclasses import replace
        new = replace(rec, postmortem=path)
        for i, e in enumerate(self.entries):
            if e is rec:
                self.entries[i] = new
        if self.active is rec:
            self.active = new
        return new

    def reset(self) -> None:
        """End the episode (operator reset); the entries stay as history."""
        self.active = None
        self.active_class = None
        self._seen.clear()

    def snapshot(self) -> tuple[FaultRecord, ...]:
        return tuple(self.entries)
