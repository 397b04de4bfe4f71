"""cdpsctl's plots, the only module that imports matplotlib (imported by the commands that draw,
so that the others start without it): the workspace map and a telemetry recording.
"""

from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from controller.config import Config, ConfigError, load_config  # noqa: E402
from controller.control.workspace import REASONS, WorkspaceMap  # noqa: E402
from controller.runtime.telemetry import STATE_CODES, read_csv  # noqa: E402

__all__ = ["PlotError", "check_image_path", "plot_recording", "plot_workspace"]

def plot_workspace(wm: WorkspaceMap, cfg: Config, path: str) -> None:
    """Write the feasibility map (reason per cell) and the min/max tension maps as a PNG."""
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
    try:
        fig.savefig(path, dpi=110)
    except OSError as e:
        raise PlotError(f"--plot {path}: cannot write ({e.strerror})") from None
    finally:
        plt.close(fig)


class PlotError(ValueError):
    """A recording that cannot be plotted (missing file/columns, bad configuration)."""


def check_image_path(path: str, option: str) -> None:
    """Refuse, before any work, an output path whose directory does not exist or whose
    extension is not an image format matplotlib writes (its own list). Raises PlotError."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    if ext not in formats:
        raise PlotError(f"{option} {path}: {'no extension' if not ext else repr('.' + ext)}; expected an image "
                        f"file ending in one of: {', '.join('.' + f for f in sorted(formats))} (e.g. map.png)")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise PlotError(f"{option} {path}: directory {parent} does not exist")


def plot_recording(path: str, out: str, config_path: str | None = None) -> dict:
    """Plot a telemetry CSV (controller.runtime.telemetry format): pose (deg), lift (mm), cable lengths
    (mm) and planned vs measured tensions (N) against time, with the configured limits drawn.
    Returns {out, rows, duration_s}. Raises PlotError naming what is wrong."""
    check_image_path(out, "--out")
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
