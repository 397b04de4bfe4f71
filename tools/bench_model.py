"""Benchmark of the model on the control cycle's hot path (run: tools/bench_model).

Prints median and p99 microseconds per call of IK + statics in plain floats (the shipped
code) and in an equivalent numpy implementation (kept here only as the comparison), of FK
(warm-started as in the loop, and cold from home), and of auto-lift. Also the ratio
numpy/plain, which is stable on a noisy machine.
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from controller.config import load_config  # noqa: E402
from controller.model.kinematics import Pose, cable_lengths, forward_kinematics  # noqa: E402
from controller.model.joint import model_from_joint  # noqa: E402
from controller.model.statics import auto_lift, solve_statics  # noqa: E402


def numpy_ik_statics(model, pose, P, q):
    """The same IK + statics with numpy arrays (4 cables, np.linalg.solve + cond)."""
    r, p, yaw, d2 = pose
    w = np.array([r, p, 0.0])
    th = float(np.linalg.norm(w))
    W = np.array([[0, 0, p], [0, 0, -r], [-p, r, 0]])
    if th < 1e-8:
        Rh = np.eye(3) + W
    else:
        Rh = np.eye(3) + math.sin(th) / th * W + (1 - math.cos(th)) / th**2 * (W @ W)
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    Q = (Rh @ (Rz @ q.T + np.array([[0], [0], [d2]]))).T
    d = P - Q
    L = np.linalg.norm(d, axis=1)
    u = d / L[:, None]
    n = Rh[:, 2]
    A = np.vstack([np.cross(Q, u).T / model.geo.p_m, u @ n])
    mg = model.mass_kg * np.array(model.gravity_m_s2)
    G = (d2 + model.com_along_shaft_m) * n
    fk = model.spring_rate_n_per_m * (model.free_length_m - (model.d1_m + d2))
    b = np.concatenate([-np.cross(G, mg) / model.geo.p_m, [-(fk + mg @ n)]])
    T = np.linalg.solve(A, b)
    return L, T, fk, np.linalg.cond(A, 1)


def bench(fn, args_list, repeat):
    times = []
    n = len(args_list)
    gc.disable()
    try:
        for i in range(repeat):
            a = args_list[i % n]
            t0 = time.perf_counter_ns()
            fn(*a)
            times.append(time.perf_counter_ns() - t0)
    finally:
        gc.enable()
    times.sort()
    return statistics.median(times) / 1e3, times[int(0.99 * len(times))] / 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    cfg = load_config()
    model = model_from_joint(cfg.joint)
    rng = random.Random(0)
    poses = []
    for _ in range(500):
        th, az = rng.uniform(0, math.radians(18)), rng.uniform(-math.pi, math.pi)
        poses.append(Pose(th * math.cos(az), th * math.sin(az), rng.uniform(-0.7, 0.7), rng.uniform(0.03, 0.07)))
    P = np.array(model.geo.base)
    q = np.array(model.geo.plat)
    # agreement check
    worst = 0.0
    for x in poses[:50]:
        a = solve_statics(model, x)
        L, T, _, _ = numpy_ik_statics(model, x, P, q)
        worst = max(worst, float(np.max(np.abs(T - np.array(a.tensions_n)))))
    print(f"plain vs numpy tensions agree to {worst:.2e} N")

    rows = []
    rows.append(("IK + statics (plain floats, shipped)",) + bench(lambda x: solve_statics(model, x), [(x,) for x in poses], args.calls))
    rows.append(("IK + statics (numpy reference)",) + bench(lambda x: numpy_ik_statics(model, x, P, q), [(x,) for x in poses], args.calls // 2))
    # FK warm start: lengths of a pose 1 ms of motion away from the guess
    warm = []
    for x in poses:
        y = Pose(x[0] + 1e-4, x[1] - 1e-4, x[2] + 1e-4, x[3] + 1e-5)
        warm.append((cable_lengths(model.geo, y), x))
    rows.append(("FK warm start (loop)",) + bench(lambda L, g: forward_kinematics(model.geo, L, g), warm, args.calls // 2))
    cold = [(cable_lengths(model.geo, x),) for x in poses]
    rows.append(("FK cold start (from home)",) + bench(lambda L: forward_kinematics(model.geo, L), cold, args.calls // 10))
    reachable = []
    for x in poses:
        try:
            auto_lift(model, x[0], x[1], x[2], 23.5, 0.03, 0.07)
            reachable.append((x,))
        except ValueError:
            pass
    rows.append(("auto-lift (pretension, Illinois)",) + bench(
        lambda x: auto_lift(model, x[0], x[1], x[2], 23.5, 0.03, 0.07, tol_n=1e-6), reachable, args.calls // 20))
    print(f"{'call':40s} {'median us':>10s} {'p99 us':>10s}")
    for name, med, p99 in rows:
        print(f"{name:40s} {med:10.1f} {p99:10.1f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"numpy / plain floats (median): {ratio:.1f}x  -> plain floats kept")
    target = 25.0
    print(f"target IK + statics median <= {target:g} us: {'met' if rows[0][1] <= target else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
