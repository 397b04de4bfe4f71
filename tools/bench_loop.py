"""Benchmark of the control loop (controller + CiA 402 master) with four simulated drives.

For each rate (default 250, 500 and 617 Hz) the real loop thread runs for N seconds (default
60): pretension, then back-and-forth jerk-limited moves. By default the simulated drives run in
their own process on a socket-pair bus (drivers.pairbus) and answer each SYNC as hardware would,
so the loop thread carries exactly what it carries with real drives; ``--sim cycle`` steps them
inside each cycle as ``cdpsd --sim`` does. Prints compute time and wake lateness (median, p99,
p99.9, max) and the deadline misses per rate, each miss broken down; then a host floor: a thread
with the same real-time settings and rate running a fixed work unit of the loop's median compute,
so that misses the host itself causes (slowed or late-woken vCPUs) are told from the loop's.
In the same run, after each rate: the bare reference loop (tools/bench_ref: a ruckig sample,
IK + statics, four frames out and in; the controller + master median is reported as a multiple
of its median) and a no-spin wake-up probe (how late sleep wakes: the spin control.busy_wait
needs). CPU use of this process (the controller's threads, as in cdpsd; the simulated drives'
process not counted) holding READY and moving. --json prints all figures as one line, keys
named with their units (compute_p99_us, reference_median_us, misses_per_10k, ...).
Usage: tools/bench_loop [--seconds N] [--rates 250,500,617] [--no-rt] [--cpus 0]
[--sim process|thread|cycle] [--floor-seconds N] [--reference-seconds N] [--wake-seconds N]
[--hold-seconds N] [--load-ceiling PCT] [--json]

Other SCHED_FIFO processes on the same CPU (e.g. a cdpsd left running) share it at equal
priority and show up as lateness and misses: benchmark on a quiet host, or pin with --cpus.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import logging
import math
import os
import random
import sys
import time
from array import array
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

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


_WITNESS_SRC = r"""
import json, os, signal, sys, time
os.sched_setaffinity(0, {int(sys.argv[2])})
end = [time.monotonic() + float(sys.argv[1])]
signal.signal(signal.SIGTERM, lambda *a: end.__setitem__(0, 0.0))
nap, gap = 0.0005, float(sys.argv[3])
prev = time.monotonic(); gaps = []
while prev < end[0]:
    time.sleep(nap)
    t = time.monotonic()
    if t - prev > nap + gap:
        gaps.append((prev, t - prev))
    prev = t
json.dump(gaps, sys.stdout)
"""


class _Witness:
    """A process on another CPU than the loop's, sleeping 0.5 ms at a time and recording each
    time it woke more than GAP_S late (monotonic start s, length s): when the loop misses a
    deadline while the witness was held up too, the host stopped or slowed both CPUs (another
    tenant of a VM host, stolen time) and the miss is the host's. It sleeps rather than spins,
    so as to take no CPU time from the loop's sibling threads. It cannot see a stall of the
    loop's CPU alone: an unmarked miss may still be the host's (compare the host floor)."""

    GAP_S = 1e-3

    def __init__(self, proc):
        self.proc = proc

    @classmethod
    def start(cls, seconds: float, cpu: int | None) -> _Witness | None:
        if cpu is None:
            return None
        import subprocess
        return cls(subprocess.Popen([sys.executable, "-c", _WITNESS_SRC, str(seconds), str(cpu), str(cls.GAP_S)],
                                    stdout=subprocess.PIPE, text=True))

    def result(self) -> list[tuple[float, float]] | None:
        import json
        try:
            self.proc.terminate()             # it stops spinning and prints what it saw
            out, _ = self.proc.communicate(timeout=30)
            return [tuple(g) for g in json.loads(out)]
        except Exception:     # no witness figures: misses are left unclassified
            self.proc.kill()
            return None


def _other_cpus(loop_cpus: tuple[int, ...]) -> set[int] | None:
    """CPUs for the simulated drives' process: those the loop is not pinned to (None: any)."""
    try:
        avail = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None
    rest = avail - set(loop_cpus)
    return rest or None


def bench_rate(rate_hz: float, seconds: float, realtime: bool = True,
               cpus: tuple[int, ...] | None = None, sim_stepping: str = "process",
               witness: bool = True, busy_wait_s: float | None = None, load_ceiling: float | None = None,
               hold_s: float = 0.0) -> dict:
    """One rate. ``sim_stepping``: "process" (the drives in their own process on a socket-pair
    bus, as hardware), "thread" (their own thread on a virtual bus) or "cycle" (stepped
    inside each cycle on a virtual bus, as ``cdpsd --sim`` does)."""
    import can

    from controller.config import load_config, master_settings
    from controller.control import commands as C
    from controller.runtime.loop import Controller
    from controller.sim_truth import truth_from_config
    from drivers.base import DriveError
    from drivers.busload import BusLoadError, check_cycle_rate
    from drivers.cia402 import Cia402Master
    from drivers.sim.network import SimNetwork

    base = load_config()
    cfg = replace(base, bus=replace(base.bus, interface="virtual", channel=f"bench{next(_chan)}",
                                    load_ceiling=base.bus.load_ceiling if load_ceiling is None else load_ceiling),
                  control=replace(base.control, rate_hz=rate_hz,
                                  busy_wait_s=base.control.busy_wait_s if busy_wait_s is None else busy_wait_s,
                                  status_rate_hz=min(base.control.status_rate_hz, rate_hz),
                                  realtime=base.control.realtime if cpus is None else
                                  replace(base.control.realtime, cpus=cpus),
                                  # a host stall is measured (lateness, misses), not a fault that
                                  # ends the timing run (nor are the consecutive misses it causes)
                                  max_stall_s=max(base.control.max_stall_s, 0.5), deadline_miss_limit=0),
                  telemetry=replace(base.telemetry, ring_s=max(10.0, min(60.0, seconds))),
                  # the simulated drives share this host: a host stall of their CPU must not end
                  # the timing run with a TPDO-timeout fault (missing TPDOs are counted instead)
                  interlocks=replace(base.interlocks, tpdo_timeout_cycles=max(
                      base.interlocks.tpdo_timeout_cycles, int(math.ceil(0.05 * rate_hz)))))
    try:   # the bus-budget guard refuses the rate: report it, not a crash
        check_cycle_rate(rate_hz, cfg.bus.bitrate_bps, len(cfg.drives.nodes), cfg.bus.load_ceiling,
                         drive_heartbeat_period_s=cfg.drives.drive_heartbeat_period_s,
                         master_heartbeat_period_s=cfg.drives.master_heartbeat_period_s)
    except BusLoadError as e:
        return {"rate_hz": rate_hz, "rate_refused": str(e)}
    n = int(rate_hz * (seconds + 30)) + 1000
    others = _other_cpus(cfg.control.realtime.cpus) if cfg.control.realtime.cpus else None
    witness_cpu = min(others) if (witness and others) else None
    sim = sim_bus = sp = None
    if sim_stepping == "process":
        from drivers.sim.process import SimProcess
        prio = cfg.control.realtime.sched_fifo_priority
        sp = SimProcess.start(None if base.source == "<memory>" else base.source,
                              cpus=_other_cpus(cfg.control.realtime.cpus),
                              sched_fifo_priority=max(0, prio - 10) if realtime and prio > 10 else 0)
        master_bus = sp.bus
    else:
        sim_bus = can.Bus(interface="virtual", channel=cfg.bus.channel)
        sim = _TimedSim(SimNetwork(truth_from_config(cfg), sim_bus), n)
        master_bus = None
    try:
        master = Cia402Master(master_settings(cfg), 1.0 / rate_hz, bus=master_bus)
    except DriveError as e:
        if sp is not None:
            sp.stop()
        if sim_bus is not None:
            sim_bus.shutdown()
        return {"rate_hz": rate_hz, "error": str(e)}
    drives = master
    if sim is not None:
        from drivers.sim.stepped import SteppedDrives
        drives = SteppedDrives(master, sim, stepping=sim_stepping)
    ctl = Controller(cfg, drives, realtime=realtime, acct_cycles=n)
    if sim is not None:
        sim.ctl = ctl
    witness = None
    ctl.start()
    try:
        st = ctl.wait_state({"DISABLED", "FAULT"}, 60.0)
        if st != "DISABLED":
            return {"rate_hz": rate_hz, "error": f"did not connect: {st} {ctl.status().active_fault}"}
        r = ctl.submit(C.Pretension()).wait(30.0)
        if r is None or not r.ok:
            return {"rate_hz": rate_hz, "error": f"pretension: {r}"}
        # CPU of this process (the controller's threads, as in cdpsd; the drives are in their
        # own process), holding READY, then moving
        cpu_hold = None
        if hold_s > 0:
            w0, p0 = time.monotonic(), time.process_time()
            time.sleep(hold_s)
            cpu_hold = (time.process_time() - p0) / (time.monotonic() - w0) * 100.0
        c0 = ctl.cycle_count
        missing0 = sum(f.get("missed_tpdo_total", 0) for f in ctl.status().drives)
        w_move, p_move = time.monotonic(), time.process_time()
        witness = _Witness.start(seconds + 1.0, witness_cpu)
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
        cpu_move = (time.process_time() - p_move) / (time.monotonic() - w_move) * 100.0
        c1 = min(ctl.cycle_count, n)
        late, comp, work, _ = ctl.accounting()
        late = list(late[c0:c1])
        comp = list(comp[c0:c1])
        work = list(work[c0:c1])
        sim_t = list(sim.times[c0:c1]) if sim_stepping == "cycle" else [0.0] * (c1 - c0)
        wake = list(ctl.wake_times()[c0:c1])
        period = 1.0 / rate_hz
        missed = [k for k, (a, b) in enumerate(zip(late, comp)) if a + b > period]
        gaps = witness.result() if witness is not None else None
        # a miss is the host's when the witness on another CPU was stalled at the same time:
        # between the previous deadline and the end of the late cycle
        host = [k for k in missed if gaps is not None and any(
            g0 < wake[k] + comp[k] and g0 + d > wake[k] - late[k] - period for g0, d in gaps)]
        miss_detail = [(c0 + k, late[k], comp[k], sim_t[k], work[k], k in host) for k in missed]
        stf = ctl.status()
        missing_tpdo = sum(f.get("missed_tpdo_total", 0) for f in stf.drives) - missing0
        return {"rate_hz": rate_hz, "c0": c0, "cycles": c1 - c0, "late": late, "comp": comp, "work": work,
                "sim": sim_t if sim_stepping == "cycle" else [], "sim_stepping": sim_stepping,
                "misses": len(missed), "miss_detail": miss_detail, "misses_total": ctl.misses_total,
                "witness": None if gaps is None else {"cpu": witness_cpu, "gaps": len(gaps),
                                                      "max_s": max((d for _, d in gaps), default=0.0),
                                                      "host_misses": len(host)},
                "missing_tpdo": missing_tpdo, "moves": moves, "refused": refused,
                "state": stf.state, "faults": [f"{f.code}: {f.cause}" for f in stf.faults],
                "realtime": ctl.realtime_text, "rt_config": cfg.control.realtime,
                "busy_wait_s": cfg.control.busy_wait_s, "cfg": cfg,
                "cpu_percent_holding": cpu_hold, "cpu_percent_moving": cpu_move,
                "tpdo_timeout_cycles": cfg.interlocks.tpdo_timeout_cycles}
    finally:
        if witness is not None and witness.proc.poll() is None:
            witness.proc.kill()
            witness.proc.wait(5)
        ctl.shutdown(5.0)
        if sp is not None:
            sp.stop()
        if sim_bus is not None:
            sim_bus.shutdown()


def _work_unit(iterations: int) -> float:
    """A fixed piece of pure-Python float work (the same instructions every call)."""
    s = 0.0
    x = 0.001
    for i in range(iterations):
        s += math.sin(x * i) * 1.0001
    return s


def host_floor(rate_hz: float, seconds: float, work_s: float, rt_cfg, busy_wait_s: float,
               realtime: bool = True) -> dict:
    """The host's own share of misses: a thread with the loop's real-time settings, sleeping
    to absolute deadlines at ``rate_hz`` like the loop and running each cycle a FIXED
    pure-Python work unit calibrated to take ``work_s`` (s, median). Whatever makes identical
    work slower or a sleeping thread wake late (other tenants of a VM host, stolen time)
    shows up here as it does in the loop; nothing of the controller runs."""
    import threading

    from controller.runtime.rt import apply_realtime

    out: dict = {}

    def run() -> None:
        rs = apply_realtime(rt_cfg) if realtime else None
        try:
            t0 = time.perf_counter()
            _work_unit(20000)
            per_it = (time.perf_counter() - t0) / 20000
            iters = max(1, int(work_s / per_it))
            for _ in range(5):                      # refine on the median of a few calls
                ts = []
                for _ in range(21):
                    t0 = time.perf_counter()
                    _work_unit(iters)
                    ts.append(time.perf_counter() - t0)
                ts.sort()
                iters = max(1, int(iters * work_s / max(ts[10], 1e-9)))
            period = 1.0 / rate_hz
            n = max(1, int(seconds * rate_hz))
            late = array("d", bytes(8 * n))
            comp = array("d", bytes(8 * n))
            clock, perf = time.monotonic, time.perf_counter
            gc.collect()
            gc.disable()
            try:
                nxt = clock() + period
                for i in range(n):
                    t = clock()
                    if nxt - t > busy_wait_s:
                        time.sleep(nxt - t - busy_wait_s)
                    while clock() < nxt:
                        pass
                    late[i] = clock() - nxt
                    t0 = perf()
                    _work_unit(iters)
                    comp[i] = perf() - t0
                    nxt += period
                    after = clock()
                    if after > nxt:
                        nxt += (int((after - nxt) / period) + 1) * period
            finally:
                gc.enable()
            out.update(late=list(late), comp=list(comp), iterations=iters,
                       realtime=rs.text if rs is not None else "off")
        finally:
            if rs is not None:
                rs.close()

    th = threading.Thread(target=run, name="host-floor")
    th.start()
    th.join()
    late, comp = out["late"], out["comp"]
    misses = sum(1 for a, b in zip(late, comp) if a + b > 1.0 / rate_hz)
    return {"cycles": len(late), "late": late, "comp": comp, "misses": misses,
            "iterations": out["iterations"], "realtime": out["realtime"]}


def _per10k(k: int, n: int) -> float:
    return k / max(1, n) * 1e4


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per rate (default 60)")
    ap.add_argument("--rates", default="250,500,617", help="comma-separated rates in Hz")
    ap.add_argument("--no-rt", action="store_true", help="do not try SCHED_FIFO/mlockall/affinity/latency")
    ap.add_argument("--cpus", default=None, help="CPU affinity of the loop, e.g. 0 or 0,1 (default: config)")
    ap.add_argument("--sim", default="process", choices=("process", "thread", "cycle"),
                    help="where the simulated drives run: their own process on a socket-pair bus "
                         "(default, as hardware), their own thread, or stepped inside each cycle "
                         "(as cdpsd --sim)")
    ap.add_argument("--busy-wait", default=None, metavar="TIME",
                    help="override control.busy_wait (the spin before each deadline), e.g. 1.5ms")
    ap.add_argument("--no-witness", action="store_true",
                    help="no witness process on another CPU (misses are then not told host/loop)")
    ap.add_argument("--floor-seconds", type=float, default=None,
                    help="seconds of the host-floor run after each rate (default: --seconds; 0: none)")
    ap.add_argument("--reference-seconds", type=float, default=None,
                    help="seconds of the bare reference loop after each rate (default: --seconds / 3; 0: none)")
    ap.add_argument("--wake-seconds", type=float, default=None,
                    help="seconds of the no-spin wake-up probe after each rate (default: --seconds / 6; 0: none)")
    ap.add_argument("--hold-seconds", type=float, default=None,
                    help="seconds holding READY (CPU measured) before the moves (default: --seconds / 6)")
    ap.add_argument("--load-ceiling", default=None, metavar="PCT",
                    help="override bus.load_ceiling (e.g. 75%%: 617 Hz fits classic CAN at 1 Mbit/s)")
    ap.add_argument("--json", action="store_true", help="also print the figures as one JSON line at the end")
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
    floor_s = a.seconds if a.floor_seconds is None else a.floor_seconds
    ref_s = a.seconds / 3 if a.reference_seconds is None else a.reference_seconds
    wake_s = a.seconds / 6 if a.wake_seconds is None else a.wake_seconds
    hold_s = a.seconds / 6 if a.hold_seconds is None else a.hold_seconds
    ceiling = None
    if a.load_ceiling is not None:
        from controller.units import UnitError, parse_quantity
        try:
            ceiling = parse_quantity(a.load_ceiling, "ratio")
        except UnitError as e:
            print(f"bench_loop: --load-ceiling must be a percentage (e.g. 75%): {e}", file=sys.stderr)
            return 2
        if not 0.0 < ceiling <= 1.0:
            print(f"bench_loop: --load-ceiling must be in (0, 100] %, got {ceiling * 100:g} %", file=sys.stderr)
            return 2
    busy = None
    if a.busy_wait is not None:
        from controller.units import UnitError, parse_quantity
        try:
            busy = parse_quantity(a.busy_wait, "time")
        except UnitError as e:
            print(f"bench_loop: --busy-wait must be a time with a unit (e.g. 1.5ms): {e}", file=sys.stderr)
            return 2
        if not 0.0 <= busy < 1.0 / max(rates or [1.0]):
            print(f"bench_loop: --busy-wait must be >= 0 and shorter than the shortest period "
                  f"({1e6 / max(rates or [1.0]):.0f} us), got {busy * 1e6:g} us", file=sys.stderr)
            return 2
    if not a.seconds > 0 or not rates or any(not r > 0 for r in rates) or not min(floor_s, ref_s, wake_s, hold_s) >= 0:
        print("bench_loop: --seconds and every rate must be > 0, --floor-seconds, --reference-seconds, "
              "--wake-seconds and --hold-seconds >= 0", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # each late TPDO is a warning of the master; the benchmark counts them instead
    logging.getLogger("drivers.cia402").setLevel(logging.ERROR)
    where = {"process": "in their own process on a socket-pair bus (drivers.pairbus), answering each SYNC",
             "thread": "in their own thread on a python-can virtual bus, answering each SYNC",
             "cycle": "stepped inside each cycle on a python-can virtual bus (as cdpsd --sim)"}[a.sim]
    print(f"bench_loop: control loop + CiA 402 master; 4 simulated drives {where}; "
          f"{a.seconds:g} s per rate" + (f", then {floor_s:g} s of host floor" if floor_s else ""))
    ok = True
    figures: dict = {"host_note": "figures are from one run; compare them with the reference and host floor of "
                                  "the same run (a shared host slows all alike)"}
    for rate in rates:
        r = bench_rate(rate, a.seconds, realtime=not a.no_rt, cpus=cpus, sim_stepping=a.sim,
                       witness=not a.no_witness, busy_wait_s=busy, load_ceiling=ceiling, hold_s=hold_s)
        print(f"\n{rate:g} Hz (period {1e6 / rate:.0f} us)")
        fig = figures.setdefault(f"{rate:g}", {"rate_hz": rate})
        if "rate_refused" in r:
            print(f"  refused at start by the bus budget (drivers.busload, bus.load_ceiling): {r['rate_refused']}")
            fig["rate_refused"] = r["rate_refused"]
            continue
        if "error" in r:
            print("  ERROR:", r["error"])
            fig["error"] = r["error"]
            ok = False
            continue
        print(f"  real-time: {r['realtime']}; busy-wait {r['busy_wait_s'] * 1e6:.0f} us before each deadline")
        print(f"  cycles {r['cycles']}, moves {r['moves']} ({r['refused']} refused), final state {r['state']}, "
              f"TPDOs missing at their cycle {r['missing_tpdo']} (all drives; TPDO timeout raised to "
              f"{r['tpdo_timeout_cycles']} cycles for this run)")
        print(_row("compute (whole cycle)", r["comp"]))
        print("  of which:")
        print(_row("  move validation slice", r["work"]))
        if r["sim"]:
            print(_row("  sim.poll", r["sim"]))
            ctl_only = [c - s - w for c, s, w in zip(r["comp"], r["sim"], r["work"])]
        else:
            ctl_only = [c - w for c, w in zip(r["comp"], r["work"])]
        print(_row("  controller + master", ctl_only))
        print(_row("wake lateness", r["late"]))
        print(f"  deadline misses {r['misses']} ({_per10k(r['misses'], r['cycles']):.2f} per 10 000 cycles)")
        us = 1e6
        cs, ws, ls = sorted(ctl_only), sorted(r["work"]), sorted(r["late"])
        fig.update(cycles=r["cycles"], busy_wait_us=r["busy_wait_s"] * us,
                   compute_median_us=_pct(cs, 0.5) * us, compute_p99_us=_pct(cs, 0.99) * us,
                   cycle_median_us=_pct(sorted(r["comp"]), 0.5) * us, cycle_p99_us=_pct(sorted(r["comp"]), 0.99) * us,
                   validation_p99_us=_pct(ws, 0.99) * us, lateness_median_us=_pct(ls, 0.5) * us,
                   lateness_p99_us=_pct(ls, 0.99) * us, misses=r["misses"],
                   misses_per_10k=_per10k(r["misses"], r["cycles"]),
                   cpu_percent_holding=r["cpu_percent_holding"], cpu_percent_moving=r["cpu_percent_moving"])
        hold_txt = "not measured" if r["cpu_percent_holding"] is None else f"{r['cpu_percent_holding']:.1f} %"
        print(f"  CPU of the controller's process (drives in their own process not counted): holding READY "
              f"{hold_txt}, moving {r['cpu_percent_moving']:.1f} % of one core")
        w = r.get("witness")
        if w is not None:
            own = r["misses"] - w["host_misses"]
            fig.update(host_misses=w["host_misses"], unexplained_misses_per_10k=_per10k(own, r["cycles"]))
            print(f"    of which {w['host_misses']} while the witness on CPU {w['cpu']} was stalled too (the host's: "
                  f"{w['gaps']} stalls > {_Witness.GAP_S * 1e3:g} ms there, longest {w['max_s'] * 1e3:.1f} ms); "
                  f"not explained by the host: {own} ({_per10k(own, r['cycles']):.2f} per 10 000 cycles)")
        for cyc, lt, cp, sm, wk, hst in r["miss_detail"][:12]:
            simtxt = f"sim {sm * 1e6:.0f}, " if r["sim"] else ""
            print(f"    cycle {cyc}: lateness {lt * 1e6:.0f} us + compute {cp * 1e6:.0f} us "
                  f"({simtxt}validation {wk * 1e6:.0f}, controller + master {(cp - sm - wk) * 1e6:.0f})"
                  + ("  [host: witness stalled]" if hst else ""))
        if r["faults"]:
            print("  faults:", "; ".join(r["faults"]))
        if not r["comp"]:     # faulted before the moves (e.g. the drives' process starved): no figures
            print("  no cycle measured (the run faulted before its moves): no host floor or reference for it")
            fig["error"] = "no cycle measured: " + ("; ".join(r["faults"]) or r["state"])
            ok = False
            continue
        if floor_s:
            med = sorted(r["comp"])[len(r["comp"]) // 2]
            f = host_floor(rate, floor_s, med, r["rt_config"], r["busy_wait_s"], realtime=not a.no_rt)
            fc = sorted(f["comp"])
            fm = fc[len(fc) // 2]
            print(f"  host floor: the same thread settings and rate, a fixed pure-Python work unit of "
                  f"the loop's median compute ({fm * 1e6:.0f} us), nothing of the controller:")
            print(f"    identical work took  p99 {_pct(fc, 0.99) / fm:.2f}x   p99.9 {_pct(fc, 0.999) / fm:.2f}x   "
                  f"max {fc[-1] / fm:.2f}x its median; cycles slower than 2x: {sum(x > 2 * fm for x in fc)}")
            print(_row("  wake lateness", f["late"]))
            fp = _per10k(f["misses"], f["cycles"])
            lp = _per10k(r["misses"], r["cycles"])
            print(f"    deadline misses {f['misses']} in {f['cycles']} cycles ({fp:.2f} per 10 000): "
                  f"the loop's {lp:.2f} per 10 000 is {lp - fp:+.2f} beyond this host's floor")
            fig.update(host_floor_misses_per_10k=fp, host_floor_lateness_p99_us=_pct(sorted(f["late"]), 0.99) * 1e6,
                       misses_beyond_floor_per_10k=lp - fp)
        if ref_s:
            from bench_ref import reference_loop
            ref = sorted(reference_loop(r["cfg"], rate, ref_s, r["busy_wait_s"], realtime=not a.no_rt)["comp"])
            rm = _pct(ref, 0.5)
            print("  reference loop (same settings and rate: a ruckig sample, IK + statics, 4 frames out and in):")
            print(_row("  compute", ref))
            print(f"    controller + master median is {fig['compute_median_us'] / (rm * 1e6):.2f}x the reference's")
            fig.update(reference_median_us=rm * 1e6, reference_p99_us=_pct(ref, 0.99) * 1e6,
                       compute_median_per_reference=fig["compute_median_us"] / (rm * 1e6))
        if wake_s:
            from bench_ref import spin_choice, wake_probe
            wl = wake_probe(r["rt_config"], rate, wake_s, realtime=not a.no_rt)["late"]
            spin, why = spin_choice(wl, 1.0 / rate)
            print(_row("sleep wake-up, no spin", wl))
            print(f"    busy-wait: {why}")
            sw = sorted(wl)
            fig.update(wake_late_p99_us=_pct(sw, 0.99) * 1e6, wake_late_p999_us=_pct(sw, 0.999) * 1e6,
                       wake_late_max_us=sw[-1] * 1e6, spin_covering_p999_us=spin * 1e6)
    if a.json:
        import json
        print(json.dumps({k: ({kk: (round(vv, 3) if isinstance(vv, float) else vv) for kk, vv in v.items()}
                              if isinstance(v, dict) else v) for k, v in figures.items()}, sort_keys=True))
    gc.collect()     # free the planners' ruckig objects before the interpreter exits
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
