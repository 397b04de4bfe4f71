"""Constants and the interpolation-period encoding of the CiA 402 start-up.

The start-up itself (read before write, every finding collected) is drivers.startup.
"""
from __future__ import annotations

import logging

__all__ = ["interpolation_period", "RPDO1_MAPPING", "TPDO1_MAPPING", "CIA402_DEVICE_PROFILE",
           "MODE_CSP"]

log = logging.getLogger(__name__)

MODE_CSP = 8
CIA402_DEVICE_PROFILE = 402            # low 16 bits of 0x1000
RPDO1_MAPPING = (0x60400010, 0x607A0020, 0x60B20010)   # controlword, target position, torque offset
TPDO1_MAPPING = (0x60410010, 0x60640020, 0x60770010)   # statusword, position actual, torque actual
PDO_DISABLED = 0x80000000


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (sub1 value u8, sub2 index i8) with value * 10**index == period_s exactly."""
    if not period_s > 0:
        raise ValueError(f"cycle period must be > 0 s, got {period_s!r}")
    for index in (-3, -4, -5, -6, -2, -1, 0):
        value = period_s / 10.0 ** index
        if abs(value - round(value)) < 1e-6 * max(1.0, value) and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"cycle period {period_s!r} s is not representable in 0x60C2 "
                     f"(1..255 x 10^index s, index -6..0)")
