"""Benchmark of the master's cyclic path: SYNC + 4 RPDOs out, 4 TPDOs in (run: tools/bench_can).

Figures printed:
- CPU cost of Cia402Master.send() and .poll() alone (a null bus / a preloaded bus), and the
  allocations per cycle (tracemalloc) of that path;
- on a real bus (python-can `virtual` in-process, or `socketcan` e.g. vcan0): a responder
  thread answers each SYNC with four TPDOs; per cycle: send cost, round trip (SYNC out ->
  4 TPDOs decoded), and frames per second when cycles run back to back.
- the bus-load budget of the configuration (worst-case stuffing).
"""
from __future__ import annotations

import argparse
import logging
import statistics
import sys
import threading
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import ConfigError, load_config, master_settings  # noqa: E402
from drivers.base import DriveError  # noqa: E402
from drivers.busload import bus_load, cycle_bits, frame_bits, max_cycle_rate_hz  # noqa: E402
from drivers.cia402 import Cia402Master  # noqa: E402
from drivers.pdo import TPDO  # noqa: E402


class _NullBus(can.BusABC):
    """Accepts every frame, returns preloaded frames from recv()."""

    def __init__(self):
        super().__init__(channel="null")
        self.rx: list[can.Message] = []
        self.channel_info = "null"

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        return (self.rx.pop() if self.rx else None), True


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def _fmt(name, xs_s):
    us = [x * 1e6 for x in xs_s]
    return (f"  {name:<34} median {statistics.median(us):8.1f} us   p99 {_pct(us, 0.99):8.1f} us   "
            f"max {max(us):8.1f} us")


def _tpdos(node_ids):
    return [can.Message(arbitration_id=0x180 + n, data=TPDO.pack(0x0237, 1000 + n, 111),
                        is_extended_id=False, check=True) for n in node_ids]


def bench_cpu(cfg, cycles: int) -> None:
    bus = _NullBus()
    m = Cia402Master(master_settings(cfg), 0.002, bus=bus)
    m._start_unconfigured(time.monotonic())
    m.request_power("enabled")                 # the preloaded TPDOs say Operation enabled
    ids = [d.node_id for d in cfg.drives.nodes]
    lengths, torques = [0.1447] * 4, [0.2] * 4
    t_send, t_poll = [], []
    frames = _tpdos(ids)
    pc = time.perf_counter
    for k in range(cycles):
        bus.rx = list(frames)
        t0 = pc()
        m.poll(k * 0.002)
        t1 = pc()
        m.send(k * 0.002, lengths, torques)
        t2 = pc()
        t_poll.append(t1 - t0)
        t_send.append(t2 - t1)
    print("CPU cost of the cyclic path (null bus: no I/O), "
          f"{cycles} cycles, drives state {m.feedback[0].state}:")
    print(_fmt("send(): SYNC + 4 RPDO packed", t_send))
    print(_fmt("poll(): 4 TPDO unpacked + checks", t_poll))
    # Allocations: net blocks and traced bytes over many cycles once warm.
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    tracemalloc.reset_peak()
    base_cur, _ = tracemalloc.get_traced_memory()
    n = 2000
    for k in range(n):
        bus.rx = list(frames)
        m.poll(1e3 + k * 0.002)
        m.send(1e3 + k * 0.002, lengths, torques)
    cur, peak = tracemalloc.get_traced_memory()
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(st.size_diff for st in snap1.compare_to(snap0, "filename") if st.size_diff > 0)
    print(f"  allocations: net growth {max(cur - base_cur, 0) / n:.1f} B/cycle over {n} cycles, "
          f"peak above start {(peak - base_cur):d} B (transient: floats, 4 test TPDO copies/cycle), "
          f"retained {grown} B")
    m.close()
    bus.shutdown()


def _responder(bus_factory, node_ids, stop: threading.Event, ready: threading.Event):
    bus = bus_factory()
    frames = _tpdos(node_ids)
    ready.set()
    try:
        while not stop.is_set():
            msg = bus.recv(0.05)
            if msg is not None and msg.arbitration_id == 0x080 and not msg.is_extended_id:
                for f in frames:
                    bus.send(f)
    finally:
        bus.shutdown()


def bench_bus(cfg, cycles: int) -> None:
    ids = [d.node_id for d in cfg.drives.nodes]
    def factory() -> can.BusABC:
        if cfg.bus.interface == "virtual":
            return can.Bus(interface="virtual", channel=cfg.bus.channel)
        return can.Bus(interface="socketcan", channel=cfg.bus.channel,
                       can_filters=[{"can_id": 0x080, "can_mask": 0x7FF}])

    m = Cia402Master(master_settings(cfg), 0.002)     # opens the bus (filters, errors) like cdpsd
    stop, ready = threading.Event(), threading.Event()
    th = threading.Thread(target=_responder, args=(factory, ids, stop, ready), daemon=True)
    th.start()
    ready.wait(5)
    try:
        m._start_unconfigured(time.monotonic())
        m.request_power("enabled")
        lengths, torques = [0.1447] * 4, [0.2] * 4
        pc = time.perf_counter
        t_send, t_rt, lost = [], [], 0
        # warm-up
        for _ in range(20):
            m.send(time.monotonic(), lengths, torques)
            time.sleep(0.002)
            m.poll(time.monotonic())
        t_start = pc()
        rx0 = m.frames_rx
        for _ in range(cycles):
            counts = [fb.tpdo_count for fb in m.feedback]
            t0 = pc()
            m.send(time.monotonic(), lengths, torques)
            t1 = pc()
            deadline = t0 + 0.5
            while True:
                m.poll(time.monotonic())
                if all(fb.tpdo_count > c for fb, c in zip(m.feedback, counts)):
                    t_rt.append(pc() - t0)
                    break
                if pc() > deadline:
                    lost += 1
                    break
                time.sleep(0)        # let the responder thread have the GIL
            t_send.append(t1 - t0)
        elapsed = pc() - t_start
        frames = m.cycles and (5 * cycles + (m.frames_rx - rx0))
        print(f"Bus path on {cfg.bus.interface}:{cfg.bus.channel}, {cycles} back-to-back cycles "
              f"(responder thread answers SYNC with 4 TPDOs):")
        print(_fmt("send(): SYNC + 4 RPDO on the bus", t_send))
        if t_rt:
            print(_fmt("round trip SYNC -> 4 TPDO decoded", t_rt))
        print(f"  {frames / elapsed:,.0f} frames/s, {cycles / elapsed:,.0f} cycles/s, "
              f"{lost} cycles without all 4 TPDOs, missed TPDOs counted "
              f"{sum(fb.missed_total for fb in m.feedback)}")
    finally:
        stop.set()
        th.join(2)
        m.close()


def print_budget(cfg, rate_hz: float) -> None:
    b, n, d = cfg.bus.bitrate_bps, len(cfg.drives.nodes), cfg.drives
    hb = dict(drive_heartbeat_period_s=d.drive_heartbeat_period_s,
              master_heartbeat_period_s=d.master_heartbeat_period_s)
    print(f"Bus-load budget ({b / 1e6:g} Mbit/s, {n} drives, worst-case stuffing): frame 8 B "
          f"{frame_bits(8)} bits, SYNC {frame_bits(0)} bits, cycle {cycle_bits(n)} bits")
    print(f"  at {rate_hz:g} Hz: load {bus_load(rate_hz, b, n) * 100:.1f} % cyclic, "
          f"{bus_load(rate_hz, b, n, **hb) * 100:.1f} % with heartbeats; ceiling "
          f"{cfg.bus.load_ceiling * 100:.0f} % -> max {max_cycle_rate_hz(b, n, cfg.bus.load_ceiling):.0f} Hz "
          f"({max_cycle_rate_hz(b, n, cfg.bus.load_ceiling, **hb):.0f} Hz with heartbeats)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench_can", description=__doc__.splitlines()[0])
    ap.add_argument("--interface", choices=("virtual", "socketcan"), default="virtual")
    ap.add_argument("--channel", default=None, help="default: bench-<pid> (virtual), vcan0 (socketcan)")
    ap.add_argument("--cycles", type=int, default=5000, help="cycles per measurement (default 5000)")
    ap.add_argument("--config", default=None, help="joint.yaml (default config/joint.yaml)")
    ap.add_argument("--rate", type=float, default=500.0, help="cycle rate for the budget line (Hz)")
    a = ap.parse_args(argv)
    if a.cycles < 10:
        ap.error(f"--cycles must be >= 10, got {a.cycles}")
    try:
        cfg = load_config(a.config)
    except ConfigError as e:
        print(f"bench_can: {e}", file=sys.stderr)
        return 2
    channel = a.channel or (f"bench-{id(a)}" if a.interface == "virtual" else "vcan0")
    # The responder sends no heartbeats: the bench does not supervise them.
    cfg = replace(cfg, bus=replace(cfg.bus, interface=a.interface, channel=channel, trace_dir=None),
                  drives=replace(cfg.drives, drive_heartbeat_timeout_s=1e9))
    logging.basicConfig(level=logging.WARNING, format="bench_can: %(levelname)s %(message)s")
    print(f"bench_can: python {sys.version.split()[0]}, python-can {can.__version__}")
    print_budget(cfg, a.rate)
    bench_cpu(cfg, a.cycles)
    try:
        bench_bus(cfg, a.cycles)
    except DriveError as e:
        print(f"bench_can: {e}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
