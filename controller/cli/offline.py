"""cdpsctl: the command line. Offline model commands (ik, fk, workspace) live here; the
daemon commands (status, move, ...) are registered from controller.cli.online.

Units are parsed here (``5deg``, ``50mm``, ``0.5kg``) and printed by controller.cli.text;
everything passed inward is SI. Exit codes (controller.service.codes): 0 success, 1 computed but
refused/infeasible, 2 bad input, 3 daemon not running; every error goes through
controller.cli.errors (one shape, JSON with --json, argparse errors included).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
from collections.abc import Sequence

from controller.cli import helptext, text
from controller.cli.errors import CliError, error_object, in_unit, quantity, report
from controller.config import Config, ConfigError, Payload, drive_scales, load_config_from, model_from_joint
from controller.control.interlocks import workspace_violation
from controller.model.joint import rest_length_m
from controller.model.kinematics import FKError, Pose, forward_kinematics, paper_from_pose
from controller.model.statics import PretensionError, auto_lift, check_tensions, solve_statics, stability
from controller.service.codes import EXIT_FAILED, EXIT_OK
from controller.service.ros.cli import CliError as RosCliError
from controller.units import UnitError, parse_quantity
from controller.version import add_version_option

__all__ = ["main", "build_parser", "CliError"]

# The model's own range of an offline pose (beyond it the formulas lose meaning or overflow);
# the joint's limits (limits.*) are narrower and reported as infeasible, not refused.
_MODEL_TILT_RAD = math.pi / 2
_MODEL_YAW_RAD = math.pi
_MODEL_LIFT_M = (0.0, 1.0)
_MODEL_PAYLOAD_KG = 100.0


class _UsageError(Exception):
    def __init__(self, prog: str, message: str, usage: str):
        super().__init__(message)
        self.prog, self.message, self.usage = prog, message, usage


class _Formatter(argparse.HelpFormatter):
    """Wraps each paragraph of a description or epilog on its own (argparse joins them)."""

    def _fill_text(self, text, width, indent):
        return "\n\n".join(super(_Formatter, self)._fill_text(p, width, indent) for p in text.split("\n\n"))


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", _Formatter)
        super().__init__(*a, **kw)

    def error(self, message: str):  # argparse hook: reported by main (text or JSON), exit 2
        raise _UsageError(self.prog, message, self.format_usage())


def _load(args) -> Config:
    try:
        cfg = load_config_from(args.config)
    except ConfigError as e:
        raise CliError(f"bad configuration: {e}") from None
    logging.getLogger("cdpsctl").info("configuration %s (%s)", cfg.source, cfg.origin)
    return cfg


# ----------------------------------------------------------------------------- ik
def _ik(args) -> int:
    cfg = _load(args)
    payload = Payload(args.payload if args.payload is not None else cfg.joint.payload.mass_kg,
                      args.payload_com if args.payload_com is not None
                      else cfg.joint.payload.com_along_shaft_m)
    if not 0 <= payload.mass_kg <= _MODEL_PAYLOAD_KG:
        raise CliError(f"--payload {in_unit(args.payload, args.payload, 'kg')}: expected a mass in "
                       f"0..{_MODEL_PAYLOAD_KG:g} kg", option="--payload")
    _check_model_range(args)
    model = model_from_joint(cfg.joint, payload)
    lim = cfg.limits
    if args.auto_lift:
        try:
            lift = auto_lift(model, args.roll, args.pitch, args.yaw, cfg.joint.pretension_n,
                             lim.lift_min_m, lim.lift_max_m)
            lift_note = "auto-lift"
        except PretensionError as e:
            return _print_refusal(args, f"auto-lift: {e}")
    else:
        lift = args.lift if args.lift is not None else cfg.joint.home_lift_m
        lift_note = "given" if args.lift is not None else "home"
    if not _MODEL_LIFT_M[0] < lift <= _MODEL_LIFT_M[1]:
        raise CliError(f"--lift {in_unit(lift, args.lift, 'm')}: expected a lift in "
                       f"({in_unit(_MODEL_LIFT_M[0], args.lift, 'm')}, {in_unit(_MODEL_LIFT_M[1], args.lift, 'm')}] "
                       f"(the joint's workspace: {lim.lift_min_m*1e3:g}..{lim.lift_max_m*1e3:g} mm, limits.lift)",
                       option="--lift")
    pose = Pose(args.roll, args.pitch, args.yaw, lift)
    res = solve_statics(model, pose)
    verdict = check_tensions(res, lim.tension_floor_n, lim.tension_ceiling_n, lim.max_condition)
    reasons = []
    box = workspace_violation(pose, lim)
    if box is not None:
        reasons.append(box.message)
    if not verdict.ok:
        reasons.append(verdict.reason)
    stab = stability(model, pose, res.tensions_n) if math.isfinite(res.condition) else None
    if stab is not None and not stab.stable:
        reasons.append("elastic equilibrium not stable (stiffness not positive definite)")
    feasible = not reasons
    tm, tb, tr, _ = paper_from_pose(pose)
    scales = drive_scales(cfg)
    rest = [rest_length_m(L, T, ea) for L, T, ea in zip(res.lengths_m, res.tensions_n, model.axial_rigidity_n)]
    motor_angle = [s.motor_angle_from_length(L0) for s, L0 in zip(scales, rest)]
    motor_torque = [s.torque_from_tension(T) for s, T in zip(scales, res.tensions_n)]
    out = {
        "roll_rad": pose.roll_rad, "pitch_rad": pose.pitch_rad, "yaw_rad": pose.yaw_rad,
        "lift_m": lift, "lift_source": lift_note,
        "theta_m_rad": tm, "theta_b_rad": tb, "theta_r_rad": tr,
        "lengths_m": list(res.lengths_m), "rest_lengths_m": rest,
        "tensions_n": list(res.tensions_n), "spring_force_n": res.spring_force_n,
        "motor_angles_rad": motor_angle, "motor_torques_nm": motor_torque,
        "payload_kg": payload.mass_kg, "condition": res.condition,
        "stable": None if stab is None else stab.stable,
        "feasible": feasible, "reasons": reasons,
    }
    if args.json:
        out["ok"] = feasible
        if not feasible:
            out["error"] = {"code": "refused", "message": "not feasible: " + "; ".join(reasons)}
        print(json.dumps(out))
    else:
        print(text.ik_text(out, [c.name for c in cfg.joint.cables], lim))
    return EXIT_OK if feasible else EXIT_FAILED


def _check_model_range(args) -> None:
    """Refuse an offline pose outside the model's own range, naming the option and the range
    in the unit the user wrote (inside it, the joint's limits make a pose infeasible)."""
    for opt, v, bound in (("--roll", args.roll, _MODEL_TILT_RAD), ("--pitch", args.pitch, _MODEL_TILT_RAD),
                          ("--yaw", args.yaw, _MODEL_YAW_RAD)):
        if not -bound <= v <= bound:
            raise CliError(f"{opt} {in_unit(v, v, 'rad')}: expected {in_unit(-bound, v, 'rad')}.."
                           f"{in_unit(bound, v, 'rad')} (the model's range; the joint's limits are narrower: "
                           f"`cdpsctl ik --help`)", option=opt)
    if math.hypot(args.roll, args.pitch) > _MODEL_TILT_RAD:
        tilt = math.hypot(args.roll, args.pitch)
        raise CliError(f"--roll/--pitch: tilt hypot(roll, pitch) = {in_unit(tilt, args.roll, 'rad')} "
                       f"beyond the model's {in_unit(_MODEL_TILT_RAD, args.roll, 'rad')}", option="--roll")


def _print_refusal(args, text: str) -> int:
    if args.json:
        print(json.dumps({"ok": False, "feasible": False, "reasons": [text],
                          "error": {"code": "refused", "message": text}}))
    else:
        print(f"verdict   NOT FEASIBLE: {text}")
    return EXIT_FAILED


# ----------------------------------------------------------------------------- fk
def _lengths(text: str) -> list[float]:
    parts = [p for p in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(
            "expected four comma-separated lengths with units (e.g. 144.7mm,144.7mm,144.7mm,144.7mm), "
            f"got {len(parts)} value{'s' if len(parts) != 1 else ''}")
    out = []
    for i, p in enumerate(parts):
        try:
            v = parse_quantity(p, "length")
        except UnitError as e:
            raise argparse.ArgumentTypeError(f"cable {i + 1}: {e}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"cable {i + 1}: {p!r}: expected a length > 0 mm")
        out.append(v)
    return out


def _fk(args) -> int:
    cfg = _load(args)
    model = model_from_joint(cfg.joint)
    try:
        r = forward_kinematics(model.geo, args.lengths)
    except FKError as e:
        return report("fk", {"code": "failed", "message": f"no pose for these lengths: {e}"}, args.json)
    p = r.pose
    if args.json:
        print(json.dumps({"ok": True, "roll_rad": p.roll_rad, "pitch_rad": p.pitch_rad,
                          "yaw_rad": p.yaw_rad, "lift_m": p.lift_m,
                          "residual_m": r.residual_m, "iterations": r.iterations}))
    else:
        print(text.fk_text(p, r.residual_m, r.iterations))
    return EXIT_OK


# ----------------------------------------------------------------------------- workspace
def _workspace(args) -> int:
    from controller.control.workspace import REASONS, feasibility_map

    cfg = _load(args)
    model = model_from_joint(cfg.joint)
    if args.grid < 5 or args.grid > 401:
        raise CliError(f"--grid {args.grid}: expected 5..401 points per axis", option="--grid")
    if not -_MODEL_YAW_RAD <= args.yaw <= _MODEL_YAW_RAD:
        raise CliError(f"--yaw {in_unit(args.yaw, args.yaw, 'rad')}: expected "
                       f"{in_unit(-_MODEL_YAW_RAD, args.yaw, 'rad')}"
                       f"..{in_unit(_MODEL_YAW_RAD, args.yaw, 'rad')}", option="--yaw")
    if args.lift is not None and not _MODEL_LIFT_M[0] < args.lift <= _MODEL_LIFT_M[1]:
        raise CliError(f"--lift {in_unit(args.lift, args.lift, 'm')}: expected a lift in (0, 1000] mm", option="--lift")
    if args.plot:
        from controller.cli.plots import PlotError, check_image_path
        try:
            check_image_path(args.plot, "--plot")
        except PlotError as e:
            raise CliError(str(e), option="--plot") from None
    wm = feasibility_map(model, cfg.limits, yaw_rad=args.yaw,
                         lift_m=args.lift, n=args.grid,
                         pretension_n=cfg.joint.pretension_n if args.auto_lift else None)
    counts = {REASONS[c]: 0 for c in range(len(REASONS))}
    for row in wm.code:
        for c in row:
            counts[REASONS[c]] += 1
    if args.plot:
        from controller.cli.plots import PlotError, plot_workspace  # matplotlib only when drawing
        try:
            plot_workspace(wm, cfg, args.plot)
        except PlotError as e:
            raise CliError(str(e), code="failed", option="--plot") from None
    if args.json:
        print(json.dumps({"ok": True, "yaw_rad": wm.yaw_rad, "auto_lift": wm.auto_lift,
                          "feasible_fraction": wm.feasible_fraction, "counts": counts,
                          "plot": args.plot}))
    else:
        lift_text = "auto-lift" if args.auto_lift else f"lift {(args.lift or cfg.joint.home_lift_m)*1e3:g} mm"
        print(text.workspace_text(args.yaw, lift_text, wm.feasible_fraction, args.grid, counts, args.plot))
    return EXIT_OK


# ----------------------------------------------------------------------------- parser
def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="configuration file (default: $CDPS_CONFIG, "
                   "else /etc/cdps/joint.yaml, else the packaged default)")
    p.add_argument("--json", action="store_true", help="print one JSON object (SI keys); errors too")


def _protocol() -> int:
    from controller.service.api import PROTOCOL_VERSION
    return PROTOCOL_VERSION


def build_parser(cfg=None) -> argparse.ArgumentParser:
    """cdpsctl's parser; ``cfg`` (a Config, optional) puts its ranges into the help texts."""
    ranges = helptext.ranges_text(cfg)
    ap = _Parser(prog="cdpsctl", description="Command line of the CDPS wrist joint controller: offline model "
                 "commands (ik, fk, workspace, plot, urdf) and the commands of the daemon cdpsd.",
                 epilog=helptext.epilog(helptext.UNITS_TEXT, ranges, online=True))
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging (and a traceback on an internal error)")
    add_version_option(ap, "cdpsctl", protocol=_protocol())
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    ang, length = quantity("angle"), quantity("length")

    p = sub.add_parser("ik", help="inverse kinematics + statics of one pose (offline)",
                       description="Cable lengths, tensions and motor set-points of one pose, and whether the "
                       "joint may go there (workspace, tensions, stability). Offline: no daemon.",
                       epilog=helptext.epilog(ranges))
    p.add_argument("--roll", type=ang, default=0.0, help="roll, e.g. 5deg, 0.1rad (default 0)")
    p.add_argument("--pitch", type=ang, default=0.0, help="pitch, e.g. -3deg (default 0)")
    p.add_argument("--yaw", type=ang, default=0.0, help="yaw, e.g. 10deg (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lift", type=length, help="d2, e.g. 50mm (default: home lift)")
    g.add_argument("--auto-lift", action="store_true", help="lift that keeps min tension at the pretension")
    p.add_argument("--payload", type=quantity("mass"), help="payload mass, e.g. 0.5kg (default: configured)")
    p.add_argument("--payload-com", type=length, help="payload centre of mass above o along the shaft, e.g. 20mm")
    _common(p)
    p.set_defaults(func=_ik)

    p = sub.add_parser("fk", help="forward kinematics: four cable lengths -> pose (offline)",
                       description="The pose whose cable lengths are the four given ones. Offline: no daemon.",
                       epilog=helptext.epilog())
    p.add_argument("--lengths", type=_lengths, required=True, metavar="L1,L2,L3,L4",
                   help="e.g. 144.7mm,144.7mm,144.7mm,144.7mm")
    _common(p)
    p.set_defaults(func=_fk)

    p = sub.add_parser("workspace", help="feasibility map over roll/pitch (offline)",
                       description="Which roll/pitch poses are feasible at one yaw and lift, and why the others "
                       "are not; optionally drawn as an image. Offline: no daemon.",
                       epilog=helptext.epilog(ranges))
    p.add_argument("--yaw", type=ang, default=0.0, help="yaw of the map, e.g. 10deg (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lift", type=length, help="lift of the map, e.g. 50mm (default: home lift)")
    g.add_argument("--auto-lift", action="store_true", help="each pose at the lift that keeps the pretension")
    p.add_argument("--grid", type=int, default=41, help="points per axis (5..401, default 41)")
    p.add_argument("--plot", metavar="IMAGE", help="write the map as an image (.png, .svg, .pdf, ...)")
    _common(p)
    p.set_defaults(func=_workspace)

    from controller.service.ros.cli import register as register_ros  # urdf, mcap
    register_ros(sub, epilog=helptext.epilog())

    from controller.cli import online  # status, move, ... (the daemon's commands)
    online.register(sub, ranges=ranges)
    from controller.cli.calibrate import register as register_calibrate
    register_calibrate(sub)

    p = sub.add_parser("completion", help="print a shell completion script (bash or zsh)",
                       description="Print the completion script of cdpsctl for a shell, generated from this "
                       "parser: `cdpsctl completion bash > /etc/bash_completion.d/cdpsctl`, or "
                       "`eval \"$(cdpsctl completion zsh)\"` in ~/.zshrc.", epilog=helptext.epilog())
    p.add_argument("shell", choices=("bash", "zsh"), help="the shell")
    p.set_defaults(func=lambda a, _ap=ap: _completion(a, _ap))
    return ap


def _completion(args, ap) -> int:
    from controller.cli.completion import bash_script, zsh_script
    sys.stdout.write(bash_script(ap) if args.shell == "bash" else zsh_script(ap))
    return EXIT_OK


_NEG_VALUE = re.compile(r"^-(\d|\.\d)")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """Let ``--roll -3deg`` mean ``--roll=-3deg`` (argparse would take -3deg for an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if (a.startswith("--") and "=" not in a and i + 1 < len(argv)
                and _NEG_VALUE.match(argv[i + 1])):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _command_name(argv: Sequence[str]) -> str:
    """The command (``sim inject``) the arguments name, for messages before parsing ended."""
    words = [a for a in argv if not a.startswith("-")]
    if words[:1] == ["sim"] and len(words) > 1:
        return f"sim {words[1]}"
    return words[0] if words else ""


def main(argv: Sequence[str] | None = None) -> int:
    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    as_json = "--json" in argv
    want_help = any(a in ("-h", "--help") for a in argv)
    ap = build_parser(helptext.config_for_help(argv) if want_help else None)
    try:
        args = ap.parse_args(argv)
    except _UsageError as e:
        if not as_json:
            sys.stderr.write(e.usage)
        name = e.prog[len("cdpsctl "):] if e.prog.startswith("cdpsctl ") else _command_name(argv)
        return report(name or "", {"code": "invalid", "message": e.message, "usage": e.usage.strip()}, as_json)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    name = args.command if args.command != "sim" else f"sim {args.sim_command}"
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        return report(name, e.error(), as_json)
    except RosCliError as e:
        return report(name, error_object("invalid", e.message, option=e.option), as_json)
    except BrokenPipeError:  # pragma: no cover
        return EXIT_OK
    except KeyboardInterrupt:
        return EXIT_FAILED
    except Exception as e:  # a bug, not the user's input: say so without a traceback unless -v
        if args.verbose:
            logging.getLogger("cdpsctl").exception("internal error")
        return report(name, {"code": "internal", "message": f"internal error ({type(e).__name__}: {e}); "
                             f"run with -v for the traceback and report it"}, as_json)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
