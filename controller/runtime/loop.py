"""The fixed-rate control cycle: read -> estimate -> check -> plan -> map -> check -> send.

Each cycle (period = 1 / control.rate):
  sim.poll (in-process simulator, if any) -> drives.poll -> measured tensions and rest lengths
  -> geometric lengths L = L0 (1 + T/EA) -> pose by forward kinematics (warm start)
  -> measured interlocks -> commands -> trajectory step -> IK + statics at the planned pose
  -> rest lengths L0 = L / (1 + T/EA) + pretension trims, torque feed-forward T r / gear
  -> output check (a violation holds the last safe setpoint and faults) -> drives.send
  -> telemetry ring and accounting (wake lateness, compute time, misses).

Timing: absolute deadlines on the monotonic clock (next += period), sleep until
control.busy_wait before the deadline, then spin. gc is frozen and disabled in the loop;
SCHED_FIFO / mlockall / affinity when permitted (controller.runtime.rt). Moves are validated inside
the loop thread, in short steps after each cycle's output (until the cycle's compute reaches
WORK_FRACTION of the period): no other thread competes with the cycle for
the GIL. The first calls of numpy/ruckig are made before the first cycle (``_warm_up``). Files are written by the
"cdps-writer" thread, which defers to the cycle. The public API is
``Controller(cfg, drives, sim)`` and its ``start``, ``submit``,
``status``, ``shutdown``, ``run_cycles`` (tests, no real time).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from array import array
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from controller.control import commands as C
from controller.config import Config
from controller.control.interlocks import (MeasuredInput, Violation, at_move_time, auto_lift_target, check_measured,
                         check_output, check_sample, output_bounds, pretension_step,
                         reset_blockers, rest_length_compliance, stability_violation,
                         workspace_violation)
from controller.model.kinematics import FKError, Pose, forward_kinematics, jacobian
from controller.model.joint import model_from_joint
from controller.runtime.rt import apply_realtime, gc_frozen, set_switch_interval
from controller.control.states import FaultClass, FaultHistory, FaultRecord, State, fault_class, transition
from controller.model.statics import solve_statics, stability, stability_steps
from controller.runtime.telemetry import STATE_CODES, Ring, postmortem_path, write_csv
from controller.control.trajectory import MotionState, PlanError, Planner, plan_offline

__all__ = ["Controller", "Status", "CycleStats", "pose_dict", "RETARGET_LEAD_S"]

log = logging.getLogger(__name__)

RETARGET_LEAD_S = 0.1        # a retarget while moving starts this long after it is received
WORK_FRACTION = 0.15         # move validation runs in each cycle until the cycle's compute reaches
                             # this fraction of the period (300 us at 500 Hz)
SAMPLE_COST_S = 120e-6       # assumed cost of one validation step (a sample, or a sixth of a stability check)
WORK_MAX_FRACTION = 0.3      # ... and at most this fraction of the period per cycle
WORK_MIN_FRACTION = 0.05     # ... but at least this fraction of the period (>= 1 step) when the
                             # controller alone used the budget (a loaded host, the emulated guest)
TRIM_RATE_M_S = 0.002        # pretension trims are ramped at this rate
POSTMORTEM_DELAY_S = 0.5     # the post-mortem includes this much of the reaction
ACCT_LEN = 4096              # cycles of lateness/compute kept for the status statistics
_NAN4 = (math.nan,) * 4


def pose_dict(p: Sequence[float] | None) -> dict | None:
    if p is None:
        return None
    return {"roll_rad": float(p[0]), "pitch_rad": float(p[1]), "yaw_rad": float(p[2]),
            "lift_m": float(p[3])}


@dataclass(frozen=True, slots=True)
class CycleStats:
    rate_hz: float
    count: int
    misses_total: int
    consecutive_misses: int
    lateness_p99_s: float
    compute_p99_s: float
    compute_max_s: float
    realtime: str


@dataclass(frozen=True, slots=True)
class Status:
    """A snapshot published by the loop (replaced by reference; read without locks)."""

    state: str
    state_reason: str
    pretensioned: bool
    time_s: float
    pose_planned: tuple
    pose_measured: tuple | None
    tensions_planned_n: tuple
    tensions_measured_n: tuple
    lengths_planned_m: tuple
    rest_lengths_cmd_m: tuple
    move: dict
    faults: tuple
    active_fault: FaultRecord | None
    drives: tuple
    cycle: CycleStats
    trims_m: tuple = (0.0, 0.0, 0.0, 0.0)

    def to_dict(self) -> dict:
        return {
            "state": self.state, "state_reason": self.state_reason,
            "pretensioned": self.pretensioned, "time_s": self.time_s,
            "pose_planned": pose_dict(self.pose_planned),
            "pose_measured": pose_dict(self.pose_measured),
            "tensions_planned_n": [float(x) for x in self.tensions_planned_n],
            "tensions_measured_n": [float(x) for x in self.tensions_measured_n],
            "lengths_planned_m": [float(x) for x in self.lengths_planned_m],
            "rest_lengths_cmd_m": [float(x) for x in self.rest_lengths_cmd_m],
            "trims_m": [float(x) for x in self.trims_m],
            "move": dict(self.move),
            "faults": [f.to_dict() for f in self.faults],
            "active_fault": None if self.active_fault is None else self.active_fault.to_dict(),
            "drives": [dict(d) for d in self.drives],
            "cycle": {k: getattr(self.cycle, k) for k in CycleStats.__slots__},
        }


@dataclass(slots=True)
class _MoveJob:
    """A move handed to the planner worker."""

    job_id: int
    start: MotionState
    target: tuple            # (roll, pitch, yaw, lift|None)
    speed: float
    switch_cycle: int | None  # None: start as soon as validated (at rest)
    reply: C.Reply | None
    purpose: str = "move"    # "move" | "pretension"
    lead_s: float = 0.0      # a retarget: time from its submission to its switch cycle (s)
    # results
    done: bool = False
    error: str | None = None
    final_target: Pose | None = None
    duration_s: float = 0.0


@dataclass(slots=True)
class _Pretension:
    phase: str = "power"      # power -> plan -> approach -> settle -> measure
    started_s: float = 0.0
    phase_s: float = 0.0
    lift_m: float = 0.0
    reply: C.Reply | None = None
    trim_target: list = field(default_factory=lambda: [0.0] * 4)
    iterations: int = 0


class Controller:
    """The control loop of one joint. See the module docstring."""

    def __init__(self, cfg: Config, drives, sim=None, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, realtime: bool = True,
                 acct_cycles: int = ACCT_LEN, sim_stepping: str = "cycle"):
        if sim_stepping not in ("cycle", "thread"):
            raise ValueError(f"sim_stepping: got {sim_stepping!r}; expected 'cycle' or 'thread'")
        self.cfg = cfg
        self.drives = drives
        self.sim = sim
        # "cycle": the simulated drives are stepped at the start of each cycle (deterministic);
        # "thread": they run in their own thread and answer each SYNC as hardware does, so
        # the loop thread carries only the controller and the master
        self._sim_in_cycle = sim is not None and sim_stepping == "cycle"
        self._sim_thread = sim is not None and sim_stepping == "thread"
        self.clock = clock
        self._sleep = sleep
        self._realtime = realtime
        self.period_s = 1.0 / cfg.control.rate_hz
        self.model = model_from_joint(cfg.joint)
        self.names = tuple(c.name for c in cfg.joint.cables)
        self.node_ids = tuple(n.node_id for n in cfg.drives.nodes)
        self.ea = self.model.axial_rigidity_n
        self.r_over_gear = tuple(n.drum_radius_m / n.gear_ratio for n in cfg.drives.nodes)
        self.bounds = output_bounds(cfg, self.model, self.period_s)
        home = self.model.home
        self.planner = Planner(cfg.trajectory, self.period_s, home)
        ring_rows = max(2, int(round(cfg.telemetry.ring_s * cfg.control.rate_hz)))
        self.ring = Ring(ring_rows)
        self.history = FaultHistory()
        J = jacobian(self.model.geo, home)
        self._dl_dlift = tuple(J[i][3] for i in range(4))
        self._compliance = rest_length_compliance(self.model, home)

        # state
        self.state = State.OFF
        self.state_reason = "not started"
        self.pretensioned = False
        self.realtime_text = "not applied"
        self.cycle_count = 0
        self.misses_total = 0
        self.consecutive_misses = 0
        self._acct_len = max(ACCT_LEN, int(acct_cycles))
        self._late = array("d", bytes(8 * self._acct_len))
        self._comp = array("d", bytes(8 * self._acct_len))
        self._worka = array("d", bytes(8 * self._acct_len))
        self._wakea = array("d", bytes(8 * self._acct_len))
        self._now = 0.0
        self._cycle_started_s: float | None = None
        # commands
        self._cmds: deque = deque()
        self._cmd_lock = threading.Lock()
        self._cmd_cap = cfg.control.command_queue
        # measurements (preallocated, updated in place)
        self._meas = MeasuredInput(tensions_n=[math.nan] * 4, rest_m=[math.nan] * 4,
                                   commanded_rest_m=[math.nan] * 4, drive_fault=[False] * 4,
                                   emcy=[None] * 4, heartbeat_ok=[True] * 4, missed_tpdo=[0] * 4,
                                   node_ids=list(self.node_ids))
        self._lengths_meas = [math.nan] * 4
        self._torque_meas = [0.0] * 4
        self._emcy_seen = [0] * 4
        self.pose_measured: Pose | None = None
        self._fk_guess: Pose = home
        # outputs
        self.trims = [0.0] * 4
        self._cmd_rest = [math.nan] * 4
        self._cmd_tq = [0.0] * 4
        self._last_safe: list | None = None
        self._lengths_planned: tuple = _NAN4
        self._tensions_planned: tuple = _NAN4
        self._follow = False           # drives enabled and following the planned setpoints
        self._power_target = "disabled"
        self._power_pending = False
        self._reset = None   # (reply, deadline_s) while a fault reset is in progress
        self._power_replies: list = []
        self._disable_after_stop = False
        self._hold: list | None = None  # hard fault: the setpoint held
        # moves
        self._job_seq = 0
        self._pending: _MoveJob | None = None
        self._move = {"id": 0, "active": False, "result": None, "duration_s": 0.0,
                      "elapsed_s": 0.0, "target": None}
        self._pt: _Pretension | None = None
        # workers
        self._jobs: deque = deque()      # move validations waiting for the in-loop planner
        self._gen = None                 # the running validation (a generator) and its job
        self._gen_job: _MoveJob | None = None
        self._t_cycle0 = 0.0
        self._work_s = 0.0               # time spent on move validation in the current cycle
        self._steps_per_cycle: float | None = None  # validation steps per budget-limited cycle (EWMA)
        self._work_budget_s = WORK_FRACTION * self.period_s
        self._write_q: queue.Queue = queue.Queue(maxsize=16)
        self._done_q: deque = deque()
        self._postmortems: list = []    # (due_s, record, end_count)
        self._workers: list[threading.Thread] = []
        # thread
        self._thread: threading.Thread | None = None
        self._stop_evt = threading.Event()
        self._shutdown_done = threading.Event()
        self._state_cv = threading.Condition()
        self._status_every = max(1, int(round(cfg.control.rate_hz / cfg.control.status_rate_hz)))
        self._stats = CycleStats(cfg.control.rate_hz, 0, 0, 0, 0.0, 0.0, 0.0, self.realtime_text)
        self._status: Status = self._make_status()
        self._heartbeat_grace_until = 0.0
        self._in_cycle = False
        self._rt_mode = False          # the real-time loop is running (workers defer to it)

    # ================================================================== public API
    def submit(self, cmd: Any) -> C.Reply:
        """Queue a command (never blocks). A full queue or a malformed command is refused."""
        err = C.validate(cmd)
        if err is not None:
            return C.Reply.resolved(C.Result(False, err, {}))
        reply = C.Reply()
        with self._cmd_lock:
            if len(self._cmds) >= self._cmd_cap:
                return C.Reply.resolved(C.Result(
                    False, f"command queue full ({self._cmd_cap}): the controller is busy", {}))
            self._cmds.append((cmd, reply))
        return reply

    def status(self) -> Status:
        return self._status

    def faults(self) -> tuple:
        return self.history.snapshot()

    def start(self) -> None:
        """Spawn the loop thread: connect the drives, then run the fixed-rate cycle."""
        if self._thread is not None:
            raise RuntimeError("controller already started")
        self._start_workers()
        self._thread = threading.Thread(target=self._thread_main, name="cdps-loop", daemon=False)
        self._thread.start()

    def wait_state(self, states: set, timeout_s: float) -> str:
        """Block (not the loop) until the state is one of ``states`` or the timeout; returns it."""
        end = time.monotonic() + timeout_s
        with self._state_cv:
            while self.state.value not in states:
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._state_cv.wait(left)
            return self.state.value

    def shutdown(self, timeout_s: float = 5.0) -> bool:
        """Stop motion, disable the drives, close them and end the loop thread."""
        self._stop_evt.set()
        if self._thread is None:
            self._finish()
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    # ---------------------------------------------------------------- test / tool entry
    def connect(self) -> bool:
        """OFF -> CONNECTING -> DISABLED on the calling thread (run_cycles users). Returns
        whether the drives came up."""
        self._start_workers()
        return self._connect()

    def run_cycles(self, n: int, *, t0_s: float | None = None) -> None:
        """Run ``n`` cycles synchronously on a simulated clock (no sleep, no RT): the same
        cycle code as the real loop. Call ``connect()`` first."""
        now = self._now + self.period_s if self._now else (self.clock() if t0_s is None else t0_s)
        for _ in range(n):
            t_start = time.perf_counter()
            self._cycle(now, 0.0)
            self._account(0.0, time.perf_counter() - t_start, timed=False)
            now += self.period_s

    def accounting(self) -> tuple[array, array, array, int]:
        """(wake lateness s, compute s, of which move validation s, cycles) of the cycles kept
        (tools/bench_loop)."""
        n = min(self.cycle_count, self._acct_len)
        return self._late[:n], self._comp[:n], self._worka[:n], self.cycle_count

    def wake_times(self) -> array:
        """Wake time (monotonic s) of each cycle kept, as accounting()'s."""
        return self._wakea[:min(self.cycle_count, self._acct_len)]

    def drain_workers(self, timeout_s: float = 5.0) -> None:
        """Wait until the planner and writer queues are empty (tests)."""
        end = time.monotonic() + timeout_s
        while self._write_q.unfinished_tasks and time.monotonic() < end:
            time.sleep(0.001)

    # ================================================================== thread
    def _thread_main(self) -> None:
        ok = False
        rt_settings = None
        try:
            # RT settings BEFORE the drives start: mlockall can take seconds (8.6 s in the
            # emulated HIL guest), and once drives.start() returns their consumer heartbeat
            # runs; a gap longer than drive_consumer_timeout quick-stops them (EMCY 0x8130).
            if self._realtime:
                rt_settings = apply_realtime(self.cfg.control.realtime)
                self.realtime_text = rt_settings.text
            else:
                self.realtime_text = "real-time settings off (tool/test)"
            self._warm_up()
            ok = self._connect()
            if ok:
                self._run_realtime()
        except Exception as e:  # pragma: no cover - last resort: never die silently
            log.exception("control loop crashed")
            self._fault_now("internal", f"control loop crashed: {e!r}")
        finally:
            # a failed start-up stays visible as FAULT (with its cause); else OFF
            self._finish(keep_fault=not ok)
            if rt_settings is not None:
                rt_settings.close()           # drop the CPU wake-up latency request

    def _warm_up(self) -> None:
        """Make the expensive first calls before the first cycle instead of inside one: numpy's
        LAPACK set-up in the stability check (47-126 ms on the development host) and ruckig's
        first offline plan; then a whole validation of a small move. Never raises."""
        t0 = time.perf_counter()
        try:
            home = self.model.home
            stability(self.model, home)
            job = _MoveJob(0, MotionState(home, (0.0,) * 4, (0.0,) * 4), (home[0] + 0.01, home[1], home[2], None),
                           0.5, None, None, purpose="warm-up")
            for _ in self._validation(job):
                pass
            if job.error:
                log.warning("warm-up validation of a 0.57 deg roll: %s", job.error)
        except Exception as e:  # pragma: no cover - the warm-up only saves time
            log.warning("warm-up failed (first move validation will be slower): %r", e)
        log.info("warm-up %.1f ms", (time.perf_counter() - t0) * 1e3)

    def _finish(self, keep_fault: bool = False) -> None:
        if self._shutdown_done.is_set():
            return
        self._shutdown_done.set()
        try:
            self.drives.request_power("disabled")
            if self.state is not State.OFF and self.cycle_count:
                # a few cycles so that the disable controlword reaches the drives
                for _ in range(3):
                    now = self.clock()
                    if self._sim_in_cycle:
                        self.sim.poll(now)
                    elif self._sim_thread:
                        self._sleep(self.period_s)
                    self.drives.poll(now)
                    self.drives.send(now, self._hold_or_measured(), (0.0,) * 4)
        except Exception as e:
            log.warning("disabling the drives at shutdown: %s", e)
        try:
            self.drives.close()
        except Exception as e:
            log.warning("closing the drives: %s", e)
        if self._sim_thread:
            self.sim.stop_thread()
        for _ in self._workers:
            try:
                self._write_q.put_nowait(None)
            except queue.Full:
                pass
        if not (keep_fault and self.state is State.FAULT):
            self._set_state(State.OFF, "shutdown")
        self._publish()

    def _start_workers(self) -> None:
        if self._workers:
            return
        for name, fn in (("cdps-writer", self._writer_worker),):
            t = threading.Thread(target=fn, name=name, daemon=True)
            t.start()
            self._workers.append(t)

    def _connect(self) -> bool:
        self._set_state(State.CONNECTING, "connecting the drives")
        from drivers.busload import BusLoadError, check_cycle_rate
        c = self.cfg
        try:
            check_cycle_rate(c.control.rate_hz, c.bus.bitrate_bps, 4, c.bus.load_ceiling,
                             drive_heartbeat_period_s=c.drives.drive_heartbeat_period_s,
                             master_heartbeat_period_s=c.drives.master_heartbeat_period_s)
        except BusLoadError as e:
            self._fault_now("rate_refused", f"control.rate {c.control.rate_hz:g} Hz refused: {e}")
            return False
        stepping = None
        if self.sim is not None and hasattr(self.sim, "start_thread"):
            self.sim.start_thread()
            stepping = "thread"
        try:
            self.drives.start()
        except Exception as e:
            self._fault_now("connect_failed", f"drive start-up failed: {e}",
                            drive=getattr(e, "node_id", None))
            return False
        finally:
            if stepping == "thread" and not self._sim_thread:
                self.sim.stop_thread()
        self._heartbeat_grace_until = self.clock() + self.cfg.drives.drive_heartbeat_timeout_s
        self._set_state(State.DISABLED, "drives connected")
        self._publish()
        return True

    def _run_realtime(self) -> None:
        set_switch_interval(1e-4)
        self._rt_mode = True
        period = self.period_s
        spin = self.cfg.control.busy_wait_s
        clock, sleep, perf = self.clock, self._sleep, time.perf_counter
        nxt = clock() + period
        self._heartbeat_grace_until = nxt + self.cfg.drives.drive_heartbeat_timeout_s
        stopping_since = None
        with gc_frozen():
            while True:
                # sleep to just before the deadline, then spin
                t = clock()
                if nxt - t > spin:
                    sleep(nxt - t - spin)
                while clock() < nxt:
                    pass
                wake = clock()
                late = wake - nxt
                t0 = perf()
                self._cycle(wake, late)
                comp = perf() - t0
                skipped = 0
                nxt += period
                after = clock()
                if after > nxt:                       # overran: skip to the next future deadline
                    skipped = int((after - nxt) / period) + 1
                    nxt += skipped * period
                self._account(late, comp, skipped)
                if self._stop_evt.is_set():
                    if stopping_since is None:
                        stopping_since = wake
                        self._begin_shutdown()
                    if self._quiet() or wake - stopping_since > 2.0:
                        break

    def _begin_shutdown(self) -> None:
        self._pending = None
        if self._pt is not None:
            self._pretension_fail("shutdown requested")
        if self.planner.mode != "idle":
            self.planner.stop()
        self._disable_after_stop = True

    def _quiet(self) -> bool:
        return self.planner.mode == "idle"

    # ================================================================== accounting
    def _account(self, late: float, comp: float, skipped: int = 0, timed: bool = True) -> None:
        """Per-cycle accounting; ``timed`` False (run_cycles: simulated time) never counts a
        deadline miss, the compute time being measured on a clock the cycle does not follow."""
        i = self.cycle_count % self._acct_len
        self._late[i] = late
        self._comp[i] = comp
        self._worka[i] = self._work_s
        self._wakea[i] = self._now
        self._work_s = 0.0
        self.cycle_count += 1
        miss = timed and (skipped > 0 or late + comp > self.period_s)
        if miss:
            self.misses_total += 1 + max(0, skipped - 1)
            self.consecutive_misses += 1
        else:
            self.consecutive_misses = 0
        self.ring.set_timing(comp, miss)       # this cycle's row: put during the cycle
        if self.cycle_count % self._status_every == 0:
            if self.cycle_count % (self._status_every * 50) == 0 or self._stats.count == 0:
                self._stats = self._cycle_stats()
            self._publish()

    def _cycle_stats(self) -> CycleStats:
        n = min(self.cycle_count, 1000)
        idx = [(self.cycle_count - 1 - k) % self._acct_len for k in range(n)]
        lat = sorted(self._late[i] for i in idx)
        comp = sorted(self._comp[i] for i in idx)
        p = max(0, int(n * 0.99) - 1)
        return CycleStats(self.cfg.control.rate_hz, self.cycle_count, self.misses_total,
                          self.consecutive_misses, lat[p] if n else 0.0, comp[p] if n else 0.0,
                          comp[-1] if n else 0.0, self.realtime_text)

    # ================================================================== the cycle
    def _yield_to_loop(self) -> None:
        """Workers call this between small pieces of work: release the GIL and stay out of
        the way while a cycle is being computed."""
        time.sleep(0)
        if not self._rt_mode:
            return
        n = 0
        while self._in_cycle and n < 200:
            time.sleep(5e-5)
            n += 1

    def _cycle(self, now: float, late: float) -> None:
        self._now = now
        self._t_cycle0 = time.perf_counter()
        self._in_cycle = True
        try:
            self._cycle_body(now, late)
        except Exception as e:
            log.exception("exception in the control cycle")
            self._fault("internal", f"exception in the control cycle: {e!r}")
            try:
                self.drives.send(now, self._hold_or_measured(), (0.0,) * 4)
            except Exception:
                pass
        finally:
            self._in_cycle = False

    def _cycle_body(self, now: float, late: float) -> None:
        if self._sim_in_cycle:
            self.sim.poll(now)
            # the simulated drives stand in for hardware: the validation budget is the controller's
            self._t_cycle0 = time.perf_counter()
        fb = self.drives.poll(now)
        m = self._meas
        ea = self.ea
        ok_lengths = True
        for i in range(4):
            f = fb[i]
            t = f.tension_n
            r = f.rest_length_m
            m.tensions_n[i] = t
            m.rest_m[i] = r
            self._torque_meas[i] = f.torque_nm
            tt = t if t > 0.0 else 0.0
            L = r * (1.0 + tt / ea[i])
            self._lengths_meas[i] = L
            if not L > 0.0:
                ok_lengths = False
            m.drive_fault[i] = f.fault
            if f.emcy_count != self._emcy_seen[i]:
                self._emcy_seen[i] = f.emcy_count
                e = f.last_emcy
                # EMCY 0x0000 is "error reset / no error": the end of an error, not a new one
                m.emcy[i] = None if (e is not None and e.error_code == 0) else (
                    e.text() if e is not None else "EMCY")
            else:
                m.emcy[i] = None
            m.heartbeat_ok[i] = f.heartbeat_ok or now < self._heartbeat_grace_until
            m.missed_tpdo[i] = f.missed_consecutive
        # pose estimate (warm start)
        if ok_lengths:
            try:
                r = forward_kinematics(self.model.geo, self._lengths_meas, self._fk_guess,
                                       tol_m=1e-10, max_iter=12)
                self.pose_measured = r.pose
                self._fk_guess = r.pose
                m.fk_error = None
                m.fk_residual_m = r.residual_m
            except FKError as e:
                self.pose_measured = None
                m.fk_error = str(e)
        else:
            self.pose_measured = None
            m.fk_error = "no valid position/tension from the drives yet"
        m.consecutive_misses = self.consecutive_misses
        m.resetting = self._reset is not None
        m.enabled = self._follow
        m.taut = self.pretensioned and self.state in (State.READY, State.MOVING, State.FAULT)
        for i in range(4):
            m.commanded_rest_m[i] = self._cmd_rest[i] if self._cmd_rest[i] == self._cmd_rest[i] else m.rest_m[i]
        if self.state is not State.OFF and self.state is not State.CONNECTING:
            vs = check_measured(m, self.cfg.limits, following_error_m=self.cfg.interlocks.following_error_m,
                                tpdo_timeout_cycles=self.cfg.interlocks.tpdo_timeout_cycles,
                                deadline_miss_limit=self.cfg.control.deadline_miss_limit,
                                fk_residual_m=self.cfg.interlocks.fk_residual_m, names=self.names)
            if vs:
                for v in vs:
                    self._fault_v(v)
        # drive events (logged)
        for ev in self.drives.events():
            log.info("drive %s %s: %s", ev.node_id, ev.kind, ev.text)
        # commands, worker results, power progress
        self._handle_commands(now)
        self._handle_done(now)
        self._power_progress(now)
        if self._reset is not None:
            self._reset_progress(now)
        if self._pt is not None:
            self._pretension_progress(now)
        # trajectory
        if self._follow and self._hold is None:
            was_moving = self.planner.mode != "idle"
            try:
                self.planner.step()
            except PlanError as e:
                self._fault("plan_error", str(e))
            if was_moving and self.planner.mode == "idle":
                self._motion_ended()
            self._ramp_trims()
            self._map_and_send(now)
        else:
            if self.pose_measured is not None and not self._follow:
                self.planner.reset(self.pose_measured)
            self._send_hold(now)
        # telemetry
        self.ring.put(now, late, 0.0, STATE_CODES[self.state.value], False, self.planner.state.pose,
                      self.pose_measured, self._lengths_planned, self._cmd_rest, m.rest_m,
                      self._tensions_planned, m.tensions_n, self._cmd_tq, self._torque_meas)
        if self._postmortems:
            self._postmortem_due(now)
        # move validation in the cycle's slack (no other thread competes for the GIL)
        if self._gen is not None or self._jobs:
            self._work(now)

    def _map_and_send(self, now: float) -> None:
        pose = self.planner.state.pose
        res = solve_statics(self.model, pose)
        L, T = res.lengths_m, res.tensions_n
        ea, rg, tr = self.ea, self.r_over_gear, self.trims
        cmd = [L[i] / (1.0 + T[i] / ea[i]) + tr[i] for i in range(4)]
        tq = [T[i] * rg[i] for i in range(4)]
        v = check_output(cmd, self._last_safe, tq, self.bounds, self.names)
        if v is not None:
            self._fault_v(v)
            self._send_hold(now)
            return
        self._lengths_planned, self._tensions_planned = L, T
        self._cmd_rest, self._cmd_tq = cmd, tq
        self._last_safe = cmd
        self.drives.send(now, cmd, tq)

    def _hold_or_measured(self) -> list:
        if self._hold is not None:
            return self._hold
        if self._last_safe is not None and self._follow:
            return self._last_safe
        return [x if x == x else 0.0 for x in self._meas.rest_m]

    def _send_hold(self, now: float) -> None:
        """Not following: hold (hard fault: the last safe setpoint; else the actual positions)."""
        if self._hold is not None:
            cmd = self._hold
            tq = self._cmd_tq
        else:
            cmd = [x for x in self._meas.rest_m]
            if any(x != x for x in cmd):
                cmd = self._last_safe or [x if x == x else 0.0 for x in cmd]
            t = self._meas.tensions_n
            tq = [min(max(t[i], 0.0), self.cfg.limits.tension_ceiling_n) * self.r_over_gear[i]
                  if t[i] == t[i] else 0.0 for i in range(4)]
            self._last_safe = cmd
        self._cmd_rest, self._cmd_tq = cmd, tq
        self.drives.send(now, cmd, tq)

    def _ramp_trims(self) -> None:
        if self._pt is None:
            return
        step = TRIM_RATE_M_S * self.period_s
        tgt = self._pt.trim_target
        for i in range(4):
            d = tgt[i] - self.trims[i]
            if d > step:
                d = step
            elif d < -step:
                d = -step
            self.trims[i] += d

    # ================================================================== state helpers
    def _set_state(self, st: State, reason: str) -> None:
        if st is not self.state:
            log.info("state %s -> %s: %s", self.state.value, st.value, reason)
        with self._state_cv:
            self.state = st
            self.state_reason = reason
            self._state_cv.notify_all()
        self._publish()

    def _event(self, event: str, reason: str) -> bool:
        t = transition(self.state, event, reason)
        if t.ok:
            self._set_state(t.state, t.reason)
        return t.ok

    def _motion_ended(self) -> None:
        mv = self._move
        if mv["active"]:
            mv["active"] = False
            if mv["result"] is None:
                mv["result"] = "arrived"
            mv["elapsed_s"] = self.planner.elapsed_s
        if self.state is State.MOVING:
            self._event("move_end", f"move {mv['id']} {mv['result']}")
        if self._disable_after_stop:
            self._do_disable("disable after stop")

    # ================================================================== commands
    def _handle_commands(self, now: float) -> None:
        for _ in range(4):
            with self._cmd_lock:
                if not self._cmds:
                    return
                cmd, reply = self._cmds.popleft()
            try:
                self._command(cmd, reply, now)
            except Exception as e:  # never let a command kill the cycle
                log.exception("command %r", cmd)
                reply.resolve(C.Result(False, f"internal error handling {type(cmd).__name__}: {e!r}", {}))

    def _refuse(self, reply, text):
        reply.resolve(C.Result(False, text, {}))

    def _command(self, cmd, reply: C.Reply, now: float) -> None:
        st = self.state
        if isinstance(cmd, C.Stop):
            self._cancel_pending("cancelled by stop")
            if self._pt is not None:
                self._pretension_fail("stopped by the operator")
            if self.planner.mode != "idle":
                self.planner.stop()
                self._move["result"] = "stopped"
            reply.resolve(C.Result(True, "", {"state": self.state.value}))
        elif isinstance(cmd, C.Disable):
            self._cancel_pending("cancelled by disable")
            if self._pt is not None:
                self._pretension_fail("disabled by the operator")
            if self.planner.mode != "idle" and self._follow and self._hold is None:
                self.planner.stop()
                self._move["result"] = "stopped"
                self._disable_after_stop = True
                self._power_replies.append(("disabled", reply))
            else:
                self._do_disable("operator disable", reply)
        elif isinstance(cmd, C.Enable):
            if st is State.FAULT:
                return self._refuse(reply, "enable refused in FAULT: run `cdpsctl reset` first")
            if st not in (State.DISABLED, State.READY, State.MOVING, State.PRETENSIONING):
                return self._refuse(reply, f"enable refused in {st.value}: drives not connected")
            if self._follow:
                return reply.resolve(C.Result(True, "", {"already": True}))
            self._request_power("enabled")
            self._power_replies.append(("enabled", reply))
        elif isinstance(cmd, C.Pretension):
            if st is State.FAULT:
                return self._refuse(reply, "pretension refused in FAULT: run `cdpsctl reset` first")
            if self._pt is not None:
                return self._refuse(reply, "pretension already running")
            t = transition(st, "pretension_start")
            if not t.ok or self.planner.mode != "idle":
                why = t.reason if not t.ok else "the joint is moving: stop first"
                return self._refuse(reply, why)
            self._event("pretension_start", "operator pretension")
            self.pretensioned = False
            self._pt = _Pretension(started_s=now, phase_s=now, lift_m=self.cfg.joint.home_lift_m,
                                   reply=reply, trim_target=list(self.trims))
            if not self._follow:
                self._request_power("enabled")
        elif isinstance(cmd, C.Move):
            self._command_move(cmd, reply, now)
        elif isinstance(cmd, C.Reset):
            if st is not State.FAULT:
                return self._refuse(reply, f"reset refused in {st.value}: reset is only for the FAULT state")
            if self._reset is not None:
                return self._refuse(reply, "reset already in progress")
            # The fault episode closes only once every drive has really left CiA 402 Fault
            # (bit-7 edge, then "disabled" reached); until then the state stays FAULT and the
            # drive-fault/EMCY interlocks are not re-armed.
            self.drives.fault_reset()
            self._request_power("disabled")
            self._follow = False
            self._hold = None
            self._last_safe = None
            self.pretensioned = False
            self.trims = [0.0] * 4
            self._reset = (reply, now + 2.0 * self.cfg.drives.state_timeout_s + 1.0)
        elif isinstance(cmd, C.Record):
            rows = int(cmd.seconds * self.cfg.control.rate_hz)
            if rows > self.ring.max_rows():
                return self._refuse(reply, f"record {cmd.seconds:g} s exceeds the telemetry ring "
                                           f"({self.ring.max_rows() / self.cfg.control.rate_hz:g} s, telemetry.ring)")
            self._submit_write(("record", cmd.path, rows, self.ring.count, reply, None))
        elif isinstance(cmd, (C.SimInject, C.SimClear)):
            if self.sim is None or not hasattr(self.sim, "faults"):
                return self._refuse(reply, "sim commands need cdpsd --sim")
            try:
                if isinstance(cmd, C.SimInject):
                    text = self.sim.faults.inject(cmd.fault, cmd.drive, cmd.value)
                else:
                    text = self.sim.faults.clear(cmd.fault, cmd.drive)
            except Exception as e:
                return self._refuse(reply, f"sim: {e}")
            reply.resolve(C.Result(True, "", {"sim": text}))
        else:
            self._refuse(reply, f"unknown command {type(cmd).__name__}")

    def _command_move(self, cmd: C.Move, reply: C.Reply, now: float) -> None:
        st = self.state
        if st is State.FAULT:
            return self._refuse(reply, "move refused in FAULT: run `cdpsctl reset` first")
        if st not in (State.READY, State.MOVING):
            if st in (State.DISABLED, State.PRETENSIONING):
                return self._refuse(reply, "move refused: not pretensioned: run `cdpsctl pretension`")
            return self._refuse(reply, f"move refused in {st.value}: not connected")
        if self._disable_after_stop:
            return self._refuse(reply, "move refused: the joint is being disabled")
        base = self.planner.target if (self.planner.mode == "move" and self.planner.target) else self.planner.state.pose
        vals = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.lift_m)
        if cmd.relative:
            tgt = [base[k] + (vals[k] or 0.0) for k in range(4)]
            lift_given = cmd.lift_m is not None
        else:
            tgt = [base[k] if vals[k] is None else vals[k] for k in range(4)]
            lift_given = cmd.lift_m is not None
        if not lift_given and self.cfg.trajectory.auto_lift:
            tgt[3] = None  # the worker solves the auto-lift
        v = workspace_violation([x if x is not None else base[3] for x in tgt], self.cfg.limits)
        if v is not None:
            return self._refuse(reply, f"move refused: target {v.message}")
        if self.planner.mode == "idle":
            start, switch = self.planner.state, None
        else:
            lead = self._retarget_lead(tgt, cmd.speed)
            start, switch = self.planner.predicted(lead * self.period_s), self.cycle_count + lead
        self._cancel_pending("superseded by a newer move")
        self._job_seq += 1
        job = _MoveJob(self._job_seq, start, tuple(tgt), cmd.speed, switch, reply)
        if switch is not None:
            job.lead_s = (switch - self.cycle_count) * self.period_s
        self._pending = job
        self._enqueue(job)

    def _retarget_lead(self, tgt, speed: float) -> int:
        """Cycles until a retarget starts: at least RETARGET_LEAD_S, longer when the new move
        is long enough that its validation needs more cycles of slack."""
        lead = int(math.ceil(RETARGET_LEAD_S / self.period_s))
        try:
            t = [x if x is not None else self.planner.state.pose[3] for x in tgt]
            dur = plan_offline(self.cfg.trajectory, self.planner.predicted(lead * self.period_s), t, speed).duration
        except PlanError:
            return lead
        tc = self.cfg.trajectory
        steps = dur / tc.check_step_s + 3
        if self.cfg.interlocks.stability_check:
            steps += 6 * (dur / tc.stability_step_s + 2)     # stability_steps + the step before it
        per_cycle = max(1.0, self._work_budget_s / SAMPLE_COST_S)
        if self._steps_per_cycle is not None:                # measured: slower on a loaded host
            per_cycle = max(1.0, min(per_cycle, self._steps_per_cycle))
        return max(lead, int(math.ceil(1.5 * steps / per_cycle)) + 5)

    def _enqueue(self, job: _MoveJob) -> None:
        if len(self._jobs) >= 8:
            old = self._jobs.popleft()
            if old.reply is not None:
                old.reply.resolve(C.Result(False, "move refused: planner busy", {}))
        self._jobs.append(job)

    def _cancel_pending(self, why: str) -> None:
        if self._pending is not None and self._pending.reply is not None:
            self._pending.reply.resolve(C.Result(False, f"move {why}", {}))
        self._pending = None

    # ================================================================== workers
    def _work(self, now: float) -> None:
        """Advance the move validation until the cycle's compute reaches its budget
        (WORK_FRACTION of the period; at least one step and WORK_MIN_FRACTION while the cycle
        is not late in its period, so that it always progresses; at most WORK_MAX_FRACTION)."""
        t_in = time.perf_counter()
        # progress (at least one step, at least WORK_MIN_FRACTION) unless the cycle is late in its period
        first = t_in < self._t_cycle0 + 0.75 * self.period_s
        until = self._t_cycle0 + self._work_budget_s
        if first:
            until = max(until, t_in + WORK_MIN_FRACTION * self.period_s)
        until = min(until, t_in + WORK_MAX_FRACTION * self.period_s)
        try:
            steps, limited = self._work_steps(now, until, first)
            if limited and steps:   # validation steps a cycle's budget holds (for retarget leads)
                e = self._steps_per_cycle
                self._steps_per_cycle = float(steps) if e is None else 0.8 * e + 0.2 * steps
        finally:
            self._work_s = time.perf_counter() - t_in

    def _work_steps(self, now: float, until: float, first: bool) -> tuple[int, bool]:
        """Run validation steps until ``until`` (perf_counter s); returns (steps run, whether
        the budget rather than the lack of work ended them)."""
        steps = 0
        while first or time.perf_counter() < until:
            first = False
            steps += 1
            if self._gen is None:
                while self._jobs:
                    job = self._jobs.popleft()
                    if job.purpose == "move" and job is not self._pending:
                        continue          # superseded or cancelled: its reply was answered
                    self._gen, self._gen_job = self._validation(job), job
                    break
                else:
                    return steps - 1, False
            job = self._gen_job
            if job.purpose == "move" and job is not self._pending:
                self._gen = self._gen_job = None
                continue
            try:
                next(self._gen)
            except StopIteration:
                self._gen = self._gen_job = None
                self._plan_done(job, now)
            except Exception as e:  # pragma: no cover - never let the planner kill the cycle
                log.exception("move validation")
                self._gen = self._gen_job = None
                job.error = f"move refused: planner error {e!r}"
                self._plan_done(job, now)
        return steps, True

    def _validation(self, job: _MoveJob):
        """Generator: the planned-move check of ``job``, one sample per step (results in job)."""
        cfg = self.cfg
        tgt = list(job.target)
        if tgt[3] is None:
            lift, v = auto_lift_target(self.model, tgt[0], tgt[1], tgt[2], cfg.joint.pretension_n, cfg.limits)
            if v is not None:
                job.error = f"move refused: {v.message}"
                return
            tgt[3] = lift
            yield
        target = Pose(*tgt)
        try:
            traj = plan_offline(cfg.trajectory, job.start, target, job.speed)
        except PlanError as e:
            job.error = f"move refused: {e}"
            return
        yield
        step = cfg.trajectory.check_step_s
        stab_step = cfg.trajectory.stability_step_s if cfg.interlocks.stability_check else None
        dur = traj.duration
        n = max(1, int(math.ceil(dur / step - 1e-9)))
        next_stab = 0.0
        for k in range(n + 1):
            t = min(k * step, dur)
            pose = Pose(*traj.at_time(t)[0])
            stab = stab_step is not None and (t >= next_stab or t >= dur)
            if stab:
                next_stab = t + stab_step
            v = check_sample(self.model, t, pose, cfg.limits, self.names)
            if v is None and stab:
                # the stability check (~150 us) in short steps, so that a cycle's budget holds
                yield
                st = yield from stability_steps(self.model, pose)
                v = at_move_time(stability_violation(st), t)
            if v is not None:
                job.error = f"move refused: {v.message}"
                return
            if t >= dur:
                break
            yield
        job.final_target = target
        job.duration_s = dur

    def _writer_worker(self) -> None:
        while True:
            item = self._write_q.get()
            try:
                if item is None:
                    return
                kind, path, rows, end, reply, rec = item
                snap = self.ring.snapshot(rows, end)
                meta = {"rate_hz": self.cfg.control.rate_hz, "kind": kind, "config": self.cfg.source}
                if rec is not None:
                    meta.update({"fault": rec.code, "class": rec.cls.value, "cause": rec.cause,
                                 "fault_time_s": rec.time_s})
                n = write_csv(path, snap, title=kind, meta=meta, pause=self._yield_to_loop)
                self._done_q.append(("write", (kind, path, n, reply, rec, None)))
            except Exception as e:
                self._done_q.append(("write", (item[0], item[1], 0, item[4], item[5], str(e))))
            finally:
                self._write_q.task_done()

    def _submit_write(self, item) -> None:
        try:
            self._write_q.put_nowait(item)
        except queue.Full:
            if item[4] is not None:
                item[4].resolve(C.Result(False, "telemetry writer busy", {}))

    def _handle_done(self, now: float) -> None:
        while self._done_q:
            kind, payload = self._done_q.popleft()
            if kind == "write":
                wkind, path, n, reply, rec, err = payload
                if rec is not None and err is None:
                    new = self.history.set_postmortem(rec, path)
                    log.warning("post-mortem of %s written: %s", new.code, path)
                    self._publish()
                elif err is not None:
                    log.warning("%s %s not written: %s", wkind, path, err)
                if reply is not None:
                    reply.resolve(C.Result(err is None, err or "", {"path": path, "rows": n}))
            elif kind == "plan":
                self._plan_done(payload, now)

    def _plan_done(self, job: _MoveJob, now: float) -> None:
        if job.purpose == "pretension":
            pt = self._pt
            if pt is None or pt.phase != "plan":
                return
            if job.error:
                return self._pretension_fail(job.error.replace("move refused: ", "approach to home refused: "))
            self.planner.set_target(job.final_target, 1.0)
            pt.phase, pt.phase_s = "approach", now
            return
        if job is not self._pending:
            return  # superseded (its reply was already answered)
        if job.error:
            self._pending = None
            return job.reply.resolve(C.Result(False, job.error, {}))
        if self.state not in (State.READY, State.MOVING) or not self._follow or self._hold is not None:
            self._pending = None
            return job.reply.resolve(C.Result(False, f"move refused: state changed to {self.state.value}", {}))
        if job.switch_cycle is None:
            if self.planner.mode != "idle" or self.planner.state != job.start:
                self._pending = None
                return job.reply.resolve(C.Result(False, "move refused: the joint moved while the move was checked", {}))
            self._start_move(job)
        elif self.cycle_count > job.switch_cycle:
            self._pending = None
            job.reply.resolve(C.Result(False, f"move refused: validating the retarget took longer than "
                                              f"its {job.lead_s * 1e3:.0f} ms lead; the current move continues", {}))
        # else: wait for the switch cycle (checked every cycle below)

    def _start_move(self, job: _MoveJob) -> None:
        self._pending = None
        # settle the answer first (a requester that gave up meanwhile cancels the move), make
        # the move visible in the status, then wake the requester: whoever reads the status
        # after an accepted move sees it MOVING, never the READY of before
        if not job.reply.resolve(C.Result(True, "", {"move_id": job.job_id, "duration_s": job.duration_s,
                                                     "target": pose_dict(job.final_target)}), deliver=False):
            log.warning("move %s not started: its requester gave up waiting (%s)", job.job_id,
                        job.reply.wait(0).error if job.reply.wait(0) else "answered")
            return
        self.planner.set_target(job.final_target, job.speed)
        self._move = {"id": job.job_id, "active": True, "result": None, "duration_s": job.duration_s,
                      "elapsed_s": 0.0, "target": pose_dict(job.final_target)}
        self._event("move_start", f"move {job.job_id}")    # publishes the status
        job.reply.deliver()

    # ================================================================== power
    def _request_power(self, target: str) -> None:
        self.drives.request_power(target)
        self._power_target = target
        self._power_pending = True
        if target != "enabled":
            self._follow = False

    def _power_progress(self, now: float) -> None:
        pj = self._pending
        if pj is not None and pj.done is False and pj.switch_cycle is not None and pj.final_target is not None \
                and self.cycle_count >= pj.switch_cycle:
            if self.state in (State.READY, State.MOVING) and self._follow and self._hold is None:
                self._start_move(pj)
        if not self._power_pending:
            return
        ps = self.drives.power_state()
        if ps.error:
            self._power_pending = False
            for tgt, rep in self._power_replies:
                rep.resolve(C.Result(False, ps.error, {}))
            self._power_replies = []
            self._fault("power_timeout", f"power {self._power_target}: {ps.error}")
            return
        if not ps.reached:
            return
        self._power_pending = False
        if self._power_target == "enabled":
            if self.pose_measured is None:
                self._fault("fk_failed", f"cannot enable: no pose from the drives' positions ({self._meas.fk_error})")
                return
            # hold where we are: the trims absorb the model's mismatch (no setpoint step)
            pose = self.pose_measured
            res = solve_statics(self.model, pose)
            L, T = res.lengths_m, res.tensions_n
            self.trims = [self._meas.rest_m[i] - L[i] / (1.0 + T[i] / self.ea[i]) for i in range(4)]
            if self._pt is not None:
                self._pt.trim_target = list(self.trims)
            self.planner.reset(pose)
            self._last_safe = list(self._meas.rest_m)
            self._follow = True
        for tgt, rep in list(self._power_replies):
            if tgt == self._power_target:
                rep.resolve(C.Result(True, "", {"power": tgt}))
                self._power_replies.remove((tgt, rep))

    def _reset_progress(self, now: float) -> None:
        """Finish a fault reset once no drive is in Fault and the drives reached "disabled";
        refuse it (state stays FAULT) when they do not within the deadline."""
        reply, deadline = self._reset
        # a cause still present would fault again at once: wait for it to go (or fail naming it)
        faulted = reset_blockers(self._meas, self.cfg.interlocks.tpdo_timeout_cycles, self.names)
        err = None if self._power_pending else self.drives.power_state().error
        if err or now > deadline:
            self._reset = None
            why = ("; ".join(faulted) if faulted
                   else f"drives did not reach disabled ({err or 'timeout'})")
            reply.resolve(C.Result(False, f"reset failed: {why}; the fault is kept (FAULT)", {}))
            return
        if not self._power_pending and not faulted and self.state is State.FAULT:
            self._reset = None
            self.planner.reset(self.pose_measured or self.planner.state.pose)
            self.history.reset()
            self.consecutive_misses = 0
            self._event("reset", "operator reset")
            reply.resolve(C.Result(True, "", {"state": self.state.value}))

    def _do_disable(self, reason: str, reply: C.Reply | None = None) -> None:
        self._disable_after_stop = False
        self._request_power("disabled")
        self.pretensioned = False
        if reply is not None:
            self._power_replies.append(("disabled", reply))
        if self.state is not State.FAULT:
            self._event("disable", reason)

    # ================================================================== pretension
    def _pretension_progress(self, now: float) -> None:
        pt = self._pt
        cfg = self.cfg
        if self.state is State.FAULT:
            return self._pretension_fail("a fault occurred", to_disabled=False)
        if now - pt.started_s > cfg.interlocks.pretension_timeout_s + 5.0:
            return self._pretension_fail(f"pretension did not finish within "
                                         f"{cfg.interlocks.pretension_timeout_s:g} s (interlocks.pretension_timeout)")
        if pt.phase == "power":
            if self._follow:
                pt.phase, pt.phase_s = "plan", now
                self._submit_pretension_move(Pose(0.0, 0.0, 0.0, pt.lift_m))
            return
        if pt.phase == "plan":
            return  # waiting for the planner worker
        if pt.phase == "approach":
            trims_done = all(abs(pt.trim_target[i] - self.trims[i]) < 1e-12 for i in range(4))
            if self.planner.mode == "idle" and trims_done:
                pt.phase, pt.phase_s = "settle", now
            return
        if pt.phase == "settle":
            if now - pt.phase_s >= cfg.interlocks.pretension_settle_s:
                pt.phase = "measure"
            else:
                return
        # measure and decide
        pt.iterations += 1
        d = pretension_step(self._meas.tensions_n, cfg.joint.pretension_n,
                            cfg.interlocks.pretension_tolerance_n, self.trims, pt.lift_m,
                            compliance_m_per_n=self._compliance, dlength_dlift=self._dl_dlift,
                            max_trim_m=cfg.interlocks.pretension_max_trim_m,
                            lift_min_m=cfg.limits.lift_min_m, lift_max_m=cfg.limits.lift_max_m,
                            elapsed_s=now - pt.started_s, timeout_s=cfg.interlocks.pretension_timeout_s,
                            names=self.names)
        if d.done:
            self.pretensioned = True
            self._pt = None
            self._event("pretension_done", f"pretension within {cfg.interlocks.pretension_tolerance_n:g} N "
                                           f"after {pt.iterations} measurement(s)")
            if pt.reply is not None:
                pt.reply.resolve(C.Result(True, "", {
                    "tensions_n": [float(x) for x in self._meas.tensions_n],
                    "trims_m": [float(x) for x in self.trims], "lift_m": pt.lift_m,
                    "iterations": pt.iterations}))
            return
        if d.failed is not None:
            return self._pretension_fail(d.failed.message)
        pt.trim_target = list(d.trims_m)
        if abs(d.lift_m - pt.lift_m) > 1e-9:
            pt.lift_m = d.lift_m
            self.planner.set_target(Pose(0.0, 0.0, 0.0, pt.lift_m), 1.0)
        pt.phase, pt.phase_s = "approach", now

    def _submit_pretension_move(self, target: Pose) -> None:
        self._job_seq += 1
        job = _MoveJob(self._job_seq, self.planner.state, tuple(target), 1.0, None, None, "pretension")
        self._enqueue(job)

    def _pretension_fail(self, why: str, to_disabled: bool = True) -> None:
        pt = self._pt
        self._pt = None
        if pt is None:
            return
        if pt.reply is not None:
            pt.reply.resolve(C.Result(False, why if why.startswith("pretension") else f"pretension failed: {why}", {}))
        if to_disabled and self.state is State.PRETENSIONING:
            if self.planner.mode != "idle":
                self.planner.stop()
                self._disable_after_stop = True
            self._event("pretension_failed", why)
            if not self._disable_after_stop:
                self._do_disable("pretension failed")

    # ================================================================== faults
    def _fault_v(self, v: Violation) -> None:
        cable = self.names[v.cable] if 0 <= v.cable < 4 else None
        drive = v.drive if v.drive >= 0 else None
        self._fault(v.code, v.message, cable=cable, drive=drive)

    def _fault_now(self, code: str, cause: str, drive=None) -> None:
        self._fault(code, cause, drive=drive)
        self._publish()

    def _fault(self, code: str, cause: str, *, cable: str | None = None, drive: int | None = None) -> None:
        cls = fault_class(code)
        rec = FaultRecord(self._now or self.clock(), time.time(), cls, code, cause, cable, drive,
                          self.state.value, tuple(self.planner.state.pose),
                          None if self.pose_measured is None else tuple(self.pose_measured),
                          tuple(self._meas.tensions_n))
        if not self.history.add(rec):
            return
        log.error("FAULT (%s, %s): %s", cls.value, code, cause)
        if self.state is not State.FAULT:
            self._event("fault", cause)
        self._cancel_pending("cancelled by a fault")
        if self._move["active"]:
            self._move["result"] = "fault"
        self._disable_after_stop = False
        eff = self.history.active_class
        if eff is FaultClass.SOFT:
            if self.planner.mode != "idle":
                self.planner.stop()
        elif eff is FaultClass.HARD:
            if self._hold is None:
                self._hold = list(self._last_safe) if self._last_safe is not None else None
            if self._follow or self._power_target == "enabled":
                self._request_power("quick_stop")
            self._follow = False
            self.planner.reset(self.planner.state.pose)
        else:
            self._request_power("disabled")
            self._hold = None
            self.planner.reset(self.planner.state.pose)
        if self._move["active"]:
            self._move["active"] = eff is FaultClass.SOFT and self.planner.mode != "idle"
        self.pretensioned = self.pretensioned and eff is FaultClass.SOFT
        self._postmortems.append((self._now + POSTMORTEM_DELAY_S, rec))
        self._publish()

    def _postmortem_due(self, now: float) -> None:
        keep = []
        for due, rec in self._postmortems:
            if now >= due or self._stop_evt.is_set():
                cur = next((e for e in self.history.entries if e.time_s == rec.time_s and e.code == rec.code), rec)
                path = postmortem_path(self.cfg.telemetry.postmortem_dir, rec.code, rec.wall_time)
                rows = min(int(self.cfg.telemetry.postmortem_s * self.cfg.control.rate_hz), self.ring.max_rows())
                self._submit_write(("postmortem", path, rows, self.ring.count, None, cur))
            else:
                keep.append((due, rec))
        self._postmortems = keep

    # ================================================================== status
    def _drives_status(self) -> tuple:
        try:
            fb = self.drives.feedback
        except AttributeError:
            return ()
        out = []
        for f in fb:
            out.append({"node_id": f.node_id, "cable": f.cable, "cia402_state": f.state,
                        "heartbeat_ok": f.heartbeat_ok, "missed_tpdo_total": f.missed_total,
                        "garbage_frames": f.garbage_frames,
                        "emcy": f.last_emcy.text() if f.last_emcy is not None else None})
        return tuple(out)

    def _make_status(self) -> Status:
        mv = dict(self._move)
        if mv["active"]:
            mv["elapsed_s"] = self.planner.elapsed_s
        return Status(
            state=self.state.value, state_reason=self.state_reason, pretensioned=self.pretensioned,
            time_s=self._now, pose_planned=tuple(self.planner.state.pose),
            pose_measured=None if self.pose_measured is None else tuple(self.pose_measured),
            tensions_planned_n=tuple(self._tensions_planned),
            tensions_measured_n=tuple(self._meas.tensions_n),
            lengths_planned_m=tuple(self._lengths_planned), rest_lengths_cmd_m=tuple(self._cmd_rest),
            move=mv, faults=self.history.snapshot(), active_fault=self.history.active,
            drives=self._drives_status(), cycle=self._stats, trims_m=tuple(self.trims))

    def _publish(self) -> None:
        self._status = self._make_status()
