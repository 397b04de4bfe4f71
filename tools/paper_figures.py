"""The paper's three tension sweeps (Figs. 5-7), at fixed d2 = 50 mm and with auto-lift.

Fig. 5: theta_b = pi/30, theta_m 0 -> 2 pi;  Fig. 6: theta_m = 0, theta_b 0 -> pi/10;
Fig. 7: theta_b = 0, theta_r 0 -> pi/4. One PNG per figure, two panels (fixed lift, auto-lift),
tensions per cable (docs/model.md numbering) with the pretension, floor and ceiling drawn.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import (
    load_config,  # noqa: E402
    model_from_joint,  # noqa: E402
)
from controller.model.kinematics import pose_from_paper  # noqa: E402
from controller.model.statics import auto_lift, solve_statics  # noqa: E402

SWEEPS = {
    "fig5": ("theta_m", "Fig. 5: theta_b = pi/30, theta_m 0 -> 2 pi", 0.0, 2 * math.pi,
             lambda a: (a, math.pi / 30, 0.0)),
    "fig6": ("theta_b", "Fig. 6: theta_m = 0, theta_b 0 -> pi/10", 0.0, math.pi / 10,
             lambda a: (0.0, a, 0.0)),
    "fig7": ("theta_r", "Fig. 7: theta_b = 0, theta_r 0 -> pi/4", 0.0, math.pi / 4,
             lambda a: (0.0, 0.0, a)),
}


def sweep(cfg, model, name: str, auto: bool, n: int = 121):
    """Rows (angle_rad, lift_m, T1..T4) along one of the paper's sweeps."""
    _, _, a0, a1, angles = SWEEPS[name]
    rows = []
    for k in range(n):
        a = a0 + (a1 - a0) * k / (n - 1)
        tm, tb, tr = angles(a)
        pose = pose_from_paper(tm, tb, tr, 0.05)
        lift = 0.05
        if auto:
            lift = auto_lift(model, pose.roll_rad, pose.pitch_rad, pose.yaw_rad,
                             cfg.joint.pretension_n, cfg.limits.lift_min_m, cfg.limits.lift_max_m)
            pose = pose._replace(lift_m=lift)
        rows.append((a, lift) + tuple(solve_statics(model, pose).tensions_n))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="out/paper-figures", help="output directory")
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", action="store_true", help="also print the sweep data as JSON")
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = load_config(args.config)
    model = model_from_joint(cfg.joint)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = {}
    for name, (var, title, _, _, _) in SWEEPS.items():
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), sharey=True)
        for ax, auto in zip(axes, (False, True)):
            rows = sweep(cfg, model, name, auto)
            data[f"{name}_{'auto' if auto else 'fixed'}"] = rows
            x = [math.degrees(r[0]) for r in rows]
            for i, style in enumerate(("-", "--", "-.", ":")):
                ax.plot(x, [r[2 + i] for r in rows], style, lw=2, label=f"cable {cfg.joint.cables[i].name}")
            ax.axhline(cfg.joint.pretension_n, color="k", lw=0.8, label=f"pretension {cfg.joint.pretension_n:g} N")
            ax.axhline(cfg.limits.tension_floor_n, color="r", lw=0.8, ls="--",
                       label=f"slack floor {cfg.limits.tension_floor_n:g} N")
            top = max(max(r[2:]) for r in rows)
            if cfg.limits.tension_ceiling_n < 1.5 * top:
                ax.axhline(cfg.limits.tension_ceiling_n, color="r", lw=0.8, label="ceiling")
            else:
                ax.annotate(f"ceiling {cfg.limits.tension_ceiling_n:g} N (off scale)", (0.02, 0.02),
                            xycoords="axes fraction", fontsize=8, color="r")
            if auto:
                lifts = [r[1] * 1e3 for r in rows]
                ax.set_title(f"auto-lift (d2 {min(lifts):.1f}..{max(lifts):.1f} mm)")
            else:
                ax.set_title("fixed d2 = 50 mm")
            ax.set_xlabel(f"{var} (deg)")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("cable tension (N)")
        axes[1].legend(fontsize=8, loc="best")
        fig.suptitle(title)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        print(f"wrote {path}")
    if args.json:
        print(json.dumps(data))
    return 0


if __name__ == "__main__":
    sys.exit(main())
