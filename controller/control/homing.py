"""Zero and homing: where count 0 of each drive is, in rest length (``cdpsctl home``).

Count 0 of drive i is the rest length ``zero_i`` (m); a drive reading ``c_i`` counts has the rest
length ``zero_i + c_i / counts_per_m_i`` (drivers.pdo). Homing finds ``zero_i`` from a state whose
rest lengths are known:

- **fixture** (:func:`fixture_zero`): the joint is pinned at the home pose; the rest lengths are
  then the home lengths, unloaded (the cables straight but carrying nothing) or loaded (each
  cable at the home statics' tension, the pretension: ``L / (1 + T / EA)``, 0.7 mm shorter).
- **tension** (:class:`TensionHoming`, the master's own procedure; where drives offer CiA 402
  homing mode the zero found is moved into them afterwards, runtime.homing_ops): the drives
  enabled, each cable is wound in slowly until it takes up tension (``contact_n``), then the
  four are balanced to the pretension with the rest-length compliance at home (a Newton step, as
  the pretension procedure). Four equal tensions at the pretension are reached only at the home
  pose (any tilt or yaw leaves a moment), so there the rest lengths are the loaded home lengths
  and the counts give the zero. The torque actual 0x6077 is an integer per mille of the rated
  torque (0.21 N of tension a step here) and the compliance is up to 6 mm/N (yaw), so the
  balance alone leaves up to ~0.6 mm: it is refined by a
  **sweep** along each eigen-direction of the compliance (out to +A, back through -A to 0, so
  that a lag cancels), a least-squares line of the tension error along that direction against
  the offset, and the offset where the line crosses zero (sub-step, as the sweep crosses many
  steps of the reading).

Stepped once per cycle; every step returns an intent (or None) for the loop, never touches the
controller. SI units: m, N, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

__all__ = ["HomingParams", "TensionHoming", "HomingDone", "HomingFailed", "fixture_zero", "zero_error_m"]


@dataclass(frozen=True, slots=True)
class HomingParams:
    """home_unloaded_m / home_loaded_m: rest lengths at the home pose without load and at the
    home statics' tensions (m); counts_per_m: signed, per drive; target_n: the pretension;
    tolerance_n: every tension within it of the target ends the balance; contact_n: the tension
    that means "the cable took up"; speed_m_s: winding speed while reeling in; max_travel_m:
    most rest-length change per cable before homing gives up; ceiling_n: tension never exceeded;
    settle_s after each balance step; timeout_s for the whole procedure; gain of the Newton step;
    compliance_m_per_n: 4x4 rest-length compliance at home (interlocks.rest_length_compliance)."""

    home_unloaded_m: tuple
    home_loaded_m: tuple
    counts_per_m: tuple
    target_n: float
    compliance_m_per_n: tuple
    names: tuple
    ceiling_n: float
    tolerance_n: float = 0.25
    contact_n: float = 5.0
    sweep_n: float = 0.8            # tension swing of each sweep (N): several steps of the reading
    sweep_speed_m_s: float = 0.004
    sweep_passes: int = 2           # the second pass starts nearer the crossing (less curvature)
    speed_m_s: float = 0.002
    max_travel_m: float = 0.1
    settle_s: float = 0.4
    timeout_s: float = 60.0
    gain: float = 0.8


def fixture_zero(counts: Sequence[int], counts_per_m: Sequence[float], home_rest_m: Sequence[float]) -> tuple:
    """Zero lengths (m) making ``counts`` read ``home_rest_m``: zero_i = L0_i - c_i / counts_per_m_i."""
    return tuple(float(home_rest_m[i] - counts[i] / counts_per_m[i]) for i in range(len(counts)))


def zero_error_m(zero_m: Sequence[float], counts: Sequence[int], counts_per_m: Sequence[float],
                 true_rest_m: Sequence[float]) -> tuple:
    """Per drive: the rest length the zero gives for ``counts`` minus the true one (m)."""
    return tuple(float(zero_m[i] + counts[i] / counts_per_m[i] - true_rest_m[i]) for i in range(len(zero_m)))


class HomingDone(NamedTuple):
    zero_lengths_m: tuple
    data: dict


class HomingFailed(NamedTuple):
    why: str


class TensionHoming:
    """One run of the tension homing (``reply``: the requester's handle, answered by the loop).

    The loop enables the drives, then calls :meth:`step` every cycle and sends ``setpoints``
    (rest lengths in the drives' current, unhomed frame: only differences matter) while
    ``driving`` is True. Phases: power -> reel -> settle -> measure -> (balance -> settle ...)."""

    def __init__(self, p: HomingParams, now_s: float, reply=None):
        self.p = p
        self.reply = reply
        self.phase = "power"
        self.started_s = now_s
        self.phase_s = now_s
        self.setpoints: list[float] = [math.nan] * 4
        self.goal: list[float] = [math.nan] * 4
        self.start_m: list[float] = [math.nan] * 4
        self.taut = [False] * 4
        self.iterations = 0
        self._last_s = now_s
        import numpy as np

        C = np.array(p.compliance_m_per_n, dtype=float)
        lam, vec = np.linalg.eigh(0.5 * (C + C.T))
        # (eigenvalue m/N, unit direction) per mode; the sweep amplitude gives sweep_n of tension
        self._modes = [(float(lam[k]), [float(x) for x in vec[:, k]]) for k in range(4)]
        self._mode = 0
        self._sweep_t = 0.0
        self._samples: list[tuple[float, float]] = []
        self._base: list[float] = []
        self.refinements: list[float] = []

    @property
    def driving(self) -> bool:
        """Whether the loop must send ``setpoints`` (the drives follow the procedure)."""
        return self.phase != "power"

    def _ramp(self, dt_s: float) -> bool:
        """Move the setpoints toward the goal at the winding speed; True when there."""
        step = self.p.speed_m_s * dt_s
        there = True
        for i in range(4):
            d = self.goal[i] - self.setpoints[i]
            self.setpoints[i] += min(max(d, -step), step)
            there = there and abs(self.goal[i] - self.setpoints[i]) < 1e-12
        return there

    def step(self, now_s: float, *, faulted: bool, enabled: bool, rest_m: Sequence[float],
             tensions_n: Sequence[float], counts: Sequence[int]):
        """One cycle: None, HomingDone (the zero lengths) or HomingFailed (naming why)."""
        p = self.p
        dt, self._last_s = now_s - self._last_s, now_s
        if faulted:
            return HomingFailed("homing failed: a fault occurred")
        if now_s - self.started_s > p.timeout_s:
            return HomingFailed(f"homing failed: not finished within {p.timeout_s:g} s (phase {self.phase})")
        if self.phase == "power":
            if enabled and all(x == x for x in rest_m):
                self.setpoints, self.goal, self.start_m = list(rest_m), list(rest_m), list(rest_m)
                self.phase, self.phase_s = "reel", now_s
            return None
        for i in range(4):
            if not tensions_n[i] <= p.ceiling_n:
                return HomingFailed(f"homing failed: cable {p.names[i]} at {tensions_n[i]:.2f} N above "
                                    f"limits.tension_ceiling {p.ceiling_n:.2f} N")
            if abs(self.goal[i] - self.start_m[i]) > p.max_travel_m:
                return HomingFailed(f"homing failed: cable {p.names[i]} moved {p.max_travel_m * 1e3:.0f} mm "
                                    f"without reaching {p.contact_n:.1f} N ({tensions_n[i]:.2f} N): is it "
                                    f"attached, and is drives.nodes[{i}].direction right?")
        if self.phase == "reel":
            for i in range(4):
                self.taut[i] = self.taut[i] or tensions_n[i] >= p.contact_n
                if not self.taut[i]:
                    self.goal[i] = self.setpoints[i] - p.speed_m_s * dt     # wind in
            self._ramp(dt)
            if all(self.taut):
                self.phase, self.phase_s = "balance", now_s
            return None
        if self.phase == "balance":
            if self._ramp(dt):
                self.phase, self.phase_s = "settle", now_s
            return None
        if self.phase == "settle":
            if now_s - self.phase_s >= p.settle_s:
                self.phase = "measure"
            return None
        if self.phase == "sweep":
            return self._sweep(dt, tensions_n)
        if self.phase == "final":
            zero = fixture_zero(counts, p.counts_per_m, p.home_loaded_m)
            return HomingDone(zero, {"method": "tension", "iterations": self.iterations,
                                     "tensions_n": [float(t) for t in tensions_n],
                                     "refinements_m": list(self.refinements),
                                     "travel_m": [float(self.goal[i] - self.start_m[i]) for i in range(4)]})
        # measure
        self.iterations += 1
        errs = [tensions_n[i] - p.target_n for i in range(4)]
        if all(abs(e) <= p.tolerance_n for e in errs):
            if self._mode >= 4:                         # refined: take the zero after this settle
                self.phase = "final"
                return None
            self.phase, self._sweep_t, self._samples, self._base = "sweep", 0.0, [], list(self.goal)
            return None
        C = p.compliance_m_per_n
        for i in range(4):
            self.goal[i] -= p.gain * sum(C[i][j] * errs[j] for j in range(4))
        # a coarse step moves every mode: the refining sweeps are the last corrections, so
        # they start again from the first mode
        self._mode, self.refinements = 0, []
        self.phase, self.phase_s = "balance", now_s
        return None

    def _sweep(self, dt: float, tensions_n: Sequence[float]):
        """One cycle of the sweep along mode ``self._mode``; at its end the fit moves the goal."""
        p = self.p
        lam, v = self._modes[self._mode]
        amp = abs(lam) * p.sweep_n
        period = 4.0 * amp / p.sweep_speed_m_s
        # the tension error along this mode (the offset applied a cycle ago produced it)
        proj = sum(v[i] * (tensions_n[i] - p.target_n) for i in range(4))
        if self._sweep_t > 0.0:
            self._samples.append((self._offset(self._sweep_t - dt, amp, period), proj))
        if self._sweep_t >= period:
            import numpy as np

            a_s = np.array([a for a, _ in self._samples])
            y_s = np.array([y for _, y in self._samples])
            # a quadratic: the curvature of a wide sweep (yaw) would bias a straight line's crossing
            q, slope, c = (float(x) for x in np.polyfit(a_s, y_s, 2))
            if not abs(slope) > 0.2 / abs(lam):         # the response is 1/lam N/m: nothing measured
                return HomingFailed(f"homing failed: no tension response along compliance mode {self._mode + 1} "
                                    f"(slope {slope:.3g} N/m, expected about {1.0 / lam:.3g} N/m)")
            disc = slope * slope - 4.0 * q * c
            # the root of q a^2 + slope a + c nearer the middle of the sweep (the stable form)
            best = -c / slope if disc < 0 else -2.0 * c / (slope + math.copysign(math.sqrt(disc), slope))
            if abs(best) > amp:
                best = math.copysign(amp, best)         # beyond the sweep: the next balance continues
            self.refinements.append(float(best))
            self.goal = [self._base[i] + best * v[i] for i in range(4)]
            self._mode += 1
            if self._mode == 4 and len(self.refinements) < 4 * p.sweep_passes:
                self._mode = 0
            self.phase = "balance"
            return None
        self._sweep_t += dt
        a = self._offset(self._sweep_t, amp, period)
        self.goal = [self._base[i] + a * v[i] for i in range(4)]
        self.setpoints = list(self.goal)
        return None

    @staticmethod
    def _offset(t: float, amp: float, period: float) -> float:
        """The triangle 0 -> +amp -> -amp -> 0 over ``period`` (m)."""
        x = min(max(t / period, 0.0), 1.0) * 4.0
        return amp * (x if x <= 1.0 else 2.0 - x if x <= 3.0 else x - 4.0)

    def progress(self, now_s: float) -> str:
        """What the procedure is doing, for the status (operator text)."""
        what = {"power": "enabling the drives", "reel": f"winding in until taut ({sum(self.taut)} of 4 taut)",
                "balance": "balancing the tensions", "settle": "settling", "final": "taking the zero",
                "sweep": f"refining: sweep {self._mode + 1} of 4",
                "measure": "measuring tensions"}.get(self.phase, self.phase)
        return f"tension homing: {what}, measurement {self.iterations}, {now_s - self.started_s:.1f} s"
