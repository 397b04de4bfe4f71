"""Analytic validation cases of the CSM solver (capacitance, floating potentials, fields).

Each case builds a Problem, solves it and compares with a closed-form answer. Tolerances
(issue 6): relative error <= 1e-4 on capacitance and floating potentials, <= 0.5 % on fields
away from singular corners (all cases here are smooth). ``run_all`` returns plain dicts:
case, quantity, measured, exact, rel_error, tolerance, passed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .solver import EPS0, FOUR_PI_EPS0, Conductor, Medium, Problem, arc_edge, solve

__all__ = ["CAP_TOL", "FIELD_TOL", "Check", "run_all", "CASES"]

CAP_TOL = 1e-4
FIELD_TOL = 5e-3


@dataclass(frozen=True)
class Check:
    case: str
    quantity: str
    measured: float
    exact: float
    tolerance: float

    @property
    def rel_error(self) -> float:
        return abs(self.measured - self.exact) / abs(self.exact)

    @property
    def passed(self) -> bool:
        return bool(self.rel_error <= self.tolerance)

    def as_dict(self) -> dict:
        return {"case": self.case, "quantity": self.quantity, "measured": self.measured,
                "exact": self.exact, "rel_error": self.rel_error, "tolerance": self.tolerance,
                "passed": self.passed}


def _field_mag(sol, r, z, medium):
    er, ez = sol.field(np.array(r, float), np.array(z, float), medium)
    return np.hypot(er, ez)


def isolated_sphere(spacing_m: float = 2.5e-3, f: float = 2.0) -> list[Check]:
    """Sphere radius R at potential V in free space: C = 4 pi eps0 R, E_s = V/R, phi = V R/r."""
    radius, v = 0.05, 1000.0
    p = Problem((Conductor("s", v),), (Medium("air", 1.0),),
                (arc_edge("s", "air", 0.0, radius),))
    sol = solve(p, spacing_m, f)
    cap = sol.conductor_charge_c("s") / v
    th = np.linspace(0.05, math.pi - 0.05, 41)
    e_s = _field_mag(sol, radius * np.sin(th), radius * np.cos(th), "air")
    worst = e_s[np.argmax(np.abs(e_s - v / radius))]
    phi = sol.potential([0.07, 0.0, 0.1], [0.02, 0.12, -0.03], "air")
    dist = np.hypot([0.07, 0.0, 0.1], [0.02, 0.12, -0.03])
    worst_phi_i = int(np.argmax(np.abs(phi - v * radius / dist)))
    name = "isolated sphere"
    return [
        Check(name, "capacitance_f", cap, FOUR_PI_EPS0 * radius, CAP_TOL),
        Check(name, "surface_field_v_per_m (worst of 41 points)", float(worst), v / radius, FIELD_TOL),
        Check(name, "potential_v at exterior points (worst of 3)", float(phi[worst_phi_i]),
              float(v * radius / dist[worst_phi_i]), CAP_TOL),
    ]


def _image_series(radius: float, h: float, v: float, n: int = 200):
    """Image charges (Q [C], z [m]) of a sphere (centre h, radius) at V above ground z=0."""
    qs, zs = [FOUR_PI_EPS0 * radius * v], [h]
    for _ in range(n):
        d = h + zs[-1]                       # distance of image -q_k (at -z_k) to the centre
        qs.append(qs[-1] * radius / d)
        zs.append(h - radius**2 / d)
        if qs[-1] < 1e-18 * qs[0]:
            break
    return np.array(qs), np.array(zs)


def sphere_above_ground(spacing_m: float = 2.0e-3, f: float = 2.0) -> list[Check]:
    """Sphere above a grounded plane (images): C = 4 pi eps0 R sinh(a) sum 1/sinh(n a)."""
    radius, h, v = 0.05, 0.07, 1000.0
    p = Problem((Conductor("s", v),), (Medium("air", 1.0),),
                (arc_edge("s", "air", h, radius),), ground_z=0.0)
    sol = solve(p, spacing_m, f)
    cap = sol.conductor_charge_c("s") / v
    alpha = math.acosh(h / radius)
    n = np.arange(1, 400)
    cap_exact = FOUR_PI_EPS0 * radius * math.sinh(alpha) * float(np.sum(1.0 / np.sinh(n * alpha)))
    # field at the sphere's lowest point from the image series (charges q at z, -q at -z)
    qs, zs = _image_series(radius, h, v)
    zp = h - radius
    e_exact = abs(float(np.sum(qs / FOUR_PI_EPS0 * (np.sign(zp - zs) / (zp - zs) ** 2
                                                   - np.sign(zp + zs) / (zp + zs) ** 2))))
    e_meas = float(_field_mag(sol, [0.0], [zp], "air")[0])
    return [
        Check("sphere above grounded plane", "capacitance_f", cap, cap_exact, CAP_TOL),
        Check("sphere above grounded plane", "field_at_gap_v_per_m", e_meas, e_exact, FIELD_TOL),
    ]


def coated_sphere(spacing_m: float = 2.0e-3, f: float = 2.0) -> list[Check]:
    """Conductor sphere (a, V) with a concentric dielectric coating (b, eps_r) in air."""
    a, b, eps, v = 0.04, 0.06, 4.0, 1000.0
    p = Problem((Conductor("s", v),), (Medium("air", 1.0), Medium("coat", eps)),
                (arc_edge("s", "coat", 0.0, a), arc_edge("coat", "air", 0.0, b)))
    sol = solve(p, spacing_m, f)
    cap = sol.conductor_charge_c("s") / v
    cap_exact = FOUR_PI_EPS0 / ((1.0 / a - 1.0 / b) / eps + 1.0 / b)
    q = cap_exact * v
    th = 0.7
    rm = 0.5 * (a + b)
    e_coat = float(_field_mag(sol, [rm * math.sin(th)], [rm * math.cos(th)], "coat")[0])
    e_air = float(_field_mag(sol, [b * math.sin(th)], [b * math.cos(th)], "air")[0])
    name = "coated sphere"
    return [
        Check(name, "capacitance_f", cap, cap_exact, CAP_TOL),
        Check(name, "field_in_coating_v_per_m", e_coat, q / (FOUR_PI_EPS0 * eps * rm**2), FIELD_TOL),
        Check(name, "field_in_air_at_coating_v_per_m", e_air, q / (FOUR_PI_EPS0 * b**2), FIELD_TOL),
    ]


def dielectric_sphere_uniform_field(spacing_m: float = 2.0e-3, f: float = 2.0) -> list[Check]:
    """Dielectric sphere (R, eps_r) in a uniform field E0: E_in = 3 E0/(eps_r+2)."""
    radius, eps, e0 = 0.05, 5.0, 1.0e5
    p = Problem((), (Medium("air", 1.0), Medium("diel", eps)),
                (arc_edge("diel", "air", 0.0, radius),), background_field_v_per_m=e0)
    sol = solve(p, spacing_m, f)
    e_in = _field_mag(sol, [0.0, 0.02, 0.03], [0.0, 0.01, -0.03], "diel")
    e_in_exact = 3.0 * e0 / (eps + 2.0)
    worst_in = float(e_in[np.argmax(np.abs(e_in - e_in_exact))])
    # outside at the pole, just on the surface: E = E0 (1 + 2 (eps-1)/(eps+2))
    e_pole = float(_field_mag(sol, [0.0], [radius], "air")[0])
    # outside at (r, z) = (0.06, 0.04): E = E0 z_hat + dipole p = (eps-1)/(eps+2) R^3 E0
    rr, zz = 0.06, 0.04
    dist = math.hypot(rr, zz)
    k = (eps - 1.0) / (eps + 2.0) * radius**3 * e0
    cos_t = zz / dist
    e_rad = e0 * cos_t + 2.0 * k * cos_t / dist**3
    e_tan = -e0 * math.sqrt(1 - cos_t**2) + k * math.sqrt(1 - cos_t**2) / dist**3
    e_out = float(_field_mag(sol, [rr], [zz], "air")[0])
    name = "dielectric sphere in uniform field"
    return [
        Check(name, "interior_field_v_per_m (worst of 3)", worst_in, e_in_exact, FIELD_TOL),
        Check(name, "pole_field_outside_v_per_m", e_pole, e0 * (1 + 2 * (eps - 1) / (eps + 2)), FIELD_TOL),
        Check(name, "exterior_field_v_per_m", e_out, math.hypot(e_rad, e_tan), FIELD_TOL),
    ]


def floating_sphere(spacing_m: float = 2.0e-3, f: float = 2.0) -> list[Check]:
    """Uncharged floating sphere in the uniform field of far plane electrodes.

    Background potential phi = V0 - E0 z (electrodes far away); the sphere takes the
    potential of its centre, V0 - E0 zc, carries zero net charge and has E = 3 E0 at its poles.
    """
    radius, zc, e0, v0 = 0.02, 0.03, 1.0e5, 5000.0
    p = Problem((Conductor("f", None),), (Medium("air", 1.0),),
                (arc_edge("f", "air", zc, radius),),
                background_field_v_per_m=e0, background_potential_v=v0)
    sol = solve(p, spacing_m, f)
    vf = sol.potentials_v["f"]
    e_pole = float(_field_mag(sol, [0.0], [zc + radius], "air")[0])
    q_net = sol.conductor_charge_c("f")
    q_scale = FOUR_PI_EPS0 * radius * e0 * radius      # charge scale of the induced dipole
    name = "floating uncharged sphere between electrodes"
    return [
        Check(name, "floating_potential_v", vf, v0 - e0 * zc, CAP_TOL),
        Check(name, "pole_field_v_per_m", e_pole, 3.0 * e0, FIELD_TOL),
        Check(name, "net_charge / dipole charge scale (+1)", 1.0 + q_net / q_scale, 1.0, CAP_TOL),
    ]


def floating_sphere_two_media(spacing_m: float = 1.5e-3, f: float = 2.0) -> list[Check]:
    """Floating sphere with charge Q on a plane interface of two half spaces (eps_a, eps_b).

    The field is radial, so V = Q / (2 pi eps0 (eps_a + eps_b) R). The sphere touches two
    media, so this checks the flux-of-D net-charge constraint used for the joint's spring.
    """
    radius, ea, eb, q = 0.03, 1.0, 4.0, 1e-9
    p = Problem((Conductor("f", None, q),), (Medium("air", ea), Medium("diel", eb)),
                (arc_edge("f", "air", 0.0, radius, 0.0, math.pi / 2),
                 arc_edge("f", "diel", 0.0, radius, math.pi / 2, math.pi)))
    sol = solve(p, spacing_m, f)
    v_exact = q / (2 * math.pi * EPS0 * (ea + eb) * radius)
    return [Check("floating charged sphere on a dielectric interface", "floating_potential_v",
                  sol.potentials_v["f"], v_exact, CAP_TOL)]


def layered_capacitor(spacing_m: float = 1.5e-3, f: float = 2.0) -> list[Check]:
    """Parallel-plate-like: dielectric layer in series with an air gap (thin spherical shells).

    Inner sphere a at V, dielectric a..b (eps_r), air b..c, outer grounded sphere c; with
    gaps of a few % of the radius this is a parallel-plate capacitor with a series layer.
    """
    a, b, c, eps, v = 0.100, 0.105, 0.110, 4.0, 1000.0
    p = Problem((Conductor("hv", v), Conductor("gnd", 0.0)),
                (Medium("air", 1.0), Medium("diel", eps)),
                (arc_edge("hv", "diel", 0.0, a),
                 arc_edge("diel", "air", 0.0, b),
                 arc_edge("gnd", "air", 0.0, c, outward=False)))
    sol = solve(p, spacing_m, f)
    cap = sol.conductor_charge_c("hv") / v
    cap_exact = FOUR_PI_EPS0 / ((1 / a - 1 / b) / eps + (1 / b - 1 / c))
    q = cap_exact * v
    th = 1.1
    r_air, r_d = 0.5 * (b + c), 0.5 * (a + b)
    e_air = float(_field_mag(sol, [r_air * math.sin(th)], [r_air * math.cos(th)], "air")[0])
    e_d = float(_field_mag(sol, [r_d * math.sin(th)], [r_d * math.cos(th)], "diel")[0])
    name = "dielectric layer in series with an air gap"
    return [
        Check(name, "capacitance_f", cap, cap_exact, CAP_TOL),
        Check(name, "air_gap_field_v_per_m", e_air, q / (FOUR_PI_EPS0 * r_air**2), FIELD_TOL),
        Check(name, "layer_field_v_per_m", e_d, q / (FOUR_PI_EPS0 * eps * r_d**2), FIELD_TOL),
    ]


CASES = (isolated_sphere, sphere_above_ground, coated_sphere, dielectric_sphere_uniform_field,
         floating_sphere, floating_sphere_two_media, layered_capacitor)


def run_all() -> list[dict]:
    """Run every analytic case; list of result dicts."""
    out: list[dict] = []
    for case in CASES:
        out.extend(c.as_dict() for c in case())
    return out
