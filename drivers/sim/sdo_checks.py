"""Which SDO writes a simulated drive (drivers.sim.slave) refuses, and with which abort code.

Pure checks of a written value against the drive's state and profile; the drive applies an
accepted write itself.
"""
from __future__ import annotations

from . import profile as prof

__all__ = ["write_abort", "ABORT_VALUE_RANGE", "ABORT_STATE"]

ABORT_VALUE_RANGE = 0x06090030
ABORT_STATE = 0x08000022  # data cannot be transferred because of the present device state
_OPERATIONAL, _OPERATION_ENABLED = 0x05, "Operation enabled"


def write_abort(s, index: int, subindex: int, value: int) -> int | None:
    """The abort code refusing ``value`` written to index:subindex of drive ``s`` (a SimSlave), or None."""
    if index == 0x6060:
        if value not in s._modes:
            return ABORT_VALUE_RANGE  # CSP, and homing if offered (0x6502)
        if s.state == _OPERATION_ENABLED and value != s.mode and not s.homing.offered:
            return ABORT_STATE
    elif index == 0x6098 and value not in s.homing.methods:
        return ABORT_VALUE_RANGE
    elif index in (0x1400, 0x1800) and subindex == 1:
        base = s.cob_rpdo if index == 0x1400 else s.cob_tpdo
        if value & 0x7FFFFFFF != base:
            return ABORT_VALUE_RANGE
    elif index in (0x1400, 0x1800) and subindex == 2:
        if value != 1 and not (index == 0x1400 and value == 255):
            return ABORT_VALUE_RANGE  # RPDO: 1 or 255; TPDO: every SYNC only
    elif index in (0x1600, 0x1A00):
        code = prof.mapping_write_abort(s._od_value, s.od, s.profile, index, subindex, value,
                                        s.nmt_state == _OPERATIONAL)
        if code is not None:
            return code
    elif index == 0x60C2:
        if subindex == 2 and not -6 <= value <= 0:
            return ABORT_VALUE_RANGE
    elif index == 0x6076:
        if value <= 0:
            return ABORT_VALUE_RANGE
    elif index == 0x6072:
        if value > 3000:
            return ABORT_VALUE_RANGE
    return None
