"""The joint's axisymmetric insulation model (home pose) as a CSM Problem.

Meridian half plane (r, z) [m], z along the shafts, origin at the universal joint.
Bodies: lower and upper steel platforms (discs of radius R, thickness tp, inner faces at
z = -S/2 and +S/2), an insulating plate (radius Rp, thickness t, eps_r) on each inner face,
and the conductive spring between the plates, homogenised as a thin-walled tube (mean radius
rs, wall = wire diameter w) touching both plates and floating (zero net charge). One
platform is energised, the other grounded; infinity is at 0 V. Not modelled: cables,
shafts, bearings, the rest of the arm, the spring's helix pitch, tilt (not axisymmetric).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ElectricalConfig, GeometryConfig
from .solver import Conductor, Edge, Medium, Problem, line_edge

__all__ = ["JointLayout", "layout", "build_problem", "evaluation_line", "medium_at"]

AIR = "air"
LOWER, UPPER, SPRING = "lower_platform", "upper_platform", "spring"
PLATE_L, PLATE_U = "plate_lower", "plate_upper"


@dataclass(frozen=True)
class JointLayout:
    """Key heights and radii [m] of one plate thickness."""

    R: float
    tp: float
    Rp: float
    t: float
    zl: float           # lower platform's inner face
    zu: float           # upper platform's inner face
    rs_in: float
    rs_out: float

    @property
    def outer_radius_m(self) -> float:
        return max(self.R, self.Rp)


def layout(geom: GeometryConfig, plate_thickness_m: float) -> JointLayout:
    s = geom.platform_separation_m
    w = geom.spring_wire_diameter_m
    return JointLayout(geom.platform_radius_m, geom.platform_thickness_m, geom.plate_radius_m,
                       plate_thickness_m, -s / 2, s / 2, geom.spring_mean_radius_m - w / 2,
                       geom.spring_mean_radius_m + w / 2)


def _e(a, b, p0, p1, hmax) -> Edge:
    """Straight edge graded at every end that is not on the axis."""
    on0, on1 = p0[0] == 0.0, p1[0] == 0.0
    grade = "end" if on0 else ("start" if on1 else "both")
    return line_edge(a, b, p0, p1, grade=grade, max_spacing_m=hmax)


def _rect(r0, r1, z0, z1) -> np.ndarray:
    return np.array([[r0, z0], [r1, z0], [r1, z1], [r0, z1]], dtype=float)


def build_problem(geom: GeometryConfig, plate_thickness_m: float, electrical: ElectricalConfig,
                  assignment_factor: float, potential_v: float | None = None) -> Problem:
    """The joint as a CSM problem; ``potential_v`` defaults to the RMS electrode potential."""
    L = layout(geom, plate_thickness_m)
    f = assignment_factor
    v = electrical.electrode_rms_v if potential_v is None else potential_v
    v_low, v_up = (0.0, v) if electrical.energized_platform == "upper" else (v, 0.0)
    h_met = 0.4 * L.tp / f            # charges stay in the first 40 % of a body's thickness
    h_pl = 0.4 * L.t / f
    h_sp = 0.4 * (L.rs_out - L.rs_in) / f
    R, Rp, tp, t, zl, zu = L.R, L.Rp, L.tp, L.t, L.zl, L.zu
    ri, ro = L.rs_in, L.rs_out
    E: list[Edge] = []
    # lower platform
    E.append(_e(LOWER, AIR, (0.0, zl - tp), (R, zl - tp), h_met))
    E.append(_e(LOWER, AIR, (R, zl - tp), (R, zl), h_met))
    if Rp >= R:
        E.append(_e(LOWER, PLATE_L, (R, zl), (0.0, zl), min(h_met, h_pl)))
    else:
        E.append(_e(LOWER, AIR, (R, zl), (Rp, zl), h_met))
        E.append(_e(LOWER, PLATE_L, (Rp, zl), (0.0, zl), min(h_met, h_pl)))
    # lower plate
    if Rp > R:
        E.append(_e(PLATE_L, AIR, (R, zl), (Rp, zl), h_pl))
    E.append(_e(PLATE_L, AIR, (Rp, zl), (Rp, zl + t), h_pl))
    E.append(_e(PLATE_L, AIR, (Rp, zl + t), (ro, zl + t), h_pl))
    E.append(_e(SPRING, PLATE_L, (ri, zl + t), (ro, zl + t), min(h_pl, h_sp)))
    E.append(_e(PLATE_L, AIR, (ri, zl + t), (0.0, zl + t), h_pl))
    # spring (thin-walled tube between the plates)
    E.append(_e(SPRING, AIR, (ro, zl + t), (ro, zu - t), h_sp))
    E.append(_e(SPRING, AIR, (ri, zu - t), (ri, zl + t), h_sp))
    E.append(_e(SPRING, PLATE_U, (ro, zu - t), (ri, zu - t), min(h_pl, h_sp)))
    # upper plate
    E.append(_e(PLATE_U, AIR, (0.0, zu - t), (ri, zu - t), h_pl))
    E.append(_e(PLATE_U, AIR, (ro, zu - t), (Rp, zu - t), h_pl))
    E.append(_e(PLATE_U, AIR, (Rp, zu - t), (Rp, zu), h_pl))
    if Rp > R:
        E.append(_e(PLATE_U, AIR, (Rp, zu), (R, zu), h_pl))
    # upper platform
    if Rp >= R:
        E.append(_e(UPPER, PLATE_U, (0.0, zu), (R, zu), min(h_met, h_pl)))
    else:
        E.append(_e(UPPER, PLATE_U, (0.0, zu), (Rp, zu), min(h_met, h_pl)))
        E.append(_e(UPPER, AIR, (Rp, zu), (R, zu), h_met))
    E.append(_e(UPPER, AIR, (R, zu), (R, zu + tp), h_met))
    E.append(_e(UPPER, AIR, (R, zu + tp), (0.0, zu + tp), h_met))
    regions = (
        (LOWER, _rect(0.0, R, zl - tp, zl)),
        (UPPER, _rect(0.0, R, zu, zu + tp)),
        (PLATE_L, _rect(0.0, Rp, zl, zl + t)),
        (PLATE_U, _rect(0.0, Rp, zu - t, zu)),
        (SPRING, _rect(ri, ro, zl + t, zu - t)),
    )
    return Problem(
        conductors=(Conductor(LOWER, v_low), Conductor(UPPER, v_up), Conductor(SPRING, None, 0.0)),
        media=(Medium(AIR, 1.0), Medium(PLATE_L, geom.plate_eps_r), Medium(PLATE_U, geom.plate_eps_r)),
        edges=tuple(E),
        outer_medium=AIR,
        regions=regions,
    )


def evaluation_line(geom: GeometryConfig, plate_thickness_m: float, line: str, distance_m: float,
                    points: int, energized: str = "upper") -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Points (r, z) [m] of the evaluation line, its coordinate s [m] and a description.

    axial: r = outer rim + distance, z over both platforms' full height (s = z).
    radial: z = energised plate's free face -/+ distance, r from 0 to rim + 30 mm (s = r).
    """
    L = layout(geom, plate_thickness_m)
    if line == "axial":
        r0 = L.outer_radius_m + distance_m
        z = np.linspace(L.zl - L.tp, L.zu + L.tp, points)
        return np.full(points, r0), z, z, (f"axial line r = {r0 * 1e3:.1f} mm ({distance_m * 1e3:g} mm "
                                           f"outside the plates' rim), z = {z[0] * 1e3:.0f}..{z[-1] * 1e3:.0f} mm")
    if energized == "upper":
        z0 = L.zu - L.t - distance_m
    else:
        z0 = L.zl + L.t + distance_m
    r = np.linspace(0.0, L.outer_radius_m + 0.03, points)
    return r, np.full(points, z0), r, (f"radial line z = {z0 * 1e3:.1f} mm ({distance_m * 1e3:g} mm from the "
                                       f"energised plate's free face), r = 0..{r[-1] * 1e3:.0f} mm")


def medium_at(problem: Problem, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Name of the body containing each point (conductor or medium); outer medium elsewhere."""
    from matplotlib.path import Path as MplPath

    out = np.full(np.shape(r), problem.outer_medium, dtype=object)
    pts = np.column_stack([np.ravel(r), np.ravel(z)])
    for name, poly in problem.regions:
        inside = MplPath(poly).contains_points(pts).reshape(np.shape(r))
        out[inside] = name
    return out
