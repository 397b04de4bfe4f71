"""The whole check of a move, as a generator that a time-budgeted caller steps.

``validate_move``: the auto-lift, the offline plan and the one planned-move check
(``interlocks.check_move`` over ``trajectory.sample_times``). It yields None between short
steps and returns its verdict; ``drain`` runs it to its end. The loop steps it in each
cycle's slack (controller.runtime.validator).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from controller.config_types import Config
from controller.control.interlocks import Violation, auto_lift_target, check_move
from controller.control.trajectory import MotionState, OfflinePlan, PlanError, iter_poses, plan_offline
from controller.model.joint import JointModel
from controller.model.kinematics import Pose

__all__ = ["Checked", "check_move", "validate_move", "drain", "steps_estimate"]


class Checked(NamedTuple):
    """A validated move: the violation that refuses it (None: accepted), the target (with the
    auto-lift solved), the duration (s) and the plan itself (what the move executes)."""

    violation: Violation | None
    target: Pose | None = None
    duration_s: float = 0.0
    plan: OfflinePlan | None = None


def validate_move(model: JointModel, cfg: Config, names: Sequence[str], start: MotionState,
                  target: Sequence[float | None], speed: float):
    """Generator: the whole check of a move from ``start`` to ``target`` (lift None: the
    auto-lift keeping the pretension) at ``speed``; returns a Checked."""
    tgt = list(target)
    if tgt[3] is None:
        lift, v = auto_lift_target(model, tgt[0], tgt[1], tgt[2], cfg.joint.pretension_n, cfg.limits)
        if v is not None:
            return Checked(v)
        tgt[3] = lift
        yield
    pose = Pose(*tgt)
    try:
        traj = plan_offline(cfg.trajectory, start, pose, speed)
    except PlanError as e:
        return Checked(Violation("plan_error", str(e)))
    yield
    stab = cfg.trajectory.stability_step_s if cfg.interlocks.stability_check else None
    v = yield from check_move(model, iter_poses(traj, cfg.trajectory.check_step_s), traj.duration,
                              cfg.limits, names, stab)
    if v is not None:
        return Checked(v)
    return Checked(None, pose, traj.duration, traj)


def drain(gen):
    """Run a check generator to its end; its verdict."""
    while True:
        try:
            next(gen)
        except StopIteration as e:
            return e.value


def steps_estimate(duration_s: float, cfg: Config) -> float:
    """Steps ``validate_move`` takes for a move of ``duration_s`` (s): one per sample, the
    auto-lift and plan steps, six per stability check."""
    tc = cfg.trajectory
    steps = duration_s / tc.check_step_s + 3
    if cfg.interlocks.stability_check:
        steps += 6 * (duration_s / tc.stability_step_s + 2)     # stability_steps + the step before it
    return steps
