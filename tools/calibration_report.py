"""The paper's comparison on the dynamic plant: planned vs measured cable tensions before and
after `cdpsctl calibrate`, on a simulated joint whose truth differs from the configuration.

Runs in process (the controller, the CiA 402 master and the simulated drives on a virtual bus,
on the simulated clock: tests/sim_rig.py), twice on the same truth file:
  before: the configuration alone: pretension, the paper's three sweeps (Figs. 5-7, auto-lift),
          N random feasible poses, a 5 deg roll from home;
  then:   the calibration excitation and fit (controller.cli.calibrate.calibrate, the code
          behind `cdpsctl calibrate`), its file applied on top of the configuration;
  after:  a fresh controller on the calibrated configuration, the same poses.
At each pose (reached, then 1 s of settling) it compares the controller's planned tensions with
the plant's own: the span tension (what acts on the platform, what a load cell on the cable
reads) and the drum tension the drives read (it sits anywhere in the hole-friction band at
rest). The oracle is the plant (drivers/sim, its own truth and equations), never the
controller's model. The 5 deg roll's landing is the plant's pose minus the target.

Prints a table (average and worst relative error, the paper's 7.18 % / 43.7 % as the row to
beat; worst absolute error over the random poses; landing), --json for the figures, --plot
for a PNG. Runtime: the excitation's plant seconds (= wall seconds on `cdpsd --sim`) and the
fit's CPU and wall seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402

from controller.calibration_file import apply_calibration, calibration_document  # noqa: E402
from controller.cli.calibrate import calibrate  # noqa: E402
from controller.config import load_config, model_from_joint  # noqa: E402
from controller.control import commands as C  # noqa: E402
from controller.control.calibration import default_plan  # noqa: E402
from controller.model.kinematics import pose_from_paper  # noqa: E402
from controller.units import UnitError, parse_quantity  # noqa: E402

PAPER = {"average_pct": 7.18, "worst_pct": 43.7}   # the prototype's planned-vs-measured tension error
DEFAULT_TRUTH = ROOT / "tests" / "data" / "truth_calib.yaml"
SWEEP_POINTS = 6
SETTLE_S = 1.0


def sweep_poses(n: int = SWEEP_POINTS) -> dict[str, list[tuple[float, float, float]]]:
    """(roll, pitch, yaw) rad along the paper's three sweeps (lift: auto-lift), n points each."""
    out = {"fig5": [pose_from_paper(2 * math.pi * k / n, math.pi / 30, 0.0, 0.05) for k in range(n)],
           "fig6": [pose_from_paper(0.0, math.pi / 10 * (k + 1) / n, 0.0, 0.05) for k in range(n)],
           "fig7": [pose_from_paper(0.0, 0.0, math.pi / 4 * (k + 1) / n, 0.05) for k in range(n)]}
    return {k: [(p.roll_rad, p.pitch_rad, p.yaw_rad) for p in v] for k, v in out.items()}


def random_poses(cfg, n: int, seed: int) -> list[tuple[float, float, float]]:
    """n attitudes (rad) inside 90 % of the tilt limit, yaw within +-30 deg (lift: auto-lift)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        tilt = cfg.limits.max_tilt_rad * 0.9 * math.sqrt(rng.uniform())
        az = rng.uniform(0.0, 2.0 * math.pi)
        out.append((-tilt * math.sin(az), tilt * math.cos(az), math.radians(30.0) * rng.uniform(-1.0, 1.0)))
    return out


def _move(ctl, attitude, lift=None) -> str | None:
    from sim_rig import wait
    res = wait(ctl, ctl.submit(C.Move(roll_rad=attitude[0], pitch_rad=attitude[1], yaw_rad=attitude[2],
                                      lift_m=lift)), 20000)
    if not res.ok:
        return res.error
    for _ in range(100000):
        st = ctl.status()
        if st.state == "FAULT":
            return f"fault: {st.active_fault}"
        if not st.move.get("active"):
            return None if st.move.get("result") == "arrived" else f"move {st.move.get('result')}"
        ctl.run_cycles(5)
    return "the move did not finish"


def measure(ctl, sim, attitude) -> dict:
    """Reach ``attitude`` (auto-lift), settle, and read the planned and the plant's tensions."""
    why = _move(ctl, attitude)
    if why is not None:
        return {"attitude_rad": list(attitude), "refused": why}
    ctl.run_cycles(round(SETTLE_S * ctl.cfg.control.rate_hz))
    st = ctl.status()
    p = sim.plant.pose
    return {"attitude_rad": list(attitude), "planned_n": [float(x) for x in st.tensions_planned_n],
            "read_n": [float(x) for x in st.tensions_measured_n],
            "span_n": [float(x) for x in sim.plant.span_tensions_n],
            "drum_n": [float(x) for x in sim.plant.tensions_n],
            "plant_pose": [p.roll_rad, p.pitch_rad, p.yaw_rad, p.lift_m],
            "planned_pose": list(st.pose_planned)}


def _errors(rows, key: str) -> dict:
    ok = [r for r in rows if "planned_n" in r]
    if not ok:
        return {"average_pct": None, "worst_pct": None, "worst_n": None, "rms_n": None}
    d = np.array([[m - p for m, p in zip(r[key], r["planned_n"])] for r in ok])
    rel = np.abs(d) / np.array([r["planned_n"] for r in ok])
    return {"average_pct": float(100 * rel.mean()), "worst_pct": float(100 * rel.max()),
            "worst_n": float(np.abs(d).max()), "rms_n": float(np.sqrt((d ** 2).mean()))}


def session(cfg, truth: str, sweeps, poses, *, calibrate_poses: int | None = None, log=print,
            fixture: bool = True) -> dict:
    """One controller on the plant ``truth``: pretension, sweeps, random poses, the 5 deg roll
    (and, with ``calibrate_poses``, the calibration at the end)."""
    from calib_rig import InProcessPort
    from sim_rig import sim_controller, wait
    out: dict = {}
    # a loaded host answers SDOs late: a generous boot timeout (the start-up is not under test)
    with sim_controller(cfg, truth_file=truth, boot_timeout_s=15.0) as (ctl, sim, _master, c):
        if fixture:
            # the simulated joint starts at the home pose: fixture homing (the integrator's path;
            # its truth file moves the drives' zero)
            res = wait(ctl, ctl.submit(C.Home(fixture=True)), 20000)
            if not res.ok:
                raise RuntimeError(f"fixture homing failed: {res.error}")
            out["homed_at_plant_pose"] = list(sim.plant.pose)
        res = wait(ctl, ctl.submit(C.Pretension()), 400000)
        if not res.ok:
            raise RuntimeError(f"pretension failed: {res.error}")
        out["sweeps"] = {k: [measure(ctl, sim, a) for a in v] for k, v in sweeps.items()}
        out["random"] = [measure(ctl, sim, a) for a in poses]
        log(f"  {len(poses)} random poses measured")
        _move(ctl, (0.0, 0.0, 0.0))
        ctl.run_cycles(round(SETTLE_S * c.control.rate_hz))
        land = measure(ctl, sim, (math.radians(5.0), 0.0, 0.0))
        out["landing_deg"] = (None if "plant_pose" not in land else
                              [math.degrees(a - b) for a, b in zip(land["plant_pose"][:3], (math.radians(5.0), 0, 0))])
        if calibrate_poses:
            lim = c.limits
            plan = default_plan(model_from_joint(c.joint), calibrate_poses, pretension_n=c.joint.pretension_n,
                                lift_min_m=lim.lift_min_m, lift_max_m=lim.lift_max_m)
            t_plant, t_cpu, t_wall = ctl.status().time_s, time.process_time(), time.monotonic()
            rep = calibrate(InProcessPort(ctl), c, plan=plan, log=log)
            rep["runtime_s"].update(excitation_plant=ctl.status().time_s - t_plant,
                                    total_cpu=time.process_time() - t_cpu, total_wall=time.monotonic() - t_wall)
            out["calibration"] = rep
    return out


def summary(s: dict) -> dict:
    rows = [r for v in s["sweeps"].values() for r in v]
    return {"sweeps_span": _errors(rows, "span_n"), "sweeps_read": _errors(rows, "read_n"),
            "random_span": _errors(s["random"], "span_n"), "random_read": _errors(s["random"], "read_n"),
            "random_refused": sum(1 for r in s["random"] if "refused" in r),
            "landing_deg": s["landing_deg"]}


def _fmt(x, f="{:7.2f}"):
    return "      -" if x is None else f.format(x)


def table(res: dict) -> str:
    lines = ["planned vs measured cable tension (paper's sweeps, Figs. 5-7, auto-lift; measured: the plant's",
             "span tension / the drives' reading)", "",
             f"{'':34s} {'avg %':>7s} {'worst %':>7s} {'worst N':>7s}",
             f"{'paper prototype (row to beat)':34s} {PAPER['average_pct']:7.2f} {PAPER['worst_pct']:7.2f}"]
    for when in ("before", "after"):
        sm = res[when]["summary"]
        for key, what in (("sweeps_span", "span"), ("sweeps_read", "drive reading")):
            e = sm[key]
            lines.append(f"{when + ' calibration, ' + what:34s} {_fmt(e['average_pct'])} {_fmt(e['worst_pct'])} "
                         f"{_fmt(e['worst_n'])}")
    lines.append("")
    lines.append(f"{res['random_poses']} random feasible poses: worst |measured - planned|")
    for when in ("before", "after"):
        sm = res[when]["summary"]
        lines.append(f"  {when:6s}  span {_fmt(sm['random_span']['worst_n'], '{:.3f}')} N (rms "
                     f"{_fmt(sm['random_span']['rms_n'], '{:.3f}')}), drive reading "
                     f"{_fmt(sm['random_read']['worst_n'], '{:.3f}')} N, refused {sm['random_refused']}")
    lines.append("5 deg roll from home, plant pose - target (roll, pitch, yaw):")
    for when in ("before", "after"):
        ld = res[when]["summary"]["landing_deg"]
        lines.append(f"  {when:6s}  " + ("-" if ld is None else ", ".join(f"{x:+.4f} deg" for x in ld)))
    cal = res["calibration"]
    rt = cal["runtime_s"]
    lines.append(f"calibration: {cal['poses']['measured']}/{cal['poses']['count']} poses, {cal['poses']['samples']} "
                 f"samples; residual max {cal['residual_before_n']['max']:.3f} -> "
                 f"{cal['residual_after_n']['max']:.3f} N"
                 f"; excitation {rt['excitation_plant']:.1f} s plant time ({rt['excitation']:.1f} s wall here), "
                 f"fit {rt['fit']:.1f} s wall, total CPU {rt['total_cpu']:.1f} s")
    for p in cal["parameters"]:
        s = "fixed: " + p["reason"] if p["fixed"] else f"+- {p['sigma']:.4g}"
        lines.append(f"  {p['name']:22s} {p['value']:14.6g} {p['unit']:4s} {s}")
    return "\n".join(lines)


def plot(res: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, name in zip(axes, ("fig5", "fig6", "fig7")):
        for when, style in (("before", "--"), ("after", "-")):
            rows = [r for r in res[when]["sweeps"][name] if "planned_n" in r]
            k = np.arange(len(rows))
            for i in range(4):
                err = [100 * (r["span_n"][i] - r["planned_n"][i]) / r["planned_n"][i] for r in rows]
                ax.plot(k, err, style, color=f"C{i}", label=f"T{i + 1} {when}" if name == "fig5" else None)
        ax.set_title(name)
        ax.set_xlabel("sweep point")
        ax.set_ylabel("(measured - planned) / planned, %")
        ax.grid(True)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None, help="configuration (default: the packaged one)")
    ap.add_argument("--truth", default=str(DEFAULT_TRUTH), help="the simulated joint's truth file")
    ap.add_argument("--routing-length", default=None,
                    help="calibration.routing_length, the measured drum-to-hole length (default: the "
                         "configuration's; 10 mm for the shipped truth file)")
    ap.add_argument("--poses", type=int, default=None, help="calibration poses (default: cdpsctl calibrate's)")
    ap.add_argument("--random-poses", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--sweep-points", type=int, default=SWEEP_POINTS)
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--no-fixture", action="store_true",
                    help="do not home by fixture first (the drives' zero as configured: the calibration then "
                         "has no known pose to tie the zero offsets to)")
    ap.add_argument("--plot", metavar="PNG", help="plot the sweeps' relative error before/after")
    ap.add_argument("--save", metavar="JSON", help="write the first session and the calibration report here")
    a = ap.parse_args(argv)
    from controller.cli.calibrate import DEFAULT_POSES
    cfg = load_config(a.config) if a.config else load_config()
    if a.routing_length is not None:
        try:
            lr = parse_quantity(a.routing_length, "length")
        except UnitError as e:
            ap.error(f"--routing-length: {e}")
        cfg = replace(cfg, calibration=replace(cfg.calibration, routing_length_m=lr))
    elif Path(a.truth) == DEFAULT_TRUTH:
        cfg = replace(cfg, calibration=replace(cfg.calibration, routing_length_m=0.010))

    # the joint under calibration differs from its model by design: the tension plausibility
    # interlock (a soft fault at 2 N by default) would stop the first session's measurements
    # (the sweeps and poses on the uncalibrated model; the calibration itself needs no such
    # change: it runs in a calibration session). The second session runs on the default bounds.
    cfg_before = replace(cfg, interlocks=replace(cfg.interlocks, plausibility_warn_n=5.0, plausibility_fault_n=20.0))

    def log(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    sweeps = sweep_poses(a.sweep_points)
    poses = random_poses(cfg, a.random_poses, a.seed)
    log("before calibration ...")
    before = session(cfg_before, a.truth, sweeps, poses, calibrate_poses=a.poses or DEFAULT_POSES, log=log,
                     fixture=not a.no_fixture)
    rep = before.pop("calibration")
    if a.save:
        Path(a.save).write_text(json.dumps({"before": before, "calibration": rep}, default=float))
    doc = calibration_document(cfg, rep, [], {"poses": rep["poses"]["count"]})
    cal_cfg = apply_calibration(cfg, doc, "calibration_report")
    log("after calibration ...")
    after = session(cal_cfg, a.truth, sweeps, poses, log=log, fixture=not a.no_fixture)
    res = {"truth": a.truth, "random_poses": a.random_poses, "paper": PAPER,
           "before": {**before, "summary": summary(before)}, "after": {**after, "summary": summary(after)},
           "calibration": {k: v for k, v in rep.items() if k not in ("samples", "residual_per_sample_n")}}
    if a.plot:
        plot(res, a.plot)
    if a.json:
        print(json.dumps(res, default=float))
    else:
        print(table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
