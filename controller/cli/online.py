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
from typing import Any

from controller.cli.text import deg_text, fault_text, format_status, mm_text, pose_text, tensions_text
from controller.service import api
from controller.service.client import Client, ClientError, CommandFailed, DaemonNotRunning, ProtocolError
from controller.service.codes import EXIT_FAILED, EXIT_NOT_RUNNING, EXIT_OK, EXIT_USAGE
from controller.units import UnitError, parse_quantity, quantity_type

__all__ = ["register", "socket_path_for"]


# API argument -> the CLI option that sets it (error messages name what the user typed)
_OPTION = {"args.roll_rad": "--roll", "args.pitch_rad": "--pitch", "args.yaw_rad": "--yaw",
           "args.lift_m": "--lift", "args.speed": "--speed", "args.relative": "--relative",
           "args.seconds": "--seconds", "args.fault": "FAULT",
           "args.drive": "--drive", "args.limit": "--limit"}

# how long each command may take in the daemon before cdpsctl gives up (s)
_TIMEOUT_S = {"pretension": 60.0, "enable": 15.0, "disable": 15.0, "reset": 15.0, "record": 30.0}


def _q(*dims: str) -> Callable[[str], float]:
    return quantity_type(*dims)


def _fraction(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number in (0, 1] (fraction of the "
                                         f"configured velocity/acceleration/jerk limits)") from None
    if not (0.0 < x <= 1.0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number in (0, 1] (fraction of the "
                                         f"configured velocity/acceleration/jerk limits)")
    return x


def _positive_seconds(text: str) -> float:
    try:
        x = parse_quantity(text, "time")
    except UnitError:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected seconds, e.g. 5 or 5s") from None
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a duration > 0 s")
    return x


def _bounded(kind, lo, hi):
    def parse(text: str):
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {'an integer' if kind is int else 'a number'} "
                                             f"in {lo:g}..{hi:g}") from None
        if not (lo <= x <= hi):
            raise argparse.ArgumentTypeError(f"{text!r}: expected a value in {lo:g}..{hi:g}")
        return x
    parse.__name__ = f"{kind.__name__} in {lo:g}..{hi:g}"
    return parse


# ----------------------------------------------------------------------------- plumbing
def socket_path_for(args: argparse.Namespace):
    """--socket, else the configuration's daemon.socket (with --config), else the default."""
    configured = None
    if getattr(args, "config", None):
        from controller.config import ConfigError, load_config
        try:
            configured = load_config(args.config).daemon.socket_path
        except ConfigError as e:
            raise _Usage(f"bad configuration {args.config}: {e}") from None
    return api.resolve_socket_path(getattr(args, "socket", None), configured, client=True)


class _Usage(Exception):
    pass


def _print_json(obj: Any) -> None:
    print(json.dumps(api.jsonable(obj)), flush=True)


def _fail_text(e: CommandFailed) -> str:
    msg = e.message
    for prefix in (f"{e.cmd} refused: ", f"{e.cmd.replace('_', ' ')} refused: "):
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
    if e.field and e.field in _OPTION:
        msg = msg.replace(e.field, f"{_OPTION[e.field]} ({e.field[5:]})")
    return msg


def _run(args: argparse.Namespace, body: Callable[[Client, argparse.Namespace], int]) -> int:
    """Connect, run ``body``, map every client error to a message and an exit code."""
    name = args.command if args.command != "sim" else f"sim {args.sim_command}"
    try:
        path = socket_path_for(args)
        with Client(path, timeout_s=args.timeout) as c:
            return body(c, args)
    except _Usage as e:
        _say_error(args, name, "usage", str(e))
        return EXIT_USAGE
    except DaemonNotRunning as e:
        _say_error(args, name, "not_running", str(e))
        return EXIT_NOT_RUNNING
    except CommandFailed as e:
        _say_error(args, name, e.code, _fail_text(e), e.error)
        return EXIT_USAGE if e.code in ("invalid", "bad_json", "bad_version", "too_large") else EXIT_FAILED
    except (ProtocolError, ClientError) as e:
        _say_error(args, name, "client", str(e))
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_OK if args.command == "watch" else EXIT_FAILED


def _say_error(args, name: str, code: str, message: str, error: dict | None = None) -> None:
    if getattr(args, "json", False):
        err = dict(error or {})
        err.update(code=code, message=message)
        _print_json({"ok": False, "error": err})
    if code == "refused":
        sys.stderr.write(f"cdpsctl {name}: refused: {message}\n")
    else:
        sys.stderr.write(f"cdpsctl {name}: error: {message}\n")


# ----------------------------------------------------------------------------- commands
def _status(c: Client, args) -> int:
    st = c.call("status")
    if args.json:
        _print_json(st)
    else:
        print(format_status(st))
    return EXIT_OK


def _simple(cmd: str, done_text: str) -> Callable[[Client, Any], int]:
    def body(c: Client, args) -> int:
        res = c.call(cmd, {}, timeout_s=_TIMEOUT_S.get(cmd, args.timeout))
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
            a[key] = v
    if not a:
        raise _Usage("give at least one of --roll, --pitch, --yaw, --lift")
    if args.relative:
        a["relative"] = True
    if args.speed is not None:
        a["speed"] = args.speed
    res = c.call("move", a)
    move_id = res.get("move_id") if isinstance(res, dict) else None
    if not args.wait:
        if args.json:
            _print_json({"ok": True, "result": res})
        else:
            tgt = res.get("target") if isinstance(res, dict) else None
            print(f"move #{move_id} started: {res.get('duration_s', 0):.2f} s to {pose_text(tgt)}")
        return EXIT_OK
    duration = float(res.get("duration_s") or 0.0)
    deadline = time.monotonic() + duration + max(10.0, args.timeout)
    last_print = 0.0
    tty = sys.stdout.isatty()
    st: dict = {}
    while True:
        st = c.call("status")
        mv = st.get("move") or {}
        if mv.get("id") == move_id and not mv.get("active"):
            break
        if st.get("state") == "FAULT":
            break
        if mv.get("id") not in (None, move_id) and mv.get("id", 0) > (move_id or 0):
            break  # superseded by a newer move from another client
        now = time.monotonic()
        if now > deadline:
            sys.stderr.write(f"cdpsctl move: the move did not finish within {duration:.1f} s + margin\n")
            return EXIT_FAILED
        if not args.json and now - last_print >= (0.1 if tty else 0.25):
            last_print = now
            line = (f"moving {mv.get('elapsed_s') or 0:5.2f}/{duration:.2f} s  "
                    f"{pose_text(st.get('pose_measured'))}")
            if tty:
                sys.stdout.write("\r" + line)
            else:
                print(line, flush=True)
        time.sleep(0.05)
    if tty and not args.json:
        sys.stdout.write("\n")
    if (st.get("move") or {}).get("result") == "arrived":
        st = _settled(c, st)
    mv = st.get("move") or {}
    result = mv.get("result") if mv.get("id") == move_id else ("fault" if st.get("state") == "FAULT" else "superseded")
    ok = result == "arrived"
    if args.json:
        _print_json({"ok": ok, "result": {"move_id": move_id, "move": mv, "outcome": result,
                                          "state": st.get("state"), "pose_planned": st.get("pose_planned"),
                                          "pose_measured": st.get("pose_measured"),
                                          "tensions_planned_n": st.get("tensions_planned_n"),
                                          "tensions_measured_n": st.get("tensions_measured_n"),
                                          "active_fault": st.get("active_fault")}})
    else:
        print(f"move #{move_id} {result}; state {st.get('state')}")
        print(f"pose planned      {pose_text(st.get('pose_planned'))}")
        print(f"pose measured     {pose_text(st.get('pose_measured'))}")
        print(f"tensions planned  {tensions_text(st.get('tensions_planned_n'))}")
        print(f"tensions measured {tensions_text(st.get('tensions_measured_n'))}")
        if st.get("active_fault"):
            print("FAULT " + fault_text(st["active_fault"]))
    if not ok:
        sys.stderr.write(f"cdpsctl move: the move ended {result}, not arrived\n")
    return EXIT_OK if ok else EXIT_FAILED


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
                  f"roll {deg_text(pm.get('roll_rad'))} pitch {deg_text(pm.get('pitch_rad'))} "
                  f"yaw {deg_text(pm.get('yaw_rad'))} deg lift {mm_text(pm.get('lift_m'))} mm | "
                  f"T {tensions_text(st.get('tensions_measured_n'))}", flush=True)
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
    return EXIT_OK


def _record(c: Client, args) -> int:
    path = os.path.abspath(args.file)
    parent = os.path.dirname(path)
    if not os.path.isdir(parent):
        raise _Usage(f"FILE {args.file}: directory {parent} does not exist")
    res = c.call("record", {"seconds": args.seconds}, timeout_s=_TIMEOUT_S["record"])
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
        raise _Usage(f"FILE {args.file}: cannot write ({e.strerror})") from None
    finally:
        if os.path.exists(part):
            os.unlink(part)
    out = {"path": path, "rows": res.get("rows"), "bytes": offset, "seconds": args.seconds}
    if args.json:
        _print_json({"ok": True, "result": out})
    else:
        print(f"recorded {res.get('rows', '?')} cycles ({args.seconds:g} s, {offset} bytes) to {path}")
    return EXIT_OK


def _sim(c: Client, args) -> int:
    if args.sim_command == "inject":
        a: dict[str, Any] = {"fault": args.fault}
        if args.drive is not None:
            a["drive"] = args.drive
        if args.value is not None:
            a["value"] = args.value
        res = c.call("sim_inject", a)
        text = f"injected {args.fault}" + (f" on drive {args.drive}" if args.drive is not None else "")
    else:
        res = c.call("sim_clear", {})
        text = "cleared every injected fault"
    if args.json:
        _print_json({"ok": True, "result": res})
    else:
        print(text)
    return EXIT_OK


def _plot(args) -> int:
    from controller.cli.plots import PlotError, plot_recording  # matplotlib only when drawing

    try:
        info = plot_recording(args.file, args.out, config_path=args.config)
    except PlotError as e:
        if args.json:
            _print_json({"ok": False, "error": {"code": "invalid", "message": str(e)}})
        sys.stderr.write(f"cdpsctl plot: error: {e}\n")
        return EXIT_USAGE
    if args.json:
        _print_json({"ok": True, "result": info})
    else:
        print(f"plot of {info['rows']} cycles ({info['duration_s']:.2f} s) written to {info['out']}")
    return EXIT_OK


# ----------------------------------------------------------------------------- parser
def _common(p: argparse.ArgumentParser, online: bool = True) -> None:
    p.add_argument("--json", action="store_true", help="print JSON (SI keys) instead of text")
    p.add_argument("--config", metavar="FILE", help="configuration (its daemon.socket; plot: its limits)")
    if online:
        p.add_argument("--socket", metavar="PATH",
                       help=f"cdpsd's socket (default: $CDPS_SOCKET, daemon.socket of --config, "
                            f"or {api.default_socket_path()})")
        p.add_argument("--timeout", type=_positive_seconds, default=10.0, metavar="S",
                       help="seconds to wait for the daemon's answer (default 10)")


def register(subparsers) -> None:
    """Add the online commands to cdpsctl's subparsers (each sets ``func``)."""
    ang, length = _q("angle"), _q("length")

    def add(name: str, help_text: str, body: Callable[[Client, Any], int]) -> argparse.ArgumentParser:
        p = subparsers.add_parser(name, help=help_text)
        p.set_defaults(func=lambda a, _b=body: _run(a, _b))
        return p

    _common(add("status", "the joint's state, poses, tensions and faults (daemon)", _status))
    _common(add("enable", "enable the drives, holding position (daemon)",
                _simple("enable", "drives enabled, holding position; run `cdpsctl pretension` before moving")))
    _common(add("disable", "stop any motion and disable the drives (daemon)", _simple("disable", "drives disabled")))
    _common(add("pretension", "bring every cable to the pretension at home (daemon)",
                _simple("pretension", "pretensioned: READY")))
    _common(add("stop", "jerk-limited stop, hold position (daemon)", _simple("stop", "stopping: holding position")))
    _common(add("reset", "acknowledge a fault: FAULT -> DISABLED (daemon)",
                _simple("reset", "reset: DISABLED; run `cdpsctl pretension` before moving")))

    p = add("move", "jerk-limited move of the joint (daemon)", _move)
    p.add_argument("--roll", type=ang, help="e.g. 5deg, 0.05rad")
    p.add_argument("--pitch", type=ang)
    p.add_argument("--yaw", type=ang)
    p.add_argument("--lift", type=length, help="e.g. 52mm (default: keep, or auto-lift)")
    p.add_argument("--relative", action="store_true", help="targets are increments")
    p.add_argument("--speed", type=_fraction, help="fraction (0, 1] of the configured limits")
    p.add_argument("--wait", action="store_true", help="wait for the end; print the final pose and tensions")
    _common(p)

    p = add("faults", "the fault history (daemon)", _faults)
    p.add_argument("--limit", type=_bounded(int, 1, 1000), default=100, help="newest N faults (1..1000)")
    _common(p)

    p = add("watch", "live status lines (daemon); Ctrl-C ends", _watch)
    p.add_argument("--rate", type=_bounded(float, 0.1, 50.0), default=5.0, help="lines per second, 0.1..50 (default 5)")
    p.add_argument("--count", type=_bounded(int, 1, 10**9), help="stop after N lines")
    _common(p)

    p = add("record", "write the last N seconds of telemetry to FILE (CSV; daemon)", _record)
    p.add_argument("--seconds", type=_positive_seconds, required=True, metavar="N")
    p.add_argument("--format", choices=("csv", "mcap"), default="csv",
                   help="csv (default) or mcap (ROS 2 schemas: Foxglove, PlotJuggler, ros2 bag)")
    p.add_argument("file", metavar="FILE")
    _common(p)

    p = subparsers.add_parser("plot", help="plot a recording: pose, lengths, tensions, limits (offline)")
    p.add_argument("file", metavar="FILE", help="a CSV or MCAP written by `cdpsctl record`")
    p.add_argument("--out", required=True, metavar="PNG")
    p.set_defaults(func=_plot)
    _common(p, online=False)

    p = subparsers.add_parser("sim", help="simulator faults on demand (cdpsd --sim only)")
    ss = p.add_subparsers(dest="sim_command", metavar="SIMCOMMAND")
    ss.required = True
    # The fault names are the simulator's: cdpsd --sim checks them and names them when refused.
    q = ss.add_parser("inject", help="inject a simulator fault (cdpsd --sim names them)")
    q.add_argument("fault", metavar="FAULT", help="a fault of the simulator; a wrong name is refused with the list")
    q.add_argument("--drive", type=int, help="node id of the drive (default configuration: 1..4 = cable 1..4); "
                                             "omitted: every drive")
    q.add_argument("--value", type=float, help="fault parameter: emcy error code, spike newtons")
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
    q = ss.add_parser("clear", help="clear every injected fault")
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
