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
from typing import Any, Callable

from controller.service import api
from controller.service.client import Client, ClientError, CommandFailed, DaemonNotRunning, ProtocolError
from controller.units import UnitError, parse_quantity, quantity_type

__all__ = ["register", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_NOT_RUNNING",
           "format_status", "socket_path_for"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NOT_RUNNING = 0, 1, 2, 3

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


# ----------------------------------------------------------------------------- formatting
def _deg(x: Any) -> str:
    return "   n/a" if x is None else f"{math.degrees(x):8.3f}"


def _mm(x: Any) -> str:
    return "   n/a" if x is None else f"{x * 1e3:8.3f}"


def _pose_text(p: dict | None) -> str:
    if not p:
        return "n/a"
    return (f"roll {_deg(p.get('roll_rad'))} deg  pitch {_deg(p.get('pitch_rad'))} deg  "
            f"yaw {_deg(p.get('yaw_rad'))} deg  lift {_mm(p.get('lift_m'))} mm")


def _tensions_text(t: list | None) -> str:
    if not t:
        return "n/a"
    return "  ".join("  n/a" if v is None else f"{v:7.2f}" for v in t) + "  N"


def _fault_text(f: dict) -> str:
    where = []
    if f.get("cable"):
        where.append(f"cable {f['cable']}")
    if f.get("drive") is not None:
        where.append(f"drive {f['drive']}")
    wall = f.get("wall_time")
    if isinstance(wall, (int, float)):
        wall = time.strftime("%H:%M:%S", time.localtime(wall))
    t = f.get("time_s")
    head = f"{wall or ''} t={t:.3f}s" if isinstance(t, (int, float)) else f"{wall or ''}"
    pm = f"  post-mortem {f['postmortem']}" if f.get("postmortem") else ""
    return (f"{head.strip()}  {f.get('class', '?'):7s} {f.get('code', '')}: {f.get('cause', '')}"
            f"{(' (' + ', '.join(where) + ')') if where else ''}{pm}")


def format_status(st: dict) -> str:
    """Human-readable status (SI values shown in deg, mm, N)."""
    lines = [f"state        {st.get('state')}" + (f"  ({st['state_reason']})" if st.get("state_reason") else ""),
             f"pretensioned {'yes' if st.get('pretensioned') else 'no'}",
             f"pose planned  {_pose_text(st.get('pose_planned'))}",
             f"pose measured {_pose_text(st.get('pose_measured'))}",
             f"tensions planned  {_tensions_text(st.get('tensions_planned_n'))}",
             f"tensions measured {_tensions_text(st.get('tensions_measured_n'))}"]
    mv = st.get("move") or {}
    if mv.get("id") is not None:
        lines.append(f"move         #{mv.get('id')} {'active' if mv.get('active') else (mv.get('result') or '')}"
                     f"  {mv.get('elapsed_s') or 0:.2f}/{mv.get('duration_s') or 0:.2f} s")
    drives = st.get("drives") or []
    if drives:
        lines.append("drives       " + "  ".join(
            f"{d.get('node_id')}:{d.get('cia402_state')}{'' if d.get('heartbeat_ok') else ' (no heartbeat)'}"
            for d in drives))
        bad = [f"{d.get('node_id')}: {d.get('missed_tpdo_total') or 0} missed TPDOs, "
               f"{d.get('garbage_frames') or 0} undecodable frames" for d in drives
               if d.get("missed_tpdo_total") or d.get("garbage_frames")]
        if bad:
            lines.append("bus          " + "; ".join(bad))
    cy = st.get("cycle") or {}
    if cy:
        lat, comp = cy.get("lateness_p99_s"), cy.get("compute_p99_s")
        lines.append(f"cycle        {cy.get('rate_hz')} Hz, {cy.get('misses_total')} deadline misses so far"
                     + (f", p99 lateness {lat * 1e6:.0f} us" if isinstance(lat, (int, float)) else "")
                     + (f", p99 compute {comp * 1e6:.0f} us" if isinstance(comp, (int, float)) else "")
                     + (f"; realtime: {cy['realtime']}" if cy.get("realtime") else ""))
    faults = st.get("faults") or []
    af = st.get("active_fault")
    if af:
        lines.append("ACTIVE FAULT " + _fault_text(af) + "   -> `cdpsctl reset`, then `cdpsctl pretension`")
    lines.append(f"faults       {len(faults)} in history" + ("" if not faults else f"; last: {_fault_text(faults[-1])}"))
    return "\n".join(lines)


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
                print(f"tensions     {_tensions_text(res['tensions_n'])}")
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
            print(f"move #{move_id} started: {res.get('duration_s', 0):.2f} s to {_pose_text(tgt)}")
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
                    f"{_pose_text(st.get('pose_measured'))}")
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
        print(f"pose planned      {_pose_text(st.get('pose_planned'))}")
        print(f"pose measured     {_pose_text(st.get('pose_measured'))}")
        print(f"tensions planned  {_tensions_text(st.get('tensions_planned_n'))}")
        print(f"tensions measured {_tensions_text(st.get('tensions_measured_n'))}")
        if st.get("active_fault"):
            print("FAULT " + _fault_text(st["active_fault"]))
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
            print(_fault_text(f))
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
                  f"roll {_deg(pm.get('roll_rad'))} pitch {_deg(pm.get('pitch_rad'))} "
                  f"yaw {_deg(pm.get('yaw_rad'))} deg lift {_mm(pm.get('lift_m'))} mm | "
                  f"T {_tensions_text(st.get('tensions_measured_n'))}", flush=True)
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


class PlotError(ValueError):
    """A recording that cannot be plotted (missing file/columns, bad configuration)."""


def plot_recording(path: str, out: str, config_path: str | None = None) -> dict:
    """Plot a telemetry CSV (controller.runtime.telemetry format): pose (deg), lift (mm), cable lengths
    (mm) and planned vs measured tensions (N) against time, with the configured limits drawn.
    Returns {out, rows, duration_s}. Raises PlotError naming what is wrong."""
    from controller.config import ConfigError, load_config
    from controller.runtime.telemetry import STATE_CODES, read_csv
    try:
        cfg = load_config(config_path)
    except ConfigError as e:
        raise PlotError(f"bad configuration {config_path or 'config/joint.yaml'}: {e}") from None
    try:
        from controller.service.ros.mcap_io import is_mcap, read_mcap
        meta, cols = read_mcap(path) if is_mcap(path) else read_csv(path)
    except FileNotFoundError:
        raise PlotError(f"FILE {path}: no such file (write one with `cdpsctl record --seconds N FILE`)") from None
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise PlotError(f"FILE {path}: not a cdpsctl recording ({e})") from None
    need = ["t_s"] + [f"{w}_{a}" for w in ("planned", "measured")
                      for a in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")] \
        + [f"{p}{i}_{u}" for p, u in (("length_planned_", "m"), ("rest_cmd_", "m"), ("rest_meas_", "m"),
                                      ("tension_planned_", "N"), ("tension_meas_", "N")) for i in (1, 2, 3, 4)]
    missing = [n for n in need if n not in cols]
    if missing:
        raise PlotError(f"FILE {path}: not a cdpsctl recording (missing columns: {', '.join(missing[:5])})")
    rows = len(cols["t_s"])
    if rows < 2:
        raise PlotError(f"FILE {path}: {rows} rows; need at least 2 cycles to plot")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = cols["t_s"][0]
    t = [x - t0 for x in cols["t_s"]]
    lim = cfg.limits
    names = [c.name for c in cfg.joint.cables]
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
    fig, ax = plt.subplots(5, 1, figsize=(11, 15), sharex=True)
    # 1: attitude
    for a, c in (("roll", "tab:blue"), ("pitch", "tab:orange"), ("yaw", "tab:green")):
        ax[0].plot(t, [math.degrees(v) for v in cols[f"planned_{a}_rad"]], "--", color=c, lw=1.2,
                   label=f"{a} planned")
        ax[0].plot(t, [math.degrees(v) for v in cols[f"measured_{a}_rad"]], "-", color=c, lw=1.0,
                   alpha=0.8, label=f"{a} measured (FK)")
    tilt = math.degrees(lim.max_tilt_rad)
    for y in (tilt, -tilt):
        ax[0].axhline(y, color="k", ls=":", lw=1)
    ax[0].text(0, tilt, f" max tilt {tilt:g} deg", va="bottom", fontsize=8)
    ax[0].set_ylabel("angle (deg)")
    ax[0].legend(fontsize=7, ncol=3, loc="best")
    ax[0].set_title(f"{os.path.basename(path)}: {rows} cycles, {t[-1]:.2f} s")
    # 2: lift
    ax[1].plot(t, [v * 1e3 for v in cols["planned_lift_m"]], "--", color="tab:purple", label="lift planned")
    ax[1].plot(t, [v * 1e3 for v in cols["measured_lift_m"]], "-", color="tab:purple", alpha=0.8,
               label="lift measured (FK)")
    for y in (lim.lift_min_m, lim.lift_max_m):
        ax[1].axhline(y * 1e3, color="k", ls=":", lw=1)
    ax[1].text(0, lim.lift_max_m * 1e3, f" lift limits {lim.lift_min_m*1e3:g}..{lim.lift_max_m*1e3:g} mm",
               va="top", fontsize=8)
    ax[1].set_ylabel("lift (mm)")
    ax[1].legend(fontsize=7, loc="best")
    # 3: lengths
    for i in range(4):
        ax[2].plot(t, [v * 1e3 for v in cols[f"length_planned_{i+1}_m"]], "-", color=colors[i], lw=1.2,
                   label=f"cable {names[i]} length planned")
        ax[2].plot(t, [v * 1e3 for v in cols[f"rest_cmd_{i+1}_m"]], "--", color=colors[i], lw=1.0,
                   label=f"cable {names[i]} rest length sent")
        ax[2].plot(t, [v * 1e3 for v in cols[f"rest_meas_{i+1}_m"]], ":", color=colors[i], lw=1.0,
                   label=f"cable {names[i]} rest length measured")
    # robust range: ignore unset rows (0 or NaN before the first command)
    vals = sorted(v * 1e3 for p in ("length_planned_", "rest_cmd_", "rest_meas_") for i in range(4)
                  for v in cols[f"{p}{i+1}_m"] if math.isfinite(v) and v > 0)
    if vals:
        med = vals[len(vals) // 2]
        good = [v for v in vals if v > 0.5 * med]
        lo, hi = good[0], good[-1]
        pad = max(0.5, 0.05 * (hi - lo))
        ax[2].set_ylim(lo - pad, hi + pad)
    ax[2].set_ylabel("cable length (mm)")
    ax[2].legend(fontsize=6, ncol=4, loc="best")
    # 4: tensions
    for i in range(4):
        ax[3].plot(t, cols[f"tension_planned_{i+1}_N"], "--", color=colors[i], lw=1.2,
                   label=f"cable {names[i]} planned")
        ax[3].plot(t, cols[f"tension_meas_{i+1}_N"], "-", color=colors[i], lw=1.0, alpha=0.8,
                   label=f"cable {names[i]} measured")
    ax[3].axhline(lim.tension_floor_n, color="r", ls=":", lw=1)
    ax[3].axhline(lim.tension_ceiling_n, color="r", ls=":", lw=1)
    ax[3].axhline(cfg.joint.pretension_n, color="k", ls="-.", lw=0.8)
    ax[3].text(0, lim.tension_floor_n, f" floor {lim.tension_floor_n:g} N", va="bottom", fontsize=8, color="r")
    ax[3].text(0, lim.tension_ceiling_n, f" ceiling {lim.tension_ceiling_n:g} N", va="top", fontsize=8, color="r")
    ax[3].text(t[-1], cfg.joint.pretension_n, f"pretension {cfg.joint.pretension_n:g} N ", ha="right",
               va="bottom", fontsize=8)
    ax[3].set_ylim(0, lim.tension_ceiling_n * 1.08)
    ax[3].set_ylabel("tension (N)")
    ax[3].legend(fontsize=6, ncol=4, loc="center right")
    # 5: tensions, zoomed on the data (limits drawn when inside the view)
    tv = []
    for i in range(4):
        for key, style in ((f"tension_planned_{i+1}_N", "--"), (f"tension_meas_{i+1}_N", "-")):
            ax[4].plot(t, cols[key], style, color=colors[i], lw=1.0)
            tv += [v for v in cols[key] if math.isfinite(v)]
    ax[4].axhline(cfg.joint.pretension_n, color="k", ls="-.", lw=0.8)
    if tv:
        lo, hi = min(tv + [cfg.joint.pretension_n]), max(tv + [cfg.joint.pretension_n])
        pad = max(0.5, 0.1 * (hi - lo))
        ax[4].set_ylim(lo - pad, hi + pad)
        for y in (lim.tension_floor_n, lim.tension_ceiling_n):
            if lo - pad < y < hi + pad:
                ax[4].axhline(y, color="r", ls=":", lw=1)
    ax[4].set_ylabel("tension (N), zoom")
    ax[4].set_xlabel("time (s)")
    ax[4].set_title("planned (dashed) vs measured (solid) tensions, zoomed", fontsize=9)
    # shade the states (MOVING, FAULT) when recorded
    if "state" in cols:
        moving, fault = STATE_CODES.get("MOVING"), STATE_CODES.get("FAULT")
        for code, color in ((moving, "tab:green"), (fault, "tab:red")):
            spans, start = [], None
            for ti, s in zip(t, cols["state"]):
                if s == code and start is None:
                    start = ti
                elif s != code and start is not None:
                    spans.append((start, ti))
                    start = None
            if start is not None:
                spans.append((start, t[-1]))
            for a0, a1 in spans:
                for a in ax:
                    a.axvspan(a0, a1, color=color, alpha=0.08, lw=0)
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(out, dpi=100)
    except OSError as e:
        raise PlotError(f"--out {out}: cannot write ({e.strerror})") from None
    finally:
        plt.close(fig)
    return {"out": os.path.abspath(out), "rows": rows, "duration_s": t[-1]}


def _plot(args) -> int:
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
    _common(add("enable", "enable the drives, holding position (daemon)", _simple("enable", "drives enabled, holding position; run `cdpsctl pretension` before moving")))
    _common(add("disable", "stop any motion and disable the drives (daemon)", _simple("disable", "drives disabled")))
    _common(add("pretension", "bring every cable to the pretension at home (daemon)", _simple("pretension", "pretensioned: READY")))
    _common(add("stop", "jerk-limited stop, hold position (daemon)", _simple("stop", "stopping: holding position")))
    _common(add("reset", "acknowledge a fault: FAULT -> DISABLED (daemon)", _simple("reset", "reset: DISABLED; run `cdpsctl pretension` before moving")))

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
    try:
        from drivers.sim.faults import FAULT_NAMES
        names = ", ".join(FAULT_NAMES)
    except ImportError:  # pragma: no cover
        names = "see the simulator"
    q = ss.add_parser("inject", help=f"inject a simulator fault ({names})")
    q.add_argument("fault", metavar="FAULT", help=f"one of: {names}")
    q.add_argument("--drive", type=int, help="node id of the drive (default configuration: 1..4 = cable 1..4); "
                                             "omitted: every drive")
    q.add_argument("--value", type=float, help="fault parameter: emcy error code, spike newtons")
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
    q = ss.add_parser("clear", help="clear every injected fault")
    q.set_defaults(func=lambda a: _run(a, _sim))
    _common(q)
