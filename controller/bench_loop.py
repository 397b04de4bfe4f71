"""Benchmark of the control loop with the four simulated drives on a python-can virtual bus.

For each rate (default 250, 500 and 617 Hz) the real loop thread runs for N seconds (default
60) with the CiA 402 master and the simulated drives stepped inside the cycle (as `cdpsd
--sim` does): pretension, then back-and-forth jerk-limited moves. Prints compute time and wake
lateness (median, p99, p99.9, max), the simulator's share of the compute, and the deadline
misses per rate. Usage: tools/bench_loop [--seconds N] [--rates 250,500,617] [--no-rt] [--cpus 0]

Other SCHED_FIFO processes on the same CPU (e.g. a cdpsd left running) share it at equal
priority and show up as lateness and misses: benchmark on a quiet host, or pin with --cpus.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import math
import random
import sys
import time
from array import array
from dataclasses import replace

__all__ = ["main", "bench_rate"]


def _pct(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    k = min(len(xs) - 1, max(0, int(math.ceil(q * len(xs))) - 1))
    return xs[k]


def _row(name: str, xs) -> str:
    s = sorted(xs)
    return (f"  {name:<22} median {_pct(s, 0.5) * 1e6:8.1f} us   p99 {_pct(s, 0.99) * 1e6:8.1f} us   "
            f"p99.9 {_pct(s, 0.999) * 1e6:8.1f} us   max {s[-1] * 1e6 if s else math.nan:9.1f} us")


class _TimedSim:
    """Wraps the simulator so that its share of each cycle's compute is measured."""

    def __init__(self, sim, n: int):
        self.sim = sim
        self.faults = sim.faults
        self.times = array("d", bytes(8 * n))
        self.k = 0
        self.n = n
        self.ctl = None

    def poll(self, now_s: float):
        t0 = time.perf_counter()
        r = self.sim.poll(now_s)
        if self.ctl is not None:
            i = self.ctl.cycle_count
            if i < self.n:
                self.times[i] = time.perf_counter() - t0
        return r

    def start_thread(self):
        self.sim.start_thread()

    def stop_thread(self):
        self.sim.stop_thread()


_chan = itertools.count()


def bench_rate(rate_hz: float, seconds: float, realtime: bool = True,
               cpus: tuple[int, ...] | None = None) -> dict:
    import can

    from . import commands as C
    from .config import load_config
    from .loop import Controller
    from drivers.cia402 import Cia402Master
    from drivers.sim.network import SimNetwork

    base = load_config()
    cfg = replace(base, bus=replace(base.bus, interface="virtual", channel=f"bench{next(_chan)}"),
                  control=replace(base.control, rate_hz=rate_hz,
                                  status_rate_hz=min(base.control.status_rate_hz, rate_hz),
                                  realtime=base.control.realtime if cpus is None else
                                  replace(base.control.realtime, cpus=cpus)),
                  telemetry=replace(base.telemetry, ring_s=max(10.0, min(60.0, seconds))))
    n = int(rate_hz * (seconds + 30)) + 1000
    sim_bus = can.Bus(interface="virtual", channel=cfg.bus.channel)
    sim = _TimedSim(SimNetwork(cfg, sim_bus), n)
    from drivers.base import DriveError
    try:
        master = Cia402Master(cfg.drives, cfg.bus, 1.0 / rate_hz)
    except DriveError as e:   # the bus-budget guard refuses the rate: report it, not a crash
        sim_bus.shutdown()
        return {"rate_hz": rate_hz, "rate_refused": str(e)}
    ctl = Controller(cfg, master, sim=sim, realtime=realtime, acct_cycles=n)
    sim.ctl = ctl
    ctl.start()
    try:
        st = ctl.wait_state({"DISABLED", "FAULT"}, 20.0)
        if st != "DISABLED":
            return {"rate_hz": rate_hz, "error": f"did not connect: {st} {ctl.status().active_fault}"}
        r = ctl.submit(C.Pretension()).wait(30.0)
        if r is None or not r.ok:
            return {"rate_hz": rate_hz, "error": f"pretension: {r}"}
        c0 = ctl.cycle_count
        t_end = time.monotonic() + seconds
        rng = random.Random(1)
        moves = refused = 0
        while time.monotonic() < t_end:
            if ctl.status().state == "READY":
                tgt = C.Move(roll_rad=math.radians(rng.uniform(-8, 8)), pitch_rad=math.radians(rng.uniform(-8, 8)),
                             yaw_rad=math.radians(rng.uniform(-10, 10)), speed=rng.uniform(0.3, 1.0))
                res = ctl.submit(tgt).wait(2.0)
                moves += 1
                refused += 0 if (res and res.ok) else 1
            if ctl.status().state == "FAULT":
                break
            time.sleep(0.05)
        c1 = min(ctl.cycle_count, n)
        late, comp, work, _ = ctl.accounting()
        late = list(late[c0:c1])
        comp = list(comp[c0:c1])
        work = list(work[c0:c1])
        sim_t = list(sim.times[c0:c1])
        misses = sum(1 for a, b in zip(late, comp) if a + b > 1.0 / rate_hz)
        stf = ctl.status()
        return {"rate_hz": rate_hz, "c0": c0, "cycles": c1 - c0, "late": late, "comp": comp, "work": work, "sim": sim_t,
                "misses": misses, "misses_total": ctl.misses_total, "moves": moves, "refused": refused,
                "state": stf.state, "faults": [f"{f.code}: {f.cause}" for f in stf.faults],
                "realtime": ctl.realtime_text}
    finally:
        ctl.shutdown(5.0)
        sim_bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per rate (default 60)")
    ap.add_argument("--rates", default="250,500,617", help="comma-separated rates in Hz")
    ap.add_argument("--no-rt", action="store_true", help="do not try SCHED_FIFO/mlockall/affinity")
    ap.add_argument("--cpus", default=None, help="CPU affinity of the loop, e.g. 0 or 0,1 (default: config)")
    a = ap.parse_args(argv)
    try:
        rates = [float(x) for x in a.rates.split(",") if x.strip()]
    except ValueError:
        print(f"bench_loop: --rates must be numbers in Hz, got {a.rates!r}", file=sys.stderr)
        return 2
    try:
        cpus = None if a.cpus is None else tuple(int(x) for x in a.cpus.split(",") if x.strip())
    except ValueError:
        print(f"bench_loop: --cpus must be CPU numbers, got {a.cpus!r}", file=sys.stderr)
        return 2
    if not a.seconds > 0 or not rates or any(not r > 0 for r in rates):
        print("bench_loop: --seconds and every rate must be > 0", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    print(f"bench_loop: control loop + CiA 402 master + 4 simulated drives (stepped in the cycle) "
          f"on a python-can virtual bus, {a.seconds:g} s per rate")
    ok = True
    for rate in rates:
        r = bench_rate(rate, a.seconds, realtime=not a.no_rt, cpus=cpus)
        print(f"\n{rate:g} Hz (period {1e6 / rate:.0f} us)")
        if "rate_refused" in r:
            print(f"  refused at start by the bus budget (drivers.busload, bus.load_ceiling): {r['rate_refused']}")
            continue
        if "error" in r:
            print("  ERROR:", r["error"])
            ok = False
            continue
        print(f"  real-time: {r['realtime']}")
        print(f"  cycles {r['cycles']}, moves {r['moves']} ({r['refused']} refused), final state {r['state']}")
        print(_row("compute (whole cycle)", r["comp"]))
        print("  of which:")
        print(_row("  move validation slice", r["work"]))
        if r["sim"]:
            print(_row("  sim.poll", r["sim"]))
            ctl_only = [c - s - w for c, s, w in zip(r["comp"], r["sim"], r["work"])]
            print(_row("  controller + master", ctl_only))
        print(_row("wake lateness", r["late"]))
        per10k = r["misses"] / max(1, r["cycles"]) * 1e4
        print(f"  deadline misses {r['misses']} ({per10k:.2f} per 10 000 cycles)")
        if r["faults"]:
            print("  faults:", "; ".join(r["faults"]))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
