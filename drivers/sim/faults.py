"""Fault switches of the simulated drives, switchable at run time (tests, the sim's stdin).

Per drive (node id):

- ``heartbeat_stop``  the drive stops producing its heartbeat (everything else keeps working)
- ``emcy [code]``     one shot: the drive signals a fault: EMCY ``code`` (default 0x2310,
                      continuous over-current) and goes to Fault (a fault reset clears it)
- ``snap``            its cable snaps: tension 0 (see :mod:`drivers.sim.plant`)
- ``spike [N]``       a tension spike of N newtons (default 100) added to its torque actual
- ``stall``           its motor stalls (position frozen): following error, then Fault
- ``tpdo_stop``       the drive stops sending its TPDOs (heartbeat, EMCY and SDO go on)
- ``garbage``         on every SYNC the drive also sends a malformed frame on one of its own
                      COB-IDs (TPDO, EMCY, heartbeat, SDO response in turn)

For the whole bus:

- ``silent``          the sim sends nothing at all (it still receives and runs)

Commands (one per line): ``inject <fault> <node|all> [value]``, ``inject silent``,
``clear`` (everything), ``clear <node>`` (every fault of that drive),
``clear <fault> [<node|all>]``, ``status``, ``help``, ``quit``.
:func:`parse_command` turns a line into a :class:`Command`, refusing bad input with a message
naming the field and the allowed values; :meth:`FaultSwitches.apply` applies it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

__all__ = ["DRIVE_FAULTS", "BUS_FAULTS", "FAULT_NAMES", "DriveFaults", "FaultSwitches",
           "Command", "CommandError", "parse_command", "DEFAULT_EMCY_CODE", "DEFAULT_SPIKE_N"]

DRIVE_FAULTS = ("heartbeat_stop", "emcy", "snap", "spike", "stall", "tpdo_stop", "garbage", "reboot")
BUS_FAULTS = ("silent",)
FAULT_NAMES = DRIVE_FAULTS + BUS_FAULTS
DEFAULT_EMCY_CODE = 0x2310
DEFAULT_SPIKE_N = 100.0
MAX_SPIKE_N = 10000.0


@dataclass(slots=True)
class DriveFaults:
    """The switches of one drive. ``emcy_pending`` is a one-shot request (code or None), as is
    ``reboot_pending`` (the drive power-cycles: boot-up frame, Pre-operational, and a profile
    that loses the zero restarts its counter)."""

    heartbeat_stop: bool = False
    snap: bool = False
    spike_n: float = 0.0
    stall: bool = False
    tpdo_stop: bool = False
    garbage: bool = False
    emcy_pending: int | None = None
    reboot_pending: bool = False

    def reset(self) -> None:
        self.heartbeat_stop = self.snap = self.stall = self.garbage = self.tpdo_stop = self.reboot_pending = False
        self.spike_n = 0.0
        self.emcy_pending = None

    def active(self) -> list[str]:
        out = [n for n in ("heartbeat_stop", "snap", "stall", "tpdo_stop", "garbage") if getattr(self, n)]
        if self.spike_n:
            out.append(f"spike={self.spike_n:g}N")
        if self.emcy_pending is not None:
            out.append(f"emcy=0x{self.emcy_pending:04X}(pending)")
        if self.reboot_pending:
            out.append("reboot(pending)")
        return out


class CommandError(ValueError):
    """A fault command that cannot be applied (the message says what is allowed)."""


@dataclass(frozen=True, slots=True)
class Command:
    verb: str                        # inject | clear | status | help | quit
    fault: str | None = None
    nodes: tuple[int, ...] = ()
    value: float | None = None


def _nodes(token: str, node_ids: tuple[int, ...]) -> tuple[int, ...]:
    if token == "all":
        return node_ids
    try:
        n = int(token, 0)
    except ValueError:
        n = -1
    if n not in node_ids:
        raise CommandError(f"node must be one of {','.join(map(str, node_ids))} or 'all', got {token!r}")
    return (n,)


def parse_command(line: str, node_ids: tuple[int, ...]) -> Command | None:
    """Parse one command line (None for a blank line or a # comment)."""
    words = line.split("#", 1)[0].split()
    if not words:
        return None
    verb = words[0].lower()
    args = words[1:]
    if verb in ("status", "help", "quit"):
        if args:
            raise CommandError(f"'{verb}' takes no arguments, got {' '.join(args)!r}")
        return Command(verb)
    if verb not in ("inject", "clear"):
        raise CommandError(f"command must be inject, clear, status, help or quit, got {verb!r}")
    if verb == "clear" and not args:
        return Command("clear")
    if not args:
        raise CommandError(f"'inject' needs a fault: one of {', '.join(FAULT_NAMES)}")
    fault = args[0].lower()
    if verb == "clear" and fault not in FAULT_NAMES and len(args) == 1:
        try:  # "clear <node|all>": every fault of those drives
            return Command("clear", None, _nodes(args[0], node_ids))
        except CommandError:
            raise CommandError(f"'clear' takes nothing, a fault ({', '.join(FAULT_NAMES)}) or a node "
                               f"({','.join(map(str, node_ids))} or 'all'), got {args[0]!r}") from None
    if fault not in FAULT_NAMES:
        raise CommandError(f"fault must be one of {', '.join(FAULT_NAMES)}, got {args[0]!r}")
    if fault in BUS_FAULTS:
        if len(args) != 1:
            raise CommandError(f"'{verb} {fault}' takes no node (it is the whole bus)")
        return Command(verb, fault)
    if verb == "clear":
        if len(args) > 2:
            raise CommandError(f"'clear {fault}' takes at most a node, got {' '.join(args[1:])!r}")
        nodes = _nodes(args[1], node_ids) if len(args) == 2 else node_ids
        return Command(verb, fault, nodes)
    if len(args) < 2:
        raise CommandError(f"'inject {fault}' needs a node: one of {','.join(map(str, node_ids))} or 'all'")
    nodes = _nodes(args[1], node_ids)
    value = None
    if fault in ("emcy", "spike"):
        if len(args) > 3:
            raise CommandError(f"'inject {fault}' takes a node and one value, got {' '.join(args[1:])!r}")
        if len(args) == 3:
            if fault == "emcy":
                try:
                    value = float(int(args[2], 0))
                except ValueError:
                    value = -1.0
                if not 0 < value <= 0xFFFF:
                    raise CommandError(f"emcy code must be an integer in 0x0001..0xFFFF, got {args[2]!r}")
            else:
                try:
                    value = float(args[2])
                except ValueError:
                    value = float("nan")
                if not -MAX_SPIKE_N <= value <= MAX_SPIKE_N:
                    raise CommandError(f"spike must be a number of newtons in [-{MAX_SPIKE_N:g}, "
                                       f"{MAX_SPIKE_N:g}], got {args[2]!r}")
    elif len(args) > 2:
        raise CommandError(f"'inject {fault}' takes only a node, got {' '.join(args[1:])!r}")
    return Command(verb, fault, nodes, value)


@dataclass
class FaultSwitches:
    """All switches of a simulated bus. Thread-safe: the command thread writes, the sim reads."""

    node_ids: tuple[int, ...]
    silent: bool = False
    drives: dict[int, DriveFaults] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        for n in self.node_ids:
            self.drives.setdefault(n, DriveFaults())

    def drive(self, node_id: int) -> DriveFaults:
        return self.drives[node_id]

    # convenience for tests
    def inject(self, fault: str, node: int | str | None = None, value: float | None = None) -> str:
        if node is None and fault in DRIVE_FAULTS:
            node = "all"  # no drive given: every drive
        parts = ["inject", fault] + ([str(node)] if node is not None else []) + \
                ([repr(value) if fault == "spike" else str(int(value))] if value is not None else [])
        return self.execute(" ".join(parts))

    def clear(self, fault: str | None = None, node: int | str | None = None) -> str:
        parts = ["clear"] + ([fault] if fault else []) + ([str(node)] if node is not None else [])
        return self.execute(" ".join(parts))

    def execute(self, line: str) -> str:
        """Parse and apply one command line; returns the answer text. Raises CommandError."""
        cmd = parse_command(line, self.node_ids)
        if cmd is None:
            return ""
        return self.apply(cmd)

    def apply(self, cmd: Command) -> str:
        with self.lock:
            if cmd.verb == "status":
                return self.describe()
            if cmd.verb == "help":
                return ("commands: inject <" + "|".join(DRIVE_FAULTS) + "> <node|all> [value]; "
                        "inject silent; clear [<fault> [<node|all>]]; status; quit")
            if cmd.verb == "quit":
                return "bye"
            on = cmd.verb == "inject"
            if cmd.fault is None and cmd.nodes:  # clear every fault of these drives
                for n in cmd.nodes:
                    self.drives[n].reset()
                return f"cleared all faults of nodes={','.join(map(str, cmd.nodes))}"
            if cmd.fault is None:  # clear everything
                self.silent = False
                for n in self.node_ids:
                    self.drives[n].reset()  # in place: slaves hold references
                return "cleared all faults"
            if cmd.fault == "silent":
                self.silent = on
                return f"{cmd.verb} silent"
            for n in cmd.nodes:
                d = self.drives[n]
                if cmd.fault == "spike":
                    d.spike_n = (DEFAULT_SPIKE_N if cmd.value is None else cmd.value) if on else 0.0
                elif cmd.fault == "emcy":
                    d.emcy_pending = (DEFAULT_EMCY_CODE if cmd.value is None else int(cmd.value)) if on else None
                elif cmd.fault == "reboot":
                    d.reboot_pending = on
                else:
                    setattr(d, cmd.fault, on)
            extra = f" {cmd.value:g}" if cmd.value is not None and cmd.fault == "spike" else (
                f" 0x{int(cmd.value):04X}" if cmd.value is not None else "")
            return f"{cmd.verb} {cmd.fault} nodes={','.join(map(str, cmd.nodes))}{extra}"

    def describe(self) -> str:
        parts = [f"silent={int(self.silent)}"]
        for n in self.node_ids:
            act = self.drives[n].active()
            parts.append(f"{n}:{'+'.join(act) if act else '-'}")
        return "faults " + " ".join(parts)

    def take_emcy(self, node_id: int) -> int | None:
        """Consume the one-shot EMCY request of a drive."""
        with self.lock:
            d = self.drives[node_id]
            code, d.emcy_pending = d.emcy_pending, None
            return code


def garbage_frame(turn: int, cob_tpdo: int, cob_emcy: int, cob_hb: int, cob_sdo_tx: int) -> tuple[int, bytes]:
    """Fault 'garbage', turn 0..3: a malformed frame (COB-ID, data) on one of a drive's COB-IDs."""
    if turn == 0:
        return cob_tpdo, b"\x37\x02\x00"          # TPDO of 3 bytes
    if turn == 1:
        return cob_emcy, b"\x30\x81"              # EMCY of 2 bytes
    if turn == 2:
        return cob_hb, b"\x05\x05\x05\x05"        # heartbeat of 4 bytes
    return cob_sdo_tx, b"\xff\xff\xff"            # unsolicited, short SDO answer
