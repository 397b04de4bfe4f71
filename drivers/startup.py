"""Start-up commissioning of one CiA 402 drive: fit the master to the drive, read before write.

The plan (`node_plan`, pure) says what a node must hold: one RPDO (controlword 0x6040, target
position 0x607A, optionally torque offset 0x60B2) and one TPDO (statusword 0x6041, position
actual 0x6064, torque actual 0x6077) with their numbers, COB-IDs and transmission types, and
the objects to hold (mode CSP, rated torque, heartbeats, interpolation period, drive limits,
the integrator's extra writes). `commission(sdo, od, plan)` runs it on a canopen SdoClient and
the node's object dictionary (EDS/DCF), blocking, start-up only:

- every object is read first; where the drive already holds the wanted value nothing is written;
- a differing object is written (PDOs disabled while remapped, CiA 301) and read back;
- a read-only (by the EDS or by the drive's abort) or absent object that differs is a finding
  naming the node, the object and what the drive holds; a fixed PDO mapping that carries every
  required object (any order, known objects only) is adopted instead of refused;
- optional objects: 0x60B2 absent -> no torque feed-forward on that drive; 0x60C2 absent ->
  0x1006 communication cycle period, else the drive interpolates on the SYNC period;
- findings never raise here: they are returned (NodeResult.problems) so the master can refuse
  the start-up with ONE error listing every node's findings.

SDO transfers are explicit `upload`/`download` calls (no property access that reads behind the
caller's back); values are decoded with the OD's data types, else the CiA 301 type of the object.
"""
from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from .pdo import rpdo_cob_id, tpdo_cob_id
from .sdo_setup import CIA402_DEVICE_PROFILE, MODE_CSP, interpolation_period

__all__ = ["PdoWant", "Ensure", "NodePlan", "PdoLayout", "NodeResult", "node_plan", "plans_for", "commission",
           "hold_consumer",
           "RPDO_OBJECTS", "TPDO_OBJECTS", "map_entry", "entry_text", "ABORT_READ_ONLY",
           "ABORT_NO_OBJECT", "ABORT_NO_SUBINDEX", "TRANSMISSION_SYNC", "TRANSMISSION_EVENT"]

log = logging.getLogger(__name__)

ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NO_SUBINDEX = 0x06090011
_ABSENT = (ABORT_NO_OBJECT, ABORT_NO_SUBINDEX)
TRANSMISSION_SYNC = 1        # acyclic synchronous (RPDO: applied at the next SYNC; TPDO: every SYNC)
TRANSMISSION_EVENT = 255     # event-driven: an RPDO is applied on receipt
PDO_INVALID = 0x80000000

# object -> (name, bits, struct code) of the objects the cyclic codecs know
RPDO_OBJECTS = {0x6040: ("controlword", 16, "H"), 0x607A: ("target position", 32, "i"),
                0x60B2: ("torque offset", 16, "h")}
TPDO_OBJECTS = {0x6041: ("statusword", 16, "H"), 0x6064: ("position actual", 32, "i"),
                0x6077: ("torque actual", 16, "h")}
RPDO_REQUIRED = (0x6040, 0x607A)
TPDO_REQUIRED = (0x6041, 0x6064, 0x6077)
TORQUE_OFFSET = 0x60B2

# CiA 301/402 types of objects the master touches, for drives whose EDS lacks them
_FALLBACK_FMT = {(0x1000, 0): "I", (0x1006, 0): "I", (0x1016, 1): "I", (0x1017, 0): "H",
                 (0x6060, 0): "b", (0x6072, 0): "H", (0x6076, 0): "I", (0x607D, 1): "i",
                 (0x607D, 2): "i", (0x60B2, 0): "h", (0x60C2, 1): "B", (0x60C2, 2): "b",
                 (0x6085, 0): "I", (0x605A, 0): "h", (0x6065, 0): "I", (0x6061, 0): "b", (0x6064, 0): "i",
                 (0x6098, 0): "b", (0x607C, 0): "i", (0x6502, 0): "I"}


def map_entry(index: int, bits: int, sub: int = 0) -> int:
    """A PDO mapping entry 0xIIIISSLL (index, sub-index, length in bits)."""
    return (index << 16) | (sub << 8) | bits


def entry_text(entry: int) -> str:
    idx = entry >> 16
    name = (RPDO_OBJECTS.get(idx) or TPDO_OBJECTS.get(idx) or ("?",))[0]
    return f"0x{idx:04X}:{(entry >> 8) & 0xFF:02X}/{entry & 0xFF} {name}"


def _fmt_for(index: int, sub: int) -> str:
    if 0x1400 <= index < 0x1600 or 0x1800 <= index < 0x1A00:
        return "I" if sub == 1 else ("H" if sub in (3, 5) else "B")
    if 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00:
        return "B" if sub == 0 else "I"
    return _FALLBACK_FMT.get((index, sub), "i")


@dataclass(frozen=True, slots=True)
class PdoWant:
    """One PDO as the master wants it: kind 'RPDO' | 'TPDO', number 1..512, COB-ID (11-bit),
    mapped objects (indices, frame order), transmission type, and which the master accepts."""

    kind: str
    number: int
    cob_id: int
    objects: tuple[int, ...]
    transmission: int = TRANSMISSION_SYNC
    accepted_transmissions: tuple[int, ...] = (TRANSMISSION_SYNC,)

    @property
    def comm_index(self) -> int:
        return (0x1400 if self.kind == "RPDO" else 0x1800) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1600 if self.kind == "RPDO" else 0x1A00) + self.number - 1

    @property
    def known(self) -> dict:
        return RPDO_OBJECTS if self.kind == "RPDO" else TPDO_OBJECTS

    @property
    def required(self) -> tuple[int, ...]:
        return RPDO_REQUIRED if self.kind == "RPDO" else TPDO_REQUIRED

    def entries(self, objects: Sequence[int] | None = None) -> tuple[int, ...]:
        return tuple(map_entry(o, self.known[o][1]) for o in (self.objects if objects is None else objects))

    def name(self) -> str:
        return f"{self.kind}{self.number}"


@dataclass(frozen=True, slots=True)
class Ensure:
    """An object the drive must hold: written only if it differs, then read back.
    required False: absent on the drive is a note, not a finding."""

    index: int
    sub: int
    value: int
    label: str
    required: bool = True

    def where(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X} ({self.label})"


@dataclass(frozen=True, slots=True)
class NodePlan:
    """What one node must hold at the end of start-up (see module docstring)."""

    node_id: int
    cable: str
    rpdo: PdoWant
    tpdo: PdoWant
    ensures: tuple[Ensure, ...]
    interpolation: tuple[int, int]          # 0x60C2 (value, index)
    cycle_period_us: int                    # 0x1006 fallback

    def who(self) -> str:
        return f"drive node {self.node_id} (cable {self.cable})"


@dataclass(frozen=True, slots=True)
class PdoLayout:
    """A PDO as commissioned: COB-ID, mapped objects in frame order, struct format, transmission."""

    cob_id: int
    objects: tuple[int, ...]
    fmt: str
    transmission: int

    @property
    def size(self) -> int:
        return struct.calcsize(self.fmt)


@dataclass(frozen=True, slots=True)
class NodeResult:
    """The outcome of commissioning one node: layouts (None if not usable), capabilities, what
    was written / already held, notes (logged) and problems (the start-up is refused)."""

    node_id: int
    cable: str
    rpdo: PdoLayout | None
    tpdo: PdoLayout | None
    torque_ff: bool
    interpolation: str                      # "0x60C2" | "0x1006" | "SYNC"
    drive_limits: bool                      # 0x607D and 0x6072 hold the caller's limits
    written: tuple[str, ...]
    kept: tuple[str, ...]
    notes: tuple[str, ...]
    problems: tuple[str, ...]


def node_plan(node_id: int, cable: str, cycle_period_s: float, *, rated_torque_mnm: int,
              master_node_id: int, consumer_timeout_s: float, producer_period_s: float,
              rpdo_number: int = 1, tpdo_number: int = 1, rpdo_cob: int | None = None,
              tpdo_cob: int | None = None, rpdo_objects: Sequence[int] = (0x6040, 0x607A, 0x60B2),
              tpdo_objects: Sequence[int] = (0x6041, 0x6064, 0x6077),
              extra: Sequence[tuple[int, int, int, str]] = (),
              position_limits_counts: tuple[int, int] | None = None,
              max_torque_permille: int | None = None) -> NodePlan:
    """The plan of one node (pure; ValueError naming the field on a bad value).

    extra: the integrator's (index, sub, value, label) writes, each verified by read-back.
    position_limits_counts: 0x607D (min, max); max_torque_permille: 0x6072 (both optional)."""
    value, index = interpolation_period(cycle_period_s)
    consumer_ms = round(consumer_timeout_s * 1000)
    producer_ms = round(producer_period_s * 1000)
    if not 1 <= consumer_ms <= 0xFFFF:
        raise ValueError(f"drive_consumer_timeout must be 1..65535 ms, got {consumer_ms} ms")
    if not 1 <= producer_ms <= 0xFFFF:
        raise ValueError(f"drive_heartbeat_period must be 1..65535 ms, got {producer_ms} ms")
    if not 1 <= master_node_id <= 127:
        raise ValueError(f"master_node_id must be 1..127, got {master_node_id}")
    for kind, num, objs, known, req in (("rpdo", rpdo_number, rpdo_objects, RPDO_OBJECTS, RPDO_REQUIRED),
                                        ("tpdo", tpdo_number, tpdo_objects, TPDO_OBJECTS, TPDO_REQUIRED)):
        if not 1 <= num <= 512:
            raise ValueError(f"{kind}.number must be 1..512, got {num}")
        bad = [o for o in objs if o not in known]
        if bad or len(set(objs)) != len(objs) or any(r not in objs for r in req):
            raise ValueError(f"{kind}.objects must list each of {[f'0x{o:04X}' for o in req]} once, "
                             f"optionally {[f'0x{o:04X}' for o in known if o not in req]}, got "
                             f"{[f'0x{o:04X}' for o in objs]}")
    for name, cob in (("rpdo.cob_id", rpdo_cob), ("tpdo.cob_id", tpdo_cob)):
        if cob is not None and not 0x001 <= cob <= 0x7FF:
            raise ValueError(f"{name} must be an 11-bit COB-ID 0x001..0x7FF, got {cob:#x}")
    e = Ensure
    ensures = [
        e(0x6060, 0, MODE_CSP, "modes of operation = CSP"),
        e(0x6076, 0, rated_torque_mnm, "motor rated torque (mN*m)"),
        e(0x1017, 0, producer_ms, "producer heartbeat time (ms)"),
        e(0x1016, 1, (master_node_id << 16) | consumer_ms, "consumer heartbeat (master id, ms)"),
    ]
    if position_limits_counts is not None:
        lo, hi = position_limits_counts
        if not -(1 << 31) <= lo < hi <= (1 << 31) - 1:
            raise ValueError(f"position limits must be INT32 with min < max, got {lo}..{hi} counts")
        ensures += [e(0x607D, 1, lo, "software position limit min (counts)", required=False),
                    e(0x607D, 2, hi, "software position limit max (counts)", required=False)]
    if max_torque_permille is not None:
        if not 1 <= max_torque_permille <= 0xFFFF:
            raise ValueError(f"max torque must be 1..65535 per mille, got {max_torque_permille}")
        ensures.append(e(0x6072, 0, max_torque_permille, "max torque (per mille)", required=False))
    for idx, sub, val, label in extra:
        if not (0x1000 <= idx <= 0xFFFF and 0 <= sub <= 0xFF):
            raise ValueError(f"sdo write 0x{idx:04X}:{sub:02X}: index must be 0x1000..0xFFFF, sub 0..255")
        ensures.append(e(idx, sub, int(val), label))
    return NodePlan(
        node_id, cable,
        PdoWant("RPDO", rpdo_number, rpdo_cob if rpdo_cob is not None else rpdo_cob_id(node_id),
                tuple(rpdo_objects), accepted_transmissions=(TRANSMISSION_SYNC, TRANSMISSION_EVENT)),
        PdoWant("TPDO", tpdo_number, tpdo_cob if tpdo_cob is not None else tpdo_cob_id(node_id),
                tuple(tpdo_objects)),
        tuple(ensures), (value, index), round(cycle_period_s * 1e6))


def plans_for(settings, cycle_period_s: float, limits_counts: Sequence, max_torque_permille: Sequence
              ) -> tuple[NodePlan, ...]:
    """The plans of the master's drives (drivers.settings.MasterSettings; limits per node or None)."""
    return tuple(node_plan(
        d.node_id, d.cable, cycle_period_s, rated_torque_mnm=d.scale.rated_torque_mnm,
        master_node_id=settings.master_node_id, consumer_timeout_s=settings.drive_consumer_timeout_s,
        producer_period_s=settings.drive_heartbeat_period_s, extra=tuple(getattr(d, "sdo_writes", ())),
        position_limits_counts=limits_counts[i], max_torque_permille=max_torque_permille[i])
        for i, d in enumerate(settings.nodes))


# ------------------------------------------------------------------------------ SDO access
class _Abort(Exception):
    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


class _NoAnswer(Exception):
    pass


@dataclass
class _Node:
    """SDO access to one node plus the bookkeeping of its findings."""

    sdo: object
    od: object
    plan: NodePlan
    between: Callable[[], None] | None
    written: list = field(default_factory=list)
    kept: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    problems: list = field(default_factory=list)

    def var(self, index: int, sub: int):
        return self.od.get_variable(index, sub) if index in self.od else None

    def _struct(self, index: int, sub: int) -> struct.Struct:
        var = self.var(index, sub)
        if var is not None and var.data_type in var.STRUCT_TYPES:
            return var.STRUCT_TYPES[var.data_type]
        return struct.Struct("<" + _fmt_for(index, sub))

    def writable(self, index: int, sub: int) -> bool | None:
        """By the EDS/DCF: True/False, None when the object is not described."""
        var = self.var(index, sub)
        return None if var is None else var.writable

    def _call(self, fn):
        import canopen  # start-up only
        if self.between is not None:
            self.between()
        try:
            return fn()
        except canopen.SdoAbortedError as exc:
            raise _Abort(exc.code, str(exc)) from None
        except (canopen.SdoCommunicationError, OSError) as exc:
            raise _NoAnswer(str(exc)) from None

    def read(self, index: int, sub: int) -> int:
        st = self._struct(index, sub)
        data = self._call(lambda: self.sdo.upload(index, sub))
        if len(data) < st.size:
            raise _Abort(0x06070013, f"{len(data)} bytes, expected {st.size}")
        return st.unpack(bytes(data[:st.size]))[0]

    def write(self, index: int, sub: int, value: int) -> None:
        st = self._struct(index, sub)
        try:
            data = st.pack(value)
        except struct.error:
            raise _Abort(0x06090030, f"value {value} does not fit the object's type") from None
        self._call(lambda: self.sdo.download(index, sub, data))

    def problem(self, text: str) -> None:
        self.problems.append(f"{self.plan.who()}: {text}")

    def note(self, text: str) -> None:
        self.notes.append(f"{self.plan.who()}: {text}")


def _hex(v: int) -> str:
    return f"{v:#x}" if v >= 0 else str(v)


# ------------------------------------------------------------------------------ objects
def _ensure(n: _Node, en: Ensure) -> str:
    """Hold en.value in the object: 'kept' | 'written' | 'absent' | 'problem'."""
    where = en.where()
    if en.index not in n.od or n.var(en.index, en.sub) is None:
        if en.required:
            n.problem(f"{where} is not in the drive's EDS/DCF; need {_hex(en.value)}")
            return "problem"
        n.note(f"{where} is not in the drive's EDS/DCF: not written")
        return "absent"
    try:
        held = n.read(en.index, en.sub)
    except _Abort as a:
        if a.code in _ABSENT and not en.required:
            n.note(f"{where} does not exist on the drive (SDO abort {a.code:#010x}): not written")
            return "absent"
        n.problem(f"{where} cannot be read: SDO abort {a}; need {_hex(en.value)}")
        return "problem"
    if held == en.value:
        n.kept.append(where)
        return "kept"
    if n.writable(en.index, en.sub) is False:
        n.problem(f"{where} is read-only and holds {_hex(held)}, need {_hex(en.value)}")
        return "problem"
    try:
        n.write(en.index, en.sub, en.value)
    except _Abort as a:
        what = "is read-only" if a.code == ABORT_READ_ONLY else f"refused the write (SDO abort {a})"
        n.problem(f"{where} {what} and holds {_hex(held)}, need {_hex(en.value)}")
        return "problem"
    got = n.read(en.index, en.sub)
    if got != en.value:
        n.problem(f"{where} read back {_hex(got)} after writing {_hex(en.value)}")
        return "problem"
    n.written.append(f"{where} = {_hex(en.value)} (held {_hex(held)})")
    return "written"


def _interpolation(n: _Node) -> str:
    p = n.plan
    value, index = p.interpolation
    a = _ensure(n, Ensure(0x60C2, 1, value, "interpolation time period value", required=False))
    if a in ("kept", "written"):
        if _ensure(n, Ensure(0x60C2, 2, index, "interpolation time index")) in ("kept", "written"):
            return "0x60C2"
        return "problem"
    if a == "problem":
        return "problem"
    b = _ensure(n, Ensure(0x1006, 0, p.cycle_period_us, "communication cycle period (us)", required=False))
    if b in ("kept", "written"):
        n.note("no 0x60C2: the cycle period is given in 0x1006 instead")
        return "0x1006"
    if b == "problem":
        return "problem"
    n.note("neither 0x60C2 nor 0x1006: the drive must interpolate on the SYNC period")
    return "SYNC"


# ------------------------------------------------------------------------------ PDOs
def _read_pdo(n: _Node, w: PdoWant) -> tuple[int, int, tuple[int, ...]]:
    cob = n.read(w.comm_index, 1)
    trans = n.read(w.comm_index, 2)
    count = n.read(w.map_index, 0)
    entries = tuple(n.read(w.map_index, k) for k in range(1, count + 1))
    return cob, trans, entries


def _usable_objects(w: PdoWant, entries: Sequence[int]) -> tuple[int, ...] | None:
    """The held mapping's objects if the cyclic codec can use it: known objects with their
    standard length, sub-index 0, every required object present; else None."""
    objs = []
    for e in entries:
        idx, sub, bits = e >> 16, (e >> 8) & 0xFF, e & 0xFF
        if idx not in w.known or sub != 0 or bits != w.known[idx][1]:
            return None
        objs.append(idx)
    if len(set(objs)) != len(objs) or any(r not in objs for r in w.required):
        return None
    return tuple(objs)


def _layout(w: PdoWant, cob: int, objects: Sequence[int], trans: int) -> PdoLayout:
    return PdoLayout(cob & 0x7FF, tuple(objects), "<" + "".join(w.known[o][2] for o in objects), trans)


def _describe(entries: Sequence[int]) -> str:
    return "[" + ", ".join(entry_text(e) for e in entries) + "]" if entries else "[] (nothing mapped)"


def _missing(w: PdoWant, entries: Sequence[int]) -> str:
    held = {e >> 16 for e in entries}
    miss = [f"0x{o:04X} {w.known[o][0]}" for o in w.required if o not in held]
    other = [entry_text(e) for e in entries if (e >> 16) not in w.known]
    out = []
    if miss:
        out.append("missing " + ", ".join(miss))
    if other:
        out.append("carries " + ", ".join(other) + " the master cannot use")
    return "; ".join(out) or "mapping differs"


def _pdo(n: _Node, w: PdoWant, objects: tuple[int, ...]) -> PdoLayout | None:
    """Bring one PDO to (COB-ID, objects, transmission) or adopt what the drive holds."""
    name = f"{w.name()} (0x{w.comm_index:04X}/0x{w.map_index:04X})"
    if w.comm_index not in n.od or w.map_index not in n.od:
        n.problem(f"{name} is not in the drive's EDS/DCF; need {_describe(w.entries(objects))}")
        return None
    cob, trans, entries = _read_pdo(n, w)
    want_entries = w.entries(objects)
    valid = not cob & PDO_INVALID
    cob_ok = valid and (cob & 0x7FF) == w.cob_id
    trans_ok = trans in w.accepted_transmissions
    map_ok = entries == want_entries
    if cob_ok and trans_ok and map_ok:
        n.kept.append(f"{name} {_describe(entries)} COB-ID 0x{cob & 0x7FF:03X} transmission {trans}")
        return _layout(w, cob, objects, trans)
    held_objects = _usable_objects(w, entries)
    problems_before = len(n.problems)
    # 1. the mapping
    if not map_ok:
        if n.writable(w.map_index, 0) is False:
            refused = "is read-only (EDS)"
        else:
            refused = _remap(n, w, cob, entries, want_entries)
        if refused is None:
            entries = want_entries
            held_objects = objects
            cob = n.read(w.comm_index, 1)
            cob_ok = not cob & PDO_INVALID and (cob & 0x7FF) == w.cob_id
        elif held_objects is not None:
            n.note(f"{name} mapping {refused}; adopted the drive's own {_describe(entries)}")
        else:
            n.problem(f"{name} mapping {refused} and holds {_describe(entries)}: {_missing(w, entries)}; "
                      f"need {_describe(want_entries)}")
            return None
    # 2. transmission type
    if not trans_ok:
        res = _ensure(n, Ensure(w.comm_index, 2, w.transmission, f"{w.name()} transmission type"))
        if res == "problem":
            return None
        trans = w.transmission
    # 3. COB-ID (valid, the wanted id; a fixed other id is adopted)
    if not cob_ok:
        want = w.cob_id
        if n.writable(w.comm_index, 1) is False:
            refused = "read-only (EDS)"
        else:
            try:
                if not cob & PDO_INVALID:        # CiA 301: a valid PDO's COB-ID is not changed
                    n.write(w.comm_index, 1, cob | PDO_INVALID)
                try:
                    n.write(w.comm_index, 1, want)
                except _Abort:
                    if not cob & PDO_INVALID:
                        n.write(w.comm_index, 1, cob)   # the drive's own id, valid again
                    raise
                refused = None
            except _Abort as a:
                refused = "read-only" if a.code == ABORT_READ_ONLY else f"refused (SDO abort {a})"
        if refused is None:
            cob = n.read(w.comm_index, 1)
            if cob != want:
                n.problem(f"{name} COB-ID read back {cob:#x} after writing {want:#x}")
                return None
            n.written.append(f"{name} COB-ID 0x{want:03X}")
        elif valid:
            n.note(f"{name} COB-ID is {refused}: adopted the drive's 0x{cob & 0x7FF:03X}")
        else:
            n.problem(f"{name} COB-ID is {refused} and holds {cob:#x} (PDO disabled), need 0x{want:03X}")
            return None
    if len(n.problems) > problems_before:
        return None
    return _layout(w, cob, held_objects, trans)


def _remap(n: _Node, w: PdoWant, cob: int, held: tuple[int, ...], want_entries: tuple[int, ...]) -> str | None:
    """CiA 301 remapping: PDO invalid, count 0, entries, count. None on success, else why not
    (the drive's own mapping and COB-ID are then restored as far as it lets us)."""
    steps = []
    if not cob & PDO_INVALID:
        steps.append((w.comm_index, 1, cob | PDO_INVALID))
    steps.append((w.map_index, 0, 0))
    steps += [(w.map_index, k + 1, e) for k, e in enumerate(want_entries)]
    steps.append((w.map_index, 0, len(want_entries)))
    for k, (idx, sub, val) in enumerate(steps):
        try:
            n.write(idx, sub, val)
        except _Abort as a:
            undo = [(w.map_index, k2 + 1, e) for k2, e in enumerate(held)] + [(w.map_index, 0, len(held))] \
                if idx == w.map_index and sub != 0 or (idx, sub, val) == steps[-1] else []
            if not cob & PDO_INVALID and k > 0:
                undo.append((w.comm_index, 1, cob))
            for u in ([(w.map_index, 0, 0)] if undo and undo[0][0] == w.map_index else []) + undo:
                try:
                    n.write(*u)
                except _Abort:
                    pass
            what = "is read-only" if a.code == ABORT_READ_ONLY else f"was refused (SDO abort {a})"
            return f"0x{idx:04X}:{sub:02X} {what}"
    got = tuple(n.read(w.map_index, k) for k in range(1, n.read(w.map_index, 0) + 1))
    if got != want_entries:
        return f"read back {_describe(got)} after writing"
    n.written.append(f"{w.name()} mapping {_describe(want_entries)}")
    return None


# ------------------------------------------------------------------------------ one node
def commission(sdo, od, plan: NodePlan, between: Callable[[], None] | None = None) -> NodeResult:
    """Commission one node (blocking). Findings are returned, never raised (see module doc)."""
    n = _Node(sdo, od, plan, between)
    rpdo = tpdo = None
    torque_ff = False
    interp = "SYNC"
    limits = False
    try:
        devtype = n.read(0x1000, 0)
        if devtype & 0xFFFF != CIA402_DEVICE_PROFILE:
            n.problem(f"0x1000:00 (device type) = 0x{devtype:08X} is not a CiA 402 drive "
                      f"(expected low word 0x{CIA402_DEVICE_PROFILE:04X})")
        else:
            objects = plan.rpdo.objects
            if TORQUE_OFFSET in objects and n.var(TORQUE_OFFSET, 0) is None:
                n.note("0x60B2 (torque offset) is not in the drive's EDS/DCF: no torque feed-forward")
                objects = tuple(o for o in objects if o != TORQUE_OFFSET)
            elif TORQUE_OFFSET in objects:
                try:
                    n.read(TORQUE_OFFSET, 0)
                except _Abort as a:
                    if a.code not in _ABSENT:
                        raise
                    n.note(f"0x60B2 (torque offset) does not exist on the drive (SDO abort "
                           f"{a.code:#010x}): no torque feed-forward")
                    objects = tuple(o for o in objects if o != TORQUE_OFFSET)
            rpdo = _pdo(n, plan.rpdo, objects)
            tpdo = _pdo(n, plan.tpdo, plan.tpdo.objects)
            torque_ff = rpdo is not None and TORQUE_OFFSET in rpdo.objects
            if rpdo is not None and not torque_ff and TORQUE_OFFSET in objects:
                n.note("the RPDO adopted carries no 0x60B2: no torque feed-forward")
            interp = _interpolation(n)
            # the consumer heartbeat last (hold_consumer): a drive starts watching the master when
            # it is written, and an SDO transfer to a slow drive can outlast its timeout
            ens = [en for en in plan.ensures if en.index != 0x1016]
            results = [_ensure(n, en) for en in ens]
            lim = [r for en, r in zip(ens, results) if en.index in (0x607D, 0x6072)]
            limits = bool(lim) and all(r in ("kept", "written") for r in lim)
    except _NoAnswer as exc:
        n.problem(f"no SDO answer ({exc}); the rest of this node was not checked")
    except _Abort as a:
        n.problem(f"SDO abort {a}; the rest of this node was not checked")
    ok = not n.problems
    return NodeResult(plan.node_id, plan.cable, rpdo if ok else None, tpdo if ok else None,
                      torque_ff, interp, limits, tuple(n.written), tuple(n.kept), tuple(n.notes),
                      tuple(n.problems))


def hold_consumer(sdo, od, plan: NodePlan, between: Callable[[], None] | None = None) -> tuple[str, ...]:
    """The last start-up write of a node: its consumer heartbeat 0x1016 (read before write,
    verified); the master sends its heartbeat right after. Returns the findings."""
    n = _Node(sdo, od, plan, between)
    try:
        for en in plan.ensures:
            if en.index == 0x1016:
                _ensure(n, en)
    except _NoAnswer as exc:
        n.problem(f"no SDO answer ({exc}) writing the consumer heartbeat")
    except _Abort as a:
        n.problem(f"SDO abort {a} writing the consumer heartbeat")
    return tuple(n.problems)
