"""Drive profiles of the simulated drives: what a real drive has that the master must cope with.

A profile file (YAML, every key optional; `cdps-drive-sim --profile FILE`) chooses:

    name: fixed-equal                    # shown in logs
    rpdo:                                # the RPDO1 the drive powers on with
      mapping: [0x6040, 0x607A, 0x60B2]  # objects in frame order (default: the EDS default)
      fixed: true                        # mapping read-only (SDO abort 0x06010002)
      mappable: [0x6040, 0x607A]         # limited: only these objects may be mapped
      max_objects: 2                     # limited: at most this many entries
      transmission: 255                  # power-on transmission type (RPDO: 1 or 255)
    tpdo: {mapping: [0x6041, 0x6064, 0x6077], fixed: true}
    absent: [0x60C2, 0x60B2]             # objects the drive does not have (SDO abort 0x06020000)
    boot_delay: 0.5 s                    # boot-up message this long after power-on / NMT reset
    encoder_offset: 0                    # counts added to the position the drive reports
    lose_zero_on_power_cycle: false      # true: the counter restarts at 0 at every power-on
    torque_reversed: [2]                 # nodes wired the other way round: their 0x6077 and 0x60B2
                                         # are + toward decreasing counts (not CiA 402)
    brake: false                         # true: a brake holds while not Operation enabled (torque actual 0)
    homing_methods: [37, 35]             # CiA 402 homing mode 6 with these methods (drivers.sim.homing);
                                         # default: none (no 0x6098 / 0x607C, 0x6502 bit 5 clear)

The simulated drive codes its PDOs after its mapping, so a fixed mapping in another order is a
real test of the master's codecs. Bad keys are refused with ProfileError naming the key.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ProfileError", "PdoProfile", "DriveProfile", "DEFAULT_PROFILE", "load_profile",
           "parse_profile", "SIM_RPDO_OBJECTS", "SIM_TPDO_OBJECTS", "shape_dictionary", "pdo_layout",
           "mapping_write_abort"]

# objects the simulated drive can carry in its PDOs -> (bits, struct code)
SIM_RPDO_OBJECTS = {0x6040: (16, "H"), 0x607A: (32, "i"), 0x60B2: (16, "h")}
SIM_TPDO_OBJECTS = {0x6041: (16, "H"), 0x6064: (32, "i"), 0x6077: (16, "h"), 0x6061: (8, "b")}
_OPTIONAL = (0x60C2, 0x60B2, 0x1006, 0x607D, 0x6072, 0x6085, 0x605A, 0x6065)


class ProfileError(ValueError):
    """A bad drive profile; the message names the key and what is allowed."""


@dataclass(frozen=True, slots=True)
class PdoProfile:
    mapping: tuple[int, ...] | None = None     # None: the EDS default
    fixed: bool = False
    mappable: tuple[int, ...] | None = None    # None: every object the sim can carry
    max_objects: int = 8
    transmission: int | None = None            # None: the EDS default


@dataclass(frozen=True, slots=True)
class DriveProfile:
    name: str = "default"
    rpdo: PdoProfile = field(default_factory=PdoProfile)
    tpdo: PdoProfile = field(default_factory=PdoProfile)
    absent: tuple[int, ...] = ()
    boot_delay_s: float = 0.0
    encoder_offset_counts: int = 0
    lose_zero_on_power_cycle: bool = False
    torque_reversed: tuple[int, ...] = ()      # node ids whose torque sign is against CiA 402
    brake: bool = False                        # torque actual 0 while not Operation enabled
    homing_methods: tuple[int, ...] = ()       # CiA 402 homing mode (6) offered with these 0x6098 methods


DEFAULT_PROFILE = DriveProfile()


def _int_list(key: str, v: Any, allowed: dict | tuple | None = None) -> tuple[int, ...]:
    if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
        raise ProfileError(f"{key}: expected a list of object indices (e.g. [0x6040, 0x607A]), got {v!r}")
    if allowed is not None:
        bad = [x for x in v if x not in allowed]
        if bad:
            raise ProfileError(f"{key}: {', '.join(f'0x{x:04X}' for x in bad)} not allowed here; allowed: "
                               f"{', '.join(f'0x{x:04X}' for x in allowed)}")
    if len(set(v)) != len(v):
        raise ProfileError(f"{key}: an object is listed twice: {v!r}")
    return tuple(v)


def _pdo(key: str, v: Any, objects: dict, transmissions: tuple[int, ...]) -> PdoProfile:
    if v is None:
        return PdoProfile()
    if not isinstance(v, dict):
        raise ProfileError(f"{key}: expected a mapping with mapping/fixed/mappable/max_objects/transmission")
    unknown = set(v) - {"mapping", "fixed", "mappable", "max_objects", "transmission"}
    if unknown:
        raise ProfileError(f"{key}.{sorted(unknown)[0]}: unknown key; known: mapping, fixed, mappable, "
                           f"max_objects, transmission")
    mapping = _int_list(f"{key}.mapping", v["mapping"], objects) if "mapping" in v else None
    if mapping is not None and sum(objects[o][0] for o in mapping) > 64:
        raise ProfileError(f"{key}.mapping: more than 64 bits")
    fixed = v.get("fixed", False)
    if not isinstance(fixed, bool):
        raise ProfileError(f"{key}.fixed: expected true or false, got {fixed!r}")
    mappable = _int_list(f"{key}.mappable", v["mappable"], objects) if "mappable" in v else None
    mx = v.get("max_objects", 8)
    if not isinstance(mx, int) or isinstance(mx, bool) or not 1 <= mx <= 8:
        raise ProfileError(f"{key}.max_objects: expected an integer 1..8, got {mx!r}")
    tr = v.get("transmission")
    if tr is not None and tr not in transmissions:
        raise ProfileError(f"{key}.transmission: expected one of {transmissions}, got {tr!r}")
    return PdoProfile(mapping, fixed, mappable, mx, tr)


def parse_profile(data: Any) -> DriveProfile:
    """A DriveProfile from the parsed YAML (see the module docstring); ProfileError if bad."""
    from .truth import TruthError, parse_si

    if data is None:
        return DEFAULT_PROFILE
    if not isinstance(data, dict):
        raise ProfileError("profile: expected a mapping of keys")
    known = {"name", "rpdo", "tpdo", "absent", "boot_delay", "encoder_offset", "lose_zero_on_power_cycle",
             "torque_reversed", "brake", "homing_methods"}
    unknown = set(data) - known
    if unknown:
        raise ProfileError(f"{sorted(unknown, key=str)[0]}: unknown key; known: {', '.join(sorted(known))}")
    name = data.get("name", "unnamed")
    if not isinstance(name, str):
        raise ProfileError(f"name: expected a string, got {name!r}")
    absent = _int_list("absent", data.get("absent", []), _OPTIONAL)
    rpdo_objects = {k: v for k, v in SIM_RPDO_OBJECTS.items() if k not in absent}
    rpdo = _pdo("rpdo", data.get("rpdo"), rpdo_objects, (1, 255))
    tpdo = _pdo("tpdo", data.get("tpdo"), SIM_TPDO_OBJECTS, (1,))
    raw_delay = data.get("boot_delay", "0 s")
    try:
        delay = parse_si("boot_delay", raw_delay, "time")
    except TruthError as e:
        raise ProfileError(f"boot_delay: expected a time with a unit (e.g. 0.5 s): {e}") from None
    if not 0.0 <= delay <= 30.0:
        raise ProfileError(f"boot_delay: expected 0..30 s, got {raw_delay!r}")
    off = data.get("encoder_offset", 0)
    if not isinstance(off, int) or isinstance(off, bool) or not -(1 << 30) <= off <= (1 << 30):
        raise ProfileError(f"encoder_offset: expected an integer count within +-2^30, got {off!r}")
    lose = data.get("lose_zero_on_power_cycle", False)
    if not isinstance(lose, bool):
        raise ProfileError(f"lose_zero_on_power_cycle: expected true or false, got {lose!r}")
    rev = data.get("torque_reversed", [])
    if not isinstance(rev, list) or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 127
                                            for n in rev):
        raise ProfileError(f"torque_reversed: expected a list of node ids 1..127, got {rev!r}")
    brake = data.get("brake", False)
    if not isinstance(brake, bool):
        raise ProfileError(f"brake: expected true or false, got {brake!r}")
    from .homing import CURRENT_POSITION_METHODS

    hm = data.get("homing_methods", [])
    if not isinstance(hm, list) or not all(m in CURRENT_POSITION_METHODS and not isinstance(m, bool) for m in hm) \
            or len(set(hm)) != len(hm):
        raise ProfileError(f"homing_methods: expected a list of distinct CiA 402 homing methods out of "
                           f"{list(CURRENT_POSITION_METHODS)} (current position), got {hm!r}")
    return DriveProfile(name, rpdo, tpdo, absent, float(delay), int(off), lose, tuple(rev), brake, tuple(hm))


def load_profile(path: str | Path) -> DriveProfile:
    """Read and parse a profile file; ProfileError (naming the file) if unreadable or bad."""
    import yaml

    try:
        text = Path(path).read_text()
        data = yaml.safe_load(text)
    except (OSError, yaml.YAMLError) as e:
        raise ProfileError(f"profile {str(path)!r}: cannot read: {e}") from None
    try:
        return parse_profile(data)
    except ProfileError as e:
        raise ProfileError(f"profile {str(path)!r}: {e}") from None


# ------------------------------------------------------------------ the slave's dictionary
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_PARAM_INCOMPATIBLE = 0x06040043
ABORT_STATE = 0x08000022


def shape_dictionary(od, profile: DriveProfile) -> None:
    """Shape a simulated drive's object dictionary (canopen) after its profile: absent objects
    removed, the PDO mapping it powers on with, a fixed mapping read-only."""
    for index in profile.absent:
        if index in od:
            del od[index]
    for comm, mapi, pp, objects in ((0x1400, 0x1600, profile.rpdo, SIM_RPDO_OBJECTS),
                                    (0x1800, 0x1A00, profile.tpdo, SIM_TPDO_OBJECTS)):
        m = od[mapi]
        if pp.mapping is not None:
            m[0].default = len(pp.mapping)
            for k in range(1, 9):
                o = pp.mapping[k - 1] if k <= len(pp.mapping) else None
                m[k].default = (o << 16) | objects[o][0] if o is not None else 0
        if pp.fixed:
            for k in range(0, 9):
                m[k].access_type = "ro"
        if pp.transmission is not None:
            od[comm][2].default = pp.transmission


def pdo_layout(value, mapi: int, objects: dict) -> tuple[tuple[int, ...], struct.Struct]:
    """(mapped objects, frame struct) of mapping object ``mapi``; value(index, sub) reads the OD."""
    objs = tuple(value(mapi, k) >> 16 for k in range(1, value(mapi, 0) + 1))
    return objs, struct.Struct("<" + "".join(objects[o][1] for o in objs))


def mapping_write_abort(value, od, profile: DriveProfile, index: int, sub: int, new: int,
                        operational: bool) -> int | None:
    """The SDO abort code refusing a write to mapping object 0x1600/0x1A00 (CiA 301 sequence,
    the profile's limits), or None to accept it. value(index, sub) reads the current OD."""
    rx = index == 0x1600
    pp = profile.rpdo if rx else profile.tpdo
    objects = SIM_RPDO_OBJECTS if rx else SIM_TPDO_OBJECTS
    comm = 0x1400 if rx else 0x1800
    if not value(comm, 1) & 0x80000000 and operational:
        return ABORT_STATE
    if sub == 0:
        if not 0 <= new <= pp.max_objects:
            return ABORT_PDO_LENGTH if new <= 8 else ABORT_PARAM_INCOMPATIBLE
        entries = [value(index, k) for k in range(1, new + 1)]
        if not all(entries):
            return ABORT_PARAM_INCOMPATIBLE
        if sum(e & 0xFF for e in entries) > 64:
            return ABORT_PDO_LENGTH
        return None
    if value(index, 0) != 0:
        return ABORT_STATE                      # CiA 301: set sub0 = 0 first
    if new != 0:
        obj, s, bits = new >> 16, (new >> 8) & 0xFF, new & 0xFF
        if (obj not in objects or obj not in od or s != 0 or bits != objects[obj][0]
                or (pp.mappable is not None and obj not in pp.mappable)):
            return ABORT_NOT_MAPPABLE
    return None
