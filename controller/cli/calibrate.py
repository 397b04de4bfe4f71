"""``cdpsctl calibrate``: run the excitation through cdpsd as ordinary moves, fit, apply.

The excitation (controller.control.calibration.default_plan, or ``--plan FILE``) is a list of
static poses, each reached twice: from above in lift (every cable wound in last) and from below
(paid out), so hole friction separates from load. Every move is planned and validated by the
daemon like any other; a refused pose is skipped and reported. After each arrival the joint
settles, then status samples are averaged: measured tensions, and the rest lengths the drives
hold (the commanded ones: the servo's integrator holds them exactly at rest).

The daemon runs it all inside a calibration session (the pretension too, which calibrate runs
itself unless the joint is READY): controller.control.commands.CALIBRATION_SESSION_RULE.

``--apply`` writes the calibration file (controller.calibration_file) that cdpsd applies at
its next start; ``--show`` prints it; ``--revert`` removes it.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import yaml

from controller.control.calibration import Sample, anchor_misfit_m, approach_signs, default_plan, fit, param_specs
from controller.model.kinematics import Pose
from controller.service.codes import EXIT_OK
from controller.units import pose_text

__all__ = ["register", "run_excitation", "settle", "ClientPort", "read_plan", "calibrate"]

SETTLE_RATE_N_S = 1.0   # at rest: every tension changes by less than this (the servo settles in ~0.5-1 s)
SETTLE_TIMEOUT_S = 0.8  # the sweeps are sampled past SKIP_M into their cruise, where the capstan is on its
                        # bound whatever the start: a longer wait bought nothing but time (24 waits a run)
SWEEP_SPEED = 0.25      # of the lift velocity limit: slow enough to be quasi-static, fast enough
                        # that the motors run beyond their friction's linear zone
WINDOWS = 4             # averaged samples per sweep
SKIP_M = 1.0e-3         # lift after the cruise begins before sampling
DEFAULT_POSES = 12
SESSION_TIMEOUT_S = 900.0   # the daemon closes a forgotten calibration session after this
PRETENSION_TIMEOUT_S = 120.0


class ClientPort:
    """The excitation's view of cdpsd through the socket API (controller.service.client)."""

    def __init__(self, client, sleep: Callable[[float], None] = time.sleep):
        self.c, self.sleep = client, sleep

    def move(self, pose: Sequence[float], speed: float = 1.0,
             on_status: Callable[[dict], None] | None = None) -> str | None:
        """Move to ``pose`` (absolute, every axis) and wait; None on arrival, else why not.
        ``on_status``: called with every status polled while the move runs."""
        from controller.service.client import CommandFailed
        try:
            res = self.c.call("move", {"roll_rad": pose[0], "pitch_rad": pose[1], "yaw_rad": pose[2],
                                       "lift_m": pose[3], "speed": speed})
        except CommandFailed as e:
            return e.message
        mid = res.get("move_id")
        deadline = time.monotonic() + float(res.get("duration_s") or 0.0) + 10.0
        while time.monotonic() < deadline:
            st = self.c.call("status")
            mv = st.get("move") or {}
            if st.get("state") == "FAULT":
                return f"fault: {(st.get('active_fault') or {}).get('cause')}"
            if mv.get("id") == mid and not mv.get("active"):
                return None if mv.get("result") == "arrived" else f"move {mv.get('result')}"
            if on_status is not None and mv.get("id") == mid:
                on_status(st)
            self.sleep(0.0 if on_status is not None else 0.02)
        return "the move did not finish in time"

    def status(self) -> dict:
        return self.c.call("status")

    def wait(self, seconds: float) -> None:
        self.sleep(seconds)

    def session(self, active: bool, timeout_s: float = SESSION_TIMEOUT_S) -> None:
        """Open or close the daemon's calibration session (CALIBRATION_SESSION_RULE)."""
        self.c.call("calibration", {"active": active, "timeout_s": timeout_s})

    def pretension(self) -> str | None:
        """Run the pretension procedure; None when done, else why not."""
        from controller.service.client import CommandFailed
        try:
            self.c.call("pretension", {}, timeout_s=PRETENSION_TIMEOUT_S)
        except CommandFailed as e:
            return e.message
        return None


def settle(port, *, rate_n_per_s: float = SETTLE_RATE_N_S, window_s: float = 0.1,
           timeout_s: float = SETTLE_TIMEOUT_S) -> float:
    """Wait until every measured tension changes by less than ``rate_n_per_s`` over
    ``window_s`` (the servo and the structure have come to rest); the time waited (s)."""
    last = port.status()["tensions_measured_n"]
    waited = 0.0
    while waited < timeout_s:
        port.wait(window_s)
        waited += window_s
        now = port.status()["tensions_measured_n"]
        if max(abs(a - b) for a, b in zip(now, last)) <= rate_n_per_s * window_s:
            break
        last = now
    return waited


def _windows(rows: list[dict], n: int, skip_m: float) -> list[Sample]:
    """Cruise samples of one sweep averaged in ``n`` windows: kept are the statuses at the
    sweep's cruise speed, past ``skip_m`` of lift from where the cruise began (the capstan
    reaches its bound and the servo its steady lag there)."""
    if not rows:
        return []
    vmax = max(abs(r["velocity_planned"][3]) for r in rows)
    cruise = [r for r in rows if abs(r["velocity_planned"][3]) >= 0.98 * vmax
              and None not in r["rest_lengths_measured_m"]]
    if len(cruise) < 2 * n:
        return []
    z0 = cruise[0]["pose_planned"]["lift_m"]
    cruise = [r for r in cruise if abs(r["pose_planned"]["lift_m"] - z0) >= skip_m]
    if len(cruise) < 2 * n:
        return []
    first, last = cruise[0]["rest_lengths_measured_m"], cruise[-1]["rest_lengths_measured_m"]
    signs = approach_signs(first, last)
    if 0 in signs:
        return []
    out = []
    for w in np.array_split(np.arange(len(cruise)), n):
        sel = [cruise[k] for k in w]
        pose = [float(np.mean([r["pose_planned"][a] for r in sel])) for a in _AXES]
        rest = [float(np.mean([r["rest_lengths_measured_m"][i] for r in sel])) for i in range(4)]
        ten = [float(np.mean([r["tensions_measured_n"][i] for r in sel])) for i in range(4)]
        out.append(Sample(tuple(pose), tuple(rest), tuple(ten), signs, True))  # type: ignore[arg-type]
    return out


_AXES = ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")


def run_excitation(port, plan: Sequence[tuple[Pose, Pose, Pose]], *, sweep_speed: float = SWEEP_SPEED,
                   windows: int = WINDOWS, skip_m: float = SKIP_M, log: Callable[[str], None] | None = None):
    """Sweep every pose of ``plan`` in lift, from below to above (every cable paid out) and
    back (wound in), at a slow constant speed, and sample on the way: with the drums turning
    the hole friction sits on its bound of known sign; a drum at rest may hold any tension
    inside the friction band (its final few micrometres of servo settling decide), so static
    samples do not separate friction from load. (samples, refused) where refused lists
    {"pose", "reason"} of the poses the daemon did not reach."""
    out: list[Sample] = []
    refused: list[dict] = []
    for k, (target, above, below) in enumerate(plan):
        why = port.move(below)
        got: list[Sample] = []
        for b in (above, below):
            if why is not None:
                break
            settle(port)
            rows: list[dict] = []
            why = port.move(b, sweep_speed, rows.append)
            got += _windows(rows, windows, skip_m)
        if why is not None:
            refused.append({"pose": list(target), "reason": why})
            if log:
                log(f"pose {k + 1}: skipped ({why})")
            continue
        out += got
        if log:
            log(f"pose {k + 1}/{len(plan)} measured ({len(got)} samples)")
    return out, refused


def read_plan(path: str, approach_m: float = 0.003) -> list[tuple[Pose, Pose, Pose]]:
    """A plan file: YAML list of poses {roll, pitch, yaw, lift} with units ('5 deg', '48 mm')."""
    from controller.units import UnitError, parse_quantity
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise ValueError(f"--plan {path}: cannot read ({e})") from None
    if not isinstance(data, list) or not data:
        raise ValueError(f"--plan {path}: expected a non-empty list of poses {{roll, pitch, yaw, lift}}")
    out = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or set(item) - {"roll", "pitch", "yaw", "lift"} or "lift" not in item:
            raise ValueError(f"--plan {path}: pose {i + 1}: keys roll, pitch, yaw (angles) and lift (a length)")
        try:
            v = [parse_quantity(item.get(k, "0 deg"), "angle") for k in ("roll", "pitch", "yaw")]
            lift = parse_quantity(item["lift"], "length")
        except UnitError as e:
            raise ValueError(f"--plan {path}: pose {i + 1}: {e}") from None
        out.append((Pose(*v, lift), Pose(*v, lift + approach_m), Pose(*v, lift - approach_m)))
    return out


def _base_offsets(cfg) -> dict[str, float]:
    """Offsets and biases already applied (a new fit measures relative to them)."""
    a = cfg.calibration.applied
    if a is None:
        return {}
    return {n: v for n, v in a["parameters"].items() if n.startswith(("zero_offset", "tension_bias"))}


def calibrate(port, cfg, *, plan, log=None, per_cable_ea: bool = True, pretension: bool = False) -> dict:
    """Excitation + fit on the calibrated-or-not ``cfg`` the daemon runs: the JSON report
    (parameters in absolute terms, relative to the configuration file). The excitation (and
    the pretension first, with ``pretension``) runs inside a calibration session of the daemon
    (CALIBRATION_SESSION_RULE), closed again whatever happens."""
    from controller.config import model_from_joint
    t0 = time.monotonic()
    model = model_from_joint(cfg.joint)
    t_pre = 0.0
    port.session(True)
    try:
        if pretension:
            if log:
                log("pretension (inside the calibration session)")
            why = port.pretension()
            if why is not None:
                raise RuntimeError(f"pretension failed: {why}")
        t_pre, t0 = time.monotonic() - t0, time.monotonic()   # the excitation's time excludes the pretension
        # the fixture homing's sample (a known pose) when the joint was homed so in this run
        anchor = (port.status().get("homing") or {}).get("fixture_sample")
        samples, refused = run_excitation(port, plan, log=log)
    finally:
        port.session(False)
    t1 = time.monotonic()
    if len(samples) < 4:
        raise RuntimeError(f"only {len(samples)} poses measured ({len(refused)} refused): too few to fit")
    res = fit(model, samples, specs=param_specs(model, per_cable_ea=per_cable_ea),
              pretension_n=cfg.joint.pretension_n,
              known={"routing_length": (cfg.calibration.routing_length_m, "calibration.routing_length")},
              anchor=anchor)
    summary = res.summary()
    if anchor:
        summary["anchor"] = {"method": anchor.get("method"), "pose": anchor["pose"],
                             "misfit_after_m": anchor_misfit_m(model, res.values, anchor,
                                                               cfg.joint.pretension_n).tolist(),
                             # the span rest lengths at the fixture as this calibration knows them
                             # (what the drives read there + the zero offsets): a fixture homing on
                             # the calibrated joint takes these (controller.runtime.homing_ops)
                             "fixture_rest_m": [anchor["rest_m"][i] + res.values[f"zero_offset_{i + 1}"]
                                                for i in range(4)]}
    base = _base_offsets(cfg)
    for p in summary["parameters"]:
        if p["name"] in base:
            p["value"] += base[p["name"]]
            p["prior"] += base[p["name"]]
    summary.update(poses={"count": len(plan), "measured": len(plan) - len(refused),
                          "samples": len(samples), "refused": refused},
                   runtime_s={"pretension": t_pre, "excitation": t1 - t0, "fit": time.monotonic() - t1})
    summary["samples"] = [s.to_dict() for s in samples]
    return summary


# ----------------------------------------------------------------------------- CLI
def _cal_path(cfg) -> Path | None:
    return None if cfg.calibration.file is None else Path(cfg.calibration.file)


def _body(args) -> int:
    """Every outcome through the one error shape and exit code contract (controller.cli.errors:
    a CliError is reported by cdpsctl's main, or by online._run inside the daemon session)."""
    from controller.calibration_file import calibration_document, load_applied, read_calibration, write_calibration
    from controller.cli.errors import CliError
    from controller.cli.online import _run
    from controller.config import ConfigError, load_config_from
    try:
        cfg = load_config_from(args.config)
    except ConfigError as e:
        raise CliError(f"bad configuration: {e}", option="--config") from None
    path = _cal_path(cfg)
    if args.show or args.revert:
        if path is None or not path.exists():
            _emit(args, {"calibration": None, "file": None if path is None else str(path)},
                  "no calibration file" + (f" ({path})" if path else " (calibration.file: none)"))
            return EXIT_OK
        if args.revert:
            try:
                path.rename(path.with_name(path.name + ".reverted"))
            except OSError as e:
                raise CliError(f"--revert: cannot rename {path} ({e.strerror})", code="failed",
                               option="--revert") from None
            _emit(args, {"reverted": str(path)}, f"calibration {path} removed (kept as "
                  f"{path.name}.reverted); restart cdpsd to run on the configuration alone")
            return EXIT_OK
        try:
            doc = read_calibration(path)
        except ConfigError as e:
            raise CliError(f"--show: {e}", option="--show") from None
        _emit(args, {k: doc[k] for k in doc if k != "samples"}, _show_text(path, doc))
        return EXIT_OK
    if args.apply and path is None:
        raise CliError("--apply: the configuration has no calibration file (calibration.file: none); set "
                       "calibration.file to write one", option="--apply")
    try:
        cfg = load_applied(cfg)
    except ConfigError as e:
        raise CliError(f"the applied calibration is refused: {e} (`cdpsctl calibrate --revert` removes it)",
                       option="--config") from None
    try:
        plan = read_plan(args.plan) if args.plan else None
    except ValueError as e:
        raise CliError(str(e), option="--plan") from None
    from controller.config import model_from_joint
    if plan is None:
        lim = cfg.limits
        plan = default_plan(model_from_joint(cfg.joint), args.poses, pretension_n=cfg.joint.pretension_n,
                            lift_min_m=lim.lift_min_m, lift_max_m=lim.lift_max_m)

    def body(c, a) -> int:
        st = c.call("status")
        state = st.get("state")
        if state not in ("READY", "DISABLED", "HOLDING"):
            hint = ("`cdpsctl reset`, then `cdpsctl calibrate` (it pretensions the joint itself, inside its "
                    "calibration session)" if state == "FAULT" else "wait until it is READY or DISABLED")
            raise CliError(f"calibrate refused in {state}: {hint}", code="refused")
        log = None if a.json else (lambda s: print(s, flush=True))
        try:
            report = calibrate(ClientPort(c), cfg, plan=plan, log=log, per_cable_ea=not a.common_ea,
                               pretension=not (state == "READY" and st.get("pretensioned")))
        except RuntimeError as e:
            raise CliError(f"calibrate failed: {e}", code="failed") from None
        if a.apply:
            doc = calibration_document(cfg, report, report["samples"], {"poses": len(plan)})
            try:
                write_calibration(path, doc)
            except OSError as e:
                raise CliError(f"--apply: cannot write {path} ({e.strerror})", code="failed",
                               option="--apply") from None
            report["applied"] = str(path)
        out = {k: v for k, v in report.items() if k != "samples" or a.json}
        _emit(a, out, _report_text(report))
        return EXIT_OK
    return _run(args, body)


def _emit(args, obj: dict, text: str) -> None:
    if args.json:
        from controller.service import api
        print(json.dumps(api.jsonable({"ok": True, "result": obj})), flush=True)
    else:
        print(text)


def _show_text(path, doc) -> str:
    lines = [f"calibration {path} ({doc.get('date')})"]
    for n, p in doc["parameters"].items():
        lines.append(f"  {n:22s} {p['value']:>18s}  sigma {p['sigma'] or '-':>12s}"
                     f"{'  fixed: ' + p.get('reason', '') if p['fixed'] else ''}")
    return "\n".join(lines)


# SI unit of a fitted parameter -> (the unit it is printed in, factor); "1": dimensionless (the
# hole friction coefficient), printed in % so that it carries a unit like every other number
_SHOWN = {"m": ("mm", 1e3), "N/m": ("N/mm", 1e-3), "1": ("%", 100.0)}


def _report_text(r: dict) -> str:
    lines = [f"poses {r['poses']['measured']}/{r['poses']['count']} ({r['poses']['samples']} samples), "
             f"residual before max {r['residual_before_n']['max']:.3f} N rms {r['residual_before_n']['rms']:.3f} N, "
             f"after max {r['residual_after_n']['max']:.3f} N rms {r['residual_after_n']['rms']:.3f} N"]
    for p in r["parameters"]:
        unit, f = _SHOWN.get(p["unit"], (p["unit"], 1.0))
        s = "fixed: " + p["reason"] if p["fixed"] else f"+- {p['sigma'] * f:.4g} {unit}".rstrip()
        lines.append(f"  {p['name']:22s} {p['value'] * f:14.6g} {unit:4s} {s}")
    for x in r["poses"]["refused"]:
        lines.append(f"  skipped pose {pose_text(x['pose'])}: {x['reason']}")
    if r.get("applied"):
        lines.append(f"written to {r['applied']}; restart cdpsd to apply it")
    return "\n".join(lines)


def _poses(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 4 <= n <= 500:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number: 4..500 poses")
    return n


def register(subparsers) -> None:
    from controller.cli.helptext import epilog
    from controller.cli.online import _common
    p = subparsers.add_parser("calibrate", help="identify the joint from its own measurements (daemon)",
                              description="Identify the joint from its own measurements (daemon): visit a plan "
                              "of poses, fit the model, and optionally write the calibration file cdpsd applies "
                              "at start.", epilog=epilog(online=True))
    p.add_argument("--poses", type=_poses, default=DEFAULT_POSES,
                   help=f"poses of the default plan (default {DEFAULT_POSES})")
    p.add_argument("--plan", metavar="FILE", help="YAML list of poses {roll, pitch, yaw, lift} with units")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--apply", action="store_true", help="write the calibration file cdpsd applies at start")
    g.add_argument("--show", action="store_true", help="print the calibration file (offline)")
    g.add_argument("--revert", action="store_true", help="remove the calibration file (offline)")
    p.add_argument("--common-ea", action="store_true", help="one E*A for all cables (default: per cable)")
    _common(p)
    p.set_defaults(func=_body)

