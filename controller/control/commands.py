"""Commands handed to the control loop and their replies (plain data, thread-safe handoff).

The API thread builds a command, ``Controller.submit`` puts it on a bounded queue and returns
a ``Reply``; the loop thread resolves the reply with a ``Result`` (ok, error text naming the
limit, data, and a machine code: refused | busy | bad_request | internal; the text is for
people, the code for programs). Nothing here blocks the loop: resolving sets a ``threading.Event``.
SI units: rad, m, s.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = ["Result", "Reply", "Enable", "Disable", "Pretension", "Move", "Stop", "Reset",
           "Record", "Home", "Calibration", "CALIBRATION_SESSION_RULE",
           "Command", "COMMANDS", "CODES", "MOVE_BASE_RULE", "validate", "refused", "busy", "bad_request"]

# machine codes of a failed Result
CODES = ("refused", "busy", "bad_request", "timeout", "internal", "not_homed")


class Result(NamedTuple):
    ok: bool
    error: str = ""
    data: dict = {}
    code: str = ""          # "" when ok; one of CODES when not (a bare failure means "refused")


def refused(text: str, data: dict | None = None) -> Result:
    """The joint's state or an interlock refuses: ``text`` names why."""
    return Result(False, text, data or {}, "refused")


def busy(text: str) -> Result:
    """A bounded queue is full: retry later."""
    return Result(False, text, {}, "busy")


def bad_request(text: str) -> Result:
    """The command itself is malformed (type or range)."""
    return Result(False, text, {}, "bad_request")


_RESOLVE_LOCK = threading.Lock()  # resolve vs abandon race between the loop and the API thread


class Reply:
    """A one-shot reply: ``wait(timeout_s) -> Result | None``; resolved once by the loop."""

    __slots__ = ("_event", "_result")

    def __init__(self) -> None:
        self._event = threading.Event()
        self._result: Result | None = None

    def resolve(self, result: Result, *, deliver: bool = True) -> bool:
        """Answer once; True if this call answered (False: it was answered or abandoned before).
        ``deliver=False`` settles the answer (a later abandon fails) without waking the
        requester yet: the loop first makes the state the answer announces visible, then
        calls ``deliver()``."""
        with _RESOLVE_LOCK:
            if self._result is not None:
                return False
            self._result = result
        if deliver:
            self._event.set()
        return True

    def deliver(self) -> None:
        """Wake the requester of an answer settled with ``resolve(..., deliver=False)``."""
        self._event.set()

    def abandon(self, text: str) -> bool:
        """The requester gives up (e.g. the API's deadline passed): the reply is answered with
        ``text`` as a failure, so the loop's later resolve() returns False and the command
        (a move not yet started) is dropped instead of acted on. True if it was still open."""
        return self.resolve(Result(False, text, {}, "timeout"))

    def done(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float | None = None) -> Result | None:
        self._event.wait(timeout_s)
        return self._result

    @classmethod
    def resolved(cls, result: Result) -> Reply:
        r = cls()
        r.resolve(result)
        return r


@dataclass(frozen=True, slots=True)
class Enable:
    """Drives enabled holding their actual positions (motion still needs Pretension)."""


@dataclass(frozen=True, slots=True)
class Disable:
    """Stop if moving, then drives disabled."""


@dataclass(frozen=True, slots=True)
class Pretension:
    """Enable if needed, go home, adjust lift and trim cables to the pretension."""


@dataclass(frozen=True, slots=True)
class Move:
    """Move to a pose (rad, rad, rad, m); None keeps that axis (relative: +0). lift None with
    trajectory.auto_lift: the lift keeping min tension at the pretension. 0 < speed <= 1.
    The base of omitted axes and of ``relative`` is MOVE_BASE_RULE. ``client`` names the
    requester (the daemon sets it); a move while another client's move is in flight is
    refused unless ``replace``."""

    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None
    lift_m: float | None = None
    relative: bool = False
    speed: float = 1.0
    client: str = ""
    replace: bool = False


# the one rule for omitted axes and --relative, the same for every client (move --help says it)
MOVE_BASE_RULE = ("omitted axes keep, and --relative adds to, the target of the move in flight "
                  "(the planned pose when none is); a move while another client's move is in "
                  "flight is refused unless --replace; stop works from any client")


@dataclass(frozen=True, slots=True)
class Stop:
    """Jerk-limited stop."""


@dataclass(frozen=True, slots=True)
class Reset:
    """Leave FAULT: drives fault-reset and disabled; pretension again."""


@dataclass(frozen=True, slots=True)
class Record:
    """Write the last ``seconds`` (s) of telemetry to ``path`` (CSV with units)."""

    seconds: float
    path: str


@dataclass(frozen=True, slots=True)
class Home:
    """Find the drives' zero (control.homing): ``fixture`` the joint pinned at home (``unloaded``:
    its cables carry no load; else the home statics' tensions), else tension homing."""

    fixture: bool = False
    unloaded: bool = False


@dataclass(frozen=True, slots=True)
class Calibration:
    """Open (``active``) or close a calibration session (``cdpsctl calibrate``): while one is open
    the tension plausibility check warns instead of faulting (CALIBRATION_SESSION_RULE); it
    closes by itself after ``timeout_s`` (s), so a lost client cannot leave the check disarmed."""

    active: bool
    timeout_s: float = 900.0


# the one rule for the plausibility check during a calibration (cdpsctl calibrate --help, status)
CALIBRATION_SESSION_RULE = ("while a calibration session is open (cdpsctl calibrate, which pretensions the joint "
                            "inside it when needed), a tension plausibility excess beyond "
                            "interlocks.plausibility_fault is a warning, not a fault: the joint under calibration "
                            "is expected to differ from its model; every other interlock stays armed")

Command = Enable | Disable | Pretension | Move | Stop | Reset | Record | Home | Calibration

# the loop's command set: API name -> command class (fields = the API's arguments)
COMMANDS: dict[str, type] = {"enable": Enable, "disable": Disable, "pretension": Pretension,
                             "move": Move, "stop": Stop, "reset": Reset, "record": Record, "home": Home,
                             "calibration": Calibration}


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def validate(cmd: Any) -> str | None:
    """Type/range errors of a command (None when well-formed); the limits of the joint are
    checked by the loop's interlocks."""
    if isinstance(cmd, Move):
        for k in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m"):
            v = getattr(cmd, k)
            if v is not None and not _num(v):
                return f"move {k} must be a finite number or omitted, got {v!r}"
        if not isinstance(cmd.relative, bool):
            return f"move relative must be true/false, got {cmd.relative!r}"
        if not isinstance(cmd.replace, bool):
            return f"move replace must be true/false, got {cmd.replace!r}"
        if not isinstance(cmd.client, str):
            return f"move client must be a string, got {cmd.client!r}"
        if not _num(cmd.speed) or not 0.0 < cmd.speed <= 1.0:
            return f"move speed {cmd.speed!r} outside (0, 1]"
        return None
    if isinstance(cmd, Record):
        if not _num(cmd.seconds) or cmd.seconds <= 0:
            return f"record seconds must be > 0, got {cmd.seconds!r}"
        if not isinstance(cmd.path, str) or not cmd.path:
            return "record path must be a non-empty string"
        return None
    if isinstance(cmd, Home):
        for k in ("fixture", "unloaded"):
            if not isinstance(getattr(cmd, k), bool):
                return f"home {k} must be true/false, got {getattr(cmd, k)!r}"
        if cmd.unloaded and not cmd.fixture:
            return "home unloaded applies to fixture homing only (give fixture: true)"
        return None
    if isinstance(cmd, Calibration):
        if not isinstance(cmd.active, bool):
            return f"calibration active must be true/false, got {cmd.active!r}"
        if not _num(cmd.timeout_s) or not 0.0 < cmd.timeout_s <= 3600.0:
            return f"calibration timeout_s {cmd.timeout_s!r} outside (0, 3600] s"
        return None
    if isinstance(cmd, (Enable, Disable, Pretension, Stop, Reset)):
        return None
    return f"unknown command {type(cmd).__name__}"
