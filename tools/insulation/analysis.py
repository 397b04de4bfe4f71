"""Joint insulation check: field along the evaluation line, thickness sweep, convergence.

Pure functions on the config dataclasses; results are plain dicts in SI units (fields in V/m,
RMS unless a key says peak). Fields exactly at metal-dielectric-air junctions are singular,
so the tool reports the maximum on a line at a stated distance, never a surface maximum.
"""

from __future__ import annotations

import math

import numpy as np

from .config import InsulationConfig
from .geometry import build_problem, evaluation_line, medium_at
from .solver import Solution, solve

__all__ = ["solve_joint", "field_at", "line_result", "sweep", "convergence_table"]


def solve_joint(cfg: InsulationConfig, thickness_m: float, spacing_m: float | None = None,
                assignment_factor: float | None = None) -> Solution:
    """Solve the joint for one plate thickness (RMS electrode potential)."""
    f = cfg.solver.assignment_factor if assignment_factor is None else assignment_factor
    h = cfg.solver.contour_spacing_m if spacing_m is None else spacing_m
    return solve(build_problem(cfg.geometry, thickness_m, cfg.electrical, f), h, f)


def field_at(sol: Solution, r: np.ndarray, z: np.ndarray):
    """(phi [V], |E| [V/m], E_r, E_z, body name) at points; inside metal E = 0, phi = V_c."""
    r = np.asarray(r, float)
    z = np.asarray(z, float)
    body = medium_at(sol.problem, r, z)
    media = {m.name for m in sol.problem.media}
    in_med = np.array([b in media for b in body.ravel()]).reshape(body.shape)
    phi = np.full(r.shape, np.nan)
    er = np.zeros(r.shape)
    ez = np.zeros(r.shape)
    if in_med.any():
        p, a, b = sol.evaluate(r[in_med], z[in_med], body[in_med])
        phi[in_med], er[in_med], ez[in_med] = p, a, b
    for name, v in sol.potentials_v.items():
        phi[body == name] = v
    return phi, np.hypot(er, ez), er, ez, body


def line_result(cfg: InsulationConfig, sol: Solution, thickness_m: float,
                line: str | None = None) -> dict:
    """Potential and field along the evaluation line, its maximum and the verdict."""
    ev = cfg.evaluation
    line = line or ev.line
    r, z, s, desc = evaluation_line(cfg.geometry, thickness_m, line, ev.distance_m, ev.points,
                                    cfg.electrical.energized_platform)
    phi, e, _, _, body = field_at(sol, r, z)
    air = body == sol.problem.outer_medium
    e_air = np.where(air, e, -np.inf)
    i = int(np.argmax(e_air))
    e_max = float(e[i])
    strength = cfg.electrical.air_strength_rms_v_per_m
    return {
        "thickness_m": thickness_m,
        "line": line,
        "line_description": desc,
        "distance_m": ev.distance_m,
        "max_field_v_per_m": e_max,
        "max_field_peak_v_per_m": e_max * math.sqrt(2.0),
        "max_location_m": {"r": float(r[i]), "z": float(z[i])},
        "field_kind": "rms",
        "voltage_interpretation": cfg.electrical.describe(),
        "electrode_potential_rms_v": cfg.electrical.electrode_rms_v,
        "spring_potential_rms_v": float(sol.potentials_v["spring"]),
        "air_strength_rms_v_per_m": strength,
        "margin_v_per_m": strength - e_max,
        "margin_ratio": strength / e_max if e_max > 0 else math.inf,
        "verdict": "pass" if e_max < strength else "fail",
        "n_charges": sol.n_charges,
        "accuracy": sol.check_errors(),
        "profile": {"s_m": s.tolist(), "r_m": r.tolist(), "z_m": z.tolist(),
                    "potential_v": np.nan_to_num(phi).tolist(), "field_v_per_m": e.tolist(),
                    "in_air": air.tolist()},
    }


def sweep(cfg: InsulationConfig, thicknesses_m=None, line: str | None = None):
    """(results, solutions) over plate thicknesses (default: the config's sweep)."""
    ts = cfg.sweep_thickness_m if thicknesses_m is None else tuple(thicknesses_m)
    results, sols = [], []
    for t in ts:
        sol = solve_joint(cfg, t)
        results.append(line_result(cfg, sol, t, line))
        sols.append(sol)
    return results, sols


def convergence_table(cfg: InsulationConfig, thickness_m: float,
                      spacings_m=None, factors=(0.75, 1.0, 1.5)) -> list[dict]:
    """Max line field and boundary errors as the spacing halves and the factor changes."""
    h0 = cfg.solver.contour_spacing_m
    spacings = spacings_m or (h0, h0 / 2, h0 / 4)
    rows = []
    for f in factors:
        for h in spacings:
            sol = solve_joint(cfg, thickness_m, h, f)
            res = line_result(cfg, sol, thickness_m)
            acc = res["accuracy"]
            rows.append({"spacing_m": h, "assignment_factor": f, "n_charges": sol.n_charges,
                         "max_field_v_per_m": res["max_field_v_per_m"],
                         "spring_potential_v": res["spring_potential_rms_v"],
                         "conductor_potential_rel_away": acc["conductor_potential_rel_away_from_corners"],
                         "interface_flux_rel_away": acc["interface_flux_rel_away_from_corners"]})
    return rows
