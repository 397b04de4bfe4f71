"""The operator's commands (dispatched by a table, refused by ``states.admit``), the
multi-cycle procedures they start (fault reset, pretension) and the fault reaction
(``states.reaction``), applied to the Controller (part of runtime.loop.Controller). The
procedures decide (control.reset, control.pretension); this module applies their intents.
"""

from __future__ import annotations

import logging
import time

from controller.control import commands as C
from controller.control.interlocks import Violation, reset_blockers, workspace_violation
from controller.control.pretension import Failed, Finished, PlanApproach, PretensionProcedure, Retarget
from controller.control.reset import FaultReset, ResetDone, ResetFailed, reset_deadline_s
from controller.control.residuals import free_length_from_pretension
from controller.control.states import FaultClass, FaultRecord, Reaction, State, admit, fault_class, reaction
from controller.model.joint import rest_length_m
from controller.model.statics import PretensionError, StaticsSolver, solve_statics
from controller.runtime.setpoints import SetpointMap
from controller.runtime.validator import MoveJob
from controller.units import pose_text

__all__ = ["Operations"]

log = logging.getLogger("controller.runtime.loop")

# with a calibrated free length, pretension corrects it only beyond this (m): the friction band
# of the four readings at home (+-0.6 N) moves the pretension's estimate by up to ~1 mm
CALIBRATED_FREE_LENGTH_KEEP_M = 1.5e-3

_NAMES = {cls: name for name, cls in C.COMMANDS.items()}


class Operations:
    """The command and procedure side of the Controller (mixin: uses the Controller's state)."""

    # ================================================================== commands
    def _commands(self, now: float) -> None:
        if not self._cmds:     # the common case; a command queued meanwhile is seen next cycle
            return
        for _ in range(4):
            with self._cmd_lock:
                if not self._cmds:
                    return
                cmd, reply = self._cmds.popleft()
            handler = self._handlers.get(type(cmd))
            if handler is None:
                reply.resolve(C.bad_request(f"unknown command {type(cmd).__name__}"))
                continue
            try:
                handler(cmd, reply, now)
            except Exception as e:  # never let a command kill the cycle
                log.exception("command %r", cmd)
                reply.resolve(C.Result(False, f"internal error handling {type(cmd).__name__}: {e!r}", {},
                                       "internal"))

    def _refused(self, cmd) -> str | None:
        return admit(self.state, _NAMES[type(cmd)])

    def _cmd_stop(self, cmd: C.Stop, reply: C.Reply, now: float) -> None:
        self._cancel_pending("cancelled by stop")
        self._homing_fail("homing stopped by the operator")
        if self._pt is not None:
            self._pretension_fail("stopped by the operator")
        moving = self.planner.mode != "idle"
        if moving:
            self.planner.stop()
            self._move["result"] = "stopped"
        text = ("stopping: braking along the move's path, then holding" if moving and self._follow else
                "nothing moving: holding position" if self._follow else
                f"nothing moving: the drives are not enabled (state {self.state.value})")
        reply.resolve(C.Result(True, "", {"state": self.state.value, "moving": moving, "text": text,
                                          "move_id": self._move["id"] if moving and self._move["active"] else None}))

    def _cmd_disable(self, cmd: C.Disable, reply: C.Reply, now: float) -> None:
        self._cancel_pending("cancelled by disable")
        self._homing_fail("homing stopped: disabled by the operator")
        if self._pt is not None:
            self._pretension_fail("disabled by the operator")
        if self.planner.mode != "idle" and self._follow and self._hold is None:
            self.planner.stop()
            self._move["result"] = "stopped"
            self._disable_after_stop = True
            self.power.wait_for("disabled", reply)
        else:
            self._do_disable("operator disable", reply)

    def _cmd_enable(self, cmd: C.Enable, reply: C.Reply, now: float) -> None:
        why = self._refused(cmd)
        if why:
            return reply.resolve(C.refused(why))
        if self._follow:
            return reply.resolve(C.Result(True, "", {"already": True}))
        self._request_power("enabled")
        self.power.wait_for("enabled", reply)

    def _cmd_pretension(self, cmd: C.Pretension, reply: C.Reply, now: float) -> None:
        why = None
        if self._pt is not None and self.state is not State.FAULT:
            why = "pretension already running"
        why = why or self._refused(cmd) or (
            "the joint is moving: stop first" if self.planner.mode != "idle" else None)
        if why:
            return reply.resolve(C.refused(why))
        if self._not_homed() is not None:
            return reply.resolve(self._not_homed())
        self._event("pretension_start", "operator pretension")
        self.pretensioned = False
        self._pt = PretensionProcedure(self._pt_params, now, self.cfg.joint.home_lift_m, self.trims, reply)
        if not self._follow:
            self._request_power("enabled")

    def _cmd_calibration(self, cmd: C.Calibration, reply: C.Reply, now: float) -> None:
        """Open or close a calibration session (C.CALIBRATION_SESSION_RULE); admitted in every state."""
        was = self.plaus.calibrating(now)
        self.plaus.calibration_until_s = now + cmd.timeout_s if cmd.active else None
        if cmd.active != was:
            log.info("calibration session %s: the tension plausibility check %s", "opened" if cmd.active
                     else "closed", "warns only" if cmd.active else "faults again beyond its bound")
        reply.resolve(C.Result(True, "", {"calibrating": cmd.active, "until_s": self.plaus.calibration_until_s,
                                          "rule": C.CALIBRATION_SESSION_RULE}))

    def _cmd_reset(self, cmd: C.Reset, reply: C.Reply, now: float) -> None:
        why = self._refused(cmd) or ("reset already in progress" if self._reset is not None else None)
        if why:
            return reply.resolve(C.refused(why))
        # The fault episode closes only once every drive has really left CiA 402 Fault
        # (bit-7 edge, then "disabled" reached); until then the state stays FAULT and the
        # drive-fault/EMCY interlocks are not re-armed.
        self.drives.fault_reset()
        self._request_power("disabled")
        self._hold = None
        self._last_safe = None
        self.pretensioned = False
        self.trims = [0.0] * 4
        self._reset = FaultReset(reply, now + reset_deadline_s(self.cfg.drives.state_timeout_s))

    def _cmd_record(self, cmd: C.Record, reply: C.Reply, now: float) -> None:
        rate = self.cfg.control.rate_hz
        rows = int(cmd.seconds * rate)
        if rows > self.ring.max_rows():
            return reply.resolve(C.refused(f"record {cmd.seconds:g} s exceeds the telemetry ring "
                                           f"({self.ring.max_rows() / rate:g} s, telemetry.ring)"))
        if not self.recorder.record(cmd.path, rows, reply):
            reply.resolve(C.busy("telemetry writer busy"))

    def _cmd_move(self, cmd: C.Move, reply: C.Reply, now: float) -> None:
        why = self._refused(cmd) or (
            "move refused: the joint is being disabled" if self._disable_after_stop else None)
        if why:
            return reply.resolve(C.refused(why))
        if self._not_homed() is not None:
            return reply.resolve(self._not_homed())
        pl = self.planner
        owner_why = self._ownership(cmd)
        if owner_why:
            return reply.resolve(C.refused(owner_why))
        base = pl.target if (pl.mode == "move" and pl.target) else pl.state.pose
        vals = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.lift_m)
        if cmd.relative:
            tgt = [base[k] + (vals[k] or 0.0) for k in range(4)]
        else:
            tgt = [base[k] if vals[k] is None else vals[k] for k in range(4)]
        if cmd.lift_m is None and self.cfg.trajectory.auto_lift:
            tgt[3] = None  # the validation solves the auto-lift
        lifted = [x if x is not None else base[3] for x in tgt]
        v = workspace_violation(lifted, self.cfg.limits)
        if v is not None:
            return reply.resolve(C.refused(f"move refused: target {v.message}"))
        if pl.mode == "idle":
            start, switch = pl.state, None
        else:
            given = [x if x is not None else pl.state.pose[3] for x in tgt]
            lead = self.validator.retarget_lead(pl.predicted, given, cmd.speed)
            start, switch = pl.predicted(lead), self.cycle_count + lead
        self._cancel_pending("superseded by a newer move")
        self._job_seq += 1
        job = MoveJob(self._job_seq, start, tuple(tgt), cmd.speed, switch, reply, owner=cmd.client)
        if switch is not None:
            job.lead_s = (switch - self.cycle_count) * self.period_s
        self._pending = job
        self._enqueue(job)

    def _ownership(self, cmd: C.Move) -> str | None:
        """The refusal of a move while another client's move is in flight (or being checked)."""
        if cmd.replace:
            return None
        mv, pj = self._move, self._pending
        if pj is not None and pj.purpose == "move" and pj.owner != cmd.client:
            mid, owner = pj.job_id, pj.owner
        elif mv["active"] and self.planner.mode == "move" and mv.get("owner", "") != cmd.client:
            mid, owner = mv["id"], mv.get("owner", "")
        else:
            return None
        return (f"move refused: move {mid} of {owner or 'another client'} is in flight; wait for it, "
                f"stop it (`cdpsctl stop`), or send this move with --replace")

    def _enqueue(self, job: MoveJob) -> None:
        old = self.validator.submit(job)
        if old is not None and old.reply is not None:
            old.reply.resolve(C.busy("move refused: planner busy"))

    def _cancel_pending(self, why: str) -> None:
        if self._pending is not None and self._pending.reply is not None:
            self._pending.reply.resolve(C.refused(f"move {why}"))
        self._pending = None

    # ---------------------------------------------------------------- written files
    def _files_written(self) -> None:
        for w in self.recorder.finished():
            if w.fault is not None and w.error is None:
                new = self.history.set_postmortem(w.fault, w.path)
                log.warning("post-mortem of %s written: %s", new.code, w.path)
                self._publish()
            elif w.error is not None:
                log.warning("%s %s not written: %s", w.kind, w.path, w.error)
            if w.token is not None:
                w.token.resolve(C.Result(True, "", {"path": w.path, "rows": w.rows}) if w.error is None
                                else C.Result(False, w.error, {"path": w.path, "rows": w.rows}, "internal"))

    # ---------------------------------------------------------------- fault reset
    def _reset_step(self, now: float) -> None:
        rs = self._reset
        blockers = reset_blockers(self._meas, self.cfg.interlocks.tpdo_timeout_cycles, self.names)
        v = rs.step(now, power_pending=self.power.pending, power_error=self.power.error(),
                    blockers=blockers, in_fault=self.state is State.FAULT)
        if isinstance(v, ResetFailed):
            self._reset = None
            rs.reply.resolve(C.refused(v.message))
        elif isinstance(v, ResetDone):
            self._reset = None
            self.planner.reset(self.pose_measured or self.planner.state.pose)
            self.history.reset()
            self.plaus.reset()
            self.acct.consecutive_misses = 0
            self._event("reset", "operator reset")
            rs.reply.resolve(C.Result(True, "", {"state": self.state.value}))

    # ---------------------------------------------------------------- pretension
    def _pretension_step(self, now: float) -> None:
        pt = self._pt
        self._apply_pretension(pt.step(now, faulted=self.state is State.FAULT, following=self._follow,
                                       planner_idle=self.planner.mode == "idle", trims_m=self.trims,
                                       # the drum readings: at rest each lies somewhere in its capstan
                                       # band (controller.model.friction), which the tolerance covers;
                                       # a span estimate from the last travel direction flipped with the
                                       # procedure's own trims and drove them along the yaw-like pattern
                                       tensions_n=self._meas.tensions_n))

    def _apply_pretension(self, intent) -> None:
        pt = self._pt
        if intent is None or pt is None:
            return
        if isinstance(intent, PlanApproach):
            # every motion of the procedure is validated like any move (the approach home and
            # each lift correction), from the state it will start from (the planner is idle)
            self._job_seq += 1
            self._pt_job = MoveJob(self._job_seq, self.planner.state, tuple(intent.target), 1.0, None, None,
                                   "pretension")
            self._enqueue(self._pt_job)
        elif isinstance(intent, Retarget):
            job = self._pt_job
            if job is None or job.result is None or self.planner.mode != "idle" \
                    or self.planner.state != job.start:
                return self._pretension_fail("the joint moved while its pretension move was checked")
            log.info("pretension: moving to %s (%.2f s)", pose_text(intent.target), job.result.duration_s)
            self._begin_motion(job.result, 1.0)
        elif isinstance(intent, Finished):
            self._learn_from_pretension(intent.data)
            self.pretensioned = True
            self._pt = None
            self._event("pretension_done", intent.reason)
            if pt.reply is not None:
                pt.reply.resolve(C.Result(True, "", intent.data))
        elif isinstance(intent, Failed):
            why = intent.why
            f = self.history.active
            if not intent.to_disabled and f is not None:
                why = f"{why}: {f.code} ({f.cause})"
            self._pretension_fail(why, intent.to_disabled)

    def _learn_from_pretension(self, data: dict) -> None:
        """Online correction: the spring free length with which the home attitude at the lift
        where pretension ended carries the pretension (control.residuals), so that auto-lift
        does not undo it; the trims take the model's change, so the command does not step."""
        pose = self.planner.state.pose
        try:
            new = free_length_from_pretension(self.model, pose[3], data["tensions_n"])
        except PretensionError as e:
            log.warning("pretension: free length not corrected: %s", e)
            return
        change = new.free_length_m - self.model.free_length_m
        fitted = (self.cfg.calibration.applied or {}).get("parameters", {})
        if "spring_free_length" not in fitted or not any(n.startswith("zero_offset") for n in fitted) \
                or abs(change) < CALIBRATED_FREE_LENGTH_KEEP_M:
            # at home a homing (zero) error and a spring error look alike: without calibrated zeros
            # the mismatch is left to the tension plausibility check to report, not absorbed here;
            # with them, a calibration's fit (many poses) knows the free length better than one
            # pretension (each reading sits anywhere in its friction band): only a larger change
            # (a changed spring) is taken
            return
        a, b = solve_statics(self.model, pose), solve_statics(new, pose)
        for i in range(4):
            self.trims[i] += (rest_length_m(a.lengths_m[i], a.tensions_n[i], self.ea[i])
                              - rest_length_m(b.lengths_m[i], b.tensions_n[i], self.ea[i]))
        log.info("pretension: spring free length %.3f -> %.3f mm (every cable at %.2f N at lift %.2f mm)",
                 self.model.free_length_m * 1e3, new.free_length_m * 1e3, self.cfg.joint.pretension_n, pose[3] * 1e3)
        data["free_length_m"] = new.free_length_m
        # every holder of the belief: the setpoints' and the plausibility check's statics solvers
        self.model = new
        self.validator.model = new
        self.setpoints = SetpointMap(new, self.scales)
        self.plaus.tensions.solver = StaticsSolver(new)

    def _pretension_fail(self, why: str, to_disabled: bool = True) -> None:
        pt = self._pt
        self._pt = None
        if pt is None:
            return
        if pt.reply is not None:
            pt.reply.resolve(C.refused(why if why.startswith("pretension") else f"pretension failed: {why}"))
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
        r = reaction(self.history.active_class)
        self._react(r)
        if self._move["active"]:
            self._move["active"] = r is Reaction.HOLD and self.planner.mode != "idle"
        self.pretensioned = self.pretensioned and self.history.active_class is FaultClass.SOFT
        self.recorder.fault(rec, self._now)
        self._publish()

    def _react(self, r: Reaction) -> None:
        """Apply the reaction of the episode's class (states.reaction)."""
        if r is Reaction.HOLD:
            if self.planner.mode != "idle":
                self.planner.stop()
        elif r is Reaction.QUICK_STOP:
            if self._hold is None:
                self._hold = list(self._last_safe) if self._last_safe is not None else None
            if self._follow or self.power.target == "enabled":
                self._request_power("quick_stop")
            self._follow = False
            self.planner.reset(self.planner.state.pose)
        else:
            self._request_power("disabled")
            self._hold = None
            self.planner.reset(self.planner.state.pose)
