"""Jerk-limited trajectories in (roll, pitch, yaw, lift) with ruckig (community edition).

Units: rad, rad/s, rad/s^2, rad/s^3 for the three angles; m, m/s, m/s^2, m/s^3 for lift.
``plan_offline`` computes a whole time-optimal trajectory (``ruckig.Trajectory``) from a
start state (position, velocity, acceleration) to rest at a target, so it can be validated by
sampling ``at_time`` before it starts; ``Planner`` (stepped once per control cycle) executes
exactly that plan at k periods, retargets by switching to another validated plan whose start
is a predicted state of the current one, and stops by braking along the current plan's path.

A speed scale 0 < s <= 1 stretches time: velocity limits x s, acceleration x s^2, jerk x s^3,
so a scaled move has the same path and 1/s of the speed. ruckig's community edition has no
position limits: moves are validated (controller.control.interlocks) before they start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from controller.config_types import TrajectoryConfig
from controller.model.kinematics import Pose

__all__ = ["PlanError", "MotionState", "Planner", "OfflinePlan", "plan_offline", "sample_poses", "sample_times",
           "iter_poses", "scaled_limits", "check_speed"]

_ZERO4 = (0.0, 0.0, 0.0, 0.0)
# ruckig works in rad and mm: its absolute tolerances fail on metre-scale lift moves of a few
# mm (ErrorExecutionTimeCalculation, "error in step 1"). Scale on the way in, unscale out.


def _sc(x) -> list:
    return [x[0], x[1], x[2], x[3] * 1000.0]


def _un(x) -> tuple:
    return (x[0], x[1], x[2], x[3] * 1e-3)


# ruckig's result codes; the Python binding's enum lacks some (then int -> Result raises ValueError)
_RUCKIG_CODES = {-1: "Error", -100: "ErrorInvalidInput", -101: "ErrorTrajectoryDuration (the move "
                 "would last longer than ruckig's numerical limit: raise --speed)",
                 -102: "ErrorPositionalLimits", -104: "ErrorZeroLimits",
                 -110: "ErrorExecutionTimeCalculation", -111: "ErrorSynchronizationCalculation"}


def _result_text(e: ValueError) -> str:
    m = str(e).split(" is not a valid", 1)[0].strip()
    try:
        code = int(m)
    except ValueError:
        return str(e)
    return f"code {code}: {_RUCKIG_CODES.get(code, 'unknown ruckig result')}"


class PlanError(ValueError):
    """ruckig could not plan (invalid input or limits); the message says why."""


class MotionState(NamedTuple):
    """Planned state: position (Pose), velocity and acceleration per axis (SI, chart order)."""

    pose: Pose
    velocity: tuple[float, float, float, float]
    acceleration: tuple[float, float, float, float]

    @classmethod
    def at_rest(cls, pose: Sequence[float]) -> MotionState:
        return cls(Pose(*pose), _ZERO4, _ZERO4)

    @property
    def at_rest_now(self) -> bool:
        return not any(self.velocity) and not any(self.acceleration)


def check_speed(speed: float) -> None:
    """Raise PlanError unless 0 < speed <= 1."""
    if not (isinstance(speed, (int, float)) and not isinstance(speed, bool)
            and math.isfinite(speed) and 0.0 < speed <= 1.0):
        raise PlanError(f"speed {speed!r} outside (0, 1]")


def scaled_limits(cfg: TrajectoryConfig, speed: float = 1.0):
    """(max_velocity, max_acceleration, max_jerk) lists for ruckig, each limit scaled by ``speed``.

    Not a pure time-stretch (which would scale acceleration by s^2 and jerk by s^3): a retarget
    at a low speed from a fast motion must still be able to brake, and with s^3 jerk ruckig
    needs hours to shed the excess velocity (ErrorTrajectoryDuration)."""
    check_speed(speed)
    axes = cfg.axes
    return ([a.velocity * speed for a in axes],
            [a.acceleration * speed for a in axes],
            [a.jerk * speed for a in axes])


def _ruckig_limits(cfg: TrajectoryConfig, speed: float):
    v, a, j = scaled_limits(cfg, speed)
    return _sc(v), _sc(a), _sc(j)


def _fill(inp: InputParameter, cfg: TrajectoryConfig, start: MotionState, target: Sequence[float],
          speed: float) -> None:
    v, a, j = _ruckig_limits(cfg, speed)
    inp.control_interface = ControlInterface.Position
    inp.current_position = _sc(start.pose)
    inp.current_velocity = _sc(start.velocity)
    inp.current_acceleration = _sc(start.acceleration)
    inp.target_position = _sc([float(x) for x in target])
    inp.target_velocity = list(_ZERO4)
    inp.target_acceleration = list(_ZERO4)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = v, a, j


class OfflinePlan:
    """A whole planned move (SI): ``duration`` (s) and ``at_time(t) -> (pos, vel, acc)``."""

    __slots__ = ("_traj", "duration")

    def __init__(self, traj: Trajectory):
        self._traj = traj
        self.duration = traj.duration

    def at_time(self, t_s: float):
        p, v, a = self._traj.at_time(t_s)
        return _un(p), _un(v), _un(a)


def plan_offline(cfg: TrajectoryConfig, start: MotionState, target: Sequence[float],
                 speed: float = 1.0) -> OfflinePlan:
    """The whole time-optimal trajectory from ``start`` to rest at ``target`` (a Pose), as the
    online planner will execute it. Raises PlanError."""
    if len(target) != 4 or not all(math.isfinite(float(x)) for x in target):
        raise PlanError(f"target must be four finite numbers, got {list(target)!r}")
    inp = InputParameter(4)
    _fill(inp, cfg, start, target, speed)
    traj = Trajectory(4)
    try:
        res = Ruckig(4).calculate(inp, traj)
    except RuntimeError as e:
        raise PlanError(f"ruckig could not plan the move: {str(e).strip().splitlines()[0]}") from None
    except Exception as e:  # ruckig.RuckigError is not a RuntimeError in every binding version
        if isinstance(e, (PlanError, ValueError)):
            raise PlanError(f"ruckig could not plan the move ({_result_text(e)})") from None
        why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise PlanError(f"ruckig could not plan the move: {why}") from None
    if res not in (Result.Working, Result.Finished):
        raise PlanError(f"ruckig could not plan the move ({res.name})")
    return OfflinePlan(traj)


def sample_times(duration_s: float, step_s: float, t0_s: float = 0.0):
    """The one sampling of a planned move: t0, t0 + step, ... up to ``duration_s``, the end
    included (s). A generator."""
    if not step_s > 0.0:
        raise ValueError("step_s must be > 0")
    n = max(1, int(math.ceil((duration_s - t0_s) / step_s - 1e-9)))
    for k in range(n + 1):
        t = min(t0_s + k * step_s, duration_s)
        yield t
        if t >= duration_s:
            return


def iter_poses(traj: OfflinePlan, step_s: float, t0_s: float = 0.0):
    """(t, Pose) at ``sample_times`` of ``traj``, computed as they are drawn."""
    for t in sample_times(traj.duration, step_s, t0_s):
        yield t, Pose(*traj.at_time(t)[0])


def sample_poses(traj: OfflinePlan, step_s: float, t0_s: float = 0.0):
    """[(t, Pose)] every ``step_s`` from t0 to the end of ``traj``, the end included (s)."""
    return list(iter_poses(traj, step_s, t0_s))


class Planner:
    """The online generator stepped once per cycle of ``period_s`` seconds: it executes whole
    trajectories (``OfflinePlan``), sampled at k periods, so that a move runs exactly the
    trajectory that was validated (``follow``), and the state k periods ahead is known from the
    first cycle on (``predicted``).

    Modes: "idle" (holding ``state``), "move" (along a plan), "stop" (braking along the plan's
    path: the pose stays on the path the move was validated over, the time along it slows to
    rest, see ``stop``).
    """

    def __init__(self, cfg: TrajectoryConfig, period_s: float, start: Sequence[float]):
        self.cfg = cfg
        self.period_s = period_s
        self.mode = "idle"
        self.target: Pose | None = None
        self.speed = 1.0
        self.state = MotionState.at_rest(start)
        self.elapsed_s = 0.0
        self.duration_s = 0.0
        self.plan: OfflinePlan | None = None
        self._k = 0                  # periods since the plan (or the braking) started
        self._brake_t0 = 0.0         # time along the plan where braking started (s)
        self._brake_s = 0.0          # braking duration (s)

    # ------------------------------------------------------------------ commands
    def reset(self, pose: Sequence[float]) -> None:
        """Hold at rest at ``pose`` (no motion): used while disabled to follow the measured pose."""
        self.mode = "idle"
        self.target = None
        self.plan = None
        self.state = MotionState.at_rest(pose)
        self.elapsed_s = self.duration_s = 0.0
        self._k = 0

    def set_target(self, target: Sequence[float], speed: float = 1.0) -> None:
        """Move to rest at ``target`` from the current planned state (an unvalidated plan:
        tools and tests; the controller only ``follow``s validated ones). Raises PlanError."""
        self.follow(plan_offline(self.cfg, self.state, target, speed), target, speed)

    def follow(self, plan: OfflinePlan, target: Sequence[float], speed: float = 1.0) -> None:
        """Execute ``plan`` (which starts at the current state) to rest at ``target``."""
        check_speed(speed)
        self.plan = plan
        self.mode = "move"
        self.target = Pose(*(float(x) for x in target))
        self.speed = speed
        self.elapsed_s = 0.0
        self.duration_s = plan.duration
        self._k = 0

    def stop(self) -> None:
        """Brake to rest along the current plan's path (so the poses stay on the validated
        path: inside the workspace and the tension window). The time along the path advances
        at the rate r(x) = 1 - (10x^3 - 15x^4 + 6x^5), x = t / T (r' and r'' are 0 at the start:
        acceleration and jerk are continuous), covering T/2 of the plan; T is the shortest time
        for which the braking term v*r' (<= 1.875 v/T) stays within each axis' acceleration
        limit and v*r'' (<= 5.78 v/T^2) within its jerk limit, lengthened until the sampled
        braking keeps acceleration and jerk within twice the limits (velocity never exceeds
        the move's, and its poses are the validated ones). When the plan ends sooner, it runs
        to its end (the move's own, validated deceleration)."""
        if self.mode != "move" or self.plan is None:
            if self.mode == "idle":
                return
            if self.plan is None:          # nothing to brake along: hold (cannot happen in use)
                self.reset(self.state.pose)
            return
        t0 = self._k * self.period_s
        v, _a = self.state.velocity, self.state.acceleration
        T = 2.0 * self.period_s
        for i, ax in enumerate(self.cfg.axes):
            T = max(T, 1.875 * abs(v[i]) / ax.acceleration, math.sqrt(5.78 * abs(v[i]) / ax.jerk))
        T = math.ceil(T / self.period_s) * self.period_s
        self.mode, self._brake_t0 = "stop", t0
        for _ in range(8):
            if t0 + 0.5 * T >= self.plan.duration:
                self.mode = "move"
                return
            self._brake_s = T
            if self._brake_bounded():
                break
            T = math.ceil(1.3 * T / self.period_s) * self.period_s
        self.target = None
        self.elapsed_s = 0.0
        self.duration_s = T
        self._k = 0

    def _brake_bounded(self) -> bool:
        """Whether the braking of ``_brake_s`` keeps acceleration and jerk (finite differences
        over two periods) within twice each axis' limits."""
        axes, dt = self.cfg.axes, 2 * self.period_s
        n = int(round(self._brake_s / dt))
        prev = self.state.acceleration
        for k in range(1, n + 1):
            acc = self._state_at(2 * k)[0].acceleration
            for i, ax in enumerate(axes):
                if abs(acc[i]) > 2.0 * ax.acceleration or abs(acc[i] - prev[i]) > 2.0 * ax.jerk * dt:
                    return False
            prev = acc
        return True

    # ------------------------------------------------------------------ cycle
    def _state_at(self, k: int) -> tuple[MotionState, bool]:
        """(the state k periods into the current plan or braking, whether it is the end)."""
        plan = self.plan
        if self.mode == "move":
            t = k * self.period_s
            if t >= plan.duration:
                return MotionState.at_rest(self.target), True
            p, v, a = plan.at_time(t)
            return MotionState(Pose(*p), v, a), False
        T = self._brake_s
        x = min(k * self.period_s / T, 1.0)
        x2, x3 = x * x, x ** 3
        tau = self._brake_t0 + T * (x - 2.5 * x3 * x + 3.0 * x3 * x2 - x3 * x3)
        p, v, a = plan.at_time(tau)
        if x >= 1.0:
            return MotionState.at_rest(p), True
        r = 1.0 - (10.0 * x3 - 15.0 * x3 * x + 6.0 * x3 * x2)
        dr = -(30.0 * x2 - 60.0 * x3 + 30.0 * x3 * x) / T
        return MotionState(Pose(*p), tuple(v[i] * r for i in range(4)),
                           tuple(a[i] * r * r + v[i] * dr for i in range(4))), False

    def step(self) -> MotionState:
        """Advance one period; returns the new planned state."""
        if self.mode == "idle":
            return self.state
        self._k += 1
        self.state, end = self._state_at(self._k)
        self.elapsed_s = self._k * self.period_s
        if end:
            self.mode = "idle"
            self.plan = None
        return self.state

    def predicted(self, ahead_cycles: int) -> MotionState:
        """The planned state ``ahead_cycles`` periods from now (exactly the state ``step``
        will reach then): the start state of a retarget switching in then."""
        if self.mode == "idle" or ahead_cycles <= 0:
            return self.state
        return self._state_at(self._k + ahead_cycles)[0]
