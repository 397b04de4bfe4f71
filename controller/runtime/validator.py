"""Move validation in the cycle's slack: the loop thread steps ``validation.validate_move``
after each cycle's output until the cycle's compute reaches its budget, so that no other
thread competes with the cycle for the GIL.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from controller.config import Config
from controller.control import commands as C
from controller.control.interlocks import Violation
from controller.control.trajectory import MotionState, PlanError, plan_offline
from controller.control.validation import Checked, steps_estimate, validate_move

__all__ = ["MoveJob", "Validator", "RETARGET_LEAD_S", "WORK_FRACTION"]

log = logging.getLogger(__name__)

RETARGET_LEAD_S = 0.1        # a retarget while moving starts this long after it is received
WORK_FRACTION = 0.15         # validation runs until the cycle's compute reaches this fraction of the period
SAMPLE_COST_S = 120e-6       # assumed cost of one validation step (a sample, or a sixth of a stability check)
WORK_MAX_FRACTION = 0.3      # ... and at most this fraction of the period per cycle
WORK_MIN_FRACTION = 0.05     # ... but at least this fraction of the period (>= 1 step) when the
                             # controller alone used the budget (a loaded host, the emulated guest)
_LATE_FRACTION = 0.75        # a cycle this far into its period runs no minimum of validation
_MAX_JOBS = 8


@dataclass(slots=True)
class MoveJob:
    """A move to validate: start state, target (roll, pitch, yaw, lift|None), speed, the cycle
    it switches in (None: as soon as validated, at rest), the requester's reply."""

    job_id: int
    start: MotionState
    target: tuple
    speed: float
    switch_cycle: int | None
    reply: C.Reply | None
    purpose: str = "move"    # "move" | "pretension" | "warm-up"
    owner: str = ""          # the requesting client ("" unnamed)
    lead_s: float = 0.0      # a retarget: time from its submission to its switch cycle (s)
    result: Checked | None = None


class Validator:
    """The queue of move validations and the budgeted stepping of the running one."""

    def __init__(self, model, cfg: Config, names, period_s: float):
        self.model, self.cfg, self.names, self.period_s = model, cfg, names, period_s
        self.budget_s = WORK_FRACTION * period_s
        self._jobs: deque = deque()
        self._gen = None
        self._job: MoveJob | None = None
        self.steps_per_cycle: float | None = None   # steps a budget-limited cycle held (EWMA)
        self.work_s = 0.0                           # time spent in the current cycle

    def busy(self) -> bool:
        return self._gen is not None or bool(self._jobs)

    def submit(self, job: MoveJob) -> MoveJob | None:
        """Queue ``job``; returns the oldest job dropped when the queue is full."""
        old = self._jobs.popleft() if len(self._jobs) >= _MAX_JOBS else None
        self._jobs.append(job)
        return old

    def generator(self, job: MoveJob):
        return validate_move(self.model, self.cfg, self.names, job.start, job.target, job.speed)

    def run(self, t_cycle0: float, live: Callable[[MoveJob], bool],
            done: Callable[[MoveJob], None]) -> None:
        """Step the validations until the cycle's compute (from ``t_cycle0``, perf_counter s)
        reaches the budget: at least one step and WORK_MIN_FRACTION while the cycle is not late
        in its period, at most WORK_MAX_FRACTION. ``live(job)`` False drops a job (superseded);
        ``done(job)`` gets each finished job (``job.result`` set)."""
        t_in = time.perf_counter()
        period = self.period_s
        first = t_in < t_cycle0 + _LATE_FRACTION * period
        until = t_cycle0 + self.budget_s
        if first:
            until = max(until, t_in + WORK_MIN_FRACTION * period)
        until = min(until, t_in + WORK_MAX_FRACTION * period)
        try:
            steps, limited = self._steps(until, first, live, done)
            if limited and steps:
                e = self.steps_per_cycle
                self.steps_per_cycle = float(steps) if e is None else 0.8 * e + 0.2 * steps
        finally:
            self.work_s = time.perf_counter() - t_in

    def _steps(self, until: float, first: bool, live, done) -> tuple[int, bool]:
        """(steps run, whether the budget rather than the lack of work ended them)."""
        steps = 0
        while first or time.perf_counter() < until:
            first = False
            steps += 1
            if self._gen is None:
                while self._jobs:
                    job = self._jobs.popleft()
                    if live(job):
                        self._gen, self._job = self.generator(job), job
                        break
                else:
                    return steps - 1, False
            job = self._job
            if not live(job):
                self._gen = self._job = None
                continue
            try:
                next(self._gen)
            except StopIteration as e:
                self._gen = self._job = None
                job.result = e.value
                done(job)
            except Exception as e:  # pragma: no cover - never let the planner kill the cycle
                log.exception("move validation")
                self._gen = self._job = None
                job.result = Checked(Violation("plan_error", f"planner error {e!r}"))
                done(job)
        return steps, True

    def retarget_lead(self, start_in: Callable[[int], MotionState], target, speed: float) -> int:
        """Cycles until a retarget starts: at least RETARGET_LEAD_S, longer when the new move
        is long enough that its validation needs more cycles of slack. ``start_in(n)``: the
        planned state ``n`` cycles from now; ``target`` with its lift given."""
        lead = int(math.ceil(RETARGET_LEAD_S / self.period_s))
        try:
            dur = plan_offline(self.cfg.trajectory, start_in(lead), target, speed).duration
        except PlanError:
            return lead
        steps = steps_estimate(dur, self.cfg)
        per_cycle = max(1.0, self.budget_s / SAMPLE_COST_S)
        if self.steps_per_cycle is not None:                 # measured: slower on a loaded host
            per_cycle = max(1.0, min(per_cycle, self.steps_per_cycle))
        return max(lead, int(math.ceil(1.5 * steps / per_cycle)) + 5)
