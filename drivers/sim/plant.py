"""The simulated drives' load: four CSP servos driving the joint's dynamics (pure).

No I/O, no clock: the owner calls :meth:`Plant.step` with the elapsed (SYNC) time, which is
integrated in fixed internal steps ``truth.step_s`` (>= 5 kHz; the remainder carries over to
the next call).

Time dilation (``truth.time_scale`` = k >= 1, for a host too slow for real time, e.g. the
emulated HIL guest): the elapsed wall time dt advances the plant by dt / k, and the
interpolation period 0x60C2 (wall time between two SYNCs) becomes a ramp of 0x60C2 / k plant
seconds, so the demand still reaches each target at the next SYNC. Everything physical (the
internal step, servo, filters, dynamics) runs in plant time: the physics is unchanged, only
slower against the wall clock. The protocol (heartbeats, SDO, consumer timeouts) stays in wall
time, in the slave. Per internal step each drive's :class:`~drivers.sim.servo.Servo` reads its
quantised encoder and sets its motor torque, then :class:`~drivers.sim.dynamics.Dynamics`
advances platform, cables and drums. The plant knows only its :class:`~drivers.sim.truth.Truth`
(never the controller's model): static equilibrium is where the dynamics come to rest.

Drive frame (what a drive reports): counts = round(direction * theta * cpr / 2 pi), theta the
motor angle (+ pays the cable out); torques are motor torques positive toward increasing
counts (CiA 402), i.e. direction * (the torque in theta's sense). A drive holding a taut cable
therefore reports a negative torque when increasing counts pay cable out (direction 1).

Faults (switchable any time, see :mod:`drivers.sim.faults`):

- snapped cable: it carries nothing from then on; the platform moves to wherever the other
  three cables, the spring and the end stops hold it (``pose_status`` "stop" while a
  mechanical end stop is engaged). Clearing it replaces the cable: a new one of the
  commissioned length, fitted slack at the geometry the platform swung to, then drawn in to
  that length at a hand's speed (``Dynamics.reattach``), never the old rest length re-attached
  where it would be stretched by the swing.
- tension spike: ``spike_n`` newtons added to the *reported* torque as a tension would be
  (direction * -spike * r / gear); the mechanics are unchanged.
- stalled motor: the shaft is blocked (it does not turn; the drive reports the torque holding
  the cable); the demand keeps moving, so the following error grows.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .dynamics import Dynamics
from .servo import Servo
from .truth import Truth

__all__ = ["Plant", "PlantPose"]

TWO_PI = 2.0 * math.pi


class PlantPose(NamedTuple):
    """The platform's true pose (rad, rad, rad, m) in docs/model.md's chart."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    lift_m: float

    @property
    def tilt_rad(self) -> float:
        return math.hypot(self.roll_rad, self.pitch_rad)


class Plant:
    """Four drives + cables + the joint. Mutable state, plain floats, no I/O."""

    def __init__(self, truth: Truth) -> None:
        self.truth = truth
        self.h = truth.step_s
        self.time_scale = truth.time_scale
        self.dyn = Dynamics(truth)
        self.dirs = [d.direction for d in truth.drives]
        self.cpr = [d.counts_per_rev for d in truth.drives]
        self.count_per_rad = [d.direction * d.counts_per_rev / TWO_PI for d in truth.drives]
        self.rg = list(self.dyn.rg)
        self.servos = []
        for i, d in enumerate(truth.drives):
            s = Servo(d, self.h, self.counts(i))
            s.preload(self.dirs[i] * self.dyn.tau_m[i])
            self.servos.append(s)
        self.spike_n = [0.0] * 4
        self.stalled = [False] * 4
        self.snapped = [False] * 4
        self.saturated_steps = 0
        self.clipped_steps = 0
        self.time_s = 0.0                  # plant time (s)
        self._carry = 0.0

    # ------------------------------------------------------------------ drive frame
    def counts(self, i: int) -> int:
        """Encoder position of drive i (counts, quantised)."""
        return math.floor(self.dyn.th[i] * self.count_per_rad[i] + 0.5)

    def set_target_counts(self, i: int, counts: int, ramp_s: float = 0.0) -> None:
        """Drive i's new position target (counts), interpolated over ``ramp_s`` (0x60C2, wall
        seconds: ``ramp_s / time_scale`` of plant time)."""
        self.servos[i].set_target(counts, ramp_s / self.time_scale)

    def set_torque_offset(self, i: int, torque_nm: float) -> None:
        """Torque offset 0x60B2 of drive i (N*m at the motor, + toward increasing counts)."""
        self.servos[i].offset_nm = torque_nm

    def set_torque_limit(self, i: int, limit_nm: float) -> None:
        if not (math.isfinite(limit_nm) and limit_nm >= 0):
            raise ValueError(f"torque limit of motor {i + 1} must be >= 0 N*m, got {limit_nm!r}")
        self.servos[i].torque_limit_nm = limit_nm

    def hold(self, i: int) -> None:
        """Demand = actual position (drive not following: stay where it is)."""
        self.servos[i].hold()

    def torque_actual_nm(self, i: int) -> float:
        """What drive i reports as torque actual 0x6077 (N*m, + toward increasing counts): the
        filtered motor torque, plus any injected tension spike."""
        return self.servos[i].tau_f - self.dirs[i] * self.spike_n[i] * self.rg[i]

    def following_error_counts(self, i: int) -> int:
        return abs(round(self.servos[i].following_error_counts()))

    # ------------------------------------------------------------------ faults
    def set_snapped(self, i: int, on: bool) -> None:
        """Snap cable i (on) or replace it (off, after a snap: :meth:`Dynamics.reattach`)."""
        if self.snapped[i] == on:
            return
        self.snapped[i] = on
        if on:
            self.dyn.snapped[i] = True
        else:
            self.dyn.reattach(i)

    def set_stalled(self, i: int, on: bool) -> None:
        self.stalled[i] = on
        self.dyn.locked[i] = on

    def set_spike(self, i: int, spike_n: float) -> None:
        self.spike_n[i] = spike_n

    # ------------------------------------------------------------------ truth (for tests, status)
    @property
    def pose(self) -> PlantPose:
        return PlantPose(*self.dyn.pose())

    @property
    def pose_status(self) -> str:
        return "stop" if self.dyn.stop_active else "ok"

    @property
    def tensions_n(self) -> list[float]:
        """True tension at each drum (N): what the motor holds."""
        return self.dyn.tension_drum

    @property
    def span_tensions_n(self) -> list[float]:
        """True tension in each span between the holes (N): what acts on the platform."""
        return self.dyn.tension_span

    @property
    def theta_rad(self) -> list[float]:
        return self.dyn.th

    def rest_length_m(self, i: int) -> float:
        """Unstretched cable paid out beyond the routing (m), the drives contract's length."""
        return self.dyn.u_total(i) - self.dyn.ur0[i]

    # ------------------------------------------------------------------ time
    def step(self, dt_s: float) -> int:
        """Advance by ``dt_s`` wall seconds, i.e. ``dt_s / time_scale`` plant seconds (clipped
        to ``truth.max_advance_s``), in fixed internal steps; returns the number taken."""
        if not dt_s > 0.0:
            return 0
        dt_s /= self.time_scale
        if dt_s > self.truth.max_advance_s:
            dt_s = self.truth.max_advance_s
            self.clipped_steps += 1
        t = self._carry + dt_s
        h = self.h
        n = int(t / h + 1e-9)
        self._carry = t - n * h
        dyn, servos, cpr, dirs = self.dyn, self.servos, self.count_per_rad, self.dirs
        th, tau_m, stalled = dyn.th, dyn.tau_m, self.stalled
        floor = math.floor
        for _ in range(n):
            for i in range(4):
                s = servos[i]
                c = floor(th[i] * cpr[i] + 0.5)
                if stalled[i]:
                    s.blocked(c, h, -dirs[i] * dyn.tension_drum[i] * self.rg[i])
                    continue
                tau = s.step(c, h)
                if s.saturated:
                    self.saturated_steps += 1
                tau_m[i] = dirs[i] * tau
            dyn.step(h)
        self.time_s += n * h
        return n
