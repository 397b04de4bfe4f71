"""cdpsd's socket protocol: newline-delimited JSON requests/replies, schemas and validation.

A request is one line of UTF-8 JSON::

    {"v": 1, "id": 7, "cmd": "move", "args": {"roll_rad": 0.0873, "speed": 0.5}}

and its reply one line::

    {"v": 1, "id": 7, "ok": true, "result": {...}}
    {"v": 1, "id": 7, "ok": false, "error": {"code": "invalid", "field": "args.roll_rad",
                                            "message": "..."}}

Arguments are SI (rad, m, s; speed is a fraction of the configured axis limits). Every
request is validated here before it reaches the control loop: unknown keys and commands are
refused, every field is type- and range-checked, and each error names the field and the
allowed range. This module is pure (no I/O besides the default socket path resolution).

Commands (``args`` in SI; ``[]`` optional, defaults filled):

=========== ================================================== =========================
cmd         args                                               result
=========== ================================================== =========================
info        -                                                  protocol, mode, limits
status      -                                                  the loop's status snapshot
faults      [limit 1..1000]                                    {faults: [...]}
enable      -                                                  drives on, holding
disable     -                                                  stop, drives off
pretension  -                                                  {tensions_n, trims_m, lift_m}
move        [roll_rad pitch_rad yaw_rad lift_m] (one at least)  {move_id, duration_s, target}
            [relative false] [speed 0<s<=1, 1]
stop        -                                                  jerk-limited stop
reset       -                                                  FAULT -> DISABLED
home        [fixture false] [unloaded false]                   {method, zero_lengths_m, counts}
record      seconds (0, telemetry.ring]                        {token, rows, bytes}
fetch       token [offset 0] [length <= FETCH_MAX_BYTES]       {data, next_offset, eof}
sim_inject  fault (simulator name) [drive node id] [value]     (cdpsd --sim only)
sim_clear   [fault] [drive]                                    (cdpsd --sim only)
sim_status  -                                                  plant truth (--sim only)
=========== ================================================== =========================

Error codes: see ``ERROR_CODES``; ``refused`` carries the loop's reason (limit, value, time).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.control import commands as C

__all__ = [
    "PROTOCOL_VERSION", "MAX_MESSAGE_BYTES", "MAX_ID_LENGTH", "RequestError", "Request",
    "FieldSpec", "CommandSpec", "build_schema", "parse_request", "validate_request",
    "encode_reply", "ok_reply", "error_reply", "encode_request", "decode_reply",
    "default_socket_path", "resolve_socket_path", "client_socket_candidates", "SYSTEM_SOCKET_PATH", "jsonable",
    "ERROR_CODES", "FETCH_MAX_BYTES",
    "TOKEN_RE",
]

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 65536
FETCH_MAX_BYTES = 49152        # recording bytes per fetch reply
TOKEN_RE = re.compile(r"^record-[0-9]{1,10}-[0-9]{1,10}\.csv$")
MAX_ID_LENGTH = 64

# Error codes of the protocol (``error.code``).
ERROR_CODES = (
    "bad_json",      # not UTF-8 JSON / not an object / NaN / duplicate keys
    "too_large",     # request line longer than the bound
    "bad_version",   # "v" missing or not this protocol's version
    "invalid",       # schema: unknown command/field, wrong type, out of range
    "refused",       # valid request refused by the joint's state or an interlock
    "bad_request",   # the controller found the command malformed (the schema let it through)
    "busy",          # the loop's command queue is full; retry
    "timeout",       # the loop did not answer in time
    "unavailable",   # e.g. a simulator command in real-hardware mode
    "too_many_clients",
    "shutting_down",
    "internal",
    "not_homed",     # motion or pretension before the drives' zero is known: run home
)


class RequestError(Exception):
    """A request refused before it reached the loop: protocol code, field path, message."""

    def __init__(self, code: str, message: str, field: str | None = None,
                 request_id: Any = None, **details: Any):
        super().__init__(message)
        self.code, self.message, self.field, self.request_id = code, message, field, request_id
        # structured facts for clients that word their own message (cdpsctl, in the user's
        # unit): value (SI), allowed [lo, hi] (SI, None: unbounded), unit (SI), limit (the
        # configuration key, when the bound is a configured limit)
        self.details: dict[str, Any] = details


@dataclass(frozen=True, slots=True)
class Request:
    """A validated request: id (echoed), command name and its arguments (SI, defaults filled)."""

    id: Any
    cmd: str
    args: Mapping[str, Any]


# --------------------------------------------------------------------------- schema
@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One argument: kind 'number' | 'integer' | 'bool' | 'string' | 'enum' | 'path' | 'token', range
    [lo, hi] (``lo_open``: lo excluded), SI unit and a display unit for messages."""

    kind: str
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    unit: str = ""
    display: str = ""           # "deg" | "mm" | "" : also shown in range messages
    limit_name: str = ""        # e.g. "limits.max_tilt": named in range messages
    choices: tuple[str, ...] = ()
    max_length: int = 256
    default: Any = None
    doc: str = ""


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """A command: its fields and a short description."""

    fields: Mapping[str, FieldSpec]
    doc: str = ""
    sim_only: bool = False


_DISPLAY = {"deg": (math.pi / 180.0, "deg"), "mm": (1e-3, "mm"), "": (1.0, "")}


def _fmt(x: float, spec: FieldSpec) -> str:
    s = f"{x:.6g}{(' ' + spec.unit) if spec.unit else ''}"
    if spec.display:
        f, u = _DISPLAY[spec.display]
        s += f" ({x / f:.4g} {u})"
    return s


def _range_text(spec: FieldSpec) -> str:
    if spec.lo is not None and spec.hi is not None:
        lb = "(" if spec.lo_open else "["
        text = f"{lb}{_fmt(spec.lo, spec)}, {_fmt(spec.hi, spec)}]"
    elif spec.lo is not None:
        text = f"{'>' if spec.lo_open else '>='} {_fmt(spec.lo, spec)}"
    elif spec.hi is not None:
        text = f"<= {_fmt(spec.hi, spec)}"
    else:
        text = "any finite value"
    if spec.limit_name:
        text += f" ({spec.limit_name})"
    return text


def build_schema(limits: Any = None, *, sim_faults: tuple[str, ...] = (),
                 telemetry_max_s: float = 60.0) -> dict[str, CommandSpec]:
    """The command schemas. ``limits`` (a LimitsConfig, optional) bounds the move targets;
    without it only gross physical bounds apply. ``sim_faults``: fault names of the
    simulator accepted by ``sim_inject``."""
    tilt = getattr(limits, "max_tilt_rad", math.radians(40.0))
    yaw_lo = getattr(limits, "yaw_min_rad", -math.radians(85.0))
    yaw_hi = getattr(limits, "yaw_max_rad", math.radians(85.0))
    lift_lo = getattr(limits, "lift_min_m", 0.0)
    lift_hi = getattr(limits, "lift_max_m", 1.0)
    tname = "the tilt limit limits.max_tilt" if limits is not None else "gross bound"
    yname = "limits.yaw" if limits is not None else "gross bound"
    lname = "limits.lift" if limits is not None else "gross bound"
    none: dict[str, FieldSpec] = {}
    move = {
        "roll_rad": FieldSpec("number", lo=-tilt, hi=tilt, unit="rad", display="deg", limit_name=tname,
                              doc="roll target (absolute) or increment (relative)"),
        "pitch_rad": FieldSpec("number", lo=-tilt, hi=tilt, unit="rad", display="deg", limit_name=tname),
        "yaw_rad": FieldSpec("number", lo=yaw_lo, hi=yaw_hi, unit="rad", display="deg", limit_name=yname),
        "lift_m": FieldSpec("number", lo=lift_lo, hi=lift_hi, unit="m", display="mm", limit_name=lname),
        "relative": FieldSpec("bool", default=False, doc="targets are increments of the current target"),
        "replace": FieldSpec("bool", default=False,
                             doc="take over a move another client has in flight (else it is refused)"),
        "speed": FieldSpec("number", lo=0.0, hi=1.0, lo_open=True, default=1.0,
                           doc="fraction of the configured velocity/acceleration/jerk limits"),
    }
    schema = {
        "info": CommandSpec(none, "protocol version, mode (sim/real), cables, limits"),
        "status": CommandSpec(none, "state, planned and measured pose and tensions, faults"),
        "enable": CommandSpec(none, "enable the drives, holding position"),
        "disable": CommandSpec(none, "stop any motion and disable the drives"),
        "pretension": CommandSpec(none, "run the pretension procedure (drives enabled first)"),
        "move": CommandSpec(move, "plan and start a jerk-limited move"),
        "stop": CommandSpec(none, "jerk-limited stop, hold position"),
        "reset": CommandSpec(none, "acknowledge faults: FAULT -> DISABLED"),
        "home": CommandSpec({
            "fixture": FieldSpec("bool", default=False,
                                 doc="the joint is pinned at the home pose: the current counts are the home lengths"),
            "unloaded": FieldSpec("bool", default=False,
                                  doc="with fixture: the cables carry no load (else the home statics' tensions)"),
        }, "find the drives' zero (from DISABLED): fixture, or tension homing (drives enabled, cables wound "
           "in until taut, balanced to the pretension at home)"),
        "faults": CommandSpec({"limit": FieldSpec("integer", lo=1, hi=1000, default=100)},
                              "fault history, newest last"),
        "record": CommandSpec({
            "seconds": FieldSpec("number", required=True, lo=0.0, hi=telemetry_max_s, lo_open=True,
                                 unit="s", limit_name="telemetry.ring",
                                 doc="the last seconds of the telemetry ring"),
        }, "snapshot the last seconds of telemetry into a spool file (CSV, units in the header); "
           "result: token, rows, bytes; read it with fetch"),
        "fetch": CommandSpec({
            "token": FieldSpec("token", required=True, doc="the token a record reply gave"),
            "offset": FieldSpec("integer", lo=0, hi=2**40, default=0, unit="bytes"),
            "length": FieldSpec("integer", lo=1, hi=FETCH_MAX_BYTES, default=FETCH_MAX_BYTES, unit="bytes"),
        }, "read a recording in chunks (the spool file is removed after its last chunk)"),
        "sim_inject": CommandSpec({
            "fault": (FieldSpec("enum", required=True, choices=tuple(sim_faults)) if sim_faults
                      else FieldSpec("string", required=True, max_length=64)),
            "drive": FieldSpec("integer", lo=1, hi=127,
                               doc="node id of the drive (default configuration: 1..4 = cables 1..4); "
                                   "none: every drive"),
            "value": FieldSpec("number", lo=0.0, hi=1e5, doc="fault parameter (emcy: code, spike: N)"),
        }, "inject a simulator fault", sim_only=True),
        "sim_clear": CommandSpec({
            "fault": (FieldSpec("enum", choices=tuple(sim_faults)) if sim_faults
                      else FieldSpec("string", max_length=64)),
            "drive": FieldSpec("integer", lo=1, hi=127, doc="node id; none: every drive"),
        }, "clear injected simulator faults (none given: every fault)", sim_only=True),
        "sim_status": CommandSpec({}, "the simulated plant's own state, its truth (not the controller's "
                                  "estimate): pose (rad, m), drum tensions (N), plant time (s)", sim_only=True),
    }
    missing = set(C.COMMANDS) - set(schema)
    if missing:  # pragma: no cover - the loop's command table and the schema are kept in step
        raise RuntimeError(f"commands.COMMANDS without a schema: {sorted(missing)}")
    return schema


# --------------------------------------------------------------------------- parsing
def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON (non-finite numbers are refused)")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def _type_name(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def _check_field(path: str, v: Any, spec: FieldSpec) -> Any:
    k = spec.kind
    if k in ("number", "integer"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (k == "integer" and not isinstance(v, int)):
            raise RequestError("invalid", f"{path}: expected {'an integer' if k == 'integer' else 'a number'}"
                               f"{(' in ' + spec.unit) if spec.unit else ''} in {_range_text(spec)}, "
                               f"got {_type_name(v)}", path)
        x = float(v) if k == "number" else int(v)
        if not math.isfinite(float(x)):
            raise RequestError("invalid", f"{path}: expected a finite number", path)
        lo, hi = spec.lo, spec.hi
        bad = (lo is not None and (x <= lo if spec.lo_open else x < lo)) or (hi is not None and x > hi)
        if bad:
            # the configuration key ends the limit's name ("the tilt limit limits.max_tilt")
            limit = spec.limit_name.split()[-1] if "." in spec.limit_name else None
            raise RequestError("invalid", f"{path}: {_fmt(float(x), spec)} is outside the allowed range "
                               f"{_range_text(spec)}", path, value=x, allowed=[lo, hi], unit=spec.unit,
                               limit=limit)
        return x
    if k == "bool":
        if not isinstance(v, bool):
            raise RequestError("invalid", f"{path}: expected true or false, got {_type_name(v)}", path)
        return v
    if k == "token":
        if not isinstance(v, str) or not TOKEN_RE.match(v):
            raise RequestError("invalid", f"{path}: expected a recording token like 'record-123-1' + '.csv' "
                               f"(from a record reply), got {repr(v)[:64]}", path)
        return v
    if k == "path":
        if not isinstance(v, str):
            raise RequestError("invalid", f"{path}: expected an absolute file path string, got {_type_name(v)}", path)
        if not 0 < len(v) <= spec.max_length or "\x00" in v or not v.startswith("/"):
            raise RequestError("invalid", f"{path}: expected an absolute file path (starting with /, at most "
                               f"{spec.max_length} characters, no NUL)", path)
        return v
    if k in ("string", "enum"):
        if not isinstance(v, str):
            raise RequestError("invalid", f"{path}: expected a string, got {_type_name(v)}", path)
        if k == "enum" and v not in spec.choices:
            raise RequestError("invalid", f"{path}: {v[:64]!r} is not one of: {', '.join(spec.choices)}", path,
                               value=v[:64], choices=list(spec.choices))
        if not 0 < len(v) <= spec.max_length:
            raise RequestError("invalid", f"{path}: expected 1..{spec.max_length} characters, got {len(v)}", path)
        return v
    raise AssertionError(f"unknown field kind {k!r}")  # pragma: no cover - schema bug


def validate_request(obj: Any, schema: Mapping[str, CommandSpec]) -> Request:
    """Validate a decoded JSON value into a Request (defaults filled). Raises RequestError."""
    if not isinstance(obj, dict):
        raise RequestError("bad_json", f"a request must be a JSON object, got {_type_name(obj)}")
    rid = obj.get("id")
    if not (rid is None or (isinstance(rid, int) and not isinstance(rid, bool) and abs(rid) < 2**53)
            or (isinstance(rid, str) and len(rid) <= MAX_ID_LENGTH)):
        raise RequestError("invalid", f"id: expected null, an integer |id| < 2^53 or a string of at most "
                           f"{MAX_ID_LENGTH} characters, got {_type_name(rid)}", "id")
    for k in obj:
        if k not in ("v", "id", "cmd", "args"):
            raise RequestError("invalid", f"{str(k)[:64]}: unknown field; a request has only v, id, cmd, args",
                               str(k)[:64], rid)
    v = obj.get("v")
    if isinstance(v, bool) or v != PROTOCOL_VERSION or not isinstance(v, int):
        raise RequestError("bad_version", f"v: this daemon speaks protocol version {PROTOCOL_VERSION}, "
                           f"got {'no version' if v is None else repr(v)[:32]}", "v", rid)
    cmd = obj.get("cmd")
    if not isinstance(cmd, str):
        raise RequestError("invalid", f"cmd: expected a command name string, one of: {', '.join(schema)}",
                           "cmd", rid)
    if cmd not in schema:
        raise RequestError("invalid", f"cmd: unknown command {cmd[:64]!r}; known: {', '.join(schema)}", "cmd", rid)
    spec = schema[cmd]
    args = obj.get("args", {})
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise RequestError("invalid", f"args: expected an object, got {_type_name(args)}", "args", rid)
    out: dict[str, Any] = {}
    for k, val in args.items():
        if k not in spec.fields:
            known = ", ".join(spec.fields) or "none"
            raise RequestError("invalid", f"args.{str(k)[:64]}: unknown field for {cmd}; allowed: {known}",
                               f"args.{str(k)[:64]}", rid)
        try:
            out[k] = _check_field(f"args.{k}", val, spec.fields[k])
        except RequestError as e:
            e.request_id = rid
            raise
    for k, fs in spec.fields.items():
        if k not in out:
            if fs.required:
                raise RequestError("invalid", f"args.{k}: required ({fs.kind}"
                                   f"{', ' + _range_text(fs) if fs.kind in ('number', 'integer') else ''})",
                                   f"args.{k}", rid)
            if fs.default is not None:
                out[k] = fs.default
    try:
        _cross_checks(cmd, out, spec)
    except RequestError as e:
        e.request_id = rid
        raise
    return Request(rid, cmd, out)


def _cross_checks(cmd: str, args: dict, spec: CommandSpec) -> None:
    if cmd == "move":
        axes = ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")
        if not any(a in args for a in axes):
            raise RequestError("invalid", "args: a move needs at least one of roll_rad, pitch_rad, yaw_rad, "
                               "lift_m", "args")
        if not args.get("relative") and "roll_rad" in args and "pitch_rad" in args:
            tilt_max = spec.fields["roll_rad"].hi
            tilt = math.hypot(args["roll_rad"], args["pitch_rad"])
            if tilt_max is not None and tilt > tilt_max:
                raise RequestError(
                    "invalid", f"args.roll_rad/args.pitch_rad: tilt hypot(roll, pitch) = {tilt:.6g} rad "
                    f"({math.degrees(tilt):.4g} deg) exceeds the tilt limit limits.max_tilt = "
                    f"{tilt_max:.6g} rad ({math.degrees(tilt_max):.4g} deg)", "args.roll_rad",
                    value=tilt, allowed=[None, tilt_max], unit="rad", limit="limits.max_tilt", quantity="tilt")


def parse_request(line: bytes, schema: Mapping[str, CommandSpec],
                  max_bytes: int = MAX_MESSAGE_BYTES) -> Request:
    """Decode and validate one request line (without or with its trailing newline)."""
    if len(line) > max_bytes:
        raise RequestError("too_large", f"request of {len(line)} bytes exceeds the limit of {max_bytes} bytes")
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RequestError("bad_json", f"request is not UTF-8 ({e.reason} at byte {e.start})") from None
    if not text.strip():
        raise RequestError("bad_json", "empty request line")
    try:
        obj = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise RequestError("bad_json", "request nests too deeply") from None
    except ValueError as e:
        raise RequestError("bad_json", f"request is not valid JSON: {str(e)[:200]}") from None
    return validate_request(obj, schema)


# --------------------------------------------------------------------------- replies
def jsonable(x: Any) -> Any:
    """A copy of ``x`` with non-finite floats as null and tuples as lists (JSON-safe)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


def ok_reply(request_id: Any, result: Any) -> dict:
    return {"v": PROTOCOL_VERSION, "id": request_id, "ok": True, "result": result}


def error_reply(request_id: Any, code: str, message: str, field: str | None = None,
                **details: Any) -> dict:
    err: dict[str, Any] = {"code": code, "message": message}
    if field is not None:
        err["field"] = field
    err.update(details)
    return {"v": PROTOCOL_VERSION, "id": request_id, "ok": False, "error": err}


def encode_reply(reply: dict) -> bytes:
    """One reply line (UTF-8, newline-terminated; non-finite floats become null)."""
    return (json.dumps(jsonable(reply), separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


def encode_request(cmd: str, args: Mapping[str, Any] | None = None, request_id: Any = None) -> bytes:
    """One request line, as the client sends it."""
    obj = {"v": PROTOCOL_VERSION, "id": request_id, "cmd": cmd, "args": dict(args or {})}
    return (json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


def decode_reply(line: bytes) -> dict:
    """Decode one reply line; raises ValueError for anything that is not a v1 reply."""
    obj = json.loads(line.decode("utf-8"))
    if not isinstance(obj, dict) or obj.get("v") != PROTOCOL_VERSION or not isinstance(obj.get("ok"), bool):
        raise ValueError(f"not a protocol v{PROTOCOL_VERSION} reply: {line[:200]!r}")
    return obj


# --------------------------------------------------------------------------- socket path
SYSTEM_SOCKET_PATH = Path("/run/cdps/cdpsd.sock")


def default_socket_path(env: Mapping[str, str] | None = None, euid: int | None = None) -> Path:
    """The socket path cdpsd listens on without a configuration: ``$CDPS_SOCKET`` if set;
    under systemd with ``RuntimeDirectory=cdps``, ``$RUNTIME_DIRECTORY/cdpsd.sock``; for root
    ``/run/cdps/cdpsd.sock``; for a user ``$XDG_RUNTIME_DIR/cdps/cdpsd.sock``, or
    ``/tmp/cdps-<uid>/cdpsd.sock`` without one."""
    env = os.environ if env is None else env
    uid = os.geteuid() if euid is None else euid
    if env.get("CDPS_SOCKET"):
        return Path(env["CDPS_SOCKET"])
    rd = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if rd and os.path.isabs(rd):
        return Path(rd) / "cdpsd.sock"
    if uid == 0:
        return SYSTEM_SOCKET_PATH
    xdg = env.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "cdps" / "cdpsd.sock"
    return Path(f"/tmp/cdps-{uid}") / "cdpsd.sock"


def client_socket_candidates(env: Mapping[str, str] | None = None, euid: int | None = None) -> list[Path]:
    """Where cdpsctl looks without --socket/--config: ``$CDPS_SOCKET`` only, if set; else the
    user's own daemon (:func:`default_socket_path`) then the system service's
    ``/run/cdps/cdpsd.sock``."""
    env = os.environ if env is None else env
    if env.get("CDPS_SOCKET"):
        return [Path(env["CDPS_SOCKET"])]
    out = [default_socket_path(env, euid)]
    if SYSTEM_SOCKET_PATH not in out:
        out.append(SYSTEM_SOCKET_PATH)
    return out


def resolve_socket_path(explicit: str | os.PathLike | None = None, configured: str | None = None,
                        env: Mapping[str, str] | None = None, euid: int | None = None,
                        *, client: bool = False) -> Path:
    """The socket path, the order README and ``--help`` state: an explicit ``--socket`` wins,
    then ``$CDPS_SOCKET``, then the configuration's ``daemon.socket`` (unless "default"), then
    the default — for the daemon :func:`default_socket_path`; for a client (``client=True``)
    the first of :func:`client_socket_candidates` that exists (the first one when none does)."""
    if explicit:
        return Path(explicit)
    env_now = os.environ if env is None else env
    if env_now.get("CDPS_SOCKET"):
        return Path(env_now["CDPS_SOCKET"])
    if configured and configured != "default":
        return Path(configured)
    if not client:
        return default_socket_path(env, euid)
    cands = client_socket_candidates(env, euid)
    for p in cands:
        if p.exists():
            return p
    return cands[0]
