"""PNG plots of the insulation check (matplotlib, Agg backend): line profiles and a field map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import field_at  # noqa: E402
from .geometry import layout  # noqa: E402

__all__ = ["plot_profiles", "plot_field_map"]


def plot_profiles(results: list[dict], strength_rms_v_per_m: float, out: Path) -> Path:
    """Potential and field along the evaluation line, one curve per plate thickness."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    for res in results:
        p = res["profile"]
        s = np.array(p["s_m"]) * 1e3
        lab = f"plate {res['thickness_m'] * 1e3:g} mm"
        ax1.plot(s, np.array(p["potential_v"]) / 1e3, label=lab)
        e = np.where(p["in_air"], np.array(p["field_v_per_m"]) / 1e6, np.nan)
        (ln,) = ax2.plot(s, e, label=f"{lab}: max {res['max_field_v_per_m'] / 1e6:.2f} kV/mm")
        loc = res["max_location_m"]
        smax = (loc["z"] if res["line"] == "axial" else loc["r"]) * 1e3
        ax2.plot([smax], [res["max_field_v_per_m"] / 1e6], "o", color=ln.get_color())
    ax2.axhline(strength_rms_v_per_m / 1e6, color="k", ls="--", lw=1,
                label=f"air strength {strength_rms_v_per_m / 1e6:g} kV/mm RMS")
    line = results[0]["line"]
    ax2.set_xlabel("z [mm]" if line == "axial" else "r [mm]")
    ax1.set_ylabel("potential [kV RMS]")
    ax2.set_ylabel("|E| in air [kV/mm RMS]")
    ax1.set_title(results[0]["line_description"], fontsize=9)
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"CDPS joint insulation (CSM): {results[0]['voltage_interpretation']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_field_map(cfg, sol, thickness_m: float, line_points, out: Path, n_r: int = 110,
                   n_z: int = 130) -> Path:
    """|E| map (log colour) with equipotentials in the meridian plane, bodies outlined."""
    L = layout(cfg.geometry, thickness_m)
    r_max = L.outer_radius_m + 0.04
    rr, zz = np.meshgrid(np.linspace(0.0005, r_max, n_r),
                         np.linspace(L.zl - L.tp - 0.02, L.zu + L.tp + 0.02, n_z))
    phi, e, _, _, body = field_at(sol, rr.ravel(), zz.ravel())
    phi = phi.reshape(rr.shape)
    e = e.reshape(rr.shape)
    metal = np.isin(body.reshape(rr.shape), [c.name for c in sol.problem.conductors])
    e_plot = np.where(metal, np.nan, np.maximum(e, 1e3)) / 1e6
    fig, ax = plt.subplots(figsize=(6.5, 7))
    pc = ax.pcolormesh(rr * 1e3, zz * 1e3, e_plot, shading="auto", cmap="viridis",
                       norm=matplotlib.colors.LogNorm(vmin=0.05, vmax=max(5.0, np.nanmax(e_plot))))
    fig.colorbar(pc, ax=ax, label="|E| [kV/mm RMS]")
    levels = np.linspace(0, cfg.electrical.electrode_rms_v / 1e3, 15)[1:-1]
    cs = ax.contour(rr * 1e3, zz * 1e3, phi / 1e3, levels=levels, colors="w", linewidths=0.6)
    ax.clabel(cs, fmt="%.0f kV", fontsize=6)
    for name, poly in sol.problem.regions:
        pp = np.vstack([poly, poly[:1]]) * 1e3
        ax.plot(pp[:, 0], pp[:, 1], color="r" if "plate" in name else "0.8", lw=1.2)
    ax.plot(np.asarray(line_points[0]) * 1e3, np.asarray(line_points[1]) * 1e3, "m--", lw=1,
            label="evaluation line")
    ax.set_aspect("equal")
    ax.set_xlabel("r [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_title(f"plate {thickness_m * 1e3:g} mm, spring floating at "
                 f"{sol.potentials_v['spring'] / 1e3:.1f} kV (metal white, plates outlined red)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
