"""The simulated drives' load: four motors winding elastic cables that hold the joint (pure).

No I/O, no clock: the owner calls :meth:`Plant.step` with the elapsed time. Frames and units:

- Motor shaft angle ``theta_rad`` is measured so that a positive angle pays the cable out
  (lengthens it); the drive's ``direction`` sign only appears in counts
  (:func:`counts_from_rest_length`, :func:`rest_length_from_counts`, drives contract).
- The motor angle sets the cable's paid-out, unstretched (rest) length
  ``L0 = zero_length_m + theta_rad * drum_radius_m / gear_ratio``.
- The joint's pose is the elastic equilibrium of those four rest lengths
  (:func:`controller.model.statics.elastic_equilibrium`, warm-started from the last pose), which
  gives the cable tensions (N).
- Motor torque (N*m at the motor, positive = pulling the cable in, i.e. holding tension):
  the cable's load torque ``T * r / gear`` minus friction (Coulomb, opposing motion, growing
  linearly from 0 below ``friction_transition_rad_s``) minus
  ``J * a``, clamped to the motor's torque limit. A drive reports this torque.

Each motor follows its setpoint through a second-order closed-loop response (natural
frequency, damping) with velocity feedforward, the setpoint being interpolated linearly over
the CSP interpolation period as a real drive does; the acceleration is whatever the clamped torque allows, so a torque
limit slows large moves (and a load above the limit pulls the cable out).

Faults (switchable any time, see :mod:`drivers.sim.faults`):

- snapped cable: the cable carries nothing (tension 0). The solver is retried with only the
  three intact cables (``pose_status = "degraded"``); three cables normally cannot hold the
  platform, the solve then fails and the plant keeps the last pose (``pose_status = "held"``),
  the intact cables' tensions being their elastic stretch at that held pose. Either way the
  snapped cable reports zero tension, so its motor torque is friction/inertia only.
- tension spike: ``spike_n`` newtons added to the *reported* torque (as ``spike * r / gear``);
  the mechanics are unchanged.
- stalled motor: the shaft is frozen (velocity 0), it holds the cable's load torque; the
  setpoint keeps moving, so the drive sees a growing following error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.model.joint import JointModel
from controller.model.kinematics import Pose, cable_vectors
from controller.model.statics import elastic_equilibrium, solve_statics

__all__ = [
    "PlantConfig", "MotorParams", "Plant", "counts_from_rest_length", "rest_length_from_counts",
    "theta_from_counts", "counts_from_theta", "home_rest_lengths", "motors_from_config",
    "plant_from_config",
]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Dynamics of the simulated motors (SI)."""

    natural_frequency_hz: float = 20.0     # closed-loop position response
    damping: float = 0.9                   # damping ratio of that response
    inertia_kg_m2: float = 5e-5            # rotor + drum, at the motor shaft
    friction_nm: float = 0.003             # Coulomb friction at the motor (opposes motion)
    friction_transition_rad_s: float = 0.02  # friction grows linearly up to this speed (no chatter)
    substep_s: float = 2.5e-4              # integration step of the motor dynamics
    max_step_s: float = 0.25               # a longer step is clipped (the sim fell behind)
    degraded_max_tilt_rad: float = 1.2     # a 3-cable solve beyond this is not accepted
    degraded_lift_range_m: tuple[float, float] = (0.0, 0.2)

    def __post_init__(self) -> None:
        for name in ("natural_frequency_hz", "damping", "inertia_kg_m2", "substep_s", "max_step_s",
                     "friction_transition_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PlantConfig.{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.friction_nm) and self.friction_nm >= 0):
            raise ValueError(f"PlantConfig.friction_nm must be >= 0, got {self.friction_nm!r}")


@dataclass(frozen=True, slots=True)
class MotorParams:
    """One drive's mechanics: drum radius (m), gear ratio (motor rev per drum rev), the rest
    length at angle 0 (m) and the torque limit at the motor (N*m)."""

    drum_radius_m: float
    gear_ratio: float
    zero_length_m: float
    torque_limit_nm: float


def counts_from_rest_length(rest_m: float, zero_length_m: float, drum_radius_m: float,
                            gear_ratio: float, counts_per_rev: int, direction: int) -> int:
    """Drives contract: counts of the paid-out rest length (m)."""
    return round(direction * (rest_m - zero_length_m) / (TWO_PI * drum_radius_m)
                 * gear_ratio * counts_per_rev)


def rest_length_from_counts(counts: int, zero_length_m: float, drum_radius_m: float,
                            gear_ratio: float, counts_per_rev: int, direction: int) -> float:
    """Inverse of :func:`counts_from_rest_length` (m)."""
    return zero_length_m + direction * counts * TWO_PI * drum_radius_m / (gear_ratio * counts_per_rev)


def theta_from_counts(counts: int, counts_per_rev: int, direction: int) -> float:
    """Motor angle (rad, + pays out) of a drive position in counts."""
    return direction * counts * TWO_PI / counts_per_rev


def counts_from_theta(theta_rad: float, counts_per_rev: int, direction: int) -> int:
    """Drive position (counts) of a motor angle (rad, + pays out)."""
    return round(direction * theta_rad * counts_per_rev / TWO_PI)


def home_rest_lengths(model: JointModel) -> tuple[float, float, float, float]:
    """Rest lengths (m) that hold the home pose with the statics tensions (elastic cables)."""
    st = solve_statics(model, model.home)
    return tuple(L / (1.0 + t / ea) for L, t, ea in  # type: ignore[return-value]
                 zip(st.lengths_m, st.tensions_n, model.axial_rigidity_n))


def _transition(wn: float, zeta: float, h: float) -> tuple[float, float, float, float]:
    """expm(A h) of x' = A x, A = [[0, 1], [-wn^2, -2 zeta wn]], as (a00, a01, a10, a11)."""
    s = -zeta * wn
    q2 = s * s - wn * wn
    if q2 > 1e-12:
        q = math.sqrt(q2)
        ch, sh = math.cosh(q * h), math.sinh(q * h) / q
    elif q2 < -1e-12:
        b = math.sqrt(-q2)
        ch, sh = math.cos(b * h), math.sin(b * h) / b
    else:
        ch, sh = 1.0, h
    g = math.exp(s * h)
    # expm(A h) = e^{s h} [(ch - s sh) I + sh A]
    return (g * (ch - s * sh), g * sh, -g * sh * wn * wn, g * (ch - s * sh - 2.0 * zeta * wn * sh))


class Plant:
    """Four motors + cables + the joint. Mutable state, plain floats, no I/O."""

    def __init__(self, model: JointModel, motors: Sequence[MotorParams],
                 config: PlantConfig = PlantConfig(),
                 initial_rest_lengths_m: Sequence[float] | None = None) -> None:
        if len(motors) != 4:
            raise ValueError(f"Plant needs 4 motors, got {len(motors)}")
        self.model = model
        self.motors = tuple(motors)
        self.config = config
        rest = list(initial_rest_lengths_m) if initial_rest_lengths_m is not None \
            else list(home_rest_lengths(model))
        if len(rest) != 4 or not all(math.isfinite(x) and x > 0 for x in rest):
            raise ValueError(f"initial_rest_lengths_m must be 4 lengths > 0 m, got {rest!r}")
        self.theta_rad = [(rest[i] - m.zero_length_m) * m.gear_ratio / m.drum_radius_m
                          for i, m in enumerate(self.motors)]
        self.omega_rad_s = [0.0] * 4
        self.setpoint_rad = list(self.theta_rad)          # the interpolated setpoint now
        self.setpoint_target_rad = list(self.theta_rad)   # where the interpolation ends
        self.setpoint_rate_rad_s = [0.0] * 4
        self.ramp_left_s = [0.0] * 4
        self._saturated = [False] * 4
        self._phi_cache: dict[float, tuple[float, float, float, float]] = {}
        self.torque_limit_nm = [m.torque_limit_nm for m in self.motors]
        self.motor_torque_nm = [0.0] * 4
        self.rest_lengths_m = rest
        self.pose: Pose = model.home
        self.tensions_n = [0.0] * 4
        self.pose_status = "ok"          # "ok" | "degraded" (3-cable solve) | "held" (no solve)
        self.solve_failures = 0
        self.clipped_steps = 0
        self.saturated_steps = 0          # motor steps integrated with the torque clamp
        self.time_s = 0.0
        # faults
        self.snapped = [False] * 4
        self.stalled = [False] * 4
        self.spike_n = [0.0] * 4
        self._solved_rest: list[float] | None = None
        self._dirty = True
        self._solve()
        for i in range(4):
            self.motor_torque_nm[i] = self._load_torque(i)

    # ------------------------------------------------------------------ inputs
    def set_setpoint(self, i: int, theta_rad: float, ramp_s: float = 0.0) -> None:
        """Motor i's new position setpoint (rad, + pays out), reached by linear interpolation
        over ``ramp_s`` seconds (a CSP drive's interpolation period 0x60C2; 0 = a jump)."""
        if ramp_s > 0.0:
            self.setpoint_rate_rad_s[i] = (theta_rad - self.setpoint_rad[i]) / ramp_s
            self.ramp_left_s[i] = ramp_s
            self.setpoint_target_rad[i] = theta_rad
        else:
            self.setpoint_rad[i] = theta_rad
            self.setpoint_target_rad[i] = theta_rad
            self.setpoint_rate_rad_s[i] = 0.0
            self.ramp_left_s[i] = 0.0

    def hold(self, i: int) -> None:
        """Setpoint = actual position (drive disabled or quick stop: stay where it is)."""
        self.set_setpoint(i, self.theta_rad[i])

    def set_torque_limit(self, i: int, limit_nm: float) -> None:
        if not (math.isfinite(limit_nm) and limit_nm >= 0):
            raise ValueError(f"torque limit of motor {i + 1} must be >= 0 N*m, got {limit_nm!r}")
        self.torque_limit_nm[i] = limit_nm

    def set_snapped(self, i: int, on: bool) -> None:
        if self.snapped[i] != on:
            self.snapped[i] = on
            self._dirty = True

    def set_stalled(self, i: int, on: bool) -> None:
        self.stalled[i] = on
        if on:
            self.omega_rad_s[i] = 0.0

    def set_spike(self, i: int, spike_n: float) -> None:
        self.spike_n[i] = spike_n

    # ------------------------------------------------------------------ outputs
    def rest_length_m(self, i: int) -> float:
        m = self.motors[i]
        return m.zero_length_m + self.theta_rad[i] * m.drum_radius_m / m.gear_ratio

    def reported_torque_nm(self, i: int) -> float:
        """What drive i reports as torque actual (N*m at the motor, + pulling): the motor
        torque plus any injected tension spike."""
        m = self.motors[i]
        return self.motor_torque_nm[i] + self.spike_n[i] * m.drum_radius_m / m.gear_ratio

    def _load_torque(self, i: int) -> float:
        m = self.motors[i]
        return self.tensions_n[i] * m.drum_radius_m / m.gear_ratio

    # ------------------------------------------------------------------ dynamics
    def step(self, dt_s: float) -> None:
        """Advance the motors by ``dt_s`` seconds (clipped to ``max_step_s``), then solve the
        joint's equilibrium for the new rest lengths."""
        if not dt_s > 0.0:
            return
        if dt_s > self.config.max_step_s:
            dt_s = self.config.max_step_s
            self.clipped_steps += 1
        self.time_s += dt_s
        for i in range(4):
            if self.stalled[i]:
                self.omega_rad_s[i] = 0.0
                self._advance_setpoint(i, dt_s)
                self.motor_torque_nm[i] = self._load_torque(i)
                continue
            ramp = self.ramp_left_s[i]
            if ramp > 0.0:
                first = ramp if ramp < dt_s else dt_s
                self._advance_motor(i, first)
                if dt_s - first > 1e-12:
                    self._advance_motor(i, dt_s - first)
            else:
                self._advance_motor(i, dt_s)
        loads = [self._load_torque(i) for i in range(4)]
        for i in range(4):
            m = self.motors[i]
            self.rest_lengths_m[i] = m.zero_length_m + self.theta_rad[i] * m.drum_radius_m / m.gear_ratio
        self._solve()
        for i in range(4):  # the reported torque carries the load of the new equilibrium
            if self.stalled[i]:
                self.motor_torque_nm[i] = self._load_torque(i)
            elif not self._saturated[i]:
                lim = self.torque_limit_nm[i]
                tau = self.motor_torque_nm[i] + self._load_torque(i) - loads[i]
                self.motor_torque_nm[i] = lim if tau > lim else (-lim if tau < -lim else tau)

    def _advance_setpoint(self, i: int, h: float) -> None:
        if self.ramp_left_s[i] > 0.0:
            if h >= self.ramp_left_s[i] - 1e-12:
                self.setpoint_rad[i] = self.setpoint_target_rad[i]
                self.setpoint_rate_rad_s[i] = 0.0
                self.ramp_left_s[i] = 0.0
            else:
                self.setpoint_rad[i] += self.setpoint_rate_rad_s[i] * h
                self.ramp_left_s[i] -= h

    def _phi(self, h: float) -> tuple[float, float, float, float]:
        phi = self._phi_cache.get(h)
        if phi is None:
            if len(self._phi_cache) > 256:
                self._phi_cache.clear()
            phi = _transition(TWO_PI * self.config.natural_frequency_hz, self.config.damping, h)
            self._phi_cache[h] = phi
        return phi

    def _advance_motor(self, i: int, h: float) -> None:
        """Advance motor i by ``h`` s with a constant setpoint rate v (one ramp segment).

        Closed loop with velocity feedforward: a = wn^2 (sp - th) + 2 zeta wn (v - w). In the
        error e = th - sp this is e'' = -wn^2 e - 2 zeta wn e' (sp'' = 0 on the segment), so
        while the torque stays inside the limit (load and friction compensated) the segment is
        advanced exactly; the torque is checked at its start, middle and end, and if it would
        exceed the limit the segment is integrated in substeps with the torque clamped."""
        cfg = self.config
        wn = TWO_PI * cfg.natural_frequency_hz
        wn2 = wn * wn
        c = 2.0 * cfg.damping * wn
        J = cfg.inertia_kg_m2
        f = cfg.friction_nm
        fk = f / cfg.friction_transition_rad_s
        load = self._load_torque(i)
        lim = self.torque_limit_nm[i]
        v = self.setpoint_rate_rad_s[i] if self.ramp_left_s[i] > 0.0 else 0.0
        sp = self.setpoint_rad[i]
        th = self.theta_rad[i]
        w = self.omega_rad_s[i]
        e = th - sp
        ed = w - v
        tau = load
        ok = True
        ee, eed = e, ed
        for phi in (None, self._phi(0.5 * h), self._phi(h)):
            if phi is not None:
                ee = phi[0] * e + phi[1] * ed
                eed = phi[2] * e + phi[3] * ed
            ww = eed + v
            fr = fk * ww
            fr = f if fr > f else (-f if fr < -f else fr)
            tau = load - fr + J * (wn2 * ee + c * eed)
            if tau > lim or tau < -lim:
                ok = False
                break
        self._saturated[i] = not ok
        if ok:
            self._advance_setpoint(i, h)
            self.theta_rad[i] = sp + v * h + ee
            self.omega_rad_s[i] = eed + v
            self.motor_torque_nm[i] = tau
            return
        self.saturated_steps += 1
        n = max(1, math.ceil(h / cfg.substep_s - 1e-9))
        hs = h / n
        for _ in range(n):
            a_cmd = wn2 * (sp - th) + c * (v - w)
            fr = fk * w
            fr = f if fr > f else (-f if fr < -f else fr)
            tau = load - fr - J * a_cmd
            if tau > lim:
                tau = lim
            elif tau < -lim:
                tau = -lim
            w += (load - tau - fr) / J * hs
            th += w * hs
            sp += v * hs
        self._advance_setpoint(i, h)
        self.theta_rad[i] = th
        self.omega_rad_s[i] = w
        self.motor_torque_nm[i] = tau

    def _solve(self) -> None:
        """Pose and tensions of the current rest lengths (see the module doc for faults)."""
        rest = self.rest_lengths_m
        if not self._dirty and self._solved_rest is not None and \
                max(abs(rest[i] - self._solved_rest[i]) for i in range(4)) < 1e-13:
            return
        self._dirty = False
        self._solved_rest = list(rest)
        solve_rest = [1e3 if self.snapped[i] else rest[i] for i in range(4)]
        try:
            pose, tens, _ = elastic_equilibrium(self.model, solve_rest, self.pose)
            if any(self.snapped):
                cfg = self.config
                lo, hi = cfg.degraded_lift_range_m
                if not (pose.tilt_rad <= cfg.degraded_max_tilt_rad and lo <= pose.lift_m <= hi
                        and abs(pose.yaw_rad) < math.pi / 2):
                    raise RuntimeError("three-cable pose outside the plausible range")
                status = "degraded"
            else:
                status = "ok"
        except RuntimeError:
            self.solve_failures += 1
            pose = self.pose  # keep the last pose (explicit: not an equilibrium)
            L = cable_vectors(self.model.geo, pose).lengths
            tens = [self.model.axial_rigidity_n[i] * (L[i] - solve_rest[i]) / solve_rest[i]
                    if L[i] > solve_rest[i] else 0.0 for i in range(4)]
            status = "held"
        self.pose = pose
        self.pose_status = status
        for i in range(4):
            self.tensions_n[i] = 0.0 if self.snapped[i] else float(tens[i])


def motors_from_config(cfg) -> tuple[MotorParams, MotorParams, MotorParams, MotorParams]:
    """MotorParams of the four drives of a :class:`controller.config.Config` (torque limit =
    the rated torque 0x6076, i.e. 0x6072 = 1000 per mille)."""
    return tuple(MotorParams(drum_radius_m=d.drum_radius_m, gear_ratio=d.gear_ratio,  # type: ignore[return-value]
                             zero_length_m=d.zero_length_m, torque_limit_nm=d.rated_torque_nm)
                 for d in cfg.drives.nodes)


def plant_from_config(cfg, config: PlantConfig = PlantConfig(),
                      initial_rest_lengths_m: Sequence[float] | None = None) -> Plant:
    """A plant for the joint and drives of a loaded config, starting at the home rest lengths."""
    from controller.config import model_from_joint

    return Plant(model_from_joint(cfg.joint), motors_from_config(cfg), config, initial_rest_lengths_m)
