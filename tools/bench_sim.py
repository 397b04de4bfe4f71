"""Figures of the simulated drives' cost on this host: ``tools/bench_sim.py``.

Prints the plant step (motor dynamics + elastic equilibrium) per cycle period and the whole
sim cycle on python-can's virtual bus (SYNC + 4 RPDO in, 4 TPDO out, plant step, duties).
Figures only: nothing is asserted.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

__all__ = ["main"]


def _bench_plant(cfg, dt_s: float, n: int) -> float:
    from drivers.sim.plant import plant_from_config

    p = plant_from_config(cfg)
    t0 = time.perf_counter()
    for k in range(n):
        for i in range(4):
            p.set_setpoint(i, p.setpoint_target_rad[i] + 0.01 * math.sin(0.01 * k + i), ramp_s=dt_s)
        p.step(dt_s)
    return (time.perf_counter() - t0) / n


def _bench_cycle(cfg, dt_s: float, n: int) -> tuple[float, int]:
    import can

    from drivers.sim.network import SimNetwork

    master = can.Bus(interface="virtual", channel="sim-bench", receive_own_messages=False)
    sim_bus = can.Bus(interface="virtual", channel="sim-bench")
    try:
        net = SimNetwork(cfg, sim_bus)
        net.power_on(0.0)
        for s in net.slaves:  # straight to CSP streaming (no SDO start-up in the figure)
            s.nmt_state = 0x05
            s.mode = 8
            s.interpolation_s = dt_s
            s.state = "Operation enabled"
        base = [s.position_counts() for s in net.slaves]
        sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False, check=True)
        rpdo = [can.Message(arbitration_id=0x200 + s.node_id, data=bytes(8), is_extended_id=False, check=True)
                for s in net.slaves]
        t = 0.0
        cost = 0.0
        got = 0
        for k in range(n):
            t += dt_s
            master.send(sync)
            for i, m in enumerate(rpdo):
                m.data = bytearray(struct.pack("<Hih", 0x0F, base[i] + round(300 * math.sin(k / 50)), 0))
                master.send(m)
            t0 = time.perf_counter()
            net.poll(t)
            cost += time.perf_counter() - t0
            while master.recv(0.0) is not None:
                got += 1
        return cost / n, got
    finally:
        master.shutdown()
        sim_bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    from controller.config import load_config

    ap = argparse.ArgumentParser(prog="tools/bench_sim.py")
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--period-ms", type=float, default=10.0)
    args = ap.parse_args(argv)
    if args.cycles < 1 or not args.period_ms > 0:
        ap.error("--cycles must be >= 1 and --period-ms > 0")
    cfg = load_config()
    dt = args.period_ms / 1000.0
    plant = _bench_plant(cfg, dt, args.cycles)
    cycle, frames = _bench_cycle(cfg, dt, args.cycles)
    print(f"plant step (4 motors + elastic equilibrium), {args.period_ms:g} ms period: {plant * 1e6:.1f} us")
    print(f"sim cycle on the virtual bus (SYNC + 4 RPDO in, {frames / args.cycles:.1f} frames out): "
          f"{cycle * 1e6:.1f} us = {cycle / dt * 100:.2f} % of the period")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
