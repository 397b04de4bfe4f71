"""cdpsctl: the command line. Offline model commands (ik, fk, workspace) live here; the
daemon commands (status, move, ...) are registered from controller.cli.online.

Units are parsed here (``5deg``, ``50mm``, ``0.5kg``) and printed by controller.cli.text;
everything passed inward is SI. Exit codes (controller.service.codes): 0 success, 1 computed but
refused/infeasible, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
from collections.abc import Sequence

from controller.cli import text
from controller.config import Config, ConfigError, Payload, drive_scales, load_config_from, model_from_joint
from controller.control.interlocks import workspace_violation
from controller.model.joint import rest_length_m
from controller.model.kinematics import FKError, Pose, forward_kinematics, paper_from_pose
from controller.model.statics import PretensionError, auto_lift, check_tensions, solve_statics, stability
from controller.service.codes import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from controller.units import UnitError, parse_quantity, quantity_type
from controller.version import add_version_option

__all__ = ["main", "build_parser", "CliError"]



class CliError(Exception):
    """Bad command-line input: printed as 'cdpsctl: error: ...', exit 2."""


def quantity(dim: str, *more: str):
    """argparse type: a quantity with a unit of the given dimension(s), returned in SI."""
    return quantity_type(dim, *more)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse hook: usage + message, exit 2
        self.print_usage(sys.stderr)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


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
    if payload.mass_kg < 0:
        raise CliError(f"--payload {payload.mass_kg:g} kg: expected a mass >= 0 kg")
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
    if not lift > 0:
        raise CliError(f"--lift {lift * 1e3:g} mm: expected a lift > 0 mm "
                       f"(workspace {lim.lift_min_m*1e3:g}..{lim.lift_max_m*1e3:g} mm)")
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
        print(json.dumps(out))
    else:
        print(text.ik_text(out, [c.name for c in cfg.joint.cables], lim))
    return EXIT_OK if feasible else EXIT_FAILED


def _print_refusal(args, text: str) -> int:
    if args.json:
        print(json.dumps({"feasible": False, "reasons": [text]}))
    else:
        print(f"verdict   NOT FEASIBLE: {text}")
    return EXIT_FAILED


# ----------------------------------------------------------------------------- fk
def _lengths(text: str) -> list[float]:
    parts = [p for p in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(
            "expected four comma-separated lengths with units (e.g. 144.7mm,144.7mm,144.7mm,144.7mm), "
            f"got {len(parts)}")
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
        if args.json:
            print(json.dumps({"ok": False, "error": str(e)}))
        else:
            print(f"fk: {e}", file=sys.stderr)
        return EXIT_FAILED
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
        raise CliError(f"--grid {args.grid}: expected 5..401 points per axis")
    wm = feasibility_map(model, cfg.limits, yaw_rad=args.yaw,
                         lift_m=args.lift, n=args.grid,
                         pretension_n=cfg.joint.pretension_n if args.auto_lift else None)
    counts = {REASONS[c]: 0 for c in range(len(REASONS))}
    for row in wm.code:
        for c in row:
            counts[REASONS[c]] += 1
    if args.plot:
        from controller.cli.plots import plot_workspace  # matplotlib only when drawing
        plot_workspace(wm, cfg, args.plot)
    if args.json:
        print(json.dumps({"yaw_rad": wm.yaw_rad, "auto_lift": wm.auto_lift,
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
    p.add_argument("--json", action="store_true", help="print one JSON object (SI keys)")


def _protocol() -> int:
    from controller.service.api import PROTOCOL_VERSION
    return PROTOCOL_VERSION


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="cdpsctl", description="Command line of the CDPS wrist joint controller.")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    add_version_option(ap, "cdpsctl", protocol=_protocol())
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    ang, length = quantity("angle"), quantity("length")

    p = sub.add_parser("ik", help="inverse kinematics + statics of one pose (offline)")
    p.add_argument("--roll", type=ang, default=0.0, help="e.g. 5deg, 0.1rad")
    p.add_argument("--pitch", type=ang, default=0.0)
    p.add_argument("--yaw", type=ang, default=0.0)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lift", type=length, help="d2, e.g. 50mm (default: home lift)")
    g.add_argument("--auto-lift", action="store_true", help="lift that keeps min tension at the pretension")
    p.add_argument("--payload", type=quantity("mass"), help="payload mass, e.g. 0.5kg")
    p.add_argument("--payload-com", type=length, help="payload centre of mass above o along the shaft")
    _common(p)
    p.set_defaults(func=_ik)

    p = sub.add_parser("fk", help="forward kinematics: four cable lengths -> pose (offline)")
    p.add_argument("--lengths", type=_lengths, required=True, metavar="L1,L2,L3,L4",
                   help="e.g. 144.7mm,144.7mm,144.7mm,144.7mm")
    _common(p)
    p.set_defaults(func=_fk)

    p = sub.add_parser("workspace", help="feasibility map over roll/pitch (offline)")
    p.add_argument("--yaw", type=ang, default=0.0)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lift", type=length)
    g.add_argument("--auto-lift", action="store_true")
    p.add_argument("--grid", type=int, default=41, help="points per axis (5..401)")
    p.add_argument("--plot", metavar="PNG", help="write the map as a PNG")
    _common(p)
    p.set_defaults(func=_workspace)

    from controller.service.ros.cli import register as register_ros  # urdf, mcap
    register_ros(sub)

    # --- daemon commands hook: controller.cli.online.register(sub) adds status/move/... ---
    try:
        from controller.cli import online as cli_daemon
    except ImportError:  # pragma: no cover - during bring-up only
        cli_daemon = None
    if cli_daemon is not None and hasattr(cli_daemon, "register"):
        cli_daemon.register(sub)
    return ap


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


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        sys.stderr.write(f"cdpsctl {args.command}: error: {e}\n")
        return EXIT_USAGE
    except BrokenPipeError:  # pragma: no cover
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
