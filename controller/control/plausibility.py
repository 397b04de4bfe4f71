"""Plausibility of the measured tensions: checks that can trip where the FK residual cannot.

- ``TorqueSignCheck`` (start-up): a cable cannot push, so a drive whose measured tension reads
  below -limits.tension_floor for ``samples`` consecutive fresh readings has its torque sign
  against the configuration (``direction`` / ``torque_polarity``, drivers.pdo.DriveScale.wire_sign)
  and is refused naming the cable and the reading; a reading above +tension_floor confirms the
  sign of that cable, which is then no longer judged. Drives that report no torque (disabled
  with a brake) stay undecided until they do.
- ``TensionPlausibility`` (at rest): with 4 cables and 4 DOF any length error becomes a pose
  error at zero FK residual; the statics of the measured pose predict the tensions, so a
  measured excess (the mean over a window of cycles at rest) beyond interlocks.plausibility_warn
  is a warning and beyond interlocks.plausibility_fault a fault. The same sign on every cable
  means a zero (homing) or spring error; one cable alone, a tension reading or a cable length.

Pure: plain numbers in, a state and a Violation out. SI: N, m, rad.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from controller.control.interlocks import Violation
from controller.model.friction import drum_from_span
from controller.model.joint import JointModel
from controller.model.statics import StaticsSolver

__all__ = ["TorqueSignCheck", "TensionPlausibility", "PLAUSIBILITY_STATES"]

PLAUSIBILITY_STATES = ("inactive", "ok", "warning", "fault")


class TorqueSignCheck:
    """Per cable: undecided -> confirmed (a taut reading) or a ``torque_polarity`` violation."""

    def __init__(self, floor_n: float, names: Sequence[str], node_ids: Sequence[int],
                 signs: Sequence[str], samples: int = 5) -> None:
        """signs: per cable the configured sign, for the message (e.g. "direction -1, torque_polarity 1")."""
        self.floor_n = floor_n
        self.names, self.node_ids, self.signs = tuple(names), tuple(node_ids), tuple(signs)
        self.samples = samples
        self.reset()

    def reset(self) -> None:
        """Judge again from the next reading (a new connection)."""
        self.confirmed = [False] * 4
        self._neg = [0] * 4
        self._pos = [0] * 4

    @property
    def done(self) -> bool:
        return all(self.confirmed)

    def step(self, tensions_n: Sequence[float], fresh: Sequence[bool]) -> Violation | None:
        """One cycle's readings; ``fresh[i]``: drive i's TPDO of this cycle arrived."""
        for i in range(4):
            if self.confirmed[i] or not fresh[i]:
                continue
            t = tensions_n[i]
            if t < -self.floor_n:
                self._neg[i] += 1
                self._pos[i] = 0
                if self._neg[i] >= self.samples:
                    return Violation(
                        "torque_polarity",
                        f"cable {self.names[i]} reads {t:.1f} N: torque polarity? A cable cannot push; drive "
                        f"node {self.node_ids[i]} ({self.signs[i]}) reports its torque with the other sign. "
                        f"Check drives.nodes[{i}].direction and torque_polarity (docs/commissioning.md)",
                        cable=i, drive=self.node_ids[i], value=t, limit=-self.floor_n)
            elif t > self.floor_n:
                self._pos[i] += 1
                self._neg[i] = 0
                if self._pos[i] >= self.samples:
                    self.confirmed[i] = True
            else:
                self._neg[i] = self._pos[i] = 0
        return None


class TensionPlausibility:
    """Measured tensions against the statics of the measured pose, judged over windows at rest."""

    def __init__(self, model: JointModel, warn_n: float, fault_n: float, window: int,
                 names: Sequence[str]) -> None:
        self.solver = StaticsSolver(model)
        self.warn_n, self.fault_n = warn_n, fault_n
        self.window = max(1, window)
        self.names = tuple(names)
        self.state = "inactive"
        self.excess_n: tuple = (math.nan,) * 4   # the last window's mean excess (N)
        self._key = ""                           # the bound the last warning or fault named
        self._sum = [0.0] * 4
        self._n = 0

    def pause(self) -> None:
        """Not at rest (moving, pretensioning, not taut): the running window is dropped."""
        self._sum = [0.0] * 4
        self._n = 0
        self._key = ""
        if self.state != "fault":
            self.state = "inactive"

    def clear(self) -> None:
        """A fault reset: judged afresh."""
        self.pause()
        self.state = "inactive"
        self.excess_n = (math.nan,) * 4

    def step(self, pose: Sequence[float], tensions_n: Sequence[float],
             warn_only: bool = False, mu_beta: Sequence[float] | None = None) -> tuple[str, Violation | None]:
        """One cycle at rest: (the state after it, a warning or fault Violation when it changes).
        ``warn_only`` (a calibration session is open): an excess beyond the fault bound is a
        warning that names that bound, never a fault. ``mu_beta``: hole friction x wrap angle per
        cable: the excess is what lies beyond the readings' capstan band."""
        s = self.solver
        s.solve(pose)
        for i in range(4):
            e = tensions_n[i] - s.tensions_n[i]
            if mu_beta is not None:
                # at rest a drum reading lies anywhere in the capstan band T e^(+-mu beta) around
                # the span tension T (controller.model.friction): only what lies beyond it counts
                e -= min(max(e, drum_from_span(s.tensions_n[i], -1, 1.0, mu_beta[i]) - s.tensions_n[i]),
                         drum_from_span(s.tensions_n[i], 1, 1.0, mu_beta[i]) - s.tensions_n[i])
            self._sum[i] += e
        self._n += 1
        if self._n < self.window:
            return self.state, None
        ex = tuple(x / self._n for x in self._sum)
        self._sum = [0.0] * 4
        self._n = 0
        self.excess_n = ex
        worst = max(range(4), key=lambda i: abs(ex[i]) if ex[i] == ex[i] else math.inf)
        mag = abs(ex[worst]) if ex[worst] == ex[worst] else math.inf
        new = "fault" if mag > self.fault_n else ("warning" if mag > self.warn_n else "ok")
        key, bound = ("plausibility_fault", self.fault_n) if new == "fault" else ("plausibility_warn", self.warn_n)
        if new == "fault" and warn_only:
            new = "warning"    # a calibration session: the excess is expected, and reported
        if self.state == "fault":
            return "fault", None
        changed = (new != self.state or key != self._key) and new in ("warning", "fault")
        self.state, self._key = new, key
        if not changed:
            return new, None
        return new, Violation("implausible_tensions", self._message(ex, worst, key, bound, warn_only),
                              cable=worst, value=ex[worst], limit=bound)

    def _message(self, ex: Sequence[float], worst: int, key: str, bound: float, warn_only: bool = False) -> str:
        each = ", ".join(f"{x:+.2f}" for x in ex)
        if all(x > 0 for x in ex) or all(x < 0 for x in ex):
            why = (f"the same sign on every cable (mean {sum(ex) / 4:+.2f} N): a zero (homing) or spring "
                   f"error? re-home the drives, or check joint.spring")
        else:
            why = f"cable {self.names[worst]} most: its tension reading (bias) or its length?"
        during = ("; a calibration session is open: a warning, not a fault"
                  if warn_only and key == "plausibility_fault" else "")
        return (f"measured tensions minus the statics of the measured pose: {each} N, |{ex[worst]:+.2f}| N "
                f"beyond interlocks.{key} {bound:g} N; {why}{during}")
