"""A drive's cyclic synchronous position (CSP) servo, run at the plant's internal step.

Everything here is in the drive's own frame: encoder counts and motor torque positive toward
increasing counts (CiA 402). Per step h:

- demand: the target position 0x607A interpolated linearly over the interpolation period
  0x60C2 (as a CSP drive does between SYNCs); its slope is the velocity feed-forward.
- position loop P on the *quantised* encoder: v_cmd = Kp (demand - counts) 2 pi / cpr + v_ff
- velocity from the counts' difference, low-pass filtered (first order at ``velocity_filter_hz``)
- velocity loop PI: tau = Kv e_v + I + tau_offset (0x60B2 added as torque feed-forward),
  I' = Kv / Ti e_v; tau clamped to the torque limit 0x6072 with the integrator held while the
  clamp acts (anti-windup).
- torque actual 0x6077: tau through a first-order filter at ``torque_filter_hz`` (drives
  report a filtered current).
"""

from __future__ import annotations

import math

from .truth import DriveTruth

__all__ = ["Servo"]

TWO_PI = 2.0 * math.pi


class Servo:
    """One drive's CSP servo; ``torque_limit_nm`` and ``offset_nm`` are set by the slave."""

    __slots__ = ("cpr", "rad_per_count", "kp", "kv", "ki", "av", "at", "demand", "rate", "ramp_left",
                 "target", "counts", "v_f", "integ", "offset_nm", "torque_limit_nm", "tau", "tau_f",
                 "saturated")

    def __init__(self, drive: DriveTruth, h: float, counts: int) -> None:
        s = drive.servo
        self.cpr = drive.counts_per_rev
        self.rad_per_count = TWO_PI / drive.counts_per_rev
        self.kp = s.position_gain_1_s
        self.kv = s.velocity_gain_nm_s
        self.ki = s.velocity_gain_nm_s / s.integral_time_s
        self.av = 1.0 - math.exp(-TWO_PI * s.velocity_filter_hz * h)
        self.at = 1.0 - math.exp(-TWO_PI * s.torque_filter_hz * h)
        self.demand = float(counts)        # counts (float: interpolated)
        self.target = float(counts)
        self.rate = 0.0                    # counts/s while interpolating
        self.ramp_left = 0.0
        self.counts = counts
        self.v_f = 0.0                     # rad/s, filtered
        self.integ = 0.0                   # N*m
        self.offset_nm = 0.0
        self.torque_limit_nm = drive.rated_torque_nm
        self.tau = 0.0
        self.tau_f = 0.0
        self.saturated = False

    def preload(self, tau_nm: float) -> None:
        """Start as if it had been holding ``tau_nm`` (integrator and filtered torque)."""
        self.integ = self.tau = self.tau_f = tau_nm

    def set_target(self, counts: int, ramp_s: float) -> None:
        """New target (counts), reached linearly over ``ramp_s`` (0: a jump)."""
        if ramp_s > 0.0:
            self.rate = (counts - self.demand) / ramp_s
            self.ramp_left = ramp_s
            self.target = float(counts)
        else:
            self.demand = self.target = float(counts)
            self.rate = 0.0
            self.ramp_left = 0.0

    def hold(self) -> None:
        """Demand = the actual position (not following: hold where it is)."""
        self.set_target(self.counts, 0.0)

    def following_error_counts(self) -> float:
        return self.demand - self.counts

    def advance_demand(self, h: float) -> float:
        """Move the interpolated demand by ``h`` s; returns the feed-forward velocity (rad/s)."""
        if self.ramp_left > 0.0:
            if h >= self.ramp_left - 1e-12:
                self.demand = self.target
                self.ramp_left = 0.0
                v_ff = self.rate * self.rad_per_count   # this step still moved
                self.rate = 0.0
            else:
                self.demand += self.rate * h
                self.ramp_left -= h
                v_ff = self.rate * self.rad_per_count
        else:
            v_ff = 0.0
        return v_ff

    def step(self, counts: int, h: float) -> float:
        """Torque (N*m, + toward increasing counts) for the encoder reading ``counts``."""
        v_ff = self.advance_demand(h)
        rpc = self.rad_per_count
        v_raw = (counts - self.counts) * rpc / h
        self.counts = counts
        self.v_f += self.av * (v_raw - self.v_f)
        ev = self.kp * (self.demand - counts) * rpc + v_ff - self.v_f
        tau = self.kv * ev + self.integ + self.offset_nm
        lim = self.torque_limit_nm
        if tau > lim:
            tau = lim
            self.saturated = True
            if ev < 0.0:
                self.integ += self.ki * ev * h
        elif tau < -lim:
            tau = -lim
            self.saturated = True
            if ev > 0.0:
                self.integ += self.ki * ev * h
        else:
            self.saturated = False
            self.integ += self.ki * ev * h
        self.tau = tau
        self.tau_f += self.at * (tau - self.tau_f)
        return tau

    def blocked(self, counts: int, h: float, tau_nm: float) -> None:
        """A blocked shaft (stall): the demand runs on, the drive holds ``tau_nm``."""
        self.advance_demand(h)
        self.counts = counts
        self.v_f = 0.0
        self.tau = self.tau_f = tau_nm
        self.integ = tau_nm - self.offset_nm
