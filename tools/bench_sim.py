"""Figures of the simulated plant's cost and of the feed-forward's effect: ``tools/bench_plant``.

- plant step per SYNC (servos + dynamics at the internal step, the joint moving), median and
  p99 of per-SYNC wall time, at each ``--rates`` SYNC rate, and the share of the period;
- the whole sim cycle on python-can's virtual bus (SYNC + 4 RPDO in, 4 TPDO out);
- feed-forward: a full-speed cable move (all four paying out together at the configured
  cable speed of a 30 deg/s roll, cosine profile), the servo integrator starting from zero as
  after enabling; worst following error (counts and um) and worst |measured - true| tension
  with the torque offset 0x60B2 of the true tension in the CiA 402 sign, without it, and with
  the wrong sign.

Figures only: nothing is asserted. ``--json`` prints one JSON object instead.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

__all__ = ["main"]


def _truth(config: str | None, truth: str | None):
    from controller.config_paths import find_config
    from drivers.sim.truth import load_truth, overlay_file

    t = load_truth(str(find_config(config).path))
    return overlay_file(t, truth) if truth else t


def _bench_plant(t, rate_hz: float, n: int) -> dict:
    from drivers.sim.plant import Plant

    p = Plant(t)
    dt = 1.0 / rate_hz
    c0 = [p.counts(i) for i in range(4)]
    cost = []
    for k in range(n):
        for i in range(4):      # +-0.5 mm, 1 Hz, opposite pairs: the platform tilts and lifts
            p.set_target_counts(i, c0[i] + round(800 * math.sin(2 * math.pi * k * dt + i)), dt)
        t0 = time.perf_counter()
        p.step(dt)
        cost.append(time.perf_counter() - t0)
    cost.sort()
    med = statistics.median(cost)
    p99 = cost[min(len(cost) - 1, int(0.99 * len(cost)))]
    return {"rate_hz": rate_hz, "steps_per_sync": round(dt / t.step_s), "median_us": med * 1e6,
            "p99_us": p99 * 1e6, "median_share": med / dt, "p99_share": p99 / dt,
            "per_internal_step_us": med / (dt / t.step_s) * 1e6}


def _bench_cycle(t, dt_s: float, n: int) -> dict:
    import can

    from drivers.sim.network import SimNetwork

    master = can.Bus(interface="virtual", channel="sim-bench", receive_own_messages=False)
    sim_bus = can.Bus(interface="virtual", channel="sim-bench")
    try:
        net = SimNetwork(t, sim_bus)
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
        now = 0.0
        cost = []
        got = 0
        for k in range(n):
            now += dt_s
            master.send(sync)
            for i, m in enumerate(rpdo):
                m.data = bytearray(struct.pack("<Hih", 0x0F, base[i] + round(300 * math.sin(k / 50)), 0))
                master.send(m)
            t0 = time.perf_counter()
            net.poll(now)
            cost.append(time.perf_counter() - t0)
            while master.recv(0.0) is not None:
                got += 1
        cost.sort()
        return {"period_ms": dt_s * 1e3, "median_us": statistics.median(cost) * 1e6,
                "p99_us": cost[int(0.99 * (len(cost) - 1))] * 1e6, "frames_out_per_cycle": got / n}
    finally:
        master.shutdown()
        sim_bus.shutdown()


def _feed_forward(t, rate_hz: float) -> dict:
    """Following and tension error of a fast pay-out with the right, no and the wrong offset."""
    from drivers.sim.plant import Plant

    dt = 1.0 / rate_hz
    # a 30 deg/s roll moves a cable at about q * 30 deg/s; a 4 mm cosine pay-out with that peak
    v_peak = t.joint.q_m * math.radians(30.0)
    dist = 4e-3
    dur = math.pi * dist / (2.0 * v_peak)
    out = {}
    for name, sgn in (("right_sign", 1.0), ("none", 0.0), ("wrong_sign", -1.0)):
        p = Plant(t)
        dirs = [d.direction for d in t.drives]
        rg = [c.drum_radius_m / d.gear_ratio for c, d in zip(t.cables, t.drives)]
        c0 = [p.counts(i) for i in range(4)]
        cpm = [d.direction * d.counts_per_rev / (2 * math.pi * c.drum_radius_m / d.gear_ratio)
               for c, d in zip(t.cables, t.drives)]
        for s in p.servos:
            s.integ = 0.0
        fe = 0
        terr = 0.0
        n = int((dur + 0.2) / dt)
        for k in range(n):
            tt = k * dt
            s = 0.5 - 0.5 * math.cos(math.pi * min(tt / dur, 1.0))
            for i in range(4):
                p.set_target_counts(i, c0[i] + round(dist * s * cpm[i]), dt)
                p.set_torque_offset(i, sgn * -dirs[i] * p.tensions_n[i] * rg[i])
            p.step(dt)
            fe = max(fe, max(p.following_error_counts(i) for i in range(4)))
            for i in range(4):
                measured = p.torque_actual_nm(i) / (-dirs[i] * rg[i])
                terr = max(terr, abs(measured - p.tensions_n[i]))
        um_per_count = 2 * math.pi * rg[0] / t.drives[0].counts_per_rev * 1e6
        out[name] = {"following_error_counts": fe, "following_error_um": fe * um_per_count,
                     "tension_error_n": terr}
    out["move"] = {"distance_mm": dist * 1e3, "peak_speed_mm_s": v_peak * 1e3, "duration_s": dur}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/bench_plant", description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--truth", default=None)
    ap.add_argument("--syncs", type=int, default=1000, help="SYNC periods per rate (default 1000)")
    ap.add_argument("--rates", default="500,25", help="SYNC rates in Hz, comma separated (default 500,25)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        rates = [float(x) for x in args.rates.split(",")]
    except ValueError:
        ap.error(f"--rates must be numbers of Hz separated by commas, got {args.rates!r}")
    if args.syncs < 10 or not all(0 < r <= 5000 for r in rates):
        ap.error("--syncs must be >= 10 and each rate in (0, 5000] Hz")
    t = _truth(args.config, args.truth)
    res = {"internal_step_us": t.step_s * 1e6,
           "plant": [_bench_plant(t, r, args.syncs if r >= 100 else max(10, args.syncs // 10)) for r in rates],
           "sim_cycle_virtual_bus": _bench_cycle(t, 0.002, args.syncs),
           "feed_forward": _feed_forward(t, 500.0)}
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"internal step {t.step_s * 1e6:g} us ({1 / t.step_s / 1e3:g} kHz)")
    for r in res["plant"]:
        print(f"plant step per SYNC at {r['rate_hz']:g} Hz ({r['steps_per_sync']} internal steps): "
              f"median {r['median_us']:.0f} us ({r['median_share'] * 100:.1f} % of the period), "
              f"p99 {r['p99_us']:.0f} us ({r['p99_share'] * 100:.1f} %); "
              f"{r['per_internal_step_us']:.1f} us per internal step")
    c = res["sim_cycle_virtual_bus"]
    print(f"sim cycle on the virtual bus at {c['period_ms']:g} ms (SYNC + 4 RPDO in, "
          f"{c['frames_out_per_cycle']:.1f} frames out): median {c['median_us']:.0f} us, p99 {c['p99_us']:.0f} us")
    f = res["feed_forward"]
    mv = f["move"]
    print(f"feed-forward, {mv['distance_mm']:g} mm pay-out at up to {mv['peak_speed_mm_s']:.0f} mm/s "
          f"in {mv['duration_s'] * 1e3:.0f} ms, integrator from zero (as after enabling):")
    for k in ("right_sign", "none", "wrong_sign"):
        v = f[k]
        print(f"  torque offset {k.replace('_', ' '):10s}: following error {v['following_error_counts']:4d} counts "
              f"({v['following_error_um']:.0f} um), worst |measured - true tension| {v['tension_error_n']:.2f} N")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
