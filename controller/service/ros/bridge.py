"""cdps-ros-bridge: cdpsd's state and commands on a ROS 2 graph over Zenoh.

A separate process (``cdpsd --ros`` starts it; ``cdps-ros-bridge`` runs it alone) that is a
client of cdpsd's socket API like cdpsctl: it never runs inside the control loop's process, so
it cannot touch the loop's timing, and every command it sends gets the daemon's validation,
refusals and ownership rules.

Publishes (``ns`` = ros.namespace): ``<ns>/joint_states`` and ``<ns>/cable_states``
(sensor_msgs/msg/JointState) at ros.rate, ``/diagnostics`` (diagnostic_msgs/msg/DiagnosticArray)
at ros.diagnostics_rate (1 Hz by default) and at once on every state change or refusal,
``<ns>/events`` (std_msgs/msg/String, one JSON object per event). Subscribes
``<ns>/joint_trajectory`` (trajectory_msgs/msg/JointTrajectory: each point becomes a ``move`` to
its absolute targets, the next point once the joint has stopped; a new trajectory or a stop
preempts the rest) and ``<ns>/stop`` (std_msgs/msg/Empty).

Threads: the publisher loop (main), the command executor, and Zenoh's own callback threads
(decode and validate only; they never block on the daemon).
"""

from __future__ import annotations

import argparse
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from controller.service import api
from controller.service.client import Client, ClientError, CommandFailed

from .keys import fully_qualified
from .messages import TYPES, CommandError, Messages, TrajectoryPoint
from .transport import Endpoint, ZenohTransport

__all__ = ["RosBridge", "main", "build_parser"]

log = logging.getLogger("cdps.ros")

RECONNECT_S = 0.5
_API_FIELD = {"roll": "roll_rad", "pitch": "pitch_rad", "yaw": "yaw_rad", "lift": "lift_m"}
_MOVE_WAIT_EXTRA_S = 5.0


class RosBridge:
    """The bridge: ``start()`` opens Zenoh and the threads, ``run(stop_event)`` publishes until
    the event is set, ``close()`` undeclares everything."""

    def __init__(self, ros: Any, socket_path: str | os.PathLike, *, wall: Callable[[], float] = time.time,
                 clock: Callable[[], float] = time.monotonic):
        self.ros, self.socket_path = ros, str(socket_path)
        self._wall, self._clock = wall, clock
        self.msgs = Messages()
        ns = ros.namespace
        mk = lambda role, name: Endpoint(role, fully_qualified(ns, name), TYPES[role],  # noqa: E731
                                         self.msgs.type_hash(TYPES[role]))
        self.endpoints = {
            "joint_states": mk("joint_states", "joint_states"),
            "cable_states": mk("cable_states", "cable_states"),
            "diagnostics": mk("diagnostics", "/diagnostics"),
            "events": mk("events", "events"),
            "joint_trajectory": mk("joint_trajectory", "joint_trajectory"),
            "stop": mk("stop", "stop"),
        }
        self.transport: ZenohTransport | None = None
        self.keys: dict[str, str] = {}
        self._cmds: queue.Queue = queue.Queue(maxsize=8)
        self._preempt = threading.Event()
        self._stop = threading.Event()
        self._exec_thread: threading.Thread | None = None
        self._last_refusal: dict | None = None
        self._diag_due = threading.Event()
        self._st: dict | None = None
        self._prev_pose: tuple | None = None
        self.counters = {"published": 0, "status_errors": 0, "commands": 0, "refused": 0}

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> RosBridge:
        r = self.ros
        self.transport = ZenohTransport(mode=r.mode, domain_id=r.domain_id, namespace=r.namespace,
                                        listen=tuple(r.endpoints), connect=tuple(r.connect))
        for role in ("joint_states", "cable_states", "diagnostics", "events"):
            self.keys[role] = self.transport.advertise(self.endpoints[role])
        self.keys["joint_trajectory"] = self.transport.subscribe(self.endpoints["joint_trajectory"],
                                                                 self._on_trajectory)
        self.keys["stop"] = self.transport.subscribe(self.endpoints["stop"], self._on_stop)
        self._exec_thread = threading.Thread(target=self._executor, name="cdps-ros-exec", daemon=True)
        self._exec_thread.start()
        log.info("ROS 2 bridge (%s, domain %d, namespace %s) listening on %s%s; joint_states on %s",
                 r.mode, r.domain_id, r.namespace, ", ".join(r.endpoints),
                 f", connecting to {', '.join(r.connect)}" if r.connect else "", self.keys["joint_states"])
        return self

    def close(self) -> None:
        self._stop.set()
        self._preempt.set()
        if self._exec_thread is not None:
            self._exec_thread.join(2.0)
        if self.transport is not None:
            self.transport.close()

    # ------------------------------------------------------------------ publishing
    def run(self, stop: threading.Event, parent_pid: int | None = None) -> None:
        """Publish at ros.rate until ``stop`` is set (or the parent process is gone)."""
        period = 1.0 / self.ros.rate_hz
        diag_period = 1.0 / self.ros.diagnostics_rate_hz
        client = Client(self.socket_path, timeout_s=2.0)
        next_t = self._clock()
        next_diag = next_t
        last_state = None
        while not stop.is_set() and not self._stop.is_set():
            if parent_pid is not None and os.getppid() != parent_pid:
                log.warning("cdpsd (pid %d) is gone: the bridge stops", parent_pid)
                break
            st = self._status(client)
            wall = self._wall()
            if st is not None:
                try:
                    self._publish_states(st, wall)
                except Exception:  # one odd snapshot must not end the bridge
                    log.exception("publishing the joint states failed")
                if st.get("state") != last_state:
                    self._diag_due.set()
                    last_state = st.get("state")
            elif last_state is not None:
                last_state = None
                self._diag_due.set()
            now = self._clock()
            if now >= next_diag or self._diag_due.is_set():
                self._diag_due.clear()
                self._publish_diagnostics(st, wall)
                if now >= next_diag:  # on schedule (a change in between does not shift it); no bursts
                    next_diag = next_diag + diag_period if next_diag + diag_period > now else now + diag_period
            next_t += period
            delay = next_t - self._clock()
            if delay < -period:  # fell behind (daemon slow or gone): do not burst to catch up
                next_t = self._clock()
                delay = 0.0
            stop.wait(max(0.0, delay if st is not None else max(delay, RECONNECT_S)))
        client.close()

    def _status(self, client: Client) -> dict | None:
        try:
            st = client.call("status")
        except ClientError as e:
            if self._st is not None or self.counters["status_errors"] == 0:
                log.warning("cdpsd not answering (%s); retrying every %.1f s", e, RECONNECT_S)
            self.counters["status_errors"] += 1
            client.close()
            self._st = None
            return None
        self._st = st
        return st

    def _velocity(self, st: dict) -> list[float]:
        """Planned velocity (rad/s, m/s): the status' own when it has it, else the difference
        of successive planned poses."""
        v = st.get("velocity_planned")
        if v is not None:
            return [float(x) for x in (v.values() if isinstance(v, dict) else v)]
        pose = st.get("pose_planned") or {}
        cur = (float(st.get("time_s", 0.0)),) + tuple(float(pose.get(k, 0.0)) for k in
                                                      ("roll_rad", "pitch_rad", "yaw_rad", "lift_m"))
        prev, self._prev_pose = self._prev_pose, cur
        if prev is None or cur[0] <= prev[0]:
            return [0.0] * 4
        dt = cur[0] - prev[0]
        return [(c - p) / dt for c, p in zip(cur[1:], prev[1:])]

    def _publish_states(self, st: dict, wall: float) -> None:
        m, t = self.msgs, self.transport
        assert t is not None
        t.publish("joint_states", m.serialize(m.joint_state(st, wall, self._velocity(st)), TYPES["joint_states"]))
        t.publish("cable_states", m.serialize(m.cable_state(st, wall), TYPES["cable_states"]))
        self.counters["published"] += 1

    def _publish_diagnostics(self, st: dict | None, wall: float) -> None:
        m = self.msgs
        bridge = {"mode": self.ros.mode, "domain_id": self.ros.domain_id, "namespace": self.ros.namespace,
                  "daemon": "connected" if st is not None else "unreachable", **self.counters}
        msg = m.diagnostics(st, wall, bridge=bridge, last_refusal=self._last_refusal)
        self.transport.publish("diagnostics", m.serialize(msg, TYPES["diagnostics"]))  # type: ignore[union-attr]

    def _event(self, payload: dict) -> None:
        payload = {"time": self._wall(), **payload}
        self.transport.publish("events", self.msgs.serialize(self.msgs.event(payload), TYPES["events"]))  # type: ignore[union-attr]

    def _refuse(self, source: str, code: str, field: str | None, message: str, **extra: Any) -> None:
        """A refused command: on <ns>/events at once and on /diagnostics (now and until the
        next accepted command)."""
        self.counters["refused"] += 1
        rec = {"event": "refused", "source": source, "code": code, "field": field, "message": message, **extra}
        log.warning("refused %s: %s", source, message)
        self._last_refusal = rec
        try:
            self._event(rec)
            self._publish_diagnostics(self._st, self._wall())
        except Exception:
            log.exception("publishing a refusal failed")

    # ------------------------------------------------------------------ commands
    def _check_key(self, role: str, key: str) -> bool:
        """rmw_zenoh mode: the sample's key must carry this topic's type and hash."""
        if self.ros.mode != "rmw_zenoh":
            return True
        want = self.transport.data_key(self.endpoints[role])  # type: ignore[union-attr]
        if key == want:
            return True
        self._refuse(role, "wrong_type", "key", f"{self.endpoints[role].fq_name}: sample on {key[:200]!r}; "
                     f"expected type {TYPES[role]} with hash {self.endpoints[role].type_hash} ({want})")
        return False

    def _on_trajectory(self, key: str, payload: bytes) -> None:
        if not self._check_key("joint_trajectory", key):
            return
        try:
            points = self.msgs.decode_trajectory(payload)
        except CommandError as e:
            self._refuse("joint_trajectory", e.code, e.field, e.message)
            return
        self._submit(("trajectory", points))

    def _on_stop(self, key: str, payload: bytes) -> None:
        if not self._check_key("stop", key):
            return
        try:
            self.msgs.decode_stop(payload)
        except CommandError as e:
            self._refuse("stop", e.code, e.field, e.message)
            return
        self._submit(("stop", None))

    def _submit(self, cmd: tuple) -> None:
        self._preempt.set()  # a new command ends the rest of the running trajectory
        try:
            self._cmds.put_nowait(cmd)
        except queue.Full:
            self._refuse(cmd[0], "busy", None, "the bridge's command queue is full; command dropped")

    def _executor(self) -> None:
        client = Client(self.socket_path, timeout_s=15.0)
        while not self._stop.is_set():
            try:
                kind, body = self._cmds.get(timeout=0.2)
            except queue.Empty:
                continue
            if self._cmds.qsize() and kind != "stop":
                continue  # a newer command is queued: this one is already preempted
            self._preempt.clear()
            self.counters["commands"] += 1
            try:
                if kind == "stop":
                    client.call("stop")
                    self._last_refusal = None
                    self._event({"event": "stopped", "source": "stop"})
                else:
                    self._run_trajectory(client, body)
            except CommandFailed as e:
                self._refuse(kind if kind == "stop" else "joint_trajectory", e.code, e.field, e.message)
            except ClientError as e:
                client.close()
                self._refuse(kind if kind == "stop" else "joint_trajectory", "unavailable", None,
                             f"cdpsd did not take the command: {e}")
            except Exception:
                log.exception("command %s failed", kind)
        client.close()

    def _run_trajectory(self, client: Client, points: list[TrajectoryPoint]) -> None:
        for j, p in enumerate(points):
            if self._preempt.is_set() or self._stop.is_set():
                self._event({"event": "preempted", "source": "joint_trajectory", "point": j})
                return
            args = {_API_FIELD[n]: x for n, x in p.targets.items()}
            try:
                res = client.call("move", args)
            except CommandFailed as e:
                self._refuse("joint_trajectory", e.code, e.field, f"points[{j}]: {e.message}", point=j)
                return
            self._last_refusal = None
            self._event({"event": "move", "source": "joint_trajectory", "point": j, "targets": args,
                         "move_id": res.get("move_id"), "duration_s": res.get("duration_s")})
            if j + 1 < len(points):
                self._wait_stopped(client, float(res.get("duration_s") or 0.0))

    def _wait_stopped(self, client: Client, duration_s: float) -> None:
        """Wait (bounded) until the joint is no longer MOVING, or a preemption."""
        end = self._clock() + duration_s + _MOVE_WAIT_EXTRA_S
        while self._clock() < end and not self._preempt.is_set():
            if client.call("status").get("state") != "MOVING":
                return
            self._preempt.wait(0.02)


# ----------------------------------------------------------------------------- process
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cdps-ros-bridge",
                                 description="cdpsd on a ROS 2 graph over Zenoh (rmw_zenoh or zenoh-bridge-ros2dds).")
    ap.add_argument("--config", metavar="FILE", help="configuration (its ros.* and daemon.socket)")
    ap.add_argument("--socket", metavar="PATH", help="cdpsd's API socket")
    ap.add_argument("--endpoint", action="append", metavar="EP",
                    help="Zenoh listen endpoint (repeatable; overrides ros.endpoints)")
    ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint to dial (overrides ros.connect)")
    ap.add_argument("--mode", choices=("rmw_zenoh", "ros2dds"), help="key layout (overrides ros.mode)")
    ap.add_argument("--parent-pid", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return ap


def main(argv: list[str] | None = None) -> int:
    from controller.config import ConfigError, load_config

    from .config import check_endpoint, is_loopback_endpoint
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg = load_config(args.config)
        ros = cfg.ros
        if args.endpoint:
            ros = replace(ros, endpoints=tuple(check_endpoint("--endpoint", e, ConfigError) for e in args.endpoint))
        if args.connect:
            ros = replace(ros, connect=tuple(check_endpoint("--connect", e, ConfigError) for e in args.connect))
        if args.mode:
            ros = replace(ros, mode=args.mode)
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        return 2
    for e in ros.endpoints:
        if not is_loopback_endpoint(e):
            log.warning("listening on %s: beyond loopback, as configured", e)
    sock = api.resolve_socket_path(args.socket, cfg.daemon.socket_path, client=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        bridge = RosBridge(ros, sock).start()
    except Exception as e:  # Zenoh refuses e.g. an endpoint already in use
        log.error("cannot start the ROS 2 bridge on %s: %s", ", ".join(ros.endpoints), e)
        return 1
    try:
        bridge.run(stop, parent_pid=args.parent_pid)
    finally:
        bridge.close()
    log.info("ROS 2 bridge stopped")
    return 0


def _entry() -> None:
    """Console entry: run, then end the process at once (Zenoh's threads must not keep it)."""
    rc = main()
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":  # pragma: no cover
    _entry()
