"""Axisymmetric charge simulation method (CSM): problem description, assembly, solve.

Geometry lives in the meridian half plane (r >= 0, z), metres. A problem is a set of
boundary *edges* (straight segments or circular arcs); each edge separates side ``a`` from
side ``b`` and its unit normal points from a into b:

- conductor | medium (side a a conductor): contour points with the Dirichlet condition
  phi = V_c in the medium; one simulation charge per contour point, placed inside the
  conductor at ``assignment_factor`` x the local contour spacing behind the surface. A
  conductor's charges act in every medium (they lie inside metal, outside every dielectric).
- medium | medium (a dielectric interface): two charge sets, one placed in b that acts only
  in a and one placed in a that acts only in b; two conditions per contour point
  (continuity of potential and of normal flux density eps*E_n).

Conductors have a fixed potential or float (unknown potential, given net free charge,
default 0). The free charge of a conductor that touches a single medium M is
4*pi*eps0*eps_M*sum(own reduced charges) (Gauss, exact); one touching several media uses
the flux of D over its surface (quadrature at the contour points). An optional uniform
background field along +z (far electrodes) and an optional grounded plane (image charges)
complete the model. Charges at less than half a contour spacing from the axis become point
charges on the axis. Accuracy is measured, not assumed: see ``Solution.check_errors``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .kernels import POINT, RING, coefficients

__all__ = [
    "EPS0", "Conductor", "Medium", "Edge", "Problem", "Discretization", "Solution",
    "discretize", "solve", "line_edge", "arc_edge",
]

log = logging.getLogger(__name__)

EPS0 = 8.8541878128e-12  # F/m
FOUR_PI_EPS0 = 4.0 * math.pi * EPS0

Grade = Literal["both", "start", "end", "none"]


@dataclass(frozen=True)
class Conductor:
    """An electrode: fixed ``potential_v`` [V], or floating (None) with ``net_charge_c`` [C]."""

    name: str
    potential_v: float | None
    net_charge_c: float = 0.0


@dataclass(frozen=True)
class Medium:
    """A linear dielectric with relative permittivity ``eps_r`` (air: 1.0)."""

    name: str
    eps_r: float


@dataclass(frozen=True)
class Edge:
    """One boundary piece; normal points from ``side_a`` into ``side_b``.

    kind "line": from p0 to p1 (r, z) [m]; the normal is the tangent turned clockwise
    (side b on the right when walking p0 -> p1 with r to the right and z up).
    kind "arc": centre (0, zc) on the axis, radius [m], polar angles theta0 -> theta1 [rad]
    measured from +z; the normal is radial, outward if ``outward`` else inward.
    ``grade`` clusters contour points toward the edge's ends (corners, junctions);
    ``max_spacing_m`` caps the spacing (thin bodies: the charges must stay inside).
    """

    kind: Literal["line", "arc"]
    side_a: str
    side_b: str
    p0: tuple[float, float] = (0.0, 0.0)
    p1: tuple[float, float] = (0.0, 0.0)
    zc: float = 0.0
    radius: float = 0.0
    theta0: float = 0.0
    theta1: float = 0.0
    outward: bool = True
    grade: Grade = "both"
    max_spacing_m: float = math.inf

    @property
    def length_m(self) -> float:
        if self.kind == "line":
            return math.hypot(self.p1[0] - self.p0[0], self.p1[1] - self.p0[1])
        return abs(self.theta1 - self.theta0) * self.radius

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Points (r, z) and unit normals (nr, nz) at parameters t in [0, 1]."""
        t = np.asarray(t, dtype=float)
        if self.kind == "line":
            (r0, z0), (r1, z1) = self.p0, self.p1
            length = self.length_m
            tr, tz = (r1 - r0) / length, (z1 - z0) / length
            r = r0 + t * (r1 - r0)
            z = z0 + t * (z1 - z0)
            return r, z, np.full_like(t, tz), np.full_like(t, -tr)
        th = self.theta0 + t * (self.theta1 - self.theta0)
        sgn = 1.0 if self.outward else -1.0
        nr, nz = np.sin(th), np.cos(th)
        return self.radius * nr, self.zc + self.radius * nz, sgn * nr, sgn * nz


def line_edge(a: str, b: str, p0, p1, grade: Grade = "both", max_spacing_m: float = math.inf):
    """A straight edge p0 -> p1 with side b on the right (see Edge)."""
    return Edge("line", a, b, p0=(float(p0[0]), float(p0[1])), p1=(float(p1[0]), float(p1[1])),
                grade=grade, max_spacing_m=max_spacing_m)


def arc_edge(a: str, b: str, zc: float, radius: float, theta0: float = 0.0,
             theta1: float = math.pi, outward: bool = True, grade: Grade = "none",
             max_spacing_m: float = math.inf):
    """A circular arc centred on the axis (a sphere's meridian); see Edge."""
    return Edge("arc", a, b, zc=float(zc), radius=float(radius), theta0=float(theta0),
                theta1=float(theta1), outward=outward, grade=grade, max_spacing_m=max_spacing_m)


@dataclass(frozen=True)
class Problem:
    """A CSM problem: conductors, media, edges, and optional background / ground plane.

    ``background_field_v_per_m`` is a uniform field E0 along +z acting in every medium, with
    potential ``background_potential_v - E0*z``. ``ground_z`` is an infinite grounded plane.
    ``regions`` are closed polygons (name, array (n, 2) of r, z) used to tell which body a
    field point lies in; anything outside every region is ``outer_medium``.
    """

    conductors: tuple[Conductor, ...]
    media: tuple[Medium, ...]
    edges: tuple[Edge, ...]
    outer_medium: str = "air"
    background_field_v_per_m: float = 0.0
    background_potential_v: float = 0.0
    ground_z: float | None = None
    regions: tuple[tuple[str, np.ndarray], ...] = field(default=(), compare=False)

    def medium(self, name: str) -> Medium:
        for m in self.media:
            if m.name == name:
                return m
        raise KeyError(name)

    def conductor(self, name: str) -> Conductor:
        for c in self.conductors:
            if c.name == name:
                return c
        raise KeyError(name)


@dataclass(frozen=True)
class Discretization:
    """Contour points, check points and charges of a problem (plain arrays, metres)."""

    # contour points
    pr: np.ndarray
    pz: np.ndarray
    pnr: np.ndarray
    pnz: np.ndarray
    ph: np.ndarray              # local contour spacing [m] (quadrature weight)
    pedge: np.ndarray           # edge index
    pt0: np.ndarray             # edge parameter at the start of the point's sub-interval
    pt1: np.ndarray             # ... and at its end
    # check points (between contour points)
    cr: np.ndarray
    cz: np.ndarray
    cnr: np.ndarray
    cnz: np.ndarray
    cedge: np.ndarray
    # charges
    kind: np.ndarray
    qa: np.ndarray
    qz0: np.ndarray
    qz1: np.ndarray
    active: np.ndarray          # (n_media, n_charges) bool
    owner: np.ndarray           # conductor index or -1
    point_of_charge: np.ndarray  # contour point index the charge belongs to


GRADING_RATIO = 1.25     # growth of the contour spacing away from a graded end
MIN_SPACING_FRACTION = 0.04  # spacing at a graded end, as a fraction of the edge's max spacing


def _param_nodes(length: float, h_max: float, grade: Grade) -> np.ndarray:
    """Node parameters in [0, 1]: spacing h(d) = min(h_max, h_min + (q-1) d), d the
    distance to the nearest graded end (smooth geometric grading; uniform if "none")."""
    if grade == "none":
        n = max(2, math.ceil(length / h_max))
        return np.linspace(0.0, 1.0, n + 1)
    h_min = MIN_SPACING_FRACTION * h_max
    s = np.linspace(0.0, length, 4001)
    d_start = s if grade in ("both", "start") else np.full_like(s, np.inf)
    d_end = length - s if grade in ("both", "end") else np.full_like(s, np.inf)
    d = np.minimum(d_start, d_end)
    h = np.minimum(h_max, h_min + (GRADING_RATIO - 1.0) * d)
    dens = 1.0 / h
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(s))])
    n = max(2, math.ceil(cum[-1]))
    t = np.interp(np.linspace(0.0, cum[-1], n + 1), cum, s) / length
    t[0], t[-1] = 0.0, 1.0
    return t


def discretize(problem: Problem, spacing_m: float, assignment_factor: float) -> Discretization:
    """Place contour points (max spacing ``spacing_m``, capped per edge) and charges."""
    if not (spacing_m > 0 and math.isfinite(spacing_m)):
        raise ValueError(f"spacing_m must be a positive length, got {spacing_m!r}")
    if not (0.2 <= assignment_factor <= 5.0):
        raise ValueError(f"assignment_factor must be in [0.2, 5], got {assignment_factor!r}")
    media = [m.name for m in problem.media]
    conds = [c.name for c in problem.conductors]
    P = {k: [] for k in ("r", "z", "nr", "nz", "h", "e", "t0", "t1")}
    C = {k: [] for k in ("r", "z", "nr", "nz", "e")}
    Q = {k: [] for k in ("r", "z", "owner", "act", "pt")}
    n_pts = 0
    for ei, edge in enumerate(problem.edges):
        a_is_c = edge.side_a in conds
        if edge.side_b not in media:
            raise ValueError(f"edge {ei}: side_b {edge.side_b!r} is not a medium of the problem")
        if not a_is_c and edge.side_a not in media:
            raise ValueError(f"edge {ei}: side_a {edge.side_a!r} is neither a conductor nor a medium")
        h_max = min(spacing_m, edge.max_spacing_m)
        t = _param_nodes(edge.length_m, h_max, edge.grade)
        n = t.size - 1
        tm = 0.5 * (t[1:] + t[:-1])
        r, z, nr, nz = edge.at(tm)
        h = np.diff(t) * edge.length_m
        rc, zc, nrc, nzc = edge.at(t[1:-1])
        for k, v in zip(("r", "z", "nr", "nz", "h"), (r, z, nr, nz, h)):
            P[k].append(v)
        P["e"].append(np.full(n, ei))
        P["t0"].append(t[:-1])
        P["t1"].append(t[1:])
        for k, v in zip(("r", "z", "nr", "nz"), (rc, zc, nrc, nzc)):
            C[k].append(v)
        C["e"].append(np.full(n - 1, ei))
        idx = np.arange(n_pts, n_pts + n)
        off = assignment_factor * h
        if a_is_c:
            act = np.ones((len(media), n), dtype=bool)
            Q["r"].append(r - off * nr)
            Q["z"].append(z - off * nz)
            Q["owner"].append(np.full(n, conds.index(edge.side_a)))
            Q["act"].append(act)
            Q["pt"].append(idx)
        else:
            ia, ib = media.index(edge.side_a), media.index(edge.side_b)
            act_a = np.zeros((len(media), n), dtype=bool)
            act_a[ia] = True
            act_b = np.zeros((len(media), n), dtype=bool)
            act_b[ib] = True
            Q["r"] += [r + off * nr, r - off * nr]
            Q["z"] += [z + off * nz, z - off * nz]
            Q["owner"] += [np.full(n, -1), np.full(n, -1)]
            Q["act"] += [act_a, act_b]
            Q["pt"] += [idx, idx]
        n_pts += n
    cat = np.concatenate
    qr = cat(Q["r"])
    h_of_charge = cat(P["h"])[cat(Q["pt"])]
    near_axis = qr < 0.5 * h_of_charge
    kind = np.where(near_axis, POINT, RING)
    qa = np.where(near_axis, 0.0, qr)
    qz = cat(Q["z"])
    return Discretization(
        pr=cat(P["r"]), pz=cat(P["z"]), pnr=cat(P["nr"]), pnz=cat(P["nz"]), ph=cat(P["h"]),
        pedge=cat(P["e"]), pt0=cat(P["t0"]), pt1=cat(P["t1"]),
        cr=cat(C["r"]), cz=cat(C["z"]), cnr=cat(C["nr"]), cnz=cat(C["nz"]), cedge=cat(C["e"]),
        kind=kind, qa=qa, qz0=qz, qz1=qz.copy(), active=np.concatenate(Q["act"], axis=1),
        owner=cat(Q["owner"]), point_of_charge=cat(Q["pt"]),
    )


def _single_medium(problem: Problem, ci: int) -> str | None:
    """The one medium a conductor touches, or None if it touches several."""
    name = problem.conductors[ci].name
    touched = {e.side_b for e in problem.edges if e.side_a == name}
    return touched.pop() if len(touched) == 1 else None


def _bg_potential(problem: Problem, z: np.ndarray) -> np.ndarray:
    return problem.background_potential_v - problem.background_field_v_per_m * np.asarray(z)


@dataclass(frozen=True)
class Solution:
    """Solved CSM problem: reduced charges q [V*m] and conductor potentials [V]."""

    problem: Problem
    disc: Discretization
    q: np.ndarray
    potentials_v: dict
    spacing_m: float
    assignment_factor: float

    @property
    def n_charges(self) -> int:
        return int(self.q.size)

    def _media_index(self, medium: str | np.ndarray, n: int) -> np.ndarray:
        names = [m.name for m in self.problem.media]
        if isinstance(medium, str):
            return np.full(n, names.index(medium))
        return np.array([names.index(m) for m in medium])

    def _eval(self, r, z, medium, chunk: int = 1500):
        r = np.atleast_1d(np.asarray(r, dtype=float))
        z = np.atleast_1d(np.asarray(z, dtype=float))
        mi = self._media_index(medium, r.size)
        d = self.disc
        phi, er, ez = np.empty(r.size), np.empty(r.size), np.empty(r.size)
        for s in range(0, r.size, chunk):
            sl = slice(s, s + chunk)
            g, gr, gz = coefficients(r[sl], z[sl], d.kind, d.qa, d.qz0, d.qz1, self.problem.ground_z)
            qm = d.active[mi[sl]] * self.q[None, :]          # (P, N) charges acting at each point
            phi[sl] = np.einsum("pn,pn->p", g, qm)
            er[sl] = np.einsum("pn,pn->p", gr, qm)
            ez[sl] = np.einsum("pn,pn->p", gz, qm)
        phi += _bg_potential(self.problem, z)
        ez += self.problem.background_field_v_per_m
        return phi, er, ez

    def potential(self, r, z, medium) -> np.ndarray:
        """Potential [V] at points (r, z) [m] evaluated with the charges acting in ``medium``."""
        return self._eval(r, z, medium)[0]

    def field(self, r, z, medium) -> tuple[np.ndarray, np.ndarray]:
        """Field (E_r, E_z) [V/m] at points (r, z) [m] in ``medium``."""
        _, er, ez = self._eval(r, z, medium)
        return er, ez

    def evaluate(self, r, z, medium) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phi [V], E_r, E_z [V/m]) at points in ``medium`` (a name or one name per point)."""
        return self._eval(r, z, medium)

    def conductor_charge_c(self, name: str) -> float:
        """Free charge [C] on a conductor (Gauss sum, or flux of D if it touches several media)."""
        ci = [c.name for c in self.problem.conductors].index(name)
        row, rhs_bg = _charge_row(self.problem, self.disc, ci)
        return FOUR_PI_EPS0 * (float(row @ self.q) + rhs_bg)

    def check_errors(self, corner_exclusion_m: float = 1e-3) -> dict:
        """Boundary-condition errors at the check points between contour points.

        Returns max |phi - V_c| / V_ref on conductor edges, max |phi_a - phi_b| / V_ref and
        max |D_a,n - D_b,n| / D_ref on interfaces (D_ref = max |D_n| at the check points),
        V_ref = the largest conductor or background potential scale.
        """
        d, p = self.disc, self.problem
        vref = max([abs(v) for v in self.potentials_v.values()] +
                   [abs(p.background_potential_v)] +
                   [abs(p.background_field_v_per_m) * _extent(d)], default=1.0) or 1.0
        out = {}
        for tag, excl in (("", 0.0), ("_away_from_corners", corner_exclusion_m)):
            out.update({k + tag: v for k, v in self._check(vref, excl).items()})
        out["corner_exclusion_m"] = corner_exclusion_m
        out["v_ref_v"] = vref
        out["n_charges"] = self.n_charges
        return out

    def _check(self, vref: float, excl: float) -> dict:
        d, p = self.disc, self.problem
        conds = [c.name for c in p.conductors]
        pot_err, cont_err, flux_vals, flux_err = [0.0], [0.0], [0.0], [0.0]
        for ei, edge in enumerate(p.edges):
            sel = d.cedge == ei
            if excl > 0 and edge.kind == "line":
                r0, z0 = edge.p0
                r1, z1 = edge.p1
                dist = np.minimum(np.hypot(d.cr - r0, d.cz - z0), np.hypot(d.cr - r1, d.cz - z1))
                sel = sel & ((dist > excl) | np.array([edge.grade == "none"]))
                if edge.grade in ("start", "end"):      # the axis end is not a corner
                    other = edge.p1 if edge.grade == "end" else edge.p0
                    dist = np.hypot(d.cr - other[0], d.cz - other[1])
                    sel = (d.cedge == ei) & (dist > excl)
            if not sel.any():
                continue
            r, z, nr, nz = d.cr[sel], d.cz[sel], d.cnr[sel], d.cnz[sel]
            phb, erb, ezb = self._eval(r, z, edge.side_b)
            if edge.side_a in conds:
                pot_err.append(float(np.max(np.abs(phb - self.potentials_v[edge.side_a]))) / vref)
            else:
                pha, era, eza = self._eval(r, z, edge.side_a)
                ea, eb = p.medium(edge.side_a).eps_r, p.medium(edge.side_b).eps_r
                cont_err.append(float(np.max(np.abs(pha - phb))) / vref)
                da = ea * (era * nr + eza * nz)
                db = eb * (erb * nr + ezb * nz)
                flux_vals.append(float(np.max(np.abs(np.concatenate([da, db])))))
                flux_err.append(float(np.max(np.abs(da - db))))
        dref = max(flux_vals) or 1.0
        return {
            "conductor_potential_rel": max(pot_err),
            "interface_potential_rel": max(cont_err),
            "interface_flux_rel": max(flux_err) / dref,
        }


def _extent(d: Discretization) -> float:
    return float(max(np.ptp(d.pr), np.ptp(d.pz), 1e-12))


def _charge_row(problem: Problem, d: Discretization, ci: int) -> tuple[np.ndarray, float]:
    """Row vector w with free charge / (4 pi eps0) = w @ q + const (background part)."""
    single = _single_medium(problem, ci)
    if single is not None:
        eps = problem.medium(single).eps_r
        return eps * (d.owner == ci).astype(float), 0.0
    # flux of D over the conductor's surface: 4-point Gauss-Legendre on every sub-interval
    name = problem.conductors[ci].name
    media = [m.name for m in problem.media]
    xg, wg = np.polynomial.legendre.leggauss(4)
    w_all, const = [], 0.0
    for ei, edge in enumerate(problem.edges):
        if edge.side_a != name:
            continue
        sel = d.pedge == ei
        t0, t1 = d.pt0[sel], d.pt1[sel]
        t = (0.5 * (t0 + t1)[:, None] + 0.5 * (t1 - t0)[:, None] * xg[None, :]).ravel()
        wt = (0.5 * (t1 - t0)[:, None] * wg[None, :]).ravel() * edge.length_m
        r, z, nr, nz = edge.at(t)
        mi = media.index(edge.side_b)
        eps = problem.media[mi].eps_r
        _, gr, gz = coefficients(r, z, d.kind, d.qa, d.qz0, d.qz1, problem.ground_z)
        gn = (gr * nr[:, None] + gz * nz[:, None]) * d.active[mi][None, :]
        w = 0.5 * eps * r * wt
        w_all.append(w @ gn)
        const += 0.5 * float(np.sum(w * problem.background_field_v_per_m * nz))
    return np.sum(w_all, axis=0), const


def solve(problem: Problem, spacing_m: float, assignment_factor: float = 2.0) -> Solution:
    """Discretise and solve the CSM system (dense, equilibrated rows)."""
    d = discretize(problem, spacing_m, assignment_factor)
    media = [m.name for m in problem.media]
    conds = [c.name for c in problem.conductors]
    floating = [i for i, c in enumerate(problem.conductors) if c.potential_v is None]
    n_q = d.kind.size
    n_unk = n_q + len(floating)
    g, gr, gz = coefficients(d.pr, d.pz, d.kind, d.qa, d.qz0, d.qz1, problem.ground_z)
    gn = gr * d.pnr[:, None] + gz * d.pnz[:, None]
    bg_phi = _bg_potential(problem, d.pz)
    bg_en = problem.background_field_v_per_m * d.pnz
    rows, rhs = [], []
    for ei, edge in enumerate(problem.edges):
        idx = np.nonzero(d.pedge == ei)[0]
        ib = media.index(edge.side_b)
        if edge.side_a in conds:
            ci = conds.index(edge.side_a)
            block = np.zeros((idx.size, n_unk))
            block[:, :n_q] = g[idx] * d.active[ib]
            c = problem.conductors[ci]
            if c.potential_v is None:
                block[:, n_q + floating.index(ci)] = -1.0
                rhs.append(-bg_phi[idx])
            else:
                rhs.append(c.potential_v - bg_phi[idx])
            rows.append(block)
        else:
            ia = media.index(edge.side_a)
            ea, eb = problem.media[ia].eps_r, problem.media[ib].eps_r
            blk_p = np.zeros((idx.size, n_unk))
            blk_p[:, :n_q] = g[idx] * d.active[ia] - g[idx] * d.active[ib]
            blk_f = np.zeros((idx.size, n_unk))
            blk_f[:, :n_q] = ea * gn[idx] * d.active[ia] - eb * gn[idx] * d.active[ib]
            rows += [blk_p, blk_f]
            rhs += [np.zeros(idx.size), -(ea - eb) * bg_en[idx]]
    for ci in floating:
        w, const = _charge_row(problem, d, ci)
        row = np.zeros((1, n_unk))
        row[0, :n_q] = w
        rows.append(row)
        rhs.append(np.array([problem.conductors[ci].net_charge_c / FOUR_PI_EPS0 - const]))
    a = np.vstack(rows)
    b = np.concatenate(rhs)
    if a.shape[0] != a.shape[1]:
        raise RuntimeError(f"CSM system not square: {a.shape}")
    scale = np.max(np.abs(a), axis=1)
    scale[scale == 0] = 1.0
    x = np.linalg.solve(a / scale[:, None], b / scale)
    pots = {c.name: c.potential_v for c in problem.conductors if c.potential_v is not None}
    for k, ci in enumerate(floating):
        pots[conds[ci]] = float(x[n_q + k])
    log.debug("CSM solved: %d charges, %d floating", n_q, len(floating))
    return Solution(problem, d, x[:n_q], pots, spacing_m, assignment_factor)
