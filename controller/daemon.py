"""cdpsd: the daemon. Wires configuration, bus, drives, the control loop and the socket API.

``cdpsd --sim`` embeds the four simulated drives on an in-process python-can virtual bus (no
hardware); ``cdpsd --config F`` drives the real SocketCAN bus of F. The daemon always comes up
DISABLED (drives powered off, nothing moves until enable/pretension). SIGTERM/SIGINT: stop any
motion, disable the drives, close the bus, remove the socket, exit 0.

Threads: the loop ("cdps-loop", controller.runtime.loop), the API server ("cdps-api", one thread for
every client), and the main thread, which only waits for signals.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from controller.service import api
from controller.config import Config, ConfigError, load_config
from controller.service.server import ApiServer, ServerError

__all__ = ["main", "run", "ControllerDispatcher", "build_parser", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE"]

log = logging.getLogger("cdpsd")

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


# ----------------------------------------------------------------------------- dispatch
class _LoopPending:
    """A command submitted to the loop's queue; the API thread polls it (never blocks)."""

    __slots__ = ("reply", "rid", "deadline_s", "cmd", "on_ok")

    def __init__(self, reply: Any, rid: Any, deadline_s: float, cmd: str, on_ok=None):
        self.reply, self.rid, self.deadline_s, self.cmd = reply, rid, deadline_s, cmd
        self.on_ok = on_ok  # data dict -> result dict (e.g. record: path -> token)

    def abandon(self) -> bool:
        """The API's deadline passed: answer the loop's reply ourselves so that a move not yet
        started is dropped by the loop, never started after the client was told 'timeout'."""
        return self.reply.abandon(f"{self.cmd} abandoned: the controller did not answer in time")

    def poll(self) -> dict | None:
        if not self.reply.done():
            return None
        res = self.reply.wait(0)
        if res is None:
            return None
        if res.ok:
            data = dict(res.data or {})
            return api.ok_reply(self.rid, self.on_ok(data) if self.on_ok else data)
        text = str(res.error or f"{self.cmd} refused")
        code = "busy" if "queue full" in text else "refused"
        return api.error_reply(self.rid, code, text, None, data=dict(res.data or {}))


class ControllerDispatcher:
    """Validated API requests -> the Controller: status/faults/info read the published
    snapshot (lock-free); everything else goes through the loop's bounded command queue."""

    SPOOL_KEEP = 4            # recordings kept in the spool at most
    SPOOL_MAX_AGE_S = 600.0   # an unfetched recording is removed after this long

    def __init__(self, ctl: Any, cfg: Config, *, sim_mode: bool, sim_faults: tuple[str, ...] = (),
                 spool_dir: str | os.PathLike | None = None, clock=time.monotonic):
        from controller.control import commands as C  # the core's command dataclasses
        self._C = C
        self.ctl, self.cfg, self.sim_mode = ctl, cfg, sim_mode
        self.schema = api.build_schema(cfg.limits, sim_faults=sim_faults,
                                       telemetry_max_s=cfg.telemetry.ring_s)
        self._clock = clock
        self.spool_dir = Path(spool_dir) if spool_dir is not None else None
        self._record_seq = 0
        self.shutting_down = False
        self._status_snap: Any = None
        self._status_json = b""
        self._prefix_null = api.encode_reply(api.ok_reply(None, None))[:-len(b"null}\n")]
        ist = cfg.interlocks
        power_s = 4 * cfg.drives.state_timeout_s + 5.0
        self._deadline_s = {"enable": power_s, "disable": power_s, "reset": power_s,
                            "pretension": ist.pretension_timeout_s + power_s + 5.0,
                            "move": 10.0, "stop": 5.0, "record": 30.0,
                            "sim_inject": 5.0, "sim_clear": 5.0}

    def _info(self) -> dict:
        cfg = self.cfg
        lim = cfg.limits
        return {
            "protocol": api.PROTOCOL_VERSION, "daemon": "cdpsd", "pid": os.getpid(),
            "mode": "sim" if self.sim_mode else "real", "config": cfg.source,
            "rate_hz": cfg.control.rate_hz,
            "bus": {"interface": cfg.bus.interface, "channel": cfg.bus.channel},
            "cables": [c.name for c in cfg.joint.cables],
            "nodes": [d.node_id for d in cfg.drives.nodes],
            "pretension_n": cfg.joint.pretension_n,
            "limits": {"tension_floor_n": lim.tension_floor_n, "tension_ceiling_n": lim.tension_ceiling_n,
                       "max_tilt_rad": lim.max_tilt_rad, "yaw_rad": [lim.yaw_min_rad, lim.yaw_max_rad],
                       "lift_m": [lim.lift_min_m, lim.lift_max_m]},
            "commands": sorted(self.schema),
        }

    def _status(self) -> dict:
        d = self.ctl.status().to_dict()
        d["mode"] = "sim" if self.sim_mode else "real"
        return d

    def _status_line(self, rid: Any) -> bytes:
        """The status reply, its result encoded once per published snapshot (the loop
        publishes at control.status_rate; a poll storm costs only the envelope)."""
        snap = self.ctl.status()
        if snap is not self._status_snap:
            d = snap.to_dict()
            d["mode"] = "sim" if self.sim_mode else "real"
            self._status_json = api.encode_reply(api.ok_reply(None, d))[len(self._prefix_null):]
            self._status_snap = snap
        head = api.encode_reply(api.ok_reply(rid, None))
        # '{"v":1,"id":<rid>,"ok":true,"result":' + cached result + '}\n'
        return head[:-len(b"null}\n")] + self._status_json

    def handle(self, r: api.Request) -> dict | _LoopPending:
        cmd, a = r.cmd, r.args
        if cmd == "info":
            return api.ok_reply(r.id, self._info())
        if cmd == "status":
            return self._status_line(r.id)
        if cmd == "faults":
            faults = list(self.ctl.faults())[-a["limit"]:]
            return api.ok_reply(r.id, {"faults": [f if isinstance(f, dict) else _as_dict(f) for f in faults]})
        if cmd == "fetch":
            return self._fetch(r)
        if self.shutting_down:
            return api.error_reply(r.id, "shutting_down", "cdpsd is shutting down (SIGTERM); no new commands")
        if self._deadline_s.get(cmd) is None:
            return api.error_reply(r.id, "invalid", f"cmd: {cmd} is not served by this daemon", "cmd")
        if cmd.startswith("sim_") and not self.sim_mode:
            return api.error_reply(r.id, "unavailable",
                                   "sim commands need cdpsd --sim; this daemon drives real hardware")
        C = self._C
        if cmd == "enable":
            c = C.Enable()
        elif cmd == "disable":
            c = C.Disable()
        elif cmd == "pretension":
            c = C.Pretension()
        elif cmd == "stop":
            c = C.Stop()
        elif cmd == "reset":
            c = C.Reset()
        elif cmd == "move":
            c = C.Move(roll_rad=a.get("roll_rad"), pitch_rad=a.get("pitch_rad"), yaw_rad=a.get("yaw_rad"),
                       lift_m=a.get("lift_m"), relative=a["relative"], speed=a["speed"])
        elif cmd == "record":
            if self.spool_dir is None:
                return api.error_reply(r.id, "unavailable", "this daemon has no spool directory for recordings")
            self._spool_cleanup()
            self._record_seq += 1
            token = f"record-{os.getpid()}-{self._record_seq}.csv"
            c = C.Record(seconds=a["seconds"], path=str(self.spool_dir / token))
            on_ok = lambda data, _t=token: self._recorded(_t, data)  # noqa: E731
            return _LoopPending(self.ctl.submit(c), r.id, self._clock() + self._deadline_s[cmd], cmd, on_ok)
        elif cmd == "sim_inject":
            c = C.SimInject(fault=a["fault"], drive=a.get("drive"), value=a.get("value"))
        elif cmd == "sim_clear":
            c = C.SimClear(fault=a.get("fault"), drive=a.get("drive"))
        else:  # pragma: no cover - schema and this table are kept in step
            return api.error_reply(r.id, "invalid", f"cmd: {cmd} not implemented", "cmd")
        reply = self.ctl.submit(c)
        return _LoopPending(reply, r.id, self._clock() + self._deadline_s[cmd], cmd)


    # ------------------------------------------------------------------ recordings
    def _recorded(self, token: str, data: dict) -> dict:
        path = self.spool_dir / token  # type: ignore[operator]
        try:
            size = path.stat().st_size
        except OSError:
            size = None
        return {"token": token, "rows": data.get("rows"), "bytes": size}

    def _spool_cleanup(self) -> None:
        assert self.spool_dir is not None
        try:
            files = sorted((p for p in self.spool_dir.iterdir() if api.TOKEN_RE.match(p.name)),
                           key=lambda p: p.stat().st_mtime)
        except OSError:
            return
        now = time.time()
        for i, p in enumerate(files):
            try:
                if i < len(files) - (self.SPOOL_KEEP - 1) or now - p.stat().st_mtime > self.SPOOL_MAX_AGE_S:
                    p.unlink()
            except OSError:
                pass

    def _fetch(self, r: api.Request) -> dict:
        """One chunk of a spooled recording, read on the API thread (small, bounded reads).
        Bytes travel as a latin-1 string so that any byte round-trips exactly."""
        a = r.args
        if self.spool_dir is None:
            return api.error_reply(r.id, "unavailable", "this daemon has no spool directory for recordings")
        path = self.spool_dir / a["token"]
        try:
            with open(path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                f.seek(a["offset"])
                chunk = f.read(a["length"])
        except FileNotFoundError:
            return api.error_reply(r.id, "refused", f"args.token: no recording {a['token']!r} (fetched "
                                   f"completely already, or expired after {self.SPOOL_MAX_AGE_S:g} s)", "args.token")
        except OSError as e:
            return api.error_reply(r.id, "refused", f"recording {a['token']}: {e.strerror}")
        nxt = a["offset"] + len(chunk)
        eof = nxt >= size
        if eof:
            try:
                path.unlink()
            except OSError:
                pass
        return api.ok_reply(r.id, {"data": chunk.decode("latin-1"), "offset": a["offset"], "next_offset": nxt,
                                   "size": size, "eof": eof})


def _as_dict(x: Any) -> dict:
    if hasattr(x, "to_dict"):
        return x.to_dict()
    if hasattr(x, "_asdict"):
        return x._asdict()
    from dataclasses import asdict, is_dataclass
    if is_dataclass(x):
        return asdict(x)
    return {"cause": str(x)}


# ----------------------------------------------------------------------------- wiring
def sim_config(cfg: Config, channel: str | None = None) -> Config:
    """The configuration with the bus forced to an in-process virtual bus (cdpsd --sim)."""
    ch = channel or f"cdps-sim-{os.getpid()}"
    return replace(cfg, bus=replace(cfg.bus, interface="virtual", channel=ch))


class _SimHandle:
    """The embedded simulator: a SimNetwork on its own virtual-bus endpoint (stepped by the loop)."""

    def __init__(self, cfg: Config, truth):
        import can
        from drivers.sim.network import SimNetwork, sim_can_filters
        self.bus = can.Bus(interface="virtual", channel=cfg.bus.channel,
                           can_filters=sim_can_filters(truth.node_ids), receive_own_messages=False)
        self.network = SimNetwork(truth, self.bus)

    def close(self) -> None:
        try:
            self.network.stop_thread()
        finally:
            self.bus.shutdown()


def build_sim(cfg: Config, truth=None) -> tuple[_SimHandle, tuple[str, ...]]:
    """The four simulated drives on cfg.bus (virtual), their joint ``truth`` (default: the
    configuration's): (handle, fault names of the simulator)."""
    from drivers.sim.faults import FAULT_NAMES

    from .sim_truth import truth_from_config
    return _SimHandle(cfg, truth if truth is not None else truth_from_config(cfg)), tuple(FAULT_NAMES)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cdpsd", description="CDPS wrist joint controller daemon.")
    ap.add_argument("--sim", action="store_true",
                    help="embed four simulated drives on an in-process virtual CAN bus (no hardware)")
    ap.add_argument("--config", metavar="FILE", help="configuration file (default config/joint.yaml)")
    ap.add_argument("--truth", metavar="FILE", help="with --sim: the simulated joint's truth, a partial "
                    "YAML with the configuration's keys and units (default: truth = configuration)")
    ap.add_argument("--socket", metavar="PATH", help="API socket (default: daemon.socket of the "
                    f"configuration, else {api.default_socket_path()})")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return ap


class _Stop:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def __call__(self, signum, frame) -> None:
        self.signal = signum
        self.event.set()


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the daemon, then end the process at once with its exit code (after
    the orderly shutdown; a loop thread that did not end must not keep the process alive,
    and interpreter teardown with the workers' extension objects is skipped)."""
    rc = run(argv)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
    os._exit(rc)


def run(argv: list[str] | None = None) -> int:
    """The daemon's body (returns its exit code)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.log_level != "DEBUG":  # canopen logs every SDO transfer at INFO
        logging.getLogger("canopen").setLevel(logging.WARNING)
    try:
        cfg = load_config(args.config)
    except ConfigError as e:
        log.error("bad configuration %s: %s", args.config or "config/joint.yaml", e)
        return EXIT_USAGE
    truth = None
    if args.truth is not None and not args.sim:
        log.error("--truth %s: needs --sim (it describes the simulated joint)", args.truth)
        return EXIT_USAGE
    if args.sim:
        cfg = sim_config(cfg)
        from drivers.sim.truth import TruthError

        from .sim_truth import truth_from_config
        try:
            truth = truth_from_config(cfg, args.truth)
        except TruthError as e:
            log.error("bad truth file %s: %s", args.truth, e)
            return EXIT_USAGE
    elif cfg.bus.interface == "virtual":
        log.warning("bus.interface is 'virtual' without --sim: nothing will answer on %s", cfg.bus.channel)
    # the loop thread must get the GIL back quickly from the API thread
    sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))

    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    sock_path = api.resolve_socket_path(args.socket, cfg.daemon.socket_path)
    sim = None
    sim_faults: tuple[str, ...] = ()
    try:
        from controller.runtime.loop import Controller
        from drivers.base import DriveError
        from drivers.cia402 import Cia402Master
    except ImportError as e:  # pragma: no cover - incomplete installation
        log.error("cannot import the controller/drivers: %s", e)
        return EXIT_FAILED

    server: ApiServer | None = None
    ctl = None
    drives = None
    loop_died = False
    try:
        # 1. the socket first: a second daemon must fail before it touches the bus
        class _Starting:  # answers until the controller exists (not served before start())
            schema = api.build_schema(cfg.limits)

            def handle(self, r):  # pragma: no cover - the server starts after wiring
                return api.error_reply(r.id, "unavailable", "cdpsd is starting; retry in a moment")

        rt = cfg.control.realtime.sched_fifo_priority
        server = ApiServer(sock_path, _Starting(), max_clients=cfg.daemon.max_clients,
                           max_message_bytes=cfg.daemon.max_message_bytes, group=cfg.daemon.group,
                           rt_priority=max(1, rt // 8) if rt else 0)  # below the loop: no GIL inversion
        server.bind()
        # 2. drives (and the simulator)
        if args.sim:
            sim, sim_faults = build_sim(cfg, truth)
        drives = Cia402Master(cfg.drives, cfg.bus, 1.0 / cfg.control.rate_hz)
        # 3. the loop, then the API
        ctl = Controller(cfg, drives, sim=sim.network if sim is not None else None)
        server.dispatcher = ControllerDispatcher(ctl, cfg, sim_mode=args.sim, sim_faults=sim_faults,
                                                 spool_dir=_spool_dir(sock_path))
        ctl.start()
        server.start()
        log.info("cdpsd %s: API on %s (mode 0660%s), %g Hz", "--sim" if args.sim else "real",
                 sock_path, f", group {cfg.daemon.group}" if cfg.daemon.group else "", cfg.control.rate_hz)
        state = "CONNECTING"
        end = time.monotonic() + cfg.drives.boot_timeout_s * 4 + 10.0
        while not stop.event.is_set() and time.monotonic() < end and state not in ("DISABLED", "FAULT"):
            state = ctl.wait_state({"DISABLED", "FAULT"}, 0.2)
        if state == "FAULT":
            af = ctl.status().to_dict().get("active_fault") or {}
            log.error("start-up fault: %s (the daemon keeps serving; `cdpsctl status`)", af.get("cause"))
        elif state == "DISABLED":
            log.info("state DISABLED: drives connected, powered off; `cdpsctl pretension` to start")
        # 4. wait for a signal (or the loop thread dying)
        loop_thread = getattr(ctl, "_thread", None)
        while not stop.event.wait(0.5):
            if loop_thread is not None and not loop_thread.is_alive():
                log.error("the control loop thread ended unexpectedly; shutting down")
                loop_died = True
                break
    except (ServerError, DriveError, ConfigError) as e:
        log.error("%s", e)
        _cleanup(server, ctl, drives, sim)
        return EXIT_FAILED
    except Exception:
        log.exception("cdpsd failed")
        _cleanup(server, ctl, drives, sim)
        return EXIT_FAILED
    log.info("signal %s: stopping motion, disabling the drives",
             signal.Signals(stop.signal).name if stop.signal else "none")
    ok = _cleanup(server, ctl, drives, sim)
    log.info("cdpsd stopped%s", "" if ok else " (the loop did not end in time)")
    return EXIT_OK if ok and not loop_died else EXIT_FAILED


def _spool_dir(sock_path: Path) -> Path | None:
    """<socket dir>/spool (0700): recordings wait here until cdpsctl fetches them."""
    d = Path(sock_path).parent / "spool"
    try:
        d.mkdir(mode=0o700, exist_ok=True)
        for p in d.iterdir():  # leftovers of a previous run
            if api.TOKEN_RE.match(p.name) or p.name.endswith(".part"):
                p.unlink()
    except OSError as e:
        log.warning("no spool directory %s (%s): `record` unavailable", d, e.strerror)
        return None
    return d


def _cleanup(server, ctl, drives, sim) -> bool:
    ok = True
    d = getattr(server, "dispatcher", None) if server is not None else None
    if isinstance(d, ControllerDispatcher):
        d.shutting_down = True
    if ctl is not None:
        try:
            ok = bool(ctl.shutdown(timeout_s=5.0))
        except Exception:
            log.exception("controller shutdown failed")
            ok = False
    elif drives is not None:
        try:
            drives.close()
        except Exception:
            log.exception("drives close failed")
    if sim is not None and hasattr(sim, "close"):
        try:
            sim.close()
        except Exception:
            log.exception("simulator close failed")
    if server is not None:
        server.close()
    return ok


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
