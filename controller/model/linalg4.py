"""4x4 linear algebra in plain floats (faster than numpy at this size; see tools/bench_model).

LU with partial pivoting unrolled over 16 scalars (no lists, no allocation: it runs in the
control cycle), solves and the 1-norm condition number; used by the statics, forward kinematics
(Newton steps) and the elastic equilibrium.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["lu_solve4", "solve4"]


def solve4(A: Sequence[Sequence[float]], b: Sequence[float]) -> list[float] | None:
    """Solve A x = b (4x4 rows, not modified); None if A is singular."""
    (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = A
    x = [0.0, 0.0, 0.0, 0.0]
    if lu_solve4(a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33,
                 b[0], b[1], b[2], b[3], x, False) == 0.0:
        return None
    return x


def lu_solve4(a00: float, a01: float, a02: float, a03: float,
              a10: float, a11: float, a12: float, a13: float,
              a20: float, a21: float, a22: float, a23: float,
              a30: float, a31: float, a32: float, a33: float,
              b0: float, b1: float, b2: float, b3: float,
              out: list, condition: bool) -> float:
    """Solve A x = b (A given as its 16 entries, row by row) into ``out[0:4]``.

    Row pivoting takes the first largest |entry| of each column; the multipliers are
    a_rk * (1/a_kk). Returns the 1-norm condition number ||A||_1 ||A^-1||_1
    when ``condition`` is true, else 1.0; returns 0.0 (never a condition number) and leaves
    ``out`` alone when A is singular (a pivot below 1e-300). Allocates nothing.
    """
    if condition:
        na = abs(a00) + abs(a10) + abs(a20) + abs(a30)
        v = abs(a01) + abs(a11) + abs(a21) + abs(a31)
        if v > na:
            na = v
        v = abs(a02) + abs(a12) + abs(a22) + abs(a32)
        if v > na:
            na = v
        v = abs(a03) + abs(a13) + abs(a23) + abs(a33)
        if v > na:
            na = v
    # column 0: pivot (the first largest |a_r0|), swap whole rows with b, eliminate
    piv, best = 0, abs(a00)
    v = abs(a10)
    if v > best:
        piv, best = 1, v
    v = abs(a20)
    if v > best:
        piv, best = 2, v
    v = abs(a30)
    if v > best:
        piv, best = 3, v
    if best < 1e-300:
        return 0.0
    if piv == 1:
        a00, a01, a02, a03, b0, a10, a11, a12, a13, b1 = a10, a11, a12, a13, b1, a00, a01, a02, a03, b0
    elif piv == 2:
        a00, a01, a02, a03, b0, a20, a21, a22, a23, b2 = a20, a21, a22, a23, b2, a00, a01, a02, a03, b0
    elif piv == 3:
        a00, a01, a02, a03, b0, a30, a31, a32, a33, b3 = a30, a31, a32, a33, b3, a00, a01, a02, a03, b0
    inv = 1.0 / a00
    f = a10 * inv
    a10 = f
    a11 -= f * a01
    a12 -= f * a02
    a13 -= f * a03
    f = a20 * inv
    a20 = f
    a21 -= f * a01
    a22 -= f * a02
    a23 -= f * a03
    f = a30 * inv
    a30 = f
    a31 -= f * a01
    a32 -= f * a02
    a33 -= f * a03
    # column 1
    piv, best = 1, abs(a11)
    v = abs(a21)
    if v > best:
        piv, best = 2, v
    v = abs(a31)
    if v > best:
        piv, best = 3, v
    if best < 1e-300:
        return 0.0
    if piv == 2:
        a10, a11, a12, a13, b1, a20, a21, a22, a23, b2 = a20, a21, a22, a23, b2, a10, a11, a12, a13, b1
    elif piv == 3:
        a10, a11, a12, a13, b1, a30, a31, a32, a33, b3 = a30, a31, a32, a33, b3, a10, a11, a12, a13, b1
    inv = 1.0 / a11
    f = a21 * inv
    a21 = f
    a22 -= f * a12
    a23 -= f * a13
    f = a31 * inv
    a31 = f
    a32 -= f * a12
    a33 -= f * a13
    # column 2
    if abs(a32) > abs(a22):
        a20, a21, a22, a23, b2, a30, a31, a32, a33, b3 = a30, a31, a32, a33, b3, a20, a21, a22, a23, b2
    if abs(a22) < 1e-300:
        return 0.0
    f = a32 * (1.0 / a22)
    a32 = f
    a33 -= f * a23
    if abs(a33) < 1e-300:
        return 0.0
    # forward (unit lower) and back substitution
    y1 = b1 - a10 * b0
    y2 = b2 - a20 * b0 - a21 * y1
    y3 = b3 - a30 * b0 - a31 * y1 - a32 * y2
    x3 = y3 / a33
    x2 = (y2 - a23 * x3) / a22
    x1 = (y1 - a12 * x2 - a13 * x3) / a11
    out[0] = (b0 - a01 * x1 - a02 * x2 - a03 * x3) / a00
    out[1] = x1
    out[2] = x2
    out[3] = x3
    if not condition:
        return 1.0
    # ||A^-1||_1: the largest column sum of U^-1 L^-1 (A^-1 = U^-1 L^-1 P has the same columns,
    # permuted); column k of L^-1 is the forward substitution of e_k, skipping its exact zeros
    z1 = -a10
    z2 = -a20 - a21 * z1
    z3 = -a30 - a31 * z1 - a32 * z2
    w3 = z3 / a33
    w2 = (z2 - a23 * w3) / a22
    w1 = (z1 - a12 * w2 - a13 * w3) / a11
    w0 = (1.0 - a01 * w1 - a02 * w2 - a03 * w3) / a00
    ni = 0.0
    v = abs(w0) + abs(w1) + abs(w2) + abs(w3)
    if v > ni:
        ni = v
    z2 = -a21
    z3 = -a31 - a32 * z2
    w3 = z3 / a33
    w2 = (z2 - a23 * w3) / a22
    w1 = (1.0 - a12 * w2 - a13 * w3) / a11
    w0 = (-a01 * w1 - a02 * w2 - a03 * w3) / a00
    v = abs(w0) + abs(w1) + abs(w2) + abs(w3)
    if v > ni:
        ni = v
    w3 = -a32 / a33
    w2 = (1.0 - a23 * w3) / a22
    w1 = (-a12 * w2 - a13 * w3) / a11
    w0 = (-a01 * w1 - a02 * w2 - a03 * w3) / a00
    v = abs(w0) + abs(w1) + abs(w2) + abs(w3)
    if v > ni:
        ni = v
    w3 = 1.0 / a33
    w2 = (-a23 * w3) / a22
    w1 = (-a12 * w2 - a13 * w3) / a11
    w0 = (-a01 * w1 - a02 * w2 - a03 * w3) / a00
    v = abs(w0) + abs(w1) + abs(w2) + abs(w3)
    if v > ni:
        ni = v
    return na * ni
