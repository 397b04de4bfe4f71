"""The yardsticks tools/bench_loop measures beside the control loop, in the same run:

- ``reference_loop``: a bare loop doing only what a cycle cannot avoid (a ruckig trajectory
  sample, IK + 4x4 statics in plain floats, four CAN frames out and four in on a virtual bus),
  with the loop's real-time settings, rate and sleep-then-spin; its compute is what the
  controller + master compute is compared with (issue 17: median <= 1.2x the reference);
- ``wake_probe``: the same thread settings sleeping to absolute deadlines with no spin: how
  late ``time.sleep`` wakes (s). control.busy_wait only needs to cover this lateness: every
  microsecond of spin beyond it is CPU burnt for nothing.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from array import array

__all__ = ["reference_loop", "wake_probe", "spin_choice"]


def _in_rt_thread(rt_cfg, realtime: bool, body) -> dict:
    from controller.runtime.rt import apply_realtime
    out: dict = {}

    def run() -> None:
        rs = apply_realtime(rt_cfg) if realtime else None
        try:
            out.update(body())
            out["realtime"] = rs.text if rs is not None else "off"
        finally:
            if rs is not None:
                rs.close()

    th = threading.Thread(target=run, name="bench-ref")
    th.start()
    th.join()
    return out


def reference_loop(cfg, rate_hz: float, seconds: float, busy_wait_s: float, realtime: bool = True) -> dict:
    """Compute (s) per cycle of the bare reference loop; ``cfg`` the loop's configuration."""
    import can

    from controller.config import model_from_joint
    from controller.control.trajectory import MotionState, plan_offline
    from controller.model.statics import StaticsSolver

    model = model_from_joint(cfg.joint)
    home = model.home
    period = 1.0 / rate_hz
    # back and forth between two poses 8 deg apart: a sample of the plan each cycle
    starts = (home, type(home)(math.radians(8), math.radians(-4), math.radians(10), home[3]))
    plans = [plan_offline(cfg.trajectory, MotionState.at_rest(a), b, 1.0) for a, b in (starts, starts[::-1])]
    solver = StaticsSolver(model)
    chan = f"benchref{id(solver)}"
    tx = can.Bus(interface="virtual", channel=chan)
    rx = can.Bus(interface="virtual", channel=chan)
    frames = [can.Message(arbitration_id=0x200 + i, data=bytes(8), is_extended_id=False) for i in range(1, 5)]

    def body() -> dict:
        n = max(1, int(seconds * rate_hz))
        comp = array("d", bytes(8 * n))
        clock, perf = time.monotonic, time.perf_counter
        k, which = 0, 0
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
                t0 = perf()
                plan = plans[which]
                tt = k * period
                if tt >= plan.duration:
                    k, which, tt = 0, 1 - which, 0.0
                    plan = plans[which]
                p, _v, _a = plan.at_time(tt)
                k += 1
                solver.solve(p)
                for f in frames:
                    tx.send(f)
                for _ in range(4):
                    rx.recv(0.0)
                comp[i] = perf() - t0
                nxt += period
                after = clock()
                if after > nxt:
                    nxt += (int((after - nxt) / period) + 1) * period
        finally:
            gc.enable()
        return {"comp": list(comp)}

    try:
        return _in_rt_thread(cfg.control.realtime, realtime, body)
    finally:
        tx.shutdown()
        rx.shutdown()


def wake_probe(rt_cfg, rate_hz: float, seconds: float, realtime: bool = True) -> dict:
    """How late (s) a sleep to each absolute deadline at ``rate_hz`` wakes, with no spin."""
    period = 1.0 / rate_hz

    def body() -> dict:
        n = max(1, int(seconds * rate_hz))
        late = array("d", bytes(8 * n))
        clock = time.monotonic
        gc.disable()
        try:
            nxt = clock() + period
            for i in range(n):
                d = nxt - clock()
                if d > 0:
                    time.sleep(d)
                late[i] = clock() - nxt
                nxt += period
        finally:
            gc.enable()
        return {"late": list(late)}

    return _in_rt_thread(rt_cfg, realtime, body)


def spin_choice(late_s, period_s: float) -> tuple[float, str]:
    """The spin (s) that covers the measured sleep lateness: its p99.9, rounded up to 50 us,
    at least 50 us, at most a quarter of the period; and why."""
    s = sorted(late_s)
    if not s:
        return 200e-6, "no wake-up measured: the configured default"
    p999 = s[min(len(s) - 1, int(0.999 * len(s)))]
    want = max(50e-6, math.ceil(p999 / 50e-6) * 50e-6)
    spin = min(want, period_s / 4)
    cost = f"{spin / period_s * 100:.0f} % of a core at this rate"
    if want > spin:
        return spin, (f"sleep woke {p999 * 1e6:.0f} us late at p99.9 (max {s[-1] * 1e6:.0f} us): no spin up to "
                      f"a quarter period covers that (the host, not the sleep, is late); {spin * 1e6:.0f} us "
                      f"would burn {cost}")
    return spin, (f"sleep woke {p999 * 1e6:.0f} us late at p99.9 (max {s[-1] * 1e6:.0f} us): a spin of "
                  f"{spin * 1e6:.0f} us covers it; a longer one only burns CPU ({cost})")
