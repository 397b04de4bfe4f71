"""Potential and field coefficients of axisymmetric simulation charges (cylindrical r, z).

All coefficients use the *reduced* charge q = Q / (4*pi*eps0) [V*m]: the potential of a
unit reduced charge is G [1/m] and its field is (Gr, Gz) [1/m^2], so phi = q*G [V] and
E = q*(Gr, Gz) [V/m] in a homogeneous medium of relative permittivity 1. Points and charges
are in metres; (r, z) with r >= 0 the distance from the symmetry axis.

Charge kinds:
- ring: total charge q spread uniformly on a circle of radius a at height z0
  (complete elliptic integrals; scipy's ellipk/ellipe take the parameter m = k^2);
- point: a point charge on the axis at z0;
- line: a uniform line charge of total q on the axis from z0 to z1.

The functions broadcast: pass point arrays of shape (P, 1) and charge arrays of shape (1, N)
to get (P, N) coefficient matrices.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ellipe, ellipkm1

__all__ = [
    "RING", "POINT", "LINE",
    "ring_coefficients", "point_coefficients", "line_coefficients", "coefficients",
]

RING, POINT, LINE = 0, 1, 2

# Below this m = k^2 the ring's radial field uses its near-axis series (avoids cancellation).
_M_SERIES = 1e-7


def ring_coefficients(r, z, a, z0):
    """(G, Gr, Gz) of a ring of radius a [m] at height z0 [m] seen from points (r, z) [m].

    On the axis (r = 0) Gr = 0 exactly and G, Gz reduce to the point-like 1/sqrt(a^2+dz^2)
    forms. The coefficients are singular on the ring itself (r = a, z = z0).
    """
    r, z, a, z0 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (r, z, a, z0)))
    dz = z - z0
    rho1_sq = (r + a) ** 2 + dz**2          # squared distance to the far side of the ring
    rho2_sq = (r - a) ** 2 + dz**2          # squared distance to the near side
    rho1 = np.sqrt(rho1_sq)
    m = 4.0 * a * r / rho1_sq
    m1 = rho2_sq / rho1_sq                  # 1 - m, computed without cancellation
    kk = ellipkm1(m1)
    ee = ellipe(m)
    g = (2.0 / np.pi) * kk / rho1
    gz = (2.0 / np.pi) * dz * ee / (rho1 * rho2_sq)
    with np.errstate(divide="ignore", invalid="ignore"):
        gr_full = (kk - (a**2 - r**2 + dz**2) / rho2_sq * ee) / (np.pi * r * rho1)
    # near-axis series: E_r = (r/2) * phi0''(z), phi0 = 1/sqrt(a^2+dz^2)
    s_sq = a**2 + dz**2
    gr_series = 0.5 * r * (2.0 * dz**2 - a**2) / s_sq**2.5
    gr = np.where(m < _M_SERIES, gr_series, gr_full)
    return g, gr, gz


def point_coefficients(r, z, z0):
    """(G, Gr, Gz) of a point charge on the axis at height z0 [m] seen from (r, z) [m]."""
    r, z, z0 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (r, z, z0)))
    dz = z - z0
    d_sq = r**2 + dz**2
    d = np.sqrt(d_sq)
    d3 = d_sq * d
    return 1.0 / d, r / d3, dz / d3


def line_coefficients(r, z, z0, z1):
    """(G, Gr, Gz) of a uniform axial line charge from z0 to z1 [m] (total charge 1).

    Valid everywhere except on the segment itself; on the axis outside the segment the
    radial coefficient is exactly 0 (stable form for points near the axis extension).
    """
    r, z, z0, z1 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (r, z, z0, z1)))
    length = z1 - z0
    u0 = z0 - z
    u1 = z1 - z
    d0 = np.sqrt(r**2 + u0**2)
    d1 = np.sqrt(r**2 + u1**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_off = np.arcsinh(u1 / r) - np.arcsinh(u0 / r)
        g_axis = np.sign(u1) * np.log(np.abs(u1) / np.abs(u0))
    g = np.where(r > 0.0, g_off, g_axis) / length
    gz = (1.0 / d1 - 1.0 / d0) / length
    # u1/d1 - u0/d0, written without cancellation when u0, u1 have the same sign
    same = (u0 * u1) > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = (r / u0) ** 2
        x1 = (r / u1) ** 2
        s0 = np.sqrt(1.0 + x0)
        s1 = np.sqrt(1.0 + x1)
        diff_same = np.sign(u1) * r * (1.0 / u0**2 - 1.0 / u1**2) / (s0 * s1 * (s0 + s1))
        diff_gen = (u1 / d1 - u0 / d0) / r
    gr = np.where(same, diff_same, diff_gen) / length
    return g, gr, gz


def coefficients(r, z, kind, a, z0, z1, ground_z=None):
    """Coefficient matrices (G, Gr, Gz), shape (P, N), for P points and N charges.

    r, z: point coordinates, shape (P,). kind, a, z0, z1: charge arrays, shape (N,)
    (kind RING uses a, z0; POINT uses z0; LINE uses z0..z1). ground_z: height of an
    infinite grounded plane (image charges of opposite sign), or None for free space.
    """
    r = np.asarray(r, dtype=float)[:, None]
    z = np.asarray(z, dtype=float)[:, None]
    kind = np.asarray(kind)
    a = np.asarray(a, dtype=float)
    z0 = np.asarray(z0, dtype=float)
    z1 = np.asarray(z1, dtype=float)
    out = [np.zeros((r.shape[0], kind.shape[0])) for _ in range(3)]
    mirrors = [(1.0, z0, z1)]
    if ground_z is not None:
        mirrors.append((-1.0, 2.0 * ground_z - z0, 2.0 * ground_z - z1))
    for sign, zz0, zz1 in mirrors:
        for k in (RING, POINT, LINE):
            idx = np.nonzero(kind == k)[0]
            if idx.size == 0:
                continue
            if k == RING:
                cs = ring_coefficients(r, z, a[idx][None, :], zz0[idx][None, :])
            elif k == POINT:
                cs = point_coefficients(r, z, zz0[idx][None, :])
            else:
                lo = np.minimum(zz0[idx], zz1[idx])[None, :]
                hi = np.maximum(zz0[idx], zz1[idx])[None, :]
                cs = line_coefficients(r, z, lo, hi)
            for o, c in zip(out, cs):
                o[:, idx] += sign * c
    return tuple(out)
