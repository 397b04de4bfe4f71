"""Process entry of the simulated drives: ``cdps-drive-sim`` (or ``python -m drivers.sim``).

    cdps-drive-sim --channel vcan0 [--config config/joint.yaml] [--truth FILE] [--interface socketcan]
                   [--profile FILE] [--fault "snap 2"]... [--log-level WARNING]

``--profile FILE``: a drive profile (drivers.sim.profile: fixed/limited PDO mapping, absent
0x60C2/0x60B2, boot delay, encoder offset) for every drive.

The joint the drives move is the configuration's (its keys the plant uses, read by the plant's
own loader :mod:`drivers.sim.truth`), overlaid by ``--truth FILE`` (a partial YAML with the
configuration's keys and units: only what differs from what the controller believes).

``--interface pair --channel FD`` uses an inherited Unix socket pair (drivers.pairbus) instead
of a CAN interface: the benchmark runs the drives in their own process that way.

Opens the bus (kernel receive filters for the frames the drives consume), powers the four
drives on (boot-up messages), runs them in a thread and prints ``READY nodes=1,2,3,4 ...``.
Then it reads fault commands on stdin, one per line (see :mod:`drivers.sim.faults`), e.g.
``inject snap 2``, ``inject heartbeat_stop 3``, ``clear``, ``status``, ``quit``, and answers
every line with ``OK <what was done>`` or ``ERROR <why>`` (``status`` first prints
``STATUS ...`` lines). End of stdin does not stop the sim; SIGTERM/SIGINT or ``quit`` do,
printing ``STOPPED ...``. Exit status: 0 stopped, 2 bad arguments/config, 3 bus unavailable.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cdps-drive-sim",
                                description="Simulated CiA 402 cable drives with the joint as their load.")
    p.add_argument("--channel", required=True, help="CAN channel, e.g. vcan0 (virtual: any name)")
    p.add_argument("--config", default=None, help="joint configuration (default: $CDPS_CONFIG, "
                   "else /etc/cdps/joint.yaml, else the packaged default)")
    p.add_argument("--truth", default=None, metavar="FILE",
                   help="the simulated joint's truth: a partial YAML with the configuration's keys "
                        "and units, overriding it (default: truth = configuration)")
    p.add_argument("--interface", default="socketcan", choices=("socketcan", "virtual", "pair"),
                   help="python-can interface (default socketcan; pair: the channel is an inherited "
                        "socket-pair file descriptor)")
    p.add_argument("--profile", default=None, metavar="FILE",
                   help="drive profile YAML (fixed/limited PDO mapping, absent objects, boot delay, ...)")
    p.add_argument("--fault", action="append", default=[], metavar="'FAULT NODE [VALUE]'",
                   help="fault active from the start, as after 'inject', e.g. --fault 'snap 2' (repeatable)")
    p.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    from controller.version import add_version_option
    add_version_option(p, "cdps-drive-sim")
    return p


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _fatal(line: str) -> None:
    """A start-up or bus error: the protocol line on stdout (for a supervisor reading it) and
    the same on stderr (for the person at the terminal)."""
    _say(line)
    sys.stderr.write(f"cdps-drive-sim: {line}\n")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr, format="sim %(levelname)s %(name)s: %(message)s")
    import can

    from controller.config_paths import find_config

    from .faults import CommandError, FaultSwitches
    from .network import SimNetwork, sim_can_filters
    from .truth import TruthError, load_truth, overlay_file

    try:
        truth = load_truth(str(find_config(args.config).path))
    except (TruthError, OSError) as exc:
        _fatal(f"ERROR config: {exc}")
        return 2
    if args.truth is not None:
        try:
            truth = overlay_file(truth, args.truth)
        except TruthError as exc:
            _fatal(f"ERROR truth: {exc}")
            return 2
    from .profile import ProfileError, load_profile
    try:
        profile = load_profile(args.profile) if args.profile else None
    except ProfileError as exc:
        _say(f"ERROR --profile: {exc}")
        return 2
    node_ids = truth.node_ids
    faults = FaultSwitches(node_ids)
    for spec in args.fault:
        try:
            faults.execute(f"inject {spec}")
        except CommandError as exc:
            _fatal(f"ERROR --fault {spec!r}: {exc}")
            return 2
    try:
        if args.interface == "pair":
            from drivers.pairbus import PairBus
            bus = PairBus(channel=args.channel, can_filters=sim_can_filters(node_ids))
        else:
            bus = can.Bus(interface=args.interface, channel=args.channel,
                          can_filters=sim_can_filters(node_ids) if args.interface == "socketcan" else None)
    except (OSError, can.CanError, ValueError) as exc:
        hint = (f"; create it with: ip link add dev {args.channel} type vcan && ip link set up {args.channel}"
                if args.interface == "socketcan" else "")
        _fatal(f"ERROR cannot open {args.interface} channel {args.channel!r}: {exc}{hint}")
        return 3
    net = SimNetwork(truth, bus, faults=faults, profile=profile)
    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def read_commands() -> None:
        for raw in sys.stdin:
            line = raw.strip()
            try:
                cmd_words = line.split("#", 1)[0].split()
                if not cmd_words:
                    continue
                if cmd_words[0].lower() == "status" and len(cmd_words) == 1:
                    for s in net.status_lines():
                        _say("STATUS " + s)
                    _say("OK " + faults.describe())
                    continue
                answer = faults.execute(line)
                _say(f"OK {answer}")
                if cmd_words[0].lower() == "quit":
                    stop.set()
                    return
            except CommandError as exc:
                _say(f"ERROR {exc}")

    net.start_thread()
    _say(f"READY nodes={','.join(map(str, node_ids))} channel={args.channel} interface={args.interface} "
         f"pid={os.getpid()} profile={profile.name if profile else 'default'} {faults.describe()}")
    if sys.stdin is not None and not sys.stdin.closed:
        threading.Thread(target=read_commands, name="sim-stdin", daemon=True).start()
    try:
        while not stop.wait(0.5):
            if not net.thread_running:       # the bus went away: nothing left to simulate
                _fatal(f"ERROR bus: {net.bus_error or 'the drives thread ended'}")
                break
    finally:
        net.stop_thread()
        bus.shutdown()
    _say(f"STOPPED rx={net.rx_frames} tx={net.tx_frames} suppressed={net.tx_suppressed} "
         f"tx_errors={net.tx_errors}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
