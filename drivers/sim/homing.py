"""CiA 402 homing mode of a simulated drive (a profile option, ``homing_methods``).

A drive whose profile lists homing methods has modes of operation 6 (homing) besides 8 (CSP):
0x6502 bit 5 set, 0x6098 homing method (INTEGER8, the listed methods only: SDO abort
0x06090030 otherwise) and 0x607C home offset (INTEGER32, counts). In homing mode and
Operation enabled a rising edge of controlword bit 4 (homing operation start) runs the method:

- **35 / 37** (CiA 402-2: the current position is the home position; 35 is the older number of
  37): no motion. CiA 402's home offset is the difference between the zero position and the home
  position, the zero being the home position plus the home offset, so the position actual
  0x6064 at the home position becomes ``-home_offset``.

Statusword in homing mode: bit 10 target reached, bit 12 homing attained, bit 13 homing error
(a position that does not fit INTEGER32). Clearing bit 4 before completion interrupts; a new
rising edge starts again. In homing mode the drive holds its position (no setpoints followed).
A homing method that needs a switch or an index pulse is not simulated (a cable winch has
neither); a hard-stop (torque threshold) method does not give a known pose of this joint: the
master's tension homing does that with all four cables at once.
"""
from __future__ import annotations

import canopen
from canopen.objectdictionary import ODVariable, datatypes

__all__ = ["HOMING_MODE", "CURRENT_POSITION_METHODS", "SimHoming", "add_homing_objects"]

HOMING_MODE = 6
CURRENT_POSITION_METHODS = (35, 37)
SW_TARGET_REACHED = 0x0400
SW_HOMING_ATTAINED = 0x1000
SW_HOMING_ERROR = 0x2000
CW_HOMING_START = 0x0010
SUPPORTED_HOMING = 0x0020             # 0x6502 bit 5: homing mode
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1


def _var(index: int, name: str, dtype: int, default: int) -> ODVariable:
    v = ODVariable(name, index)
    v.data_type, v.access_type, v.default, v.pdo_mappable = dtype, "rw", default, False
    return v


def add_homing_objects(od: canopen.ObjectDictionary, methods: tuple[int, ...]) -> None:
    """Give a simulated drive's dictionary the homing objects (0x6098, 0x607C, 0x6502 bit 5)."""
    if not methods:
        return
    od.add_object(_var(0x6098, "Homing method", datatypes.INTEGER8, methods[0]))
    od.add_object(_var(0x607C, "Home offset", datatypes.INTEGER32, 0))
    if 0x6502 in od:
        od[0x6502].default = (od[0x6502].default or 0) | SUPPORTED_HOMING


class SimHoming:
    """The homing mode of one simulated drive (its SimSlave calls it)."""

    def __init__(self, methods: tuple[int, ...]) -> None:
        self.methods = tuple(methods)
        self.offset_sign = -1        # CiA 402; +1: a drive that takes the home offset the other way
        self.reset()

    def reset(self) -> None:
        self.attained = False
        self.error = False
        self._cw_bit4 = False
        self.runs = 0

    @property
    def offered(self) -> bool:
        return bool(self.methods)

    def statusword_bits(self) -> int:
        if self.error:
            return SW_HOMING_ERROR | SW_TARGET_REACHED
        return (SW_HOMING_ATTAINED | SW_TARGET_REACHED) if self.attained else 0

    def controlword(self, slave, cw: int, enabled: bool) -> None:
        """Controlword bit 4 in homing mode; ``slave`` (SimSlave) gives the position and the OD."""
        start = bool(cw & CW_HOMING_START)
        rising, self._cw_bit4 = start and not self._cw_bit4, start
        if not enabled:
            return
        if rising:
            self.attained = self.error = False
            self.runs += 1
            method = slave._od_value(0x6098)
            if method in CURRENT_POSITION_METHODS:
                want = self.offset_sign * int(slave._od_value(0x607C))   # zero = home + home offset
                if not INT32_MIN <= want <= INT32_MAX:
                    self.error = True
                    return
                slave.encoder_offset_counts += want - slave.position_counts()
                self.attained = True
            else:
                self.error = True
        elif not start and not self.attained:
            self.error = False                                # interrupted before completion
