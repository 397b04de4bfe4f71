"""The status snapshot the loop publishes (replaced by reference; readers never lock)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.control.states import FaultRecord

__all__ = ["Status", "CycleStats", "pose_dict", "drives_status"]


def pose_dict(p: Sequence[float] | None) -> dict | None:
    """A pose (rad, rad, rad, m) as the API's dict, or None."""
    if p is None:
        return None
    return {"roll_rad": float(p[0]), "pitch_rad": float(p[1]), "yaw_rad": float(p[2]),
            "lift_m": float(p[3])}


@dataclass(frozen=True, slots=True)
class CycleStats:
    """Cycle figures over the last cycles kept (s)."""

    rate_hz: float
    count: int
    misses_total: int
    consecutive_misses: int
    lateness_p99_s: float
    compute_p99_s: float
    compute_max_s: float
    realtime: str


@dataclass(frozen=True, slots=True)
class Status:
    """A snapshot published by the loop (replaced by reference; read without locks)."""

    state: str
    state_reason: str
    pretensioned: bool
    time_s: float
    pose_planned: tuple
    pose_measured: tuple | None
    tensions_planned_n: tuple
    tensions_measured_n: tuple
    lengths_planned_m: tuple
    rest_lengths_cmd_m: tuple
    move: dict
    faults: tuple
    active_fault: FaultRecord | None
    drives: tuple
    cycle: CycleStats
    trims_m: tuple = (0.0, 0.0, 0.0, 0.0)
    velocity_planned: tuple = (0.0, 0.0, 0.0, 0.0)  # rad/s, rad/s, rad/s, m/s (chart order)
    rest_lengths_measured_m: tuple = (math.nan,) * 4  # from the drives' positions, same cycle as the tensions
    homing: dict | None = None      # {homed, how, running[, progress]} (runtime.homing_ops)
    plausibility: dict | None = None  # runtime.plausible.PlausibilityChecks.status()

    def to_dict(self) -> dict:
        return {
            "state": self.state, "state_reason": self.state_reason,
            "pretensioned": self.pretensioned, "time_s": self.time_s,
            "pose_planned": pose_dict(self.pose_planned),
            "pose_measured": pose_dict(self.pose_measured),
            "tensions_planned_n": [float(x) for x in self.tensions_planned_n],
            "tensions_measured_n": [float(x) for x in self.tensions_measured_n],
            "lengths_planned_m": [float(x) for x in self.lengths_planned_m],
            "rest_lengths_cmd_m": [float(x) for x in self.rest_lengths_cmd_m],
            "trims_m": [float(x) for x in self.trims_m],
            "velocity_planned": [float(x) for x in self.velocity_planned],
            "rest_lengths_measured_m": [None if x != x else float(x) for x in self.rest_lengths_measured_m],
            "plausibility": None if self.plausibility is None else dict(self.plausibility),
            "move": dict(self.move),
            "faults": [f.to_dict() for f in self.faults],
            "active_fault": None if self.active_fault is None else self.active_fault.to_dict(),
            "drives": [dict(d) for d in self.drives],
            "cycle": {k: getattr(self.cycle, k) for k in CycleStats.__slots__},
            "homing": dict(self.homing or {}),
        }


def drives_status(drives) -> tuple:
    """One dict per drive from the drive set's feedback (empty when it has none)."""
    try:
        fb = drives.feedback
    except AttributeError:
        return ()
    return tuple({"node_id": f.node_id, "cable": f.cable, "cia402_state": f.state,
                  "heartbeat_ok": f.heartbeat_ok, "missed_tpdo_total": f.missed_total,
                  "garbage_frames": f.garbage_frames,
                  "torque_ff": getattr(f, "torque_ff", True), "drive_limits": getattr(f, "drive_limits", False),
                  "nmt_state": getattr(f, "nmt_state", "unknown"), "homing_mode": getattr(f, "homing_mode", False),
                  "emcy": f.last_emcy.text() if f.last_emcy is not None else None} for f in fb)
