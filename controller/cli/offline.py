"""cdpsctl: the command line. Offline model commands (ik, fk, workspace) live here; the
daemon commands (status, move, ...) are registered from controller.cli.online.

Units are parsed here (``5deg``, ``50mm``, ``0.5kg``) and printed here; everything passed
inward is SI. Exit codes: 0 success, 1 computed but refused/infeasible, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
from typing import Sequence

from controller.config import Config, ConfigError, Payload, load_config
from controller.model.kinematics import FKError, Pose, forward_kinematics, paper_from_pose
from controller.model.joint import model_from_joint
from controller.model.statics import PretensionError, auto_lift, check_tensions, solve_statics, stability
from controller.units import UnitError, parse_quantity, quantity_type

__all__ = ["main", "build_parser", "CliError"]

EXIT_OK, EXIT_REFUSED, EXIT_USAGE = 0, 1, 2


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
        return load_config(args.config)
    except ConfigError as e:
        raise CliError(f"bad configuration {args.config or 'config/joint.yaml'}: {e}") from None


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
    if pose.tilt_rad > lim.max_tilt_rad + 1e-12:
        reasons.append(f"tilt {math.degrees(pose.tilt_rad):.2f} deg exceeds limits.max_tilt "
                       f"{math.degrees(lim.max_tilt_rad):.2f} deg")
    if not lim.yaw_min_rad <= pose.yaw_rad <= lim.yaw_max_rad:
        reasons.append(f"yaw {math.degrees(pose.yaw_rad):.2f} deg outside limits.yaw "
                       f"[{math.degrees(lim.yaw_min_rad):g}, {math.degrees(lim.yaw_max_rad):g}] deg")
    if not lim.lift_min_m - 1e-12 <= lift <= lim.lift_max_m + 1e-12:
        reasons.append(f"lift {lift*1e3:.2f} mm outside limits.lift "
                       f"[{lim.lift_min_m*1e3:g}, {lim.lift_max_m*1e3:g}] mm")
    if not verdict.ok:
        reasons.append(verdict.reason)
    stab = stability(model, pose, res.tensions_n) if math.isfinite(res.condition) else None
    if stab is not None and not stab.stable:
        reasons.append("elastic equilibrium not stable (stiffness not positive definite)")
    feasible = not reasons
    tm, tb, tr, d2 = paper_from_pose(pose)
    drives = cfg.drives.nodes
    rest = [L / (1.0 + T / ea) for L, T, ea in zip(res.lengths_m, res.tensions_n, model.axial_rigidity_n)]
    motor_angle = [d.direction * (L0 - d.zero_length_m) / d.drum_radius_m * d.gear_ratio
                   for d, L0 in zip(drives, rest)]
    motor_torque = [T * d.drum_radius_m / d.gear_ratio for d, T in zip(drives, res.tensions_n)]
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
        d = math.degrees
        print(f"pose      roll {d(pose.roll_rad):8.3f} deg   pitch {d(pose.pitch_rad):8.3f} deg   "
              f"yaw {d(pose.yaw_rad):8.3f} deg   lift {lift*1e3:7.3f} mm ({lift_note})")
        print(f"paper     theta_m {d(tm):8.3f} deg  theta_b {d(tb):8.3f} deg  "
              f"theta_r {d(tr):8.3f} deg  d2 {d2*1e3:7.3f} mm")
        print(f"spring    {res.spring_force_n:8.3f} N (compression)   payload {payload.mass_kg:g} kg   "
              f"condition {res.condition:.3g}")
        print(f"{'cable':>5} {'length mm':>10} {'rest mm':>10} {'tension N':>10} {'motor deg':>10} {'torque N*m':>11}")
        for i in range(4):
            print(f"{cfg.joint.cables[i].name:>5} {res.lengths_m[i]*1e3:10.3f} {rest[i]*1e3:10.3f} "
                  f"{res.tensions_n[i]:10.3f} {d(motor_angle[i]):10.3f} {motor_torque[i]:11.4f}")
        print(f"limits    tension [{lim.tension_floor_n:g}, {lim.tension_ceiling_n:g}] N, "
              f"tilt <= {d(lim.max_tilt_rad):g} deg")
        print("verdict   " + ("FEASIBLE" if feasible else "NOT FEASIBLE: " + "; ".join(reasons)))
    return EXIT_OK if feasible else EXIT_REFUSED


def _print_refusal(args, text: str) -> int:
    if args.json:
        print(json.dumps({"feasible": False, "reasons": [text]}))
    else:
        print(f"verdict   NOT FEASIBLE: {text}")
    return EXIT_REFUSED


# ----------------------------------------------------------------------------- fk
def _lengths(text: str) -> list[float]:
    parts = [p for p in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(
            f"expected four comma-separated lengths with units (e.g. 144.7mm,144.7mm,144.7mm,144.7mm), got {len(parts)}")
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
        return EXIT_REFUSED
    p = r.pose
    if args.json:
        print(json.dumps({"ok": True, "roll_rad": p.roll_rad, "pitch_rad": p.pitch_rad,
                          "yaw_rad": p.yaw_rad, "lift_m": p.lift_m,
                          "residual_m": r.residual_m, "iterations": r.iterations}))
    else:
        d = math.degrees
        print(f"roll {d(p.roll_rad):.4f} deg  pitch {d(p.pitch_rad):.4f} deg  "
              f"yaw {d(p.yaw_rad):.4f} deg  lift {p.lift_m*1e3:.4f} mm  "
              f"(residual {r.residual_m*1e9:.3g} nm, {r.iterations} iterations)")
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
        _plot_workspace(wm, cfg, args.plot)
    if args.json:
        print(json.dumps({"yaw_rad": wm.yaw_rad, "auto_lift": wm.auto_lift,
                          "feasible_fraction": wm.feasible_fraction, "counts": counts,
                          "plot": args.plot}))
    else:
        print(f"workspace at yaw {math.degrees(args.yaw):g} deg, "
              f"{'auto-lift' if args.auto_lift else f'lift {(args.lift or cfg.joint.home_lift_m)*1e3:g} mm'}: "
              f"{wm.feasible_fraction*100:.1f} % of a {args.grid}x{args.grid} grid feasible")
        for k, v in counts.items():
            if v:
                print(f"  {k:24s} {v}")
        if args.plot:
            print(f"plot written to {args.plot}")
    return EXIT_OK


def _plot_workspace(wm, cfg: Config, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import ListedColormap

    from controller.control.workspace import REASONS

    code = np.array(wm.code)
    deg = np.degrees(np.array(wm.roll_rad))
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2))
    colors = ["#2ca02c", "#d9d9d9", "#bdbdbd", "#9e9ac8", "#fdae6b", "#e377c2", "#1f77b4", "#d62728"]
    ax = axes[0]
    ax.pcolormesh(deg, deg, code, cmap=ListedColormap(colors), vmin=-0.5, vmax=len(REASONS) - 0.5,
                  shading="nearest")
    t = np.linspace(0, 2 * np.pi, 200)
    r = math.degrees(cfg.limits.max_tilt_rad)
    ax.plot(r * np.cos(t), r * np.sin(t), "k--", lw=1, label=f"max tilt {r:g} deg")
    for c in sorted(set(code.ravel().tolist())):
        ax.plot([], [], "s", color=colors[c], label=REASONS[c])
    ax.set_xlabel("roll (deg)")
    ax.set_ylabel("pitch (deg)")
    ax.set_aspect("equal")
    ax.set_title(f"feasibility, yaw {math.degrees(wm.yaw_rad):g} deg, "
                 f"{'auto-lift' if wm.auto_lift else 'fixed lift'}")
    ax.legend(loc="upper right", fontsize=7)
    panels = [(axes[1], np.array(wm.min_tension_n), "min cable tension (N)",
               [cfg.limits.tension_floor_n, cfg.joint.pretension_n]),
              (axes[2], np.array(wm.max_tension_n), "max cable tension (N)",
               [cfg.limits.tension_ceiling_n])]
    for ax, val, label, levels in panels:
        finite = val[np.isfinite(val)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if hi - lo < 1e-3:  # auto-lift holds min tension constant: show a readable band
            lo, hi = lo - 1.0, hi + 1.0
        m = ax.pcolormesh(deg, deg, val, shading="nearest", cmap="viridis", vmin=lo, vmax=hi)
        lv = [x for x in levels if lo < x < hi]
        if lv:
            ax.contour(deg, deg, val, levels=lv, colors="r", linewidths=1)
        ax.plot(r * np.cos(t), r * np.sin(t), "k--", lw=1)
        fig.colorbar(m, ax=ax, label=label)
        ax.set_xlabel("roll (deg)")
        ax.set_ylabel("pitch (deg)")
        ax.set_aspect("equal")
        ax.set_title(label + ("; red: " + ", ".join(f"{x:g} N" for x in lv) if lv else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- parser
def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="configuration file (default config/joint.yaml)")
    p.add_argument("--json", action="store_true", help="print one JSON object (SI keys)")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="cdpsctl", description="Command line of the CDPS wrist joint controller.")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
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
