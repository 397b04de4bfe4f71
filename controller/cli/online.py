"""cdpsctl's online commands: they talk to cdpsd over its socket API (controller.service.client).

``register(subparsers)`` adds status, enable, disable, pretension, move, stop, reset, faults,
watch, record, plot and sim (inject/clear) to the lead's parser (controller.cli.offline). Units are
parsed here ("5deg", "3mm") and sent in SI; replies are printed human-readable or, with
``--json``, as one JSON object per result (``watch``: one per line).

Exit codes: 0 success; 1 refused or failed (the daemon's reason is printed); 2 bad input;
3 the daemon is not running (the message says how to start it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

from controller.cli import helptext
from controller.cli.argtypes import bounded, fraction, positive_seconds, sim_value
from controller.cli.errors import CliError, error_object, in_unit, quantity, report
from controller.cli.home import add_home
from controller.cli.progress import call_with_progress, info_text
from controller.cli.text import deg_text, fault_text, format_status, mm_text, pose_inline, pose_text, tensions_text
from controller.control.commands import MOVE_BASE_RULE
from controller.service import api
from controller.service.client import BadSocketPath, Client, ClientError, CommandFailed, DaemonNotRunning, ProtocolError
from controller.service.codes import EXIT_FAILED, EXIT_OK

__all__ = ["register", "socket_path_for"]


# API argument -> the CLI option that sets it (messages name what the user typed)
_OPTION = {"args.roll_rad": "--roll", "args.pitch_rad": "--pitch", "args.yaw_rad": "--yaw",
           "args.lift_m": "--lift", "args.speed": "--speed", "args.relative": "--relative",
           "args.seconds": "--seconds", "args.fault": "FAULT", "args.value": "--value",
           "args.drive": "--drive", "args.limit": "--limit"}
_ARG = {v: k[len("args."):] for k, v in _OPTION.items()}  # --roll -> roll_rad

# how long each command may take in the daemon before cdpsctl gives up (s)
_TIMEOUT_S = {"pretension": 60.0, "enable": 15.0, "disable": 15.0, "reset": 15.0, "record": 30.0, "home": 3600.0}


def _q(*dims: str) -> Callable[[str], float]:
    return quantity(*dims)


# ----------------------------------------------------------------------------- plumbing
def socket_path_for(args: argparse.Namespace):
    """The socket (api.resolve_socket_path): --socket, $CDPS_SOCKET, daemon.socket of --config,
    the default."""
    configured = None
    if getattr(args, "config", None):
        from controller.config import ConfigError, load_config
        try:
            configured = load_config(args.config).daemon.socket_path
        except ConfigError as e:
            raise CliError(f"--config {args.config}: bad configuration: {e}", option="--config") from None
    return api.resolve_socket_path(getattr(args, "socket", None), configured, client=True)


def _print_json(obj: Any) -> None:
    print(json.dumps(api.jsonable(obj)), flush=True)


def _daemon_error(e: CommandFailed) -> dict:
    """The daemon's error as cdpsctl reports it: its code and text, the option of its field."""
    err = dict(e.error)
    opt = _OPTION.get(str(e.field or ""))
    if opt:
        err["option"] = opt
    return err


def _run(args: argparse.Namespace, body: Callable[[Client, argparse.Namespace], int]) -> int:
    """Connect, run ``body``, map every client error to one error object (codes.exit_code_for)."""
    name = args.command if args.command != "sim" else f"sim {args.sim_command}"
    as_json = getattr(args, "json", False)
    try:
        path = socket_path_for(args)
        with Client(path, timeout_s=args.timeout) as c:
            return body(c, args)
    except CliError as e:
        return report(name, e.error(), as_json)
    except DaemonNotRunning as e:
        return report(name, error_object("not_running", str(e), socket=str(e.path)), as_json)
    except BadSocketPath as e:
        return report(name, error_object("invalid", str(e), option="--socket", socket=str(e.path)), as_json)
    except CommandFailed as e:
        return report(name, _daemon_error(e), as_json)
    except (ProtocolError, ClientError) as e:
        return report(name, error_object("failed", str(e)), as_json)
    except KeyboardInterrupt:
        return EXIT_OK if args.command == "watch" else EXIT_FAILED


def _schema(c: Client) -> dict:
    """The daemon's request schema, rebuilt from its ``info`` (its loaded limits): requests are
    checked with the daemon's own rule before they are sent, so that a refusal can name the
    option and speak the user's unit."""
    info = c.call("info")
    lim = info.get("limits") or {}
    limits = SimpleNamespace(max_tilt_rad=lim["max_tilt_rad"], yaw_min_rad=lim["yaw_rad"][0],
                             yaw_max_rad=lim["yaw_rad"][1], lift_min_m=lim["lift_m"][0],
                             lift_max_m=lim["lift_m"][1])
    return api.build_schema(limits, sim_faults=tuple(info.get("sim_faults") or ()),
                            telemetry_max_s=float(info.get("telemetry_ring_s") or 60.0))


def _check(c: Client, cmd: str, a: dict, args: argparse.Namespace) -> None:
    """Validate ``cmd``'s arguments with the daemon's schema; a failure becomes a CliError in
    the user's terms: the option, the value and the range in the unit written, the limit's key
    (code ``refused`` for a configured limit, ``invalid`` otherwise)."""
    try:
        api.validate_request({"v": api.PROTOCOL_VERSION, "cmd": cmd, "args": a}, _schema(c))
    except api.RequestError as e:
        d = e.details
        opt = _OPTION.get(str(e.field), str(e.field))
        typed = getattr(args, _ARG.get(opt, "").split("_")[0], None) if opt.startswith("--") else None
        if d.get("quantity") == "tilt":
            opt, typed = "--roll/--pitch", args.roll
        unit = d.get("unit", "")
        lo, hi = (d.get("allowed") or [None, None])
        if "choices" in d:
            raise CliError(f"{opt} {d['value']!r}: expected one of: {', '.join(d['choices'])}", option=opt,
                           choices=d["choices"]) from None
        if "value" not in d:
            raise CliError(f"{opt}: {e.message}", option=opt) from None
        if lo is not None and hi is not None:
            rng = f"{in_unit(lo, typed, unit)}..{in_unit(hi, typed, unit)}"
        else:
            rng = f"<= {in_unit(hi, typed, unit)}" if hi is not None else f">= {in_unit(lo, typed, unit)}"
        what = f"{d['quantity']} " if d.get("quantity") else ""
        limit = d.get("limit")
        msg = (f"{cmd} refused: {opt}: {what}{in_unit(d['value'], typed, unit)} is outside {rng}"
               + (f" ({limit})" if limit else ""))
        raise CliError(msg, code="refused" if limit else "invalid", option=opt, limit=limit,
                       value=d["value"], allowed=[lo, hi], unit=unit or None) from None


# ----------------------------------------------------------------------------- commands
def _status(c: Client, args) -> int:
    st = c.call("status")
    if args.json:
        _print_json(st)
    else:
        print(format_status(st))
    return EXIT_OK


def _info(c: Client, args) -> int:
    info = c.call("info")
    if args.json:
        _print_json({"ok": True, "result": info})
    else:
        print(info_text(info, str(c.path)))
    return EXIT_OK


# what each power command does, said while it runs (the daemon's state and drives are polled)
_DOING = {"enable": "enabling the drives (CiA 402: shutdown, switch on, operation enabled), holding position",
          "disable": "stopping any motion, then disabling the drives",
          "pretension": "pretensioning: drives on, then every cable brought to the pretension at home",
          "reset": "acknowledging the fault (CiA 402 fault reset), drives left disabled"}


def _simple(cmd: str, done_text: str) -> Callable[[Client, Any], int]:
    def body(c: Client, args) -> int:
        timeout = _TIMEOUT_S.get(cmd, args.timeout)
        if args.json:
            res = c.call(cmd, {}, timeout_s=timeout)
        else:
            print(f"{cmd}: {_DOING[cmd]}", flush=True)
            res = call_with_progress(c, cmd, timeout)
        if args.json:
            _print_json({"ok": True, "result": res})
        else:
            print(done_text)
            if cmd == "pretension" and isinstance(res, dict) and res.get("tensions_n"):
                print(f"tensions     {tensions_text(res['tensions_n'])}")
                if res.get("lift_m") is not None:
                    print(f"lift         {res['lift_m'] * 1e3:.3f} mm")
        return EXIT_OK
    return body


def _move(c: Client, args) -> int:
    a: dict[str, Any] = {}
    for opt, key in (("roll", "roll_rad"), ("pitch", "pitch_rad"), ("yaw", "yaw_rad"), ("lift", "lift_m")):
        v = getattr(args, opt)
        if v is not None:
            a[key] = float(v)
    if not a:
        raise CliError("give at least one of --roll, --pitch, --yaw, --lift", option="--roll")
    if args.relative:
        a["relative"] = True
    if args.replace:
        a["replace"] = True
    if args.speed is not None:
        a["speed"] = args.speed
    _check(c, "move", a, args)
    res = c.call("move", a)
    t0 = time.monotonic()  # progress counts from here: a re-plan restarts the daemon's elapsed_s
    move_id = res.get("move_id") if isinstance(res, dict) else None
    if not args.wait:
        if args.json:
            _print_json({"ok": True, "result": res})
        else:
            tgt = res.get("target") if isinstance(res, dict) else None
            print(f"move #{move_id} started: {res.get('duration_s', 0):.2f} s to {pose_text(tgt)}")
        return EXIT_OK
    duration = float(res.get("duration_s") or 0.0)
    try:
        st = _wait_move(c, args, move_id, duration, t0)
    except ProtocolError as e:
        raise CliError(f"cdpsd went away during move #{move_id} after {time.monotonic() - t0:.2f} s "
                       f"(daemon shut down or crashed: {e}); the drives stop on their heartbeat timeout; "
                       f"`cdpsctl status` once it runs again", code="failed") from None
    if st is None:
        raise CliError(f"move #{move_id} did not finish within {duration:.1f} s + "
                       f"{max(10.0, args.timeout):g} s (--timeout)", code="failed")
    if (st.get("move") or {}).get("result") == "arrived":
        st = _settled(c, st)
    mv = st.get("move") or {}
    result = mv.get("result") if mv.get("id") == move_id else ("fault" if st.get("state") == "FAULT" else "superseded")
    ok = result == "arrived"
    out = {"move_id": move_id, "move": mv, "outcome": result, "elapsed_s": time.monotonic() - t0,
           "state": st.get("state"), "pose_planned": st.get("pose_planned"),
           "pose_measured": st.get("pose_measured"), "tensions_planned_n": st.get("tensions_planned_n"),
           "tensions_measured_n": st.get("tensions_measured_n"), "active_fault": st.get("active_fault")}
    why = None if ok else _not_arrived_text(move_id, result, st)
    if args.json:
        if not ok:
            _print_json({"ok": False, "error": {"code": "failed", "message": why}, "result": out})
        else:
            _print_json({"ok": True, "result": out})
    else:
        print(f"move #{move_id} {result} after {out['elapsed_s']:.2f} s; state {st.get('state')}")
        print(f"pose planned      {pose_text(st.get('pose_planned'))}")
        print(f"pose measured     {pose_text(st.get('pose_measured'))}")
        print(f"tensions planned  {tensions_text(st.get('tensions_planned_n'))}")
        print(f"tensions measured {tensions_text(st.get('tensions_measured_n'))}")
        if st.get("active_fault"):
            print("FAULT " + fault_text(st["active_fault"]))
    if not ok:
        sys.stderr.write(f"cdpsctl move: error: {why}\n")
    return EXIT_OK if ok else EXIT_FAILED


def _not_arrived_text(move_id, result: str, st: dict) -> str:
    """Why move ``move_id`` did not arrive, and where the joint is (its planned pose, at rest)."""
    at = f" at {pose_inline(st.get('pose_planned'))}" if result in ("stopped", "fault") else ""
    how = {"stopped": "was stopped (`cdpsctl stop`, disable or a daemon shutdown)",
           "fault": "ended by a fault", "superseded": "was superseded by a newer move"}.get(result, f"ended {result}")
    return f"move #{move_id} {how}{at}: not arrived at its target"


def _stop(c: Client, args) -> int:
    """Stop, and say where the stopped move came to rest (the braking takes a moment)."""
    res = dict(c.call("stop", {}) or {})
    mid = res.get("move_id")
    st = None
    if res.get("moving") and mid is not None:
        end = time.monotonic() + args.timeout
        while time.monotonic() < end:
            st = c.call("status")
            mv = st.get("move") or {}
            if mv.get("id") != mid or not mv.get("active") or st.get("state") == "FAULT":
                break
            time.sleep(0.05)
        mv = (st or {}).get("move") or {}
        res.update(move=mv, state=st.get("state"), pose_planned=st.get("pose_planned"),
                   pose_measured=st.get("pose_measured"))
        if mv.get("id") == mid and not mv.get("active"):
            res["text"] = (f"move #{mid} {mv.get('result')} at {pose_inline(st.get('pose_planned'))} after "
                           f"{mv.get('elapsed_s') or 0.0:.2f} s; state {st.get('state')}")
        else:
            res["text"] = f"move #{mid} still braking after {args.timeout:g} s (--timeout); `cdpsctl status`"
    if args.json:
        _print_json({"ok": True, "result": res})
    else:
        print(res.get("text") or "stopped")
    return EXIT_OK


def _wait_move(c: Client, args, move_id, duration: float, t0: float) -> dict | None:
    """Poll status until move ``move_id`` ends (or a fault, or a newer move); print progress
    (seconds since the move was started, not the daemon's per-plan elapsed). None: timed out."""
    deadline = t0 + duration + max(10.0, args.timeout)
    last_print = 0.0
    tty = sys.stdout.isatty()
    while True:
        st = c.call("status")
        mv = st.get("move") or {}
        if (mv.get("id") == move_id and not mv.get("active")) or st.get("state") == "FAULT":
            break
        if mv.get("id") not in (None, move_id) and mv.get("id", 0) > (move_id or 0):
            break  # superseded by a newer move from another client
        now = time.monotonic()
        if now > deadline:
            return None
        if not args.json and now - last_print >= (0.1 if tty else 0.25):
            last_print = now
            total = max(duration, (now - t0) - float(mv.get("elapsed_s") or 0.0) + float(mv.get("duration_s") or 0.0))
            line = f"moving {now - t0:5.2f}/{total:.2f} s  {pose_text(st.get('pose_measured'))}"
            if tty:
                sys.stdout.write("\r" + line)
            else:
                print(line, flush=True)
        time.sleep(0.05)
    if tty and not args.json:
        sys.stdout.write("\n")
    return st


def _settled(c: Client, st: dict, max_s: float = 0.5) -> dict:
    """After arrival, the measured pose a moment later, once it has stopped changing (the
    cables' elastic response lags the plan by a few cycles); at most ``max_s``."""
    end = time.monotonic() + max_s
    prev = st.get("pose_measured")
    while time.monotonic() < end:
        time.sleep(0.05)
        st = c.call("status")
        cur = st.get("pose_measured")
        if not prev or not cur:
            break
        d_ang = max(abs((cur[k] or 0.0) - (prev[k] or 0.0)) for k in ("roll_rad", "pitch_rad", "yaw_rad"))
        if d_ang < math.radians(0.002) and abs((cur["lift_m"] or 0.0) - (prev["lift_m"] or 0.0)) < 2e-6:
            break
        prev = cur
    return st


def _faults(c: Client, args) -> int:
    res = c.call("faults", {"limit": args.limit})
    faults = res.get("faults", []) if isinstance(res, dict) else res
    if args.json:
        _print_json({"ok": True, "result": {"faults": faults}})
    elif not faults:
        print("no faults")
    else:
        for f in faults:
            print(fault_text(f))
    return EXIT_OK


def _watch(c: Client, args) -> int:
    period = 1.0 / args.rate
    n = 0
    nxt = time.monotonic()
    while args.count is None or n < args.count:
        st = c.call("status")
        n += 1
        if args.json:
            _print_json({k: st.get(k) for k in ("time_s", "state", "pose_planned", "pose_measured",
                                                "tensions_planned_n", "tensions_measured_n", "move",
                                                "active_fault")})
        else:
            pm = st.get("pose_measured") or {}
            print(f"{time.strftime('%H:%M:%S')} {st.get('state', '?'):13s} "
                  f"roll {deg_text(pm.get('roll_rad'))} deg pitch {deg_text(pm.get('pitch_rad'))} deg "
                  f"yaw {deg_text(pm.get('yaw_rad'))} deg lift {mm_text(pm.get('lift_m'))} mm | "
                  f"T {tensions_text(st.get('tensions_measured_n'))}", flush=True)
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
    return EXIT_OK


def _record(c: Client, args) -> int:
    path = os.path.abspath(args.file)
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise CliError(f"FILE {args.file}: directory {parent} does not exist", option="FILE")
    if os.path.isdir(path):
        raise CliError(f"FILE {args.file}: is a directory; give a file name, e.g. move.csv", option="FILE")
    a = {"seconds": args.seconds}
    _check(c, "record", a, args)
    res = c.call("record", a, timeout_s=_TIMEOUT_S["record"])
    token, offset, part = res["token"], 0, path + ".part"
    try:
        with open(part, "wb") as f:  # written by cdpsctl, with the operator's own permissions
            while True:
                chunk = c.call("fetch", {"token": token, "offset": offset})
                data = chunk["data"].encode("latin-1")
                f.write(data)
                offset = chunk["next_offset"]
                if chunk["eof"] or not data:
                    break
        if getattr(args, "format", "csv") == "mcap":  # ROS 2 schemas (controller.service.ros.mcap_io)
            from controller.service.ros.mcap_io import csv_to_mcap
            csv_to_mcap(part, path)
        else:
            os.replace(part, path)
    except OSError as e:
        raise CliError(f"FILE {args.file}: cannot write ({e.strerror})", code="failed", option="FILE") from None
    finally:
        if os.path.exists(part):
            os.unlink(part)
    rate = c.call("info").get("rate_hz")
    got_s = res["rows"] / rate if isinstance(res.get("rows"), int) and rate else None
    out = {"path": path, "rows": res.get("rows"), "bytes": offset, "seconds": args.seconds,
           "seconds_recorded": got_s}
    if args.json:
        _print_json({"ok": True, "result": out})
    else:
        span = f"{args.seconds:g} s"
        if isinstance(got_s, float) and got_s < args.seconds - 0.01:  # the ring holds only what has run
            span = f"{got_s:.2f} s: the daemon has recorded only that much so far; {args.seconds:g} s asked"
        print(f"recorded {res.get('rows', '?')} cycles ({span}, {offset} bytes) to {path}")
    return EXIT_OK


def _sim(c: Client, args) -> int:
    if args.sim_command == "inject":
        a: dict[str, Any] = {"fault": args.fault}
        if args.drive is not None:
            a["drive"] = args.drive
        if args.value is not None:
            if args.fault == "spike" and not args.value.has_unit:
                raise CliError(f"--value {args.value:g}: a spike is a force; give a unit, e.g. 30N",
                               option="--value")
            if args.fault == "emcy" and args.value.has_unit:
                raise CliError("--value: an EMCY value is an error code without a unit, e.g. 0x8611",
                               option="--value")
            a["value"] = float(args.value)
        _check(c, "sim_inject", a, args)
        res = c.call("sim_inject", a)
        text = f"injected {args.fault}" + (f" on drive {args.drive}" if args.drive is not None else " on every drive")
    else:
        res = c.call("sim_clear", {})
        text = "cleared every injected fault"
    if args.json:
        _print_json({"ok": True, "result": res})
    else:
        print(text + (f": {res['sim']}" if isinstance(res, dict) and res.get("sim") else ""))
    return EXIT_OK


def _plot(args) -> int:
    from controller.cli.plots import PlotError, plot_recording  # matplotlib only when drawing

    try:
        info = plot_recording(args.file, args.out, config_path=args.config)
    except PlotError as e:
        raise CliError(str(e), option="--out" if str(e).startswith("--out") else "FILE") from None
    if args.json:
        _print_json({"ok": True, "result": info})
    else:
        print(f"plot of {info['rows']} cycles ({info['duration_s']:.2f} s) written to {info['out']}")
    return EXIT_OK


# ----------------------------------------------------------------------------- parser
def _common(p: argparse.ArgumentParser, online: bool = True) -> None:
    p.add_argument("--json", action="store_true", help="print JSON (SI keys) instead of text; errors too")
    p.add_argument("--config", metavar="FILE", help="configuration (its daemon.socket; plot: its limits)")
    if online:
        p.add_argument("--socket", metavar="PATH",
                       help="cdpsd's socket (default: $CDPS_SOCKET, else daemon.socket of --config, else the "
                            "user's or the system daemon's socket: the lookup order below)")
        p.add_argument("--timeout", type=positive_seconds, default=10.0, metavar="DURATION",
                       help="how long to wait for the daemon's answer, e.g. 10s (a bare number is seconds; "
                            "default 10 s)")


def register(subparsers, ranges: str = "") -> None:
    """Add the online commands to cdpsctl's subparsers (each sets ``func``); ``ranges``: the
    loaded configuration's workspace, for the help texts."""
    ang, length = _q("angle"), _q("length")

    def add(name: str, help_text: str, body: Callable[[Client, Any], int], description: str = "",
            extra: str = "") -> argparse.ArgumentParser:
        p = subparsers.add_parser(name, help=help_text, description=description or help_text,
                                  epilog=helptext.epilog(extra, online=True))
        p.set_defaults(func=lambda a, _b=body: _run(a, _b))
        return p

    _common(add("status", "the joint's state, poses, tensions and faults (daemon)", _status))
    _common(add("info", "what the running daemon loaded: configuration, rate, bus, nodes, limits, versions",
                _info))
    _common(add("enable", "enable the drives, holding position (daemon)",
                _simple("enable", "drives enabled, holding position; run `cdpsctl pretension` before moving")))
    _common(add("disable", "stop any motion and disable the drives (daemon)", _simple("disable", "drives disabled")))
    _common(add("pretension", "bring every cable to the pretension at home (daemon)",
                _simple("pretension", "pretensioned: READY"),
                "Enable the drives if needed, go to the home pose and trim every cable to the configured "
                "pretension (joint.pretension); required before any move. Shows the state while it runs."))
    _common(add("stop", "jerk-limited stop, hold position; says where the stopped move ended (daemon)", _stop))
    _common(add("reset", "acknowledge a fault: FAULT -> DISABLED (daemon)",
                _simple("reset", "reset: DISABLED; run `cdpsctl pretension` before moving")))
    add_home(add, _common)

    p = add("move", "jerk-limited move of the joint (daemon)", _move,
            "Plan and start a jerk-limited move to the given targets (absolute, or increments with "
            "--relative); axes not given keep their target. Refused beyond the configured limits, "
            f"naming the limit. During a move: {MOVE_BASE_RULE}.", ranges)
    p.add_argument("--roll", type=ang, help="roll target, e.g. 5deg, 0.05rad")
    p.add_argument("--pitch", type=ang, help="pitch target, e.g. -3deg")
    p.add_argument("--yaw", type=ang, help="yaw target, e.g. 10deg")
    p.add_argument("--lift", type=length, help="lift target, e.g. 52mm (default: keep, or auto-lift)")
    p.add_argument("--relative", action="store_true",
                   help="targets are increments of the current target (of the move in flight's target)")
    p.add_argument("--replace", action="store_true", help="take over a move another client has in flight")
    p.add_argument("--speed", type=fraction, help="0.5 or 50%%: fraction of the configured velocity/"
                                                   "acceleration/jerk limits (default 1)")
    p.add_argument("--wait", action="store_true", help="wait for the end; print the final pose and tensions")
    _common(p)

    p = add("faults", "the fault history (daemon)", _faults)
    p.add_argument("--limit", type=bounded(int, 1, 1000, "faults"), default=100,
                   help="newest N faults (1..1000, default 100)")
    _common(p)

    p = add("watch", "live status lines (daemon); Ctrl-C ends", _watch)
    p.add_argument("--rate", type=bounded(float, 0.1, 50.0, "Hz"), default=5.0,
                   help="lines per second, 0.1..50 (default 5; a rate, in Hz)")
    p.add_argument("--count", type=bounded(int, 1, 10**9, "lines"), help="stop after N lines (default: until Ctrl-C)")
    _common(p)

    p = add("record", "write the last N seconds of telemetry to FILE (CSV or MCAP; daemon)", _record,
            "Copy the last --seconds of the daemon's telemetry ring (every control cycle) into FILE.")
    p.add_argument("--seconds", type=positive_seconds, required=True, metavar="DURATION",
                   help="how far back, e.g. 5 or 5s (at most telemetry.ring)")
    p.add_argument("--format", choices=("csv", "mcap"), default="csv",
                   help="csv (default) or mcap (ROS 2 schemas: Foxglove, PlotJuggler, ros2 bag)")
    p.add_argument("file", metavar="FILE", help="the file to write (its directory must exist)")
    _common(p)

    p = subparsers.add_parser("plot", help="plot a recording: pose, lengths, tensions, limits (offline)",
                              description="Draw a recording of `cdpsctl record` as an image. Offline: no daemon.",
                              epilog=helptext.epilog())
    p.add_argument("file", metavar="FILE", help="a CSV or MCAP written by `cdpsctl record`")
    p.add_argument("--out", required=True, metavar="IMAGE", help="the image to write (.png, .svg, .pdf, ...)")
    p.set_defaults(func=_plot)
    _common(p, online=False)

    p = subparsers.add_parser("sim", help="simulator faults on demand (cdpsd --sim only)",
                              description="Rehearse faults on the simulated drives of `cdpsd --sim`.",
                              epilog=helptext.epilog(online=True))
    ss = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND", help="inject or clear")
    ss.required = True
    # The fault names are the simulator's: cdpsd --sim checks them and names them when refused.
    q = ss.add_parser("inject", help="inject a simulator fault (cdpsd --sim names them)",
                      description="Inject a fault of the simulated drives (heartbeat_stop, emcy, snap, spike, stall, "
                      "tpdo_stop, garbage, reboot, silent; the daemon names its list when refused).",
                      epilog=helptext.epilog(online=True))
    q.add_argument("fault", metavar="FAULT", help="a fault of the simulator; a wrong name is refused with the list")
    q.add_argument("--drive", type=bounded(int, 1, 127, "", "node id"),
                   help="node id of the drive, 1..127 (default configuration: 1..4 = cable 1..4); omitted: every drive")
    q.add_argument("--value", type=sim_value, help="fault parameter: a spike's force (e.g. 30N) or an EMCY "
                                                    "error code (e.g. 0x8611)")
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
    q = ss.add_parser("clear", help="clear every injected fault", epilog=helptext.epilog(online=True))
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
