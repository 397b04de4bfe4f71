"""Cyclic codecs of a commissioned PDO layout, and drive limits in the drive's own units.

`rpdo_packer(layout)` / `tpdo_unpacker(layout)` turn a drivers.startup.PdoLayout (objects in
frame order) into precompiled pack/unpack callables for the master's cyclic path;
`drive_limits(scale, rest_range_m, max_tension_n)` converts a rest-length range (m) and a
tension ceiling (N) into 0x607D counts and 0x6072 per mille.
"""
from __future__ import annotations

import operator
import struct
from collections.abc import Callable

from .pdo import SetpointError
from .startup import TRANSMISSION_SYNC, PdoLayout

__all__ = ["DEFAULT_RPDO", "DEFAULT_TPDO", "rpdo_packer", "tpdo_unpacker", "drive_limits"]

DEFAULT_RPDO = PdoLayout(0, (0x6040, 0x607A, 0x60B2), "<Hih", TRANSMISSION_SYNC)
DEFAULT_TPDO = PdoLayout(0, (0x6041, 0x6064, 0x6077), "<Hih", TRANSMISSION_SYNC)
_RPDO_ARG = {0x6040: 0, 0x607A: 1, 0x60B2: 2}
_TPDO_OUT = {0x6041: 0, 0x6064: 1, 0x6077: 2}


def rpdo_packer(layout: PdoLayout, offset: int = 0) -> Callable[[bytearray, int, int, int], None]:
    """pack(buf, controlword, target_counts, torque_permille) for the commissioned RPDO, its data
    at buf[offset:] (objects the RPDO does not carry are dropped); precompiled, no allocation for
    the usual orders."""
    st = struct.Struct(layout.fmt)
    idx = tuple(_RPDO_ARG[o] for o in layout.objects)
    p = st.pack_into
    if idx == (0, 1, 2):
        return lambda buf, c, t, q: p(buf, offset, c, t, q)
    if idx == (0, 1):
        return lambda buf, c, t, q: p(buf, offset, c, t)
    get = operator.itemgetter(*idx)
    return lambda buf, c, t, q: p(buf, offset, *get((c, t, q)))


def tpdo_unpacker(layout: PdoLayout) -> Callable[[bytes], tuple[int, int, int]]:
    """unpack(data) -> (statusword, position_counts, torque_permille) for the commissioned TPDO."""
    st = struct.Struct(layout.fmt)
    where = tuple(layout.objects.index(o) for o in (0x6041, 0x6064, 0x6077))
    if where == (0, 1, 2):
        return st.unpack_from
    get = operator.itemgetter(*where)
    return lambda data: get(st.unpack_from(data))


def drive_limits(scale, rest_range_m: tuple[float, float], max_tension_n: float) -> tuple[tuple[int, int], int]:
    """((min, max) counts for 0x607D, per mille for 0x6072) of one drive (a pdo.DriveScale):
    the rest-length range in the drive's direction, the tension ceiling as motor torque.
    ValueError naming the problem."""
    lo, hi = rest_range_m
    if not lo < hi:
        raise ValueError(f"drive node {scale.node_id}: need min < max rest length, got {lo!r}..{hi!r} m")
    if not max_tension_n > 0:
        raise ValueError(f"the tension ceiling must be > 0 N, got {max_tension_n!r}")
    try:
        a, b = scale.counts_from_length(lo), scale.counts_from_length(hi)
    except SetpointError as e:
        raise ValueError(str(e)) from None
    permille = round(scale.torque_from_tension(max_tension_n) * 1000.0 / scale.rated_torque_nm)
    return (min(a, b), max(a, b)), min(0xFFFF, max(1, permille))
