"""Four simulated CiA 402 drives and their shared plant on one CAN bus.

Two ways to run it:

(a) stepped, in the caller's thread: :meth:`SimNetwork.poll` ``(now_s)`` advances the plant
    to ``now_s``, processes every frame pending on the bus, then runs the drives' periodic
    duties (heartbeats, consumer-heartbeat and following-error checks). Deterministic
    for a given sequence of calls and frames (in-process tests, ``cdpsd --sim``).
(b) in its own thread: :meth:`SimNetwork.start_thread` runs :meth:`run` which blocks in
    ``bus.recv(timeout)`` until a frame arrives or the next heartbeat is due (never a busy
    wait), on the monotonic clock. The process entry (:mod:`drivers.sim.cli`) uses this.

Times are seconds on one monotonic clock (the caller's in (a), ``time.monotonic`` in (b)).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import can

from .faults import FaultSwitches
from .plant import Plant
from .slave import SimSlave
from .truth import Truth

__all__ = ["SimNetwork", "sim_can_filters"]

log = logging.getLogger(__name__)

MIN_TICK_S = 0.001          # thread mode: periodic duties at most this often between frames
MAX_WAIT_S = 0.05           # thread mode: longest blocking receive
_MAX_FRAMES_PER_POLL = 5000  # stepped mode: bound of one poll (the rest waits for the next)


def sim_can_filters(node_ids) -> list[dict]:
    """Receive filters for the sim's bus: NMT, SYNC, each drive's (``node_ids``) RPDO1 and SDO
    request, and every heartbeat (the master's feeds the consumer heartbeat)."""
    f = [{"can_id": 0x000, "can_mask": 0x7FF, "extended": False},
         {"can_id": 0x080, "can_mask": 0x7FF, "extended": False},
         {"can_id": 0x700, "can_mask": 0x780, "extended": False}]
    for n in node_ids:
        f.append({"can_id": 0x200 + n, "can_mask": 0x7FF, "extended": False})
        f.append({"can_id": 0x600 + n, "can_mask": 0x7FF, "extended": False})
    return f


class SimNetwork:
    """Four :class:`SimSlave` drives of ``truth.drives`` and one :class:`Plant` on ``bus``."""

    def __init__(self, truth: Truth, bus: can.BusABC, *, plant: Plant | None = None,
                 faults: FaultSwitches | None = None,
                 clock: Callable[[], float] = time.monotonic, profile=None) -> None:
        """profile: a drivers.sim.profile.DriveProfile for every drive (None: the default)."""
        self.truth = truth
        self.bus = bus
        self.clock = clock
        self.plant = plant if plant is not None else Plant(truth)
        self.node_ids = truth.node_ids
        self.faults = faults if faults is not None else FaultSwitches(self.node_ids)
        self.slaves = [
            SimSlave(d, i, self.plant, self._send, self.faults.drive(d.node_id),
                     take_emcy=(lambda n=d.node_id: self.faults.take_emcy(n)), profile=profile)
            for i, d in enumerate(truth.drives)
        ]
        self._by_rpdo = {s.cob_rpdo: s for s in self.slaves}
        self._by_sdo = {s.cob_sdo_rx: s for s in self.slaves}
        self._last_plant_s: float | None = None
        self._last_tick_s: float | None = None
        self.rx_frames = 0
        self.tx_frames = 0
        self.tx_suppressed = 0      # not sent: the 'silent' fault
        self.tx_errors = 0
        self.foreign_frames = 0     # extended ids, error frames, ids no drive listens to
        self.step_s_max = 0.0       # longest plant advance (s of CPU)
        self.step_s_total = 0.0     # CPU spent in the plant (s) since power-on ...
        self._power_on_s: float | None = None   # ... against the wall time since then
        self.bus_error: str | None = None   # thread mode: why the thread ended on its own
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ I/O
    def _send(self, can_id: int, data: bytes) -> None:
        if self.faults.silent:
            self.tx_suppressed += 1
            return
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                      check=True))
            self.tx_frames += 1
        except can.CanError as exc:
            self.tx_errors += 1
            if self.tx_errors <= 5 or self.tx_errors % 1000 == 0:
                log.warning("sim: send 0x%03X failed (%d so far): %s", can_id, self.tx_errors, exc)

    def power_on(self, now_s: float | None = None) -> None:
        """Switch all drives on: each sends its boot-up message and enters Pre-operational."""
        now = self.clock() if now_s is None else now_s
        self._last_plant_s = now
        self._last_tick_s = now
        self._power_on_s = now
        for s in self.slaves:
            s.power_on(now)

    def handle(self, msg: can.Message, now_s: float, rx_s: float | None = None) -> None:
        """Dispatch one received frame to the drives it concerns; ``rx_s``: when it was on the
        bus (default ``now_s``), what a drive's consumer heartbeat sees."""
        self.rx_frames += 1
        if msg.is_error_frame or msg.is_extended_id or msg.is_fd:
            self.foreign_frames += 1
            return
        cid = msg.arbitration_id
        data = bytes(msg.data) if not msg.is_remote_frame else b""
        remote = msg.is_remote_frame
        if cid == 0x080:
            self._step_plant(now_s)  # TPDOs sample the plant at the SYNC
            for s in self.slaves:
                if remote:
                    s.garbage_frames += 1
                else:
                    s.on_sync(now_s, data)
        elif cid == 0x000:
            for s in self.slaves:
                if remote:
                    s.garbage_frames += 1
                else:
                    s.on_nmt(now_s, data)
        elif cid in self._by_rpdo:
            self._by_rpdo[cid].on_rpdo(now_s, data, remote)
        elif cid in self._by_sdo:
            self._by_sdo[cid].on_sdo(now_s, data, remote)
        elif 0x700 < cid <= 0x77F and cid - 0x700 not in self.node_ids:
            for s in self.slaves:
                s.on_heartbeat(now_s if rx_s is None else rx_s, cid - 0x700, data, remote)
        else:
            self.foreign_frames += 1

    # ------------------------------------------------------------------ time
    def advance(self, now_s: float) -> None:
        """Advance the plant to ``now_s`` and run the drives' periodic duties."""
        self._step_plant(now_s)
        self._last_tick_s = now_s
        for s in self.slaves:
            s.tick(now_s)

    def _step_plant(self, now_s: float) -> None:
        if self._last_plant_s is None:
            self.power_on(now_s)
        dt = now_s - self._last_plant_s
        if dt > 0.0:
            t0 = time.perf_counter()
            self.plant.step(dt)
            cost = time.perf_counter() - t0
            self.step_s_total += cost
            if cost > self.step_s_max:
                self.step_s_max = cost
            self._last_plant_s = now_s

    def poll(self, now_s: float) -> int:
        """Stepped mode: advance the plant to ``now_s``, process every pending frame (they
        arrived by ``now_s``), then run the drives' periodic duties. Returns the number of
        frames processed."""
        with self._lock:
            self._step_plant(now_s)
            n = 0
            recv = self.bus.recv
            for _ in range(_MAX_FRAMES_PER_POLL):
                msg = recv(0.0)
                if msg is None:
                    # python-can's software filters (virtual bus) make recv(0) return None
                    # after discarding ONE non-matching frame: look again while frames remain.
                    queue = getattr(self.bus, "queue", None)
                    if queue is None or queue.empty():
                        break
                    continue
                self.handle(msg, now_s)
                n += 1
            self.advance(now_s)
            return n

    def next_deadline_s(self) -> float | None:
        t = None
        for s in self.slaves:
            d = s.next_deadline_s()
            if d is not None and (t is None or d < t):
                t = d
        return t

    def run(self) -> None:
        """Thread mode: block on the bus until a frame arrives or a duty is due; never spins."""
        clock = self.clock
        if self._last_plant_s is None:
            self.power_on(clock())
        while not self._stop.is_set():
            now = clock()
            deadline = self.next_deadline_s()
            wait = MAX_WAIT_S if deadline is None else min(MAX_WAIT_S, max(deadline - now, MIN_TICK_S))
            try:
                msg = self.bus.recv(wait)
            except can.CanOperationError as exc:   # the bus went away (e.g. a socket pair's peer)
                log.warning("sim: bus receive failed, drives stopped: %s", exc)
                self.bus_error = str(exc)
                self._stop.set()
                return
            with self._lock:
                now = clock()
                while msg is not None:
                    rx = self._rx_time(msg, now)
                    self.handle(msg, now, rx)
                    msg = self.bus.recv(0.0)
                    if msg is not None:
                        now = clock()
                        # a permanent backlog (a slow host) must not starve the periodic
                        # duties: heartbeats and the consumer-heartbeat check when due, judged
                        # at the bus time processed so far (later frames are still queued)
                        if deadline is not None and now >= deadline:
                            self.advance(max(rx, self._last_tick_s or rx))
                            deadline = self.next_deadline_s()
                if now - (self._last_tick_s or now) >= MIN_TICK_S or \
                        (deadline is not None and now >= deadline):
                    self.advance(now)

    def _rx_time(self, msg: can.Message, now_s: float) -> float:
        """Thread mode on the monotonic clock: the frame's kernel receive time (python-can's
        ``timestamp``, wall clock) on that clock, so a sim scheduled late still sees when a
        heartbeat was on the bus; ``now_s`` for another clock or an implausible stamp."""
        ts = getattr(msg, "timestamp", 0.0) or 0.0
        if self.clock is not time.monotonic or ts <= 0.0:
            return now_s
        t = ts - (time.time() - time.monotonic())
        return t if now_s - 10.0 <= t <= now_s else now_s

    def start_thread(self) -> None:
        """Run :meth:`run` in a daemon thread (call :meth:`stop_thread` to end it)."""
        if self._thread is not None:
            raise RuntimeError("sim network thread already running")
        self._stop.clear()
        if self._last_plant_s is None:
            self.power_on(self.clock())
        self._thread = threading.Thread(target=self.run, name="cdps-drive-sim", daemon=True)
        self._thread.start()

    @property
    def thread_running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop_thread(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    # ------------------------------------------------------------------ reporting
    def truth_status(self) -> dict:
        """The plant's own state (its truth, not what a controller estimates from the drives):
        pose (rad, m, docs/model.md's chart), drum tensions (N), plant time (s)."""
        with self._lock:
            p = self.plant
            pose = p.pose
            return {"pose": {"roll_rad": pose.roll_rad, "pitch_rad": pose.pitch_rad, "yaw_rad": pose.yaw_rad,
                             "lift_m": pose.lift_m},
                    "pose_status": p.pose_status, "tensions_n": [float(t) for t in p.tensions_n],
                    "plant_time_s": p.time_s}

    def status_lines(self) -> list[str]:
        """One line per drive plus the plant and counters (for the CLI's ``status``)."""
        with self._lock:
            p = self.plant
            out = []
            for s in self.slaves:
                i = s.index
                out.append(
                    f"node {s.node_id}: nmt={s.nmt_name} state={s.state.replace(' ', '_')} "
                    f"mode={s.mode} pos={s.position_counts()} torque={s.torque_permille()} "
                    f"tension={p.tensions_n[i]:.3f}N rest={p.rest_length_m(i) * 1e3:.4f}mm "
                    f"fe={s.following_error_counts()} fe_max={s.max_following_error_counts} "
                    f"sync={s.sync_count} rpdo={s.rpdo_count} tpdo={s.tpdo_count} "
                    f"hb={s.heartbeats_sent} garbage={s.garbage_frames} "
                    f"emcy={','.join(f'0x{c:04X}' for c in s.emcy_sent[-4:]) or '-'}")
            pose = p.pose
            wall = (self._last_plant_s or 0.0) - (self._power_on_s or 0.0)
            load = self.step_s_total / wall if wall > 0.0 else 0.0
            out.append(
                f"plant: pose roll={pose.roll_rad:.6f} pitch={pose.pitch_rad:.6f} "
                f"yaw={pose.yaw_rad:.6f} lift={pose.lift_m * 1e3:.4f}mm status={p.pose_status} "
                f"step_max={self.step_s_max * 1e3:.3f}ms load={load:.3f} time_scale={p.time_scale:g} "
                f"plant_time={p.time_s:.3f}s "
                f"repairing={','.join(str(i + 1) for i in range(4) if p.dyn.repairing[i]) or '-'}")
            out.append(f"bus: rx={self.rx_frames} tx={self.tx_frames} suppressed={self.tx_suppressed} "
                       f"tx_errors={self.tx_errors} foreign={self.foreign_frames}")
            return out
