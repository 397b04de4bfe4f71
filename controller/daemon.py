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

from controller.config import Config, ConfigError, load_config_from, master_settings
from controller.service import api, sdnotify
from controller.service.codes import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from controller.service.dispatcher import ControllerDispatcher
from controller.service.server import ApiServer, ServerError
from controller.version import add_version_option

__all__ = ["main", "run", "build_parser", "build_sim", "sim_config", "homing_setup", "telemetry_writers"]

log = logging.getLogger("cdpsd")


# ----------------------------------------------------------------------------- wiring
# cdpsd --sim on an ordinary desktop (no SCHED_FIFO, no mlockall, other programs running): the
# embedded drives are stepped by the loop, so a late cycle delays the simulation but does not
# harm it. The stepped plant also runs inside the loop's cycle (several internal steps per
# period), so on a slow or loaded desktop every cycle can be late for seconds: deadline misses
# are then counted and reported in the status, not a fault (0 = off). The other bounds tolerate
# the scheduling stalls of a loaded desktop (up to ~1 s) while still catching a loop that stops
# (SIM_DESKTOP_MAX_STALL_S); the configuration's (hardware) values stay as they are unless they
# are already looser. --sim-strict-timing keeps the configured values.
SIM_TIMING = {"deadline_miss_limit": 0,            # counted, not a fault
              "drive_consumer_timeout_s": 2.0,     # drives: master heartbeat silent this long
              "drive_heartbeat_timeout_s": 1.0,    # master: a drive heartbeat this late
              "tpdo_timeout_cycles": 250}          # consecutive missing TPDOs (0.5 s at 500 Hz)
# Without real-time scheduling a desktop's scheduler can hold the loop thread for hundreds of ms;
# the simulated drives wait with it (they are stepped by the loop), so a long gap is harmless
# there. With SCHED_FIFO granted the configured control.max_stall stays in force.
SIM_DESKTOP_MAX_STALL_S = 2.0


def realtime_grantable(cfg: Config) -> bool:
    """Whether the configured SCHED_FIFO priority can be had by this process (root, or an
    RLIMIT_RTPRIO that allows it); decided before the loop thread applies it."""
    prio = cfg.control.realtime.sched_fifo_priority
    if prio <= 0:
        return False
    if os.geteuid() == 0:
        return True
    import resource
    soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return soft == resource.RLIM_INFINITY or soft >= prio


def sim_config(cfg: Config, channel: str | None = None, *, desktop_timing: bool = True) -> Config:
    """The configuration with the bus forced to an in-process virtual bus (cdpsd --sim) and,
    with ``desktop_timing``, the timing bounds of SIM_TIMING (a desktop without real-time
    privileges must not fault by itself; without SCHED_FIFO also SIM_DESKTOP_MAX_STALL_S)."""
    ch = channel or f"cdps-sim-{os.getpid()}"
    cfg = replace(cfg, bus=replace(cfg.bus, interface="virtual", channel=ch))
    if not desktop_timing:
        return cfg
    t = SIM_TIMING
    stall = cfg.control.max_stall_s if realtime_grantable(cfg) else max(cfg.control.max_stall_s,
                                                                          SIM_DESKTOP_MAX_STALL_S)
    return replace(
        cfg,
        control=replace(cfg.control, deadline_miss_limit=t["deadline_miss_limit"], max_stall_s=stall),
        drives=replace(cfg.drives,
                       drive_consumer_timeout_s=max(cfg.drives.drive_consumer_timeout_s, t["drive_consumer_timeout_s"]),
                       drive_heartbeat_timeout_s=max(cfg.drives.drive_heartbeat_timeout_s,
                                                     t["drive_heartbeat_timeout_s"])),
        interlocks=replace(cfg.interlocks, tpdo_timeout_cycles=max(cfg.interlocks.tpdo_timeout_cycles,
                                                                   t["tpdo_timeout_cycles"])))


def sim_timing_text(cfg: Config) -> str:
    """The timing bounds in force, for the start-up log."""
    n = cfg.control.deadline_miss_limit
    return (f"control.deadline_miss_limit {f'{n} cycles' if n else 'off (misses counted)'}, "
            f"control.max_stall {cfg.control.max_stall_s * 1e3:g} ms, "
            f"drives.drive_consumer_timeout {cfg.drives.drive_consumer_timeout_s * 1e3:g} ms, "
            f"drives.drive_heartbeat_timeout {cfg.drives.drive_heartbeat_timeout_s * 1e3:g} ms, "
            f"interlocks.tpdo_timeout_cycles {cfg.interlocks.tpdo_timeout_cycles} cycles")


def check_socket_dir(path: Path, default: Path) -> str | None:
    """Why cdpsd may not create ``path``'s directory (None: it exists, or it is the default
    runtime directory, the one directory cdpsd creates)."""
    parent = Path(path).parent
    if parent.is_dir() or parent == Path(default).parent:
        return None
    return (f"--socket/daemon.socket {path}: directory {parent} does not exist (cdpsd creates only its "
            f"runtime directory {Path(default).parent}); create it first or choose another path")


class _SimHandle:
    """The embedded simulator: a SimNetwork on its own virtual-bus endpoint (stepped by the
    drive set, drivers.sim.stepped)."""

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


def homing_setup(cfg: Config, sim_truth=None):
    """cdpsd's homing (runtime.homing_ops.HomingSetup): real drives need homing, kept in the
    homing file (unless homing.trust_zero_length). The embedded simulator's drives have absolute
    encoders whose count 0 is the configured zero_length: trusted, unless a truth file (--truth)
    moves that zero."""
    from controller.homing_file import sim_path
    from controller.runtime.homing_ops import HomingSetup
    path = None if cfg.homing.file is None else Path(cfg.homing.file)
    if sim_truth is None:
        return HomingSetup(path, "homing.trust_zero_length: absolute encoders zeroed at drives.units.zero_length"
                           if cfg.homing.trust_zero_length else None)
    same = all(abs(t.zero_length_m - d.zero_length_m) < 1e-9 for t, d in zip(sim_truth.drives, cfg.drives.nodes))
    return HomingSetup(None if path is None else sim_path(path), "simulated drives: absolute encoders zeroed "
                       "at drives.units.zero_length" if same else None)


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
    ap.add_argument("--config", metavar="FILE", help="configuration file (default: $CDPS_CONFIG, "
                    "else /etc/cdps/joint.yaml, else the packaged default)")
    ap.add_argument("--truth", metavar="FILE", help="with --sim: the simulated joint's truth, a partial "
                    "YAML with the configuration's keys and units (default: truth = configuration)")
    ap.add_argument("--check-config", nargs="?", const="", metavar="FILE",
                    help="validate FILE (default: as --config) and print it resolved, then exit 0 (2: refused)")
    ap.add_argument("--channel", metavar="IFACE", help="CAN interface, overriding bus.channel (cdpsd@IFACE.service)")
    add_version_option(ap, "cdpsd", protocol=api.PROTOCOL_VERSION)
    ap.add_argument("--socket", metavar="PATH", help="API socket (default: $CDPS_SOCKET, else daemon.socket of "
                    f"the configuration, else {api.default_socket_path()}); its directory must exist unless it is "
                    f"that default's")
    ap.add_argument("--sim-strict-timing", action="store_true",
                    help="with --sim: keep the configuration's (hardware) timing bounds instead of the desktop "
                         "ones (deadline misses, heartbeat and TPDO timeouts)")
    ap.add_argument("--ros", action="store_true",
                    help="publish on ROS 2 over Zenoh (the ros.* settings, enabled; README 'Use from ROS 2')")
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
    if args.check_config is not None:
        from controller.check_config import check_config
        return check_config(args.check_config or args.config)
    try:
        cfg = load_config_from(args.config)
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        return EXIT_USAGE
    log.info("configuration %s (%s)", cfg.source, cfg.origin)
    try:
        cfg = _calibrated(cfg)
    except ConfigError as e:
        log.error("calibration refused: %s (cdpsctl calibrate --revert removes it)", e)
        return EXIT_USAGE
    if args.channel:
        cfg = replace(cfg, bus=replace(cfg.bus, channel=args.channel))
    truth = None
    if args.truth is not None and not args.sim:
        log.error("--truth %s: needs --sim (it describes the simulated joint)", args.truth)
        return EXIT_USAGE
    if args.sim:
        cfg = sim_config(cfg, desktop_timing=not args.sim_strict_timing)
        log.info("--sim timing bounds%s: %s", " (configuration's, --sim-strict-timing)" if args.sim_strict_timing
                 else " for a desktop without real-time privileges", sim_timing_text(cfg))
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
    why = check_socket_dir(sock_path, api.default_socket_path({k: v for k, v in os.environ.items()
                                                              if k != "CDPS_SOCKET"}))
    if why is not None:
        log.error("%s", why)
        return EXIT_USAGE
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
    ros_bridge = None  # the ROS 2 bridge's process (--ros / ros.enabled)
    ctl = None
    drives = None
    loop_died = False
    watchdog = None
    try:
        # 1. the socket first: a second daemon must fail before it touches the bus
        class _Starting:  # answers until the controller exists (not served before start())
            schema = api.build_schema(cfg.limits)

            def handle(self, r):  # pragma: no cover - the server starts after wiring
                return api.error_reply(r.id, "unavailable", "cdpsd is starting; retry in a moment")

        rt = cfg.control.realtime.sched_fifo_priority
        server = ApiServer(sock_path, _Starting(), max_clients=cfg.daemon.max_clients,
                           idle_timeout_s=cfg.daemon.idle_timeout_s,
                           max_message_bytes=cfg.daemon.max_message_bytes, group=cfg.daemon.group,
                           rt_priority=max(1, rt // 8) if rt else 0)  # below the loop: no GIL inversion
        server.bind()
        # 2. drives (and the simulator)
        if args.sim:
            sim, sim_faults = build_sim(cfg, truth)
        drives = Cia402Master(master_settings(cfg), 1.0 / cfg.control.rate_hz)
        set_drive_limits(drives, cfg)
        if sim is not None:  # the loop steps the simulated drives through the DriveSet port
            from drivers.sim.stepped import SteppedDrives
            drives = SteppedDrives(drives, sim.network)
        # 3. the loop, then the API
        ctl = Controller(cfg, drives, homing=homing_setup(cfg, truth if args.sim else None),
                         writers=telemetry_writers(cfg))
        server.dispatcher = ControllerDispatcher(ctl, cfg, sim=sim.network.faults if sim is not None else None,
                                                 sim_faults=sim_faults, spool_dir=_spool_dir(sock_path),
                                                 sim_truth=sim.network.truth_status if sim is not None else None)
        ctl.start()
        server.start()
        if args.ros or cfg.ros.enabled:
            from controller.service.ros.launch import start_bridge
            ros_bridge = start_bridge(args.config, sock_path, args.log_level,
                                      tuple(cfg.control.realtime.cpus))
        log.info("cdpsd %s: API on %s (mode 0660%s), %g Hz", "--sim" if args.sim else "real",
                 sock_path, f", group {cfg.daemon.group}" if cfg.daemon.group else "", cfg.control.rate_hz)
        state = "CONNECTING"
        end = time.monotonic() + cfg.drives.boot_timeout_s * 4 + 10.0
        while not stop.event.is_set() and time.monotonic() < end and state not in ("DISABLED", "FAULT"):
            state = ctl.wait_state({"DISABLED", "FAULT"}, 0.2)
        _say_realtime(ctl, args.sim)
        if state == "FAULT":
            af = ctl.status().to_dict().get("active_fault") or {}
            log.error("start-up fault: %s (the daemon keeps serving: `cdpsctl status`, `faults`; `cdpsctl reset` "
                      "retries the start-up)", af.get("cause"))
        elif state == "DISABLED":
            log.info("state DISABLED: drives connected, powered off; %s", "`cdpsctl pretension` to start" if ctl.homed
                     else f"{ctl.homed_how}: `cdpsctl home --fixture` (joint pinned at home) or `cdpsctl home`")
            watchdog = sdnotify.ready(lambda: ctl.ring.count)  # systemd: READY=1, loop-fed WatchdogSec
        notified = state == "DISABLED"
        # 4. wait for a signal (or the loop thread dying)
        while not stop.event.wait(0.5):
            if not ctl.alive():
                log.error("the control loop thread ended unexpectedly; shutting down")
                loop_died = True
                break
            if not notified and ctl.state.value == "DISABLED":   # a reset after a start-up fault
                log.info("state DISABLED: drives connected after a reset")
                watchdog, notified = sdnotify.ready(lambda: ctl.ring.count), True
    except (ServerError, DriveError, ConfigError) as e:
        log.error("%s", e)
        _stop_ros(ros_bridge)
        _cleanup(server, ctl, drives, sim)
        return EXIT_FAILED
    except Exception:
        log.exception("cdpsd failed")
        _stop_ros(ros_bridge)
        _cleanup(server, ctl, drives, sim)
        return EXIT_FAILED
    log.info("signal %s: stopping motion, disabling the drives",
             signal.Signals(stop.signal).name if stop.signal else "none")
    _stop_ros(ros_bridge)
    sdnotify.stopping(watchdog)
    ok = _cleanup(server, ctl, drives, sim)
    log.info("cdpsd stopped%s", "" if ok else " (the loop did not end in time)")
    return EXIT_OK if ok and not loop_died else EXIT_FAILED


def set_drive_limits(master, cfg: Config):
    """Defence in depth: the workspace's rest-length range per cable (plus trims) and the tension
    ceiling, given to the master before start-up, which writes them as 0x607D / 0x6072 and reads
    them back (controller.control.drive_limits). Returns the DriveLimits."""
    from controller.config import model_from_joint
    from controller.control.drive_limits import limits_of_config
    lim = limits_of_config(model_from_joint(cfg.joint), cfg)
    master.set_drive_limits(lim.rest_ranges_m, lim.max_tension_n)
    log.info("drive limits: rest lengths %s mm, max tension %g N (0x607D, 0x6072)",
             ", ".join(f"{lo * 1e3:.1f}..{hi * 1e3:.1f}" for lo, hi in lim.rest_ranges_m), lim.max_tension_n)
    return lim


def _say_realtime(ctl, sim: bool) -> None:
    """Say at start which real-time settings the loop did not get, and what that means."""
    text = str(getattr(ctl, "realtime_text", "") or "")
    if "not permitted" not in text and "no real-time" not in text:
        return
    if sim:
        log.warning("real time: %s. The loop's timing now depends on this computer's load; --sim uses "
                    "desktop timing bounds so that it does not fault by itself (--sim-strict-timing: the "
                    "hardware ones). Grant CAP_SYS_NICE and CAP_IPC_LOCK (the systemd unit does) for real drives.",
                    text)
    else:
        log.warning("real time: %s. With real drives late cycles fault the joint "
                    "(control.deadline_miss_limit); grant CAP_SYS_NICE and CAP_IPC_LOCK (config/cdpsd@.service "
                    "does) or run on a quiet, isolated CPU.", text)


def _calibrated(cfg: Config) -> Config:
    """The configuration with its calibration file applied (controller.calibration_file)."""
    from controller.calibration_file import load_applied
    out = load_applied(cfg)
    a = out.calibration.applied
    if a is not None:
        log.info("calibration %s (%s) applied", a["file"], a.get("date"))
    return out


def telemetry_writers(cfg: Config) -> dict:
    """The post-mortem writers the loop gets beyond CSV: telemetry.postmortem_format mcap writes
    ROS 2 schemas with the writer of `cdpsctl record --format mcap` (the runtime may not import
    the service layer, so the composition root hands it over; imported only when configured)."""
    if cfg.telemetry.postmortem_format == "mcap":
        from controller.service.ros.mcap_io import SnapshotWriter
        return {"mcap": SnapshotWriter()}
    return {}


def _stop_ros(p) -> None:
    if p is not None:
        from controller.service.ros.launch import stop_bridge
        stop_bridge(p)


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
