"""4x4 linear algebra in plain floats (faster than numpy at this size; see tools/bench_model).

LU with partial pivoting, solves, used by the statics (tensions + condition number), forward
kinematics (Newton steps) and the elastic equilibrium.
"""

from __future__ import annotations

from typing import Sequence

__all__ = ["lu4", "lu_solve", "solve4"]


def lu4(A: list[list[float]]):
    """In-place LU of a 4x4 (list of row lists) with partial pivoting.

    Returns (LU rows, permutation) or None if singular."""
    perm = [0, 1, 2, 3]
    for k in range(4):
        piv, best = k, abs(A[k][k])
        for r in range(k + 1, 4):
            v = abs(A[r][k])
            if v > best:
                piv, best = r, v
        if best < 1e-300:
            return None
        if piv != k:
            A[k], A[piv] = A[piv], A[k]
            perm[k], perm[piv] = perm[piv], perm[k]
        rk = A[k]
        inv = 1.0 / rk[k]
        for r in range(k + 1, 4):
            rr = A[r]
            f = rr[k] * inv
            rr[k] = f
            for c in range(k + 1, 4):
                rr[c] -= f * rk[c]
    return A, perm


def lu_solve(LU, perm, b: Sequence[float]) -> list[float]:
    """Solve with the factors of :func:`lu4`."""
    y = [b[perm[0]], b[perm[1]], b[perm[2]], b[perm[3]]]
    for i in range(1, 4):
        row = LU[i]
        s = y[i]
        for j in range(i):
            s -= row[j] * y[j]
        y[i] = s
    for i in (3, 2, 1, 0):
        row = LU[i]
        s = y[i]
        for j in range(i + 1, 4):
            s -= row[j] * y[j]
        y[i] = s / row[i]
    return y


def solve4(A: Sequence[Sequence[float]], b: Sequence[float]) -> list[float] | None:
    """Solve A x = b (4x4, not modified); None if A is singular."""
    lu = lu4([list(A[0]), list(A[1]), list(A[2]), list(A[3])])
    if lu is None:
        return None
    return lu_solve(lu[0], lu[1], b)
