"""ROS 2 messages of the bridge: built from cdpsd's status, serialised as CDR, and commands
decoded and validated — all through rosbags (its ROS 2 Jazzy message definitions, its CDR
codec and its REP 2011 type hashes), never hand-packed bytes.

Units: SI throughout (rad, m, N, rad/s, m/s); stamps are wall-clock (UNIX epoch) times.
Joint order: ``roll``, ``pitch``, ``yaw``, ``lift`` (the names of the URDF's joints); cable order
``cable_1`` … ``cable_4`` (docs/model.md's numbering).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

__all__ = [
    "JOINT_NAMES", "CABLE_NAMES", "TYPES", "Messages", "CommandError", "TrajectoryPoint",
    "MAX_TRAJECTORY_POINTS",
]

JOINT_NAMES = ("roll", "pitch", "yaw", "lift")
CABLE_NAMES = ("cable_1", "cable_2", "cable_3", "cable_4")
MAX_TRAJECTORY_POINTS = 64

# topic role -> ROS 2 type
TYPES = {
    "joint_states": "sensor_msgs/msg/JointState",
    "cable_states": "sensor_msgs/msg/JointState",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "events": "std_msgs/msg/String",
    "joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "stop": "std_msgs/msg/Empty",
}

_POSE_KEYS = ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")


class CommandError(ValueError):
    """A command message refused before anything moves: code, field, message."""

    def __init__(self, code: str, field: str, message: str):
        super().__init__(message)
        self.code, self.field, self.message = code, field, message

    def to_dict(self) -> dict:
        return {"code": self.code, "field": self.field, "message": self.message}


@dataclass(frozen=True, slots=True)
class TrajectoryPoint:
    """One validated point: absolute targets (rad, m; None = not commanded), time from start (s)."""

    targets: Mapping[str, float]
    time_from_start_s: float


class Messages:
    """Builds, serialises and decodes the bridge's messages (one rosbags type store)."""

    def __init__(self, store: Stores = Stores.ROS2_JAZZY):
        self.ts = get_typestore(store)
        t = self.ts.types
        self._JS, self._H, self._T = t["sensor_msgs/msg/JointState"], t["std_msgs/msg/Header"], \
            t["builtin_interfaces/msg/Time"]
        self._DA, self._DS, self._KV = t["diagnostic_msgs/msg/DiagnosticArray"], \
            t["diagnostic_msgs/msg/DiagnosticStatus"], t["diagnostic_msgs/msg/KeyValue"]
        self._S = t["std_msgs/msg/String"]

    # ------------------------------------------------------------------ type facts
    def type_hash(self, ros_type: str) -> str:
        """The RIHS01 type hash (REP 2011: sha256 of the type description) of ``ros_type``."""
        return self.ts.hash_rihs01(ros_type)

    def msgdef(self, ros_type: str) -> str:
        """The concatenated .msg definition (with its dependencies), as MCAP's ros2msg wants."""
        return self.ts.generate_msgdef(ros_type, ros_version=2)[0]

    def serialize(self, msg: Any, ros_type: str) -> bytes:
        return bytes(self.ts.serialize_cdr(msg, ros_type))

    def deserialize(self, data: bytes, ros_type: str) -> Any:
        return self.ts.deserialize_cdr(data, ros_type)

    # ------------------------------------------------------------------ builders
    def stamp(self, wall_s: float) -> Any:
        sec = math.floor(wall_s)
        return self._T(sec=int(sec), nanosec=min(int(round((wall_s - sec) * 1e9)), 999_999_999))

    def header(self, wall_s: float, frame_id: str = "") -> Any:
        return self._H(stamp=self.stamp(wall_s), frame_id=frame_id)

    def joint_state(self, st: Mapping[str, Any], wall_s: float,
                    velocity: Sequence[float] | None = None) -> Any:
        """JointState of the four joints: measured position (planned while no measurement),
        planned velocity (rad/s, m/s), no effort."""
        pose = st.get("pose_measured") or st.get("pose_planned") or {}
        pos = np.array([_f(pose.get(k)) for k in _POSE_KEYS], dtype=np.float64)
        vel = np.array(list(velocity) if velocity is not None else [], dtype=np.float64)
        return self._JS(header=self.header(wall_s), name=list(JOINT_NAMES), position=pos,
                        velocity=vel, effort=np.array([], dtype=np.float64))

    def cable_state(self, st: Mapping[str, Any], wall_s: float) -> Any:
        """JointState of the four cables: position = planned cable length (m), effort =
        measured tension (N)."""
        lengths = [_f(x) for x in (st.get("lengths_planned_m") or [None] * 4)]
        tens = [_f(x) for x in (st.get("tensions_measured_n") or [None] * 4)]
        return self._JS(header=self.header(wall_s), name=list(CABLE_NAMES),
                        position=np.array(lengths, dtype=np.float64),
                        velocity=np.array([], dtype=np.float64),
                        effort=np.array(tens, dtype=np.float64))

    def _status(self, level: int, name: str, message: str, hw: str,
                values: Mapping[str, Any]) -> Any:
        kv = [self._KV(key=str(k), value=_text(v)) for k, v in values.items()]
        return self._DS(level=level, name=name, message=message[:1000], hardware_id=hw, values=kv)

    def diagnostics(self, st: Mapping[str, Any] | None, wall_s: float, *, bridge: Mapping[str, Any],
                    last_refusal: Mapping[str, Any] | None = None) -> Any:
        """DiagnosticArray: the controller (state, faults, cycle statistics), each drive, and
        the bridge itself (daemon link, last refused command)."""
        DS = self._DS
        out = []
        if st is None:
            out.append(self._status(int(DS.STALE), "cdps: controller", "no answer from cdpsd", "cdps_wrist",
                                    {"daemon": "unreachable"}))
        else:
            state = str(st.get("state"))
            af = st.get("active_fault") or None
            level = DS.ERROR if state == "FAULT" else DS.OK
            msg = f"{state}" + (f": {af.get('cause')}" if af else "")
            cyc = st.get("cycle") or {}
            vals: dict[str, Any] = {"state": state, "state_reason": st.get("state_reason", ""),
                                    "pretensioned": st.get("pretensioned"), "mode": st.get("mode", "")}
            if af:
                vals.update({f"active_fault.{k}": v for k, v in af.items()
                             if k in ("code", "cause", "class", "time_s")})
            vals["faults_recorded"] = len(st.get("faults") or [])
            vals.update({f"cycle.{k}": v for k, v in cyc.items()})
            out.append(self._status(int(level), "cdps: controller", msg, "cdps_wrist", vals))
            for d in st.get("drives") or []:
                ok = d.get("heartbeat_ok") and d.get("cia402_state") not in ("FAULT", "FAULT_REACTION_ACTIVE")
                lvl = DS.OK if ok else DS.ERROR
                out.append(self._status(int(lvl), f"cdps: drive {d.get('node_id')}",
                                        f"{d.get('cia402_state')}"
                                        + ("" if d.get("heartbeat_ok") else ", no heartbeat"),
                                        f"cia402_node_{d.get('node_id')}", d))
        bvals = dict(bridge)
        level = DS.OK
        message = "ok"
        if last_refusal is not None:
            level = DS.WARN
            message = f"refused {last_refusal.get('source', 'command')}: {last_refusal.get('message', '')}"
            bvals.update({f"last_refusal.{k}": v for k, v in last_refusal.items()})
        out.append(self._status(int(level), "cdps: ros bridge", message, "cdps_ros_bridge", bvals))
        return self._DA(header=self.header(wall_s), status=out)

    def event(self, payload: Mapping[str, Any]) -> Any:
        """std_msgs/String carrying one JSON object (an event: refusal, accepted move, stop)."""
        return self._S(data=json.dumps(dict(payload), separators=(",", ":"), default=str))

    # ------------------------------------------------------------------ commands
    def decode_trajectory(self, data: bytes) -> list[TrajectoryPoint]:
        """A CDR JointTrajectory -> validated points. Raises CommandError naming the field."""
        try:
            msg = self.ts.deserialize_cdr(bytes(data), TYPES["joint_trajectory"])
        except Exception as e:  # rosbags raises its SerdeError (and struct errors) on garbage
            raise CommandError("bad_payload", "payload",
                               f"payload: not a CDR trajectory_msgs/msg/JointTrajectory ({str(e)[:160]})") from None
        return validate_trajectory(list(msg.joint_names), [
            (list(map(float, p.positions)), p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
            for p in msg.points])

    def build_trajectory(self, joint_names: Sequence[str], points: Sequence[tuple[Sequence[float], float]]) -> bytes:
        """A CDR JointTrajectory (for tests and integrators' scripts)."""
        t = self.ts.types
        P, D = t["trajectory_msgs/msg/JointTrajectoryPoint"], t["builtin_interfaces/msg/Duration"]
        pts = []
        for pos, tfs in points:
            sec = math.floor(tfs)
            e = np.array([], dtype=np.float64)
            pts.append(P(positions=np.array(pos, dtype=np.float64), velocities=e, accelerations=e,
                         effort=e, time_from_start=D(sec=int(sec), nanosec=int(round((tfs - sec) * 1e9)))))
        msg = t[TYPES["joint_trajectory"]](header=self.header(0.0), joint_names=list(joint_names), points=pts)
        return self.serialize(msg, TYPES["joint_trajectory"])

    def decode_stop(self, data: bytes) -> None:
        try:
            self.ts.deserialize_cdr(bytes(data), TYPES["stop"])
        except Exception as e:
            raise CommandError("bad_payload", "payload",
                               f"payload: not a CDR std_msgs/msg/Empty ({str(e)[:160]})") from None


def validate_trajectory(names: Sequence[str], points: Sequence[tuple[Sequence[float], float]]) -> list[TrajectoryPoint]:
    """Joint names among roll/pitch/yaw/lift (each once), 1..64 points, one finite position per
    name, time_from_start non-decreasing. The limits themselves are cdpsd's to check."""
    if not names:
        raise CommandError("invalid", "joint_names", "joint_names: empty; expected some of "
                           + ", ".join(JOINT_NAMES))
    for i, n in enumerate(names):
        if n not in JOINT_NAMES:
            raise CommandError("invalid", f"joint_names[{i}]", f"joint_names[{i}]: unknown joint {n[:64]!r}; "
                               f"this wrist has {', '.join(JOINT_NAMES)}")
    if len(set(names)) != len(names):
        raise CommandError("invalid", "joint_names", "joint_names: a joint is named twice")
    if not 1 <= len(points) <= MAX_TRAJECTORY_POINTS:
        raise CommandError("invalid", "points", f"points: {len(points)} points; expected 1..{MAX_TRAJECTORY_POINTS}")
    out = []
    last_t = -math.inf
    for j, (pos, tfs) in enumerate(points):
        if len(pos) != len(names):
            raise CommandError("invalid", f"points[{j}].positions",
                               f"points[{j}].positions: {len(pos)} values for {len(names)} joint names")
        for k, x in enumerate(pos):
            if not math.isfinite(x):
                raise CommandError("invalid", f"points[{j}].positions[{k}]",
                                   f"points[{j}].positions[{k}] ({names[k]}): not a finite number")
        if not math.isfinite(tfs) or tfs < 0 or tfs < last_t:
            raise CommandError("invalid", f"points[{j}].time_from_start",
                               f"points[{j}].time_from_start: {tfs:g} s; expected >= 0 and non-decreasing")
        last_t = tfs
        out.append(TrajectoryPoint({n: float(x) for n, x in zip(names, pos)}, float(tfs)))
    return out


def _f(x: Any) -> float:
    """A status number; the API sends an unknown (non-finite) value as null -> NaN here."""
    return math.nan if x is None else float(x)


def _text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, default=str, separators=(",", ":"))
    return str(v)
