"""The fixed-rate control cycle of one joint (the loop thread's shell).

Each cycle (period = 1 / control.rate) runs these phases, each a method below:
  read      drives.poll: the drives' feedback
  estimate  measured tensions and rest lengths -> lengths L = L0 (1 + T/EA) -> pose by FK
  check     the measured-state interlocks, torque sign and tension plausibility (runtime.plausible)
  commands  the operator's commands, by a table (states.admit refuses them)
  procedures  written files, power sequencing, fault reset, pretension, a due retarget
  plan/map/send  ruckig step -> IK + statics -> rest lengths + trims, torque feed-forward
            -> output check -> drives.send; or, not following, hold
  record    the telemetry ring
  validate  move validation in the cycle's slack (runtime.validator)

Timing: absolute deadlines on the monotonic clock (next += period), sleep until
control.busy_wait before the deadline, then spin; gc is frozen in the loop; SCHED_FIFO /
mlockall / affinity when permitted (runtime.rt). Files are written by the recorder's thread,
which defers to the cycle. Public API: ``Controller(cfg, drives)``, ``start``, ``submit``,
``status``, ``shutdown``, ``alive``; ``connect`` + ``run_cycles`` run it without real time.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from controller.config import Config, drive_scales, model_from_joint
from controller.control import commands as C
from controller.control.interlocks import check_measured, check_output, output_bounds, rest_length_compliance
from controller.control.pretension import PretensionParams, PretensionProcedure
from controller.control.reset import FaultReset
from controller.control.states import FaultHistory, State, transition
from controller.control.trajectory import PlanError, Planner
from controller.model.joint import rest_length_m
from controller.model.kinematics import Pose, jacobian
from controller.model.statics import solve_statics
from controller.runtime.accounting import ACCT_LEN, Accounting
from controller.runtime.estimate import Estimator
from controller.runtime.homing_ops import HomingOps, HomingSetup
from controller.runtime.moves import Moves, move_view
from controller.runtime.operations import Operations
from controller.runtime.plausible import PlausibilityChecks
from controller.runtime.power import Power, PowerFailed, PowerReached
from controller.runtime.recorder import Recorder, SnapshotWriter
from controller.runtime.setpoints import SetpointMap
from controller.runtime.shell import LoopShell
from controller.runtime.status import CycleStats, Status, drives_status, pose_dict
from controller.runtime.telemetry import STATE_CODES, Ring
from controller.runtime.validator import RETARGET_LEAD_S, MoveJob, Validator

__all__ = ["Controller", "Status", "CycleStats", "pose_dict", "RETARGET_LEAD_S"]

log = logging.getLogger(__name__)

TRIM_RATE_M_S = 0.002        # pretension trims are ramped at this rate


class Controller(LoopShell, Operations, Moves, HomingOps):
    """The control loop of one joint on a DriveSet. See the module docstring. The thread
    shell (runtime.shell), the operator's commands and procedures (runtime.operations) and
    homing (runtime.homing_ops) are its other parts."""

    def __init__(self, cfg: Config, drives, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, realtime: bool = True,
                 acct_cycles: int = ACCT_LEN, homing: HomingSetup | None = None,
                 writers: Mapping[str, SnapshotWriter] | None = None):
        self.cfg = cfg
        self.drives = drives
        self.clock = clock
        self._sleep = sleep
        self._realtime = realtime
        self.period_s = 1.0 / cfg.control.rate_hz
        self.model = model_from_joint(cfg.joint)
        self.names = tuple(c.name for c in cfg.joint.cables)
        self.node_ids = tuple(n.node_id for n in cfg.drives.nodes)
        self.ea = self.model.axial_rigidity_n
        self.scales = drive_scales(cfg)
        self.bounds = output_bounds(cfg, self.model, self.period_s)
        self.plaus = PlausibilityChecks(cfg, self.model, self.names, self.node_ids, self.scales, self.period_s)
        home = self.model.home
        self.planner = Planner(cfg.trajectory, self.period_s, home)
        self.ring = Ring(max(2, int(round(cfg.telemetry.ring_s * cfg.control.rate_hz))))
        self.history = FaultHistory()
        self.acct = Accounting(cfg.control.rate_hz, acct_cycles)
        self.power = Power(drives)
        self.validator = Validator(self.model, cfg, self.names, self.period_s)
        self.recorder = Recorder(self.ring, rate_hz=cfg.control.rate_hz, config_source=cfg.source,
                                 postmortem_dir=cfg.telemetry.postmortem_dir,
                                 postmortem_s=cfg.telemetry.postmortem_s,
                                 postmortem_keep=cfg.telemetry.postmortem_keep, pause=self._yield_to_loop,
                                 postmortem_format=cfg.telemetry.postmortem_format, writers=writers)
        J = jacobian(self.model.geo, home)
        ist, lim = cfg.interlocks, cfg.limits
        self._pt_params = PretensionParams(
            cfg.joint.pretension_n, ist.pretension_tolerance_n, ist.pretension_settle_s,
            ist.pretension_timeout_s, ist.pretension_max_trim_m, lim.lift_min_m, lim.lift_max_m,
            rest_length_compliance(self.model, home), tuple(J[i][3] for i in range(4)), self.names)
        self._homing_init(homing)
        self._handlers = {C.Stop: self._cmd_stop, C.Disable: self._cmd_disable, C.Enable: self._cmd_enable,
                          C.Pretension: self._cmd_pretension, C.Move: self._cmd_move, C.Reset: self._cmd_reset,
                          C.Record: self._cmd_record, C.Home: self._cmd_home}
        # state
        self.state = State.OFF
        self.state_reason = "not started"
        self.pretensioned = False
        self.realtime_text = "not applied"
        self._now = 0.0
        self._prev_now: float | None = None
        self._t_cycle0 = 0.0
        self._heartbeat_grace_until = 0.0
        # commands
        self._cmds: deque = deque()
        self._cmd_lock = threading.Lock()
        self._cmd_cap = cfg.control.command_queue
        # measurements (preallocated, updated in place)
        self.estimator = Estimator(self.model, self.node_ids, tuple(n.tension_bias_n for n in cfg.drives.nodes))
        self._meas = self.estimator.meas
        self.pose_measured: Pose | None = None
        # outputs
        self.trims = [0.0] * 4
        self.setpoints = SetpointMap(self.model, self.scales)
        self._cmd_rest = [math.nan] * 4
        self._cmd_tq = [0.0] * 4
        self._last_safe: list | None = None
        self._lengths_planned = [math.nan] * 4     # copies of the statics' lists (m, N)
        self._tensions_planned = [math.nan] * 4
        self._follow = False           # drives enabled and following the planned setpoints
        self._hold: list | None = None  # hard fault: the setpoint held
        self._disable_after_stop = False
        # procedures and moves
        self._reset: FaultReset | None = None
        self._pt: PretensionProcedure | None = None
        self._pt_job: MoveJob | None = None
        self._job_seq = 0
        self._pending: MoveJob | None = None
        self._move = {"id": 0, "active": False, "owner": "", "result": None, "duration_s": 0.0,
                      "planned_s": 0.0, "elapsed_s": 0.0, "target": None, "t0_s": 0.0}
        # thread
        self._thread: threading.Thread | None = None
        self._stop_evt = threading.Event()
        self._shutdown_done = threading.Event()
        self._state_cv = threading.Condition()
        self._status_every = max(1, int(round(cfg.control.rate_hz / cfg.control.status_rate_hz)))
        self._stats = CycleStats(cfg.control.rate_hz, 0, 0, 0, 0.0, 0.0, 0.0, self.realtime_text)
        self._status: Status = self._make_status()
        self._in_cycle = False
        self._rt_mode = False          # the real-time loop is running (workers defer to it)

    # ================================================================== public API
    def submit(self, cmd: Any) -> C.Reply:
        """Queue a command (never blocks). A full queue or a malformed command is refused."""
        err = C.validate(cmd)
        if err is not None:
            return C.Reply.resolved(C.bad_request(err))
        reply = C.Reply()
        with self._cmd_lock:
            if len(self._cmds) >= self._cmd_cap:
                return C.Reply.resolved(C.busy(f"command queue full ({self._cmd_cap}): the controller is busy"))
            self._cmds.append((cmd, reply))
        return reply

    def status(self) -> Status:
        return self._status

    def faults(self) -> tuple:
        return self.history.snapshot()

    @property
    def cycle_count(self) -> int:
        return self.acct.count

    @property
    def misses_total(self) -> int:
        return self.acct.misses_total

    @property
    def consecutive_misses(self) -> int:
        return self.acct.consecutive_misses

    def start(self) -> None:
        """Spawn the loop thread: connect the drives, then run the fixed-rate cycle."""
        if self._thread is not None:
            raise RuntimeError("controller already started")
        self.recorder.start()
        self._thread = threading.Thread(target=self._thread_main, name="cdps-loop", daemon=False)
        self._thread.start()

    def alive(self) -> bool:
        """Whether the loop thread runs (False before start and after it ended)."""
        return self._thread is not None and self._thread.is_alive()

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
        self.recorder.start()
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

    def accounting(self):
        """(wake lateness s, compute s, of which move validation s, cycles) of the cycles kept
        (tools/bench_loop)."""
        return self.acct.kept()

    def wake_times(self):
        """Wake time (monotonic s) of each cycle kept, as accounting()'s."""
        return self.acct.wake_times()

    def drain_workers(self, timeout_s: float = 5.0) -> None:
        """Wait until the recorder's queue is empty (tests)."""
        self.recorder.drain(timeout_s)

    def _account(self, late: float, comp: float, skipped: int = 0, timed: bool = True) -> None:
        """Per-cycle accounting (runtime.accounting) and the periodic status publication."""
        miss = self.acct.add(late, comp, self.validator.work_s, self._now, skipped, timed)
        self.validator.work_s = 0.0
        self.ring.set_timing(comp, miss)       # this cycle's row: put during the cycle
        n = self.acct.count
        if n % self._status_every == 0:
            if n % (self._status_every * 50) == 0 or self._stats.count == 0:
                self._stats = self.acct.stats(self.realtime_text)
            self._publish()

    def _yield_to_loop(self) -> None:
        """The writer calls this between small pieces of work: release the GIL and stay out
        of the way while a cycle is being computed."""
        time.sleep(0)
        if not self._rt_mode:
            return
        n = 0
        while self._in_cycle and n < 200:
            time.sleep(5e-5)
            n += 1

    # ================================================================== the cycle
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
        prev, self._prev_now = self._prev_now, now
        fb = self._read(now)
        if prev is not None:          # first: a stall is the cause of what the drives report
            self._check_stall(now - prev)
        self._estimate(now, fb)
        self._check_measured()
        self._commands(now)
        self._procedures(now)
        if self._follow and self._hold is None:
            self._plan_map_send(now)
        elif not self._homing_send(now):
            self._hold_phase(now)
        self._record(now, late)
        self._validate()

    # ---------------------------------------------------------------- read, estimate, check
    def _read(self, now: float):
        fb = self.drives.poll(now)
        # the validation budget is the controller's: the drive I/O (or a simulator standing
        # in for the drives) does not count against it
        self._t_cycle0 = time.perf_counter()
        self.drives.events()  # drained: the drive set logs each event once, when it happens
        return fb

    def _estimate(self, now: float, fb) -> None:
        """Measured input from the feedback, the pose by FK, and the controller's side of it."""
        self.pose_measured = self.estimator.update(fb, now < self._heartbeat_grace_until)
        m = self._meas
        m.consecutive_misses = self.acct.consecutive_misses
        m.resetting = self._reset is not None
        m.enabled = self._follow
        m.taut = self.pretensioned and self.state in (State.READY, State.MOVING, State.FAULT)
        for i in range(4):
            c = self._cmd_rest[i]
            m.commanded_rest_m[i] = c if c == c else m.rest_m[i]

    def _check_measured(self) -> None:
        if self.state is State.OFF or self.state is State.CONNECTING:
            return
        # the torque sign first: a wrong sign shows as every other symptom too (following error ...)
        v = self.plaus.step(self._now, self._meas, self.pose_measured, self.state is State.READY)
        if v is not None:
            self._fault_v(v)
        ist = self.cfg.interlocks
        vs = check_measured(self._meas, self.cfg.limits, following_error_m=ist.following_error_m,
                            tpdo_timeout_cycles=ist.tpdo_timeout_cycles, tension_samples=ist.tension_samples,
                            deadline_miss_limit=self.cfg.control.deadline_miss_limit,
                            fk_residual_m=ist.fk_residual_m, names=self.names)
        for v in vs or ():
            self._fault_v(v)

    def _check_stall(self, gap_s: float) -> None:
        """A gap between cycles over control.max_stall is a fault. The drives held the last
        setpoint: the plan rests there, never resumes at its old speed or time."""
        lost = gap_s - self.period_s
        limit = self.cfg.control.max_stall_s
        if lost <= limit or self.state in (State.OFF, State.CONNECTING):
            return
        if self.planner.mode != "idle":
            self.planner.reset(self.planner.state.pose)
        self._fault("stall", f"the control loop stalled {lost * 1e3:.0f} ms ({int(round(lost / self.period_s))} "
                             f"periods lost) > control.max_stall {limit * 1e3:g} ms; the drives held their last "
                             f"setpoint meanwhile")

    # ---------------------------------------------------------------- plan, map, send / hold
    def _plan_map_send(self, now: float) -> None:
        was_moving = self.planner.mode != "idle"
        try:
            self.planner.step()
        except PlanError as e:
            self._fault("plan_error", str(e))
        if was_moving and self.planner.mode == "idle":
            self._motion_ended()
        self._ramp_trims()
        pose = self.planner.state.pose
        cmd, tq = self.setpoints.compute(pose, self.trims, self._cmd_rest, self._last_safe, self._cmd_tq)
        v = check_output(cmd, self._last_safe, tq, self.bounds, self.names)
        if v is not None:
            self._fault_v(v)
            self._hold_position(now)
            return
        st = self.setpoints.statics        # its lists are overwritten next cycle: copied
        self._lengths_planned[:] = st.lengths_m
        self._tensions_planned[:] = st.tensions_n
        self._cmd_rest, self._cmd_tq = cmd, tq
        self._last_safe = cmd
        self.drives.send(now, cmd, tq)

    def _hold_phase(self, now: float) -> None:
        if self.pose_measured is not None and not self._follow:
            self.planner.reset(self.pose_measured)
        self._hold_position(now)

    def _hold_or_measured(self) -> list:
        if self._hold is not None:
            return self._hold
        if self._last_safe is not None and self._follow:
            return self._last_safe
        return [x if x == x else 0.0 for x in self._meas.rest_m]

    def _hold_position(self, now: float) -> None:
        """Not following: hold (hard fault: the last safe setpoint; else the actual positions)."""
        if self._hold is not None:
            cmd = self._hold
            tq = self._cmd_tq
        else:
            cmd = [x for x in self._meas.rest_m]
            if any(x != x for x in cmd):
                cmd = self._last_safe or [x if x == x else 0.0 for x in cmd]
            # the feed-forward is never taken from the measured torque: on a real servo that
            # closes a positive torque loop (the drive's own integrator is inside the reading)
            tq = self._cmd_tq
            self._last_safe = cmd
        self._cmd_rest, self._cmd_tq = cmd, tq
        self.drives.send(now, cmd, tq)

    def _ramp_trims(self) -> None:
        if self._pt is None:
            return
        step = TRIM_RATE_M_S * self.period_s
        tgt = self._pt.trim_target
        for i in range(4):
            self.trims[i] += min(max(tgt[i] - self.trims[i], -step), step)

    # ---------------------------------------------------------------- record, validate
    def _record(self, now: float, late: float) -> None:
        m = self._meas
        self.ring.put(now, late, 0.0, STATE_CODES[self.state.value], False, self.planner.state.pose,
                      self.pose_measured, self._lengths_planned, self._cmd_rest, m.rest_m,
                      self._tensions_planned, m.tensions_n, self._cmd_tq, self.estimator.torque_nm)
        self.recorder.step(now, self.history.entries, self._stop_evt.is_set())

    def _validate(self) -> None:
        if self.validator.busy():
            self.validator.run(self._t_cycle0, self._job_live, self._validated)

    def _job_live(self, job: MoveJob) -> bool:
        return job.purpose != "move" or job is self._pending

    # ================================================================== procedures
    def _procedures(self, now: float) -> None:
        self._files_written()
        self._move_due()
        self._power_step()
        if self._reset is not None:
            self._reset_step(now)
        if self._pt is not None:
            self._pretension_step(now)
        self._homing_check()
        if self._homing is not None:
            self._homing_step(now)

    def _move_due(self) -> None:
        """A validated retarget starts at its switch cycle, never later (its start state is the
        planned state of that cycle)."""
        pj = self._pending
        if pj is not None and pj.switch_cycle is not None and pj.result is not None \
                and pj.result.violation is None and self.cycle_count >= pj.switch_cycle \
                and self.state in (State.READY, State.MOVING) and self._follow and self._hold is None:
            if self.cycle_count > pj.switch_cycle:
                self._pending = None
                return pj.reply.resolve(C.refused("move refused: its switch cycle passed; the current "
                                                  "move continues"))
            self._start_move(pj)

    def _validated(self, job: MoveJob) -> None:
        """A validation finished (called by the validator in the cycle's slack)."""
        res = job.result
        if job.purpose == "pretension":
            pt = self._pt
            if pt is None or pt.phase != "plan" or job is not self._pt_job:
                return
            msg = None if res.violation is None else res.violation.message
            return self._apply_pretension(pt.planned(self._now, msg, res.target))
        if job is not self._pending:
            return  # superseded (its reply was already answered)
        if res.violation is not None:
            self._pending = None
            return job.reply.resolve(C.refused(f"move refused: {res.violation.message}"))
        if self.state not in (State.READY, State.MOVING) or not self._follow or self._hold is not None:
            self._pending = None
            return job.reply.resolve(C.refused(f"move refused: state changed to {self.state.value}"))
        if job.switch_cycle is None:
            if self.planner.mode != "idle" or self.planner.state != job.start:
                self._pending = None
                return job.reply.resolve(C.refused("move refused: the joint moved while the move was checked"))
            self._start_move(job)
        elif self.cycle_count >= job.switch_cycle:
            # this cycle's start phase (_move_due) has passed: starting in the next one would
            # start from a state the retarget was not validated from
            self._pending = None
            job.reply.resolve(C.refused(f"move refused: validating the retarget took longer than "
                                        f"its {job.lead_s * 1e3:.0f} ms lead; the current move continues"))
        # else: wait for the switch cycle (_move_due)

    # ---------------------------------------------------------------- power
    def _request_power(self, target: str) -> None:
        self.power.request(target)
        if target != "enabled":
            self._follow = False

    def _power_step(self) -> None:
        ev = self.power.step()
        if isinstance(ev, PowerFailed):
            self._fault("power_timeout", f"power {ev.target}: {ev.error}")
            return
        if not isinstance(ev, PowerReached):
            return
        if ev.target == "enabled" and self._homing is None:
            if self.pose_measured is None:
                self._fault("fk_failed", f"cannot enable: no pose from the drives' positions ({self._meas.fk_error})")
                return
            self._hold_here()
            if self._pt is None:
                self._event("enabled", "drives enabled, holding position (not pretensioned)")
        self.power.answer_waiters()

    def _hold_here(self) -> None:
        """Start following where the joint is: the trims absorb the model's mismatch (no step)."""
        pose = self.pose_measured
        res = solve_statics(self.model, pose)
        L, T = res.lengths_m, res.tensions_n
        self.trims = [self._meas.rest_m[i] - rest_length_m(L[i], T[i], self.ea[i]) for i in range(4)]
        if self._pt is not None:
            self._pt.enabled(self.trims)
        self.planner.reset(pose)
        self._last_safe = list(self._meas.rest_m)
        self._follow = True

    def _do_disable(self, reason: str, reply: C.Reply | None = None) -> None:
        self._disable_after_stop = False
        self._request_power("disabled")
        self.pretensioned = False
        if reply is not None:
            self.power.wait_for("disabled", reply)
        if self.state is not State.FAULT:
            self._event("disable", reason)

    # ================================================================== state and faults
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

    # ================================================================== status
    def _make_status(self) -> Status:
        mv = move_view(self._move, self._now, self.planner.duration_s - self.planner.elapsed_s)
        reason = self.state_reason
        if self._pt is not None and self.state is State.PRETENSIONING:
            reason = f"pretension: {self._pt.progress(self._now)}"     # its progress, as it goes
        elif self._homing is not None and self.state is State.HOMING:
            reason = self._homing.progress(self._now)
        return Status(
            state=self.state.value, state_reason=reason, pretensioned=self.pretensioned,
            time_s=self._now, pose_planned=tuple(self.planner.state.pose),
            pose_measured=None if self.pose_measured is None else tuple(self.pose_measured),
            tensions_planned_n=tuple(self._tensions_planned),
            tensions_measured_n=tuple(self._meas.tensions_n),
            lengths_planned_m=tuple(self._lengths_planned), rest_lengths_cmd_m=tuple(self._cmd_rest),
            move=mv, faults=self.history.snapshot(), active_fault=self.history.active,
            drives=drives_status(self.drives), cycle=self._stats, trims_m=tuple(self.trims),
            velocity_planned=tuple(self.planner.state.velocity),
            rest_lengths_measured_m=tuple(self._meas.rest_m), plausibility=self.plaus.status(),
            homing=self._homing_status())

    def _publish(self) -> None:
        self._status = self._make_status()
