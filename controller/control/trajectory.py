"""Jerk-limited trajectories in (roll, pitch, yaw, lift) with ruckig (community edition).

Units: rad, rad/s, rad/s^2, rad/s^3 for the three angles; m, m/s, m/s^2, m/s^3 for lift.
``Planner`` is the online generator stepped once per control cycle (constant time step = the
cycle period, ``pass_to_input`` after every step): retargeting starts from the current planned
state (position, velocity, acceleration), and ``stop`` brakes to rest through ruckig's velocity
interface (target velocity 0). ``plan_offline`` computes the same trajectory as a whole
(``ruckig.Trajectory``) so it can be validated by sampling ``at_time`` before it starts.

A speed scale 0 < s <= 1 stretches time: velocity limits x s, acceleration x s^2, jerk x s^3,
so a scaled move has the same path and 1/s of the speed. ruckig's community edition has no
position limits: moves are validated (controller.control.interlocks) before they start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Trajectory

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
    """Online 4-DoF ruckig generator stepped once per cycle of ``period_s`` seconds.

    Modes: "idle" (holding ``state``), "move" (position interface to a target), "stop"
    (velocity interface braking to rest, jerk-limited, full limits). No allocation beyond
    ruckig's own per step.
    """

    def __init__(self, cfg: TrajectoryConfig, period_s: float, start: Sequence[float]):
        self.cfg = cfg
        self.period_s = period_s
        self._otg = Ruckig(4, period_s)
        self._inp = InputParameter(4)
        self._out = OutputParameter(4)
        self.mode = "idle"
        self.target: Pose | None = None
        self.speed = 1.0
        self.state = MotionState.at_rest(start)
        self.elapsed_s = 0.0
        self.duration_s = 0.0

    # ------------------------------------------------------------------ commands
    def reset(self, pose: Sequence[float]) -> None:
        """Hold at rest at ``pose`` (no motion): used while disabled to follow the measured pose."""
        self.mode = "idle"
        self.target = None
        self.state = MotionState.at_rest(pose)
        self.elapsed_s = self.duration_s = 0.0

    def set_target(self, target: Sequence[float], speed: float = 1.0) -> None:
        """Move to rest at ``target`` from the current planned state (retarget while moving)."""
        check_speed(speed)
        _fill(self._inp, self.cfg, self.state, target, speed)
        self._otg.reset()
        self.mode = "move"
        self.target = Pose(*(float(x) for x in target))
        self.speed = speed
        self.elapsed_s = 0.0
        self.duration_s = math.nan

    def stop(self) -> None:
        """Jerk-limited deceleration to rest from the current planned state (full limits)."""
        if self.mode == "idle" and self.state.at_rest_now:
            return
        inp = self._inp
        v, a, j = _ruckig_limits(self.cfg, 1.0)
        inp.control_interface = ControlInterface.Velocity
        inp.current_position = _sc(self.state.pose)
        inp.current_velocity = _sc(self.state.velocity)
        inp.current_acceleration = _sc(self.state.acceleration)
        inp.target_velocity = list(_ZERO4)
        inp.target_acceleration = list(_ZERO4)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = v, a, j
        self._otg.reset()
        self.mode = "stop"
        self.target = None
        self.elapsed_s = 0.0
        self.duration_s = math.nan

    # ------------------------------------------------------------------ cycle
    def step(self) -> MotionState:
        """Advance one period; returns the new planned state. Raises PlanError on ruckig errors
        (the caller treats it as a fault: the state stays at the last good one)."""
        if self.mode == "idle":
            return self.state
        try:
            res = self._otg.update(self._inp, self._out)
        except RuntimeError as e:
            self.mode = "idle"
            raise PlanError(f"ruckig step failed: {str(e).strip().splitlines()[0]}") from None
        except ValueError as e:  # a result code the binding's enum lacks (e.g. -101)
            self.mode = "idle"
            raise PlanError(f"ruckig step failed ({_result_text(e)})") from None
        if res is not Result.Working and res is not Result.Finished:
            self.mode = "idle"
            raise PlanError(f"ruckig step failed ({res.name})")
        out = self._out
        if out.new_calculation:
            self.duration_s = out.trajectory.duration
        out.pass_to_input(self._inp)
        p, v, a = out.new_position, out.new_velocity, out.new_acceleration
        self.state = MotionState(Pose(p[0], p[1], p[2], p[3] * 1e-3), (v[0], v[1], v[2], v[3] * 1e-3),
                                 (a[0], a[1], a[2], a[3] * 1e-3))
        self.elapsed_s = out.time
        if res is Result.Finished:
            if self.mode == "move" and self.target is not None:
                self.state = MotionState.at_rest(self.target)  # land exactly
            else:
                self.state = MotionState.at_rest(self.state.pose)
            self.mode = "idle"
        return self.state

    def predicted(self, ahead_s: float) -> MotionState:
        """The planned state ``ahead_s`` seconds from now along the current trajectory (for
        validating a retarget that will start then)."""
        if self.mode == "idle" or math.isnan(self.duration_s):
            return self.state
        traj = self._out.trajectory
        t = min(self.elapsed_s + ahead_s, traj.duration)
        p, v, a = (_un(x) for x in traj.at_time(t))
        if t >= traj.duration:
            return MotionState.at_rest(p if self.mode == "stop" or self.target is None else self.target)
        return MotionState(Pose(*p), tuple(v), tuple(a))  # type: ignore[arg-type]
