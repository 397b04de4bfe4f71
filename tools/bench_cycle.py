"""Where the control cycle's time goes, phase by phase, and what it allocates (run:
tools/bench_cycle [--cycles N] [--loop-seconds S [--loop-rate HZ]] [--json]).

The Controller runs on the CiA 402 master + simulated drives on a virtual bus, on the simulated
clock (Controller.run_cycles: the same cycle code as the real-time loop, no sleeping, no RT),
through pretension and back-and-forth moves; the simulated drives are stepped between cycles,
outside the timed part. Each phase is timed by a thin wrapper (perf_counter_ns, adding well
under a microsecond): read (drives.poll + events), FK, estimate (the rest of it), interlocks
(check_measured), commands + procedures, plan (planner.step), map (IK + statics, rest lengths,
torques), check (check_output), send (drives.send: the master's encoding and frames), record
(ring + recorder), validation (the slice in the cycle's slack; run here with the validator's
clock held still, each validation finishing in one cycle, so its cost shows in fewer cycles).
Medians and p99 in microseconds, beside the bare plain-float reference of tools/bench_model
measured in the same run (the host may be shared: compare ratios).

With --loop-seconds, the same phases of the real-time loop as tools/bench_loop runs it (the
drives in their own process on a socket-pair bus: one system call per frame, as SocketCAN),
keys ``loop_<phase>_median_us`` / ``loop_<phase>_p99_us``.

Then tracemalloc, holding READY (the steady state): bytes allocated within each cycle above its
start (peak) and the growth over the cycles, on a drive set that allocates nothing itself (the
feedback frozen at rest), so that what it shows is the controller's.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import statistics
import sys
import time
import tracemalloc
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

PHASES = ("read", "fk", "estimate", "interlocks", "commands+procedures", "plan", "map", "check", "send",
          "record", "validation", "cycle")


def _pct(xs, q):
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] if s else math.nan


def bare_reference(x):
    """Plain floats, no calls: 100 multiply-adds (as tools/bench_model)."""
    a, b = x, 0.5
    for _ in range(25):
        a = a * 0.999 + b
        b = b * 0.998 + a
        a = a * 0.997 - b
        b = b * 0.996 - a
    return a


def reference_us(n=5000):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        bare_reference(1.0)
        ts.append(time.perf_counter_ns() - t0)
    return statistics.median(ts) / 1e3, _pct(ts, 0.99) / 1e3


class _Timer:
    """Accumulates the time of wrapped calls per phase for the current cycle."""

    def __init__(self, clock=None):
        self.clock = clock or time.perf_counter_ns     # ns; time.thread_time_ns: this thread's CPU
        self.cur = dict.fromkeys(PHASES, 0)
        self.rows = {k: [] for k in PHASES}

    def wrap(self, phase, fn):
        cur = self.cur
        clock = self.clock

        def timed(*a, **k):
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                cur[phase] += clock() - t0
        return timed

    def end_cycle(self, keep: bool):
        if keep:
            for k in PHASES:
                self.rows[k].append(self.cur[k])
        for k in PHASES:
            self.cur[k] = 0


def profile(cycles: int, seed_moves: int = 1) -> dict:
    """Per-phase medians and p99 (us) over ``cycles`` cycles of moves. The module attributes it
    wraps (the validator's clock, check_output, forward_kinematics) are restored after."""
    import controller.runtime.estimate as est_mod
    import controller.runtime.loop as loop_mod
    import controller.runtime.validator as validator_mod
    saved = (validator_mod.time, loop_mod.check_output, getattr(est_mod, "forward_kinematics", None))
    try:
        return _profile(cycles, seed_moves)
    finally:
        validator_mod.time, loop_mod.check_output = saved[0], saved[1]
        if saved[2] is not None:
            est_mod.forward_kinematics = saved[2]


def _profile(cycles: int, seed_moves: int) -> dict:
    import random

    from sim_rig import sim_controller, wait

    import controller.runtime.validator as validator_mod
    from controller.config import load_config
    from controller.control import commands as C

    validator_mod.time = types.SimpleNamespace(perf_counter=lambda: 0.0)
    cfg = load_config()
    timer = _Timer()
    with sim_controller(cfg, "benchcycle") as (ctl, sim, _m, _c):
        res = wait(ctl, ctl.submit(C.Pretension()))
        assert res.ok, res.error
        drives = ctl.drives
        drives.stepping = "thread"           # poll no longer steps the simulator: done below
        est = ctl.estimator
        if hasattr(est, "fk"):
            fk = est.fk
            class _FK:   # forwards the solver's results (the wrapper only times the call)
                def __init__(self, inner):
                    self.inner = inner
                    self.solve = timer.wrap("fk", inner.solve)

                @property
                def residual_m(self):
                    return self.inner.residual_m

                @property
                def pose(self):
                    return self.inner.pose
            est.fk = _FK(fk)
        _instrument(ctl, timer, fk_done=hasattr(est, "fk"))
        rng = random.Random(seed_moves)
        now = ctl._now
        kept = 0
        gc.collect()
        gc.disable()
        try:
            while kept < cycles:
                if ctl.state.value == "READY" and ctl.planner.mode == "idle" and ctl._pending is None:
                    D = math.radians
                    ctl.submit(C.Move(roll_rad=D(rng.uniform(-8, 8)), pitch_rad=D(rng.uniform(-8, 8)),
                                      yaw_rad=D(rng.uniform(-10, 10)), speed=rng.uniform(0.3, 1.0)))
                now = ctl._now + ctl.period_s
                sim.poll(now)                    # the drives' side, untimed
                ctl.run_cycles(1)
                timer.end_cycle(True)
                kept += 1
                assert ctl.state.value in ("READY", "MOVING"), ctl.history.active
        finally:
            gc.enable()
    rows = timer.rows
    # map: _plan_map_send less what it calls that is timed on its own
    rows["map"] = [m - p - c - s for m, p, c, s in zip(rows["map"], rows["plan"], rows["check"], rows["send"])]
    rows["estimate"] = [e - f for e, f in zip(rows["estimate"], rows["fk"])]
    out = {}
    for k in PHASES:
        xs = rows[k]
        out[k] = (statistics.median(xs) / 1e3, _pct(xs, 0.99) / 1e3)
    return out


def _instrument(ctl, timer, fk_done: bool):
    """Wrap the phases of ``ctl`` (this code's or the code before issue 17, whichever runs)."""
    import controller.runtime.estimate as est_mod
    import controller.runtime.loop as loop_mod
    w = timer.wrap
    drives = ctl.drives
    drives.poll = w("read", drives.poll)
    drives.events = w("read", drives.events)
    drives.send = w("send", drives.send)
    if not fk_done:                            # before issue 17: forward_kinematics per cycle
        est_mod.forward_kinematics = w("fk", est_mod.forward_kinematics)
    ctl._estimate = w("estimate", ctl._estimate)
    ctl._check_measured = w("interlocks", ctl._check_measured)
    ctl._commands = w("commands+procedures", ctl._commands)
    ctl._procedures = w("commands+procedures", ctl._procedures)
    ctl.planner.step = w("plan", ctl.planner.step)
    loop_mod.check_output = w("check", loop_mod.check_output)
    ctl._plan_map_send = w("map", ctl._plan_map_send)
    ctl._record = w("record", ctl._record)
    ctl._validate = w("validation", ctl._validate)
    ctl._cycle = w("cycle", ctl._cycle)


def loop_profile(rate_hz: float, seconds: float, cpu: bool = False) -> dict:
    """Per-phase medians and p99 (us) of the REAL-TIME loop as tools/bench_loop runs it (the
    drives in their own process on a socket-pair bus, SCHED_FIFO when permitted), over the
    cycles READY or MOVING: the same wrappers as ``profile`` on the Controller bench_loop
    starts. The master's frame I/O here is that of a bus with one system call per frame.
    ``cpu``: each phase's CPU time of the loop thread (time.thread_time_ns) instead of wall
    time: what a shared host's preemptions do not inflate (its cache and memory contention do)."""
    import bench_loop

    import controller.runtime.loop as loop_mod
    timer = _Timer(time.thread_time_ns if cpu else None)
    start0 = loop_mod.Controller.start

    def start(ctl):
        est = ctl.estimator
        inner_fk = est.fk

        class _FK:
            solve = staticmethod(timer.wrap("fk", inner_fk.solve))
            residual_m = property(lambda s: inner_fk.residual_m)
            pose = property(lambda s: inner_fk.pose)
        est.fk = _FK()
        _instrument(ctl, timer, fk_done=True)
        timed = ctl._cycle

        def cycle(now, late):
            timed(now, late)
            timer.end_cycle(ctl._rt_mode and ctl.state.value in ("READY", "MOVING"))
        ctl._cycle = cycle
        start0(ctl)
    loop_mod.Controller.start = start
    try:
        r = bench_loop.bench_rate(rate_hz, seconds, hold_s=0.0)
    finally:
        loop_mod.Controller.start = start0
    rows = timer.rows
    if "error" in r or not rows["cycle"]:
        raise RuntimeError(f"the loop did not run: {r.get('error') or r.get('rate_refused')}")
    rows["map"] = [m - p - c - s for m, p, c, s in zip(rows["map"], rows["plan"], rows["check"], rows["send"])]
    rows["estimate"] = [e - f for e, f in zip(rows["estimate"], rows["fk"])]
    out = {k: (statistics.median(rows[k]) / 1e3, _pct(rows[k], 0.99) / 1e3) for k in PHASES}
    out["cycles"] = len(rows["cycle"])
    return out


def allocations(cycles: int) -> dict:
    """tracemalloc holding READY on frozen feedback: per-cycle peak above the cycle's start
    (B; median, max, and over the cycles that publish no status) and the growth (B)."""
    from fake_drives import FakeDrives

    from controller.config import load_config, model_from_joint
    from controller.control import commands as C
    from controller.runtime.loop import Controller
    cfg = load_config()
    model = model_from_joint(cfg.joint)
    fake = FakeDrives(cfg, model)
    ctl = Controller(cfg, fake, realtime=False)
    try:
        assert ctl.connect()
        reply = ctl.submit(C.Pretension())
        for _ in range(20000):
            if reply.done():
                break
            ctl.run_cycles(1)
        res = reply.wait(0)
        assert res is not None and res.ok, res
        ctl.run_cycles(200)
        assert ctl.state.value == "READY"
        # freeze the drives: the joint rests where it is, and the fake allocates nothing
        fake.poll = lambda now_s: fake.feedback
        fake.send = lambda now_s, r, t: None
        ctl.run_cycles(200)
        every = ctl._status_every
        peaks, quiet = [], []
        gc.collect()
        tracemalloc.start()
        try:
            ctl.run_cycles(50)
            gc.collect()            # growth is what stays: garbage awaiting the collector is not
            base0, _ = tracemalloc.get_traced_memory()
            for _ in range(cycles):
                cur, _ = tracemalloc.get_traced_memory()
                tracemalloc.reset_peak()
                publishes = (ctl.cycle_count + 1) % every == 0
                ctl.run_cycles(1)
                _, peak = tracemalloc.get_traced_memory()
                peaks.append(peak - cur)
                if not publishes:
                    quiet.append(peak - cur)
            gc.collect()
            end, _ = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        return {"alloc_cycle_peak_median_bytes": statistics.median(peaks), "alloc_cycle_peak_max_bytes": max(peaks),
                "alloc_cycle_peak_max_no_status_bytes": max(quiet) if quiet else 0,
                "alloc_growth_bytes": end - base0, "alloc_cycles": cycles, "status_every_cycles": every}
    finally:
        ctl.shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=3000, help="cycles profiled (default 3000)")
    ap.add_argument("--alloc-cycles", type=int, default=500)
    ap.add_argument("--loop-seconds", type=float, default=0.0,
                    help="also profile the real-time loop for this long (drives in their own process, as "
                         "tools/bench_loop; default 0: not run)")
    ap.add_argument("--loop-rate", type=float, default=500.0, help="rate of that loop (Hz, default 500)")
    ap.add_argument("--loop-cpu", action="store_true",
                    help="time that loop's phases in the loop thread's CPU time, not wall time (a shared host)")
    ap.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    a = ap.parse_args(argv)
    if not (a.loop_seconds >= 0 and a.loop_rate > 0):
        print(f"bench_cycle: --loop-seconds must be >= 0 and --loop-rate > 0, got {a.loop_seconds} and "
              f"{a.loop_rate}", file=sys.stderr)
        return 2
    if a.cycles < 10 or a.alloc_cycles < 10:
        print(f"bench_cycle: --cycles and --alloc-cycles must be >= 10, got {a.cycles} and {a.alloc_cycles}",
              file=sys.stderr)
        return 2
    import logging
    logging.basicConfig(level=logging.ERROR)
    ref0 = reference_us()
    prof = profile(a.cycles)
    ref1 = reference_us()
    ref = (min(ref0[0], ref1[0]), min(ref0[1], ref1[1]))
    print(f"control cycle phases over {a.cycles} cycles of moves (simulated clock; us; the host may be shared)")
    print(f"  bare reference (100 mul-add): median {ref[0]:.1f}  p99 {ref[1]:.1f}  (before {ref0[0]:.1f}, "
          f"after {ref1[0]:.1f})")
    print(f"  {'phase':<22}{'median us':>10}{'p99 us':>10}{'median/ref':>12}")
    figs = {"reference_median_us": round(ref[0], 2), "reference_p99_us": round(ref[1], 2)}
    for k in PHASES:
        med, p99 = prof[k]
        print(f"  {k:<22}{med:10.1f}{p99:10.1f}{med / ref[0]:12.2f}")
        key = k.replace("+", "_")
        figs[f"{key}_median_us"] = round(med, 2)
        figs[f"{key}_p99_us"] = round(p99, 2)
    try:
        al = allocations(a.alloc_cycles)
    except Exception as e:   # the code before issue 17 has no such path: say so, not a crash
        print(f"  allocation check not run: {e!r}")
        al = {}
    if al:
        print(f"tracemalloc, holding READY, {al['alloc_cycles']} cycles (status published every "
              f"{al['status_every_cycles']}): per-cycle peak median {al['alloc_cycle_peak_median_bytes']:.0f} B, "
              f"max {al['alloc_cycle_peak_max_bytes']} B, max in cycles without a status "
              f"{al['alloc_cycle_peak_max_no_status_bytes']} B; growth {al['alloc_growth_bytes']} B")
        figs.update(al)
    if a.loop_seconds:
        sys.path.insert(0, str(ROOT / "tools"))
        lp = loop_profile(a.loop_rate, a.loop_seconds, a.loop_cpu)
        print(f"real-time loop at {a.loop_rate:g} Hz, drives in their own process (socket-pair bus), "
              f"{lp['cycles']} cycles READY or MOVING (us of {'thread CPU' if a.loop_cpu else 'wall'} time):")
        print(f"  {'phase':<22}{'median us':>10}{'p99 us':>10}")
        for k in PHASES:
            med, p99 = lp[k]
            print(f"  {k:<22}{med:10.1f}{p99:10.1f}")
            figs[f"loop_{k.replace('+', '_')}_median_us"] = round(med, 2)
            figs[f"loop_{k.replace('+', '_')}_p99_us"] = round(p99, 2)
    if a.json:
        print(json.dumps(figs, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
