"""The control cycle's model paths (StaticsSolver, FKSolver, lu_solve4 and the generic functions
built on them) give the numbers of the implementation before issue 17 (tests/model_before.py,
kept verbatim) bit for bit, agree with an independent numpy solve, take the general FK path when
full Newton steps are not enough, and allocate nothing per call in the steady state."""

from __future__ import annotations

import math
import random
import threading
import tracemalloc
from dataclasses import replace

import model_before as before
import numpy as np
import pytest

from controller.model.kinematics import FKError, FKResult, FKSolver, Geometry, Pose, cable_lengths, forward_kinematics
from controller.model.linalg4 import lu_solve4, solve4
from controller.model.statics import StaticsSolver, solve_statics


def _poses(rng, n, tilt=math.radians(30), yaw=1.6):
    out = [Pose(0.0, 0.0, 0.0, 0.05), Pose(0.0, 0.0, 0.7, 0.03), Pose(1e-9, -1e-9, 0.0, 0.05)]
    while len(out) < n:
        th = rng.uniform(0, 0.012) if rng.random() < 0.15 else rng.uniform(0, tilt)  # series branch
        az = rng.uniform(-math.pi, math.pi)
        out.append(Pose(th * math.cos(az), th * math.sin(az), rng.uniform(-yaw, yaw), rng.uniform(0.015, 0.09)))
    return out


def _numpy_statics(model, pose):
    """Independent oracle: the equilibrium built and solved with numpy (docs/model.md)."""
    r, p, yaw, d2 = pose
    W = np.array([[0, 0, p], [0, 0, -r], [-p, r, 0.0]])
    th = math.hypot(r, p)
    Rh = np.eye(3) + (math.sin(th) / th * W + (1 - math.cos(th)) / th**2 * (W @ W) if th > 1e-9 else W)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1.0]])
    q = np.array(model.geo.plat)
    Q = (Rh @ (Rz @ q.T + np.array([[0.0], [0.0], [d2]]))).T
    d = np.array(model.geo.base) - Q
    L = np.linalg.norm(d, axis=1)
    u = d / L[:, None]
    n = Rh[:, 2]
    A = np.vstack([np.cross(Q, u).T / model.geo.p_m, u @ n])
    mg = model.mass_kg * np.array(model.gravity_m_s2)
    fk = model.spring_rate_n_per_m * (model.free_length_m - (model.d1_m + d2))
    b = np.concatenate([-np.cross((d2 + model.com_along_shaft_m) * n, mg) / model.geo.p_m, [-(fk + mg @ n)]])
    return L, np.linalg.solve(A, b), np.linalg.cond(A, 1)


def test_statics_equal_to_before_bit_for_bit_and_to_numpy(model):
    rng = random.Random(17)
    solver = StaticsSolver(model)
    heavy = model.with_payload(1.2, 0.03).with_gravity((1.5, -2.0, -9.5))
    heavy_solver = StaticsSolver(heavy)
    for pose in _poses(rng, 600):
        for m, s in ((model, solver), (heavy, heavy_solver)):
            ref = before.solve_statics(m, pose)
            assert solve_statics(m, pose) == ref
            cond = s.solve(pose)
            assert (s.lengths_m, s.tensions_n, s.spring_force_n, cond, s.condition) == \
                (list(ref.lengths_m), list(ref.tensions_n), ref.spring_force_n, ref.condition, ref.condition)
            L, T, c = _numpy_statics(m, pose)
            assert s.lengths_m == pytest.approx(L, abs=1e-15)
            assert s.tensions_n == pytest.approx(T, rel=1e-9, abs=1e-9)
            assert s.condition == pytest.approx(c, rel=1e-9)


def test_statics_singular_as_before(model):
    # every cable through the same pair of holes: A has four equal columns (singular)
    geo = Geometry((model.geo.base[0],) * 4, (model.geo.plat[0],) * 4, model.d1_m, model.geo.p_m)
    m = replace(model, geo=geo)
    pose = Pose(0.05, -0.02, 0.1, 0.05)
    ref = before.solve_statics(m, pose)
    assert ref.condition == math.inf and all(math.isnan(t) for t in ref.tensions_n)
    res = solve_statics(m, pose)
    assert res.lengths_m == ref.lengths_m and res.condition == math.inf and res.spring_force_n == ref.spring_force_n
    assert all(math.isnan(t) for t in res.tensions_n)
    s = StaticsSolver(m)
    assert s.solve(pose) == math.inf and all(math.isnan(t) for t in s.tensions_n)


def test_lu_solve4_equal_to_before():
    rng = random.Random(4)
    for k in range(3000):
        A = [[rng.gauss(0, 1) * (10 ** rng.randint(-3, 3)) for _ in range(4)] for _ in range(4)]
        if k % 7 == 0:  # a zero leading entry forces a pivot; repeated entries tie the search
            A[0][0] = 0.0
            A[2][1] = A[3][1] = A[1][1]
        b = [rng.gauss(0, 1) for _ in range(4)]
        assert solve4(A, b) == before.solve4(A, b)
        out = [0.0] * 4
        cond = lu_solve4(*A[0], *A[1], *A[2], *A[3], *b, out, True)
        x_ref, cond_ref = before._solve_with_condition([row[:] for row in A], b)
        assert (out, cond) == (x_ref, cond_ref)
        assert cond == pytest.approx(np.linalg.cond(np.array(A), 1), rel=1e-8)
    sing = [[1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    out = [7.0] * 4
    assert lu_solve4(*sing[0], *sing[1], *sing[2], *sing[3], 1.0, 1.0, 1.0, 1.0, out, True) == 0.0
    assert out == [7.0] * 4 and solve4(sing, [1.0] * 4) is None


def _fk_before(geo, L, guess, tol, it):
    try:
        return before.forward_kinematics(geo, L, guess, tol_m=tol, max_iter=it)
    except FKError as e:
        return str(e)


def _fk_solver(s, L):
    try:
        s.solve(L)
        return FKResult(Pose(*s.pose), s.iterations, s.residual_m)
    except FKError as e:
        return str(e)


@pytest.mark.parametrize("tol,max_iter", [(1e-10, 12), (1e-12, 30)])
def test_fk_equal_to_before_warm_started(model, tol, max_iter):
    """Warm starts a cycle apart (up to 0.5 rad jumps): generic FK and FKSolver equal before."""
    geo = model.geo
    rng = random.Random(11)
    for step in (0.0, 1e-6, 1e-4, 1e-3, 1e-2, 0.1, 0.5):
        for x in _poses(rng, 60, tilt=math.radians(25), yaw=0.8):
            y = Pose(x[0] + step * rng.uniform(-1, 1), x[1] + step * rng.uniform(-1, 1),
                     x[2] + step * rng.uniform(-1, 1), x[3] + 0.04 * step * rng.uniform(-1, 1))
            L = cable_lengths(geo, y)
            ref = _fk_before(geo, L, x, tol, max_iter)
            try:
                assert forward_kinematics(geo, L, x, tol_m=tol, max_iter=max_iter) == ref
            except FKError as e:
                assert str(e) == ref
            assert _fk_solver(FKSolver(geo, x, tol_m=tol, max_iter=max_iter), L) == ref


def test_fk_fallback_near_the_edge_and_for_mirror_guesses(model):
    """Big jumps to the workspace edge and guesses on the mirror side need damping or another
    start: FKSolver falls back, with the numbers of before; a failure keeps the last pose."""
    geo = model.geo
    rng = random.Random(5)
    fallbacks = 0
    for _ in range(300):
        th, az = rng.uniform(0.3, 0.75), rng.uniform(-math.pi, math.pi)
        y = Pose(th * math.cos(az), th * math.sin(az), rng.uniform(-1.5, 1.5), rng.uniform(0.01, 0.1))
        g = Pose(-y[0] * rng.uniform(0, 1), -y[1] * rng.uniform(0, 1), -y[2], rng.uniform(-0.1, 0.1))
        L = cable_lengths(geo, y)
        s = FKSolver(geo, g, tol_m=1e-10, max_iter=12)
        assert _fk_solver(s, L) == _fk_before(geo, L, g, 1e-10, 12)
        fallbacks += s.fallbacks
    assert fallbacks >= 50
    # inconsistent or invalid lengths: FKError as before, the guess kept for the next cycle
    s = FKSolver(geo, Pose(0.01, 0.02, 0.03, 0.05), tol_m=1e-10, max_iter=12)
    for bad in ([0.30, 0.05, 0.144, 0.144], [0.1, math.nan, 0.1, 0.1], [0.1, -0.1, 0.1, 0.1], [0.1, 0.1, 0.1]):
        with pytest.raises(FKError) as ei:
            s.solve(bad)
        assert str(ei.value) == _fk_before(geo, bad, Pose(0.01, 0.02, 0.03, 0.05), 1e-10, 12)
        assert s.pose == [0.01, 0.02, 0.03, 0.05]
    # no guess: the standard starts, as forward_kinematics without a guess
    s = FKSolver(geo, None)
    L = cable_lengths(geo, Pose(0.1, -0.2, 0.3, 0.04))
    assert _fk_solver(s, L) == _fk_before(geo, L, None, 1e-12, 30) and s.fallbacks == 1


def _full_speed_move(n, dt=0.002):
    """Poses 2 ms apart along a move at the configured speed limits (30 deg/s, 20 mm/s)."""
    w = math.radians(30.0)
    out = []
    for k in range(n):
        t = k * dt
        out.append(Pose(0.25 * math.sin(w * t / 0.25), 0.25 * math.sin(w * t / 0.25 + 1.0),
                        0.6 * math.sin(w * t / 0.6), 0.05 + 0.015 * math.sin(0.02 * t / 0.015)))
    return out


def _unshared(geo):
    """The geometry with cables 3 and 4 at platform holes of their own (slightly moved), so that
    FKSolver cannot take Q_3, Q_4 from cables 1 and 2."""
    plat = list(geo.plat)
    plat[2] = (plat[2][0] + 0.002, plat[2][1] - 0.001, plat[2][2])
    plat[3] = (plat[3][0] - 0.001, plat[3][1] + 0.002, plat[3][2])
    return Geometry(geo.base, tuple(plat), geo.d1_m, geo.p_m)


@pytest.mark.parametrize("holes", ["shared", "unshared"])
def test_fk_solver_follows_a_move_like_the_loop(model, holes):
    """The loop's use: each cycle warm-starts at the previous solution (tol 1e-10, 12 steps),
    starting from the cable state the previous solve ended with; the platform holes shared by
    two cables each (the config's) or not: the numbers of before, bit for bit."""
    geo = model.geo if holes == "shared" else _unshared(model.geo)
    from controller.model.kinematics import _shares_platform_holes
    assert _shares_platform_holes(geo) == (holes == "shared")
    moves = _full_speed_move(1500)
    s = FKSolver(geo, moves[0], tol_m=1e-10, max_iter=12)
    guess = moves[0]
    hist = [0] * 13
    for x in moves:
        L = cable_lengths(geo, x)
        ref = before.forward_kinematics(geo, L, guess, tol_m=1e-10, max_iter=12)
        guess = ref.pose
        s.solve(L)
        assert (s.pose, s.iterations, s.residual_m) == (list(ref.pose), ref.iterations, ref.residual_m)
        assert s.pose == pytest.approx(list(x), abs=1e-9)   # closed form: the pose the lengths came from
        hist[s.iterations] += 1
    assert s.fallbacks == 0 and sum(hist[:3]) == len(moves)


def _traced(fn, args, n, windows=3):
    """Bytes (current, peak) above the level at the start of each of ``windows`` runs of n calls
    fn(a), a from ``args`` in order, after n traced warm-up calls (objects CPython keeps on its
    free lists settle). The loop makes no objects of its own; reading the counters does (a
    constant few bytes in the peak)."""
    out = []
    chunks = [args[w * n:(w + 1) * n] for w in range(windows + 1)]
    tracemalloc.start()
    try:
        for a in chunks[0]:
            fn(a)
        for chunk in chunks[1:]:
            base, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for a in chunk:
                fn(a)
            cur, peak = tracemalloc.get_traced_memory()
            out.append((cur - base, peak - base))
    finally:
        tracemalloc.stop()
    return out


def test_cycle_paths_allocate_nothing_per_call(model):
    geo = model.geo
    moves = _full_speed_move(4000)
    lengths = [list(cable_lengths(geo, x)) for x in moves]
    statics = StaticsSolver(model)
    fk = FKSolver(geo, moves[0], tol_m=1e-10, max_iter=12)
    n = 1000
    bare = _traced(lambda a: None, moves, n)
    floor = bare[0][1]
    assert bare == [(0, floor)] * 3 and floor < 100   # the harness's own, the same every window
    # and it sees allocation: the generic call builds two lists and a NamedTuple per call, the
    # implementation before issue 17 many more
    assert all(peak >= floor + 128 for _, peak in _traced(lambda a: solve_statics(model, a), moves, 100))
    assert all(peak >= floor + 400 for _, peak in _traced(lambda a: before.solve_statics(model, a), moves, 100))
    for fn, args in ((statics.solve, moves), (fk.solve, lengths)):
        # an object kept per call would grow 1000 blocks a window, one made and dropped per call
        # would lift the peak as the generic call's does; what is left is CPython's float free
        # list settling (a few floats, depending on the poses; more in the first window)
        # tracemalloc counts every thread: a background thread another test left behind (a
        # writer, a bridge) can allocate inside a window; such a window is measured again (at
        # most 3 times), an allocating solver fails every time
        for _attempt in range(3):
            w = _traced(fn, args, n)
            if all(cur <= 64 for cur, _ in w) and all(peak <= floor + 96 for _, peak in w[1:]):
                break
        assert all(cur <= 64 for cur, _ in w), (w, floor, [t.name for t in threading.enumerate()])
        assert all(peak <= floor + 96 for _, peak in w[1:]), (w, floor, [t.name for t in threading.enumerate()])
    assert fk.fallbacks == 0
