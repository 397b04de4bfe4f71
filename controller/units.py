"""Quantities with units at the edges: parse "5deg", "74 mm", "2.12 N*m" into SI floats.

Only the CLI, the configuration loader and the tools parse units; everything
inside the code is SI (m, rad, N, s, kg, N*m, N/m).
"""

from __future__ import annotations

import math
import re

__all__ = ["UnitError", "DIMENSIONS", "accepted_units", "parse_quantity", "quantity_type", "pose_text"]


class UnitError(ValueError):
    """A quantity string could not be parsed or has the wrong dimension."""


# unit spelling -> (dimension, factor to SI)
_UNITS: dict[str, tuple[str, float]] = {
    # length
    "m": ("length", 1.0),
    "mm": ("length", 1e-3),
    "cm": ("length", 1e-2),
    "um": ("length", 1e-6),
    # angle
    "rad": ("angle", 1.0),
    "deg": ("angle", math.pi / 180.0),
    "°": ("angle", math.pi / 180.0),
    "mrad": ("angle", 1e-3),
    # force
    "N": ("force", 1.0),
    "kN": ("force", 1e3),
    # mass
    "kg": ("mass", 1.0),
    "g": ("mass", 1e-3),
    # torque
    "N*m": ("torque", 1.0),
    "Nm": ("torque", 1.0),
    "N.m": ("torque", 1.0),
    "mN*m": ("torque", 1e-3),
    # stiffness (spring rate)
    "N/m": ("stiffness", 1.0),
    "N/mm": ("stiffness", 1e3),
    # axial rigidity of a cable E*A
    "kN/strain": ("rigidity", 1e3),
    "N/strain": ("rigidity", 1.0),
    # acceleration
    "m/s^2": ("acceleration", 1.0),
    "m/s2": ("acceleration", 1.0),
    # time
    "s": ("time", 1.0),
    "ms": ("time", 1e-3),
    "us": ("time", 1e-6),
    # frequency
    "Hz": ("frequency", 1.0),
    "kHz": ("frequency", 1e3),
    # bitrate
    "bit/s": ("bitrate", 1.0),
    "kbit/s": ("bitrate", 1e3),
    "Mbit/s": ("bitrate", 1e6),
    # velocities (trajectory limits)
    "m/s": ("velocity", 1.0),
    "mm/s": ("velocity", 1e-3),
    "rad/s": ("angular_velocity", 1.0),
    "deg/s": ("angular_velocity", math.pi / 180.0),
    "mm/s^2": ("acceleration", 1e-3),
    "rad/s^2": ("angular_acceleration", 1.0),
    "deg/s^2": ("angular_acceleration", math.pi / 180.0),
    "m/s^3": ("jerk", 1.0),
    "mm/s^3": ("jerk", 1e-3),
    "rad/s^3": ("angular_jerk", 1.0),
    "deg/s^3": ("angular_jerk", math.pi / 180.0),
    # ratio
    "%": ("ratio", 1e-2),
    # voltage and field (insulation tool)
    "V": ("voltage", 1.0),
    "kV": ("voltage", 1e3),
    "V/m": ("field", 1.0),
    "kV/mm": ("field", 1e6),
    "kV/cm": ("field", 1e5),
    "MV/m": ("field", 1e6),
    # data size (disk bounds of traces and post-mortems)
    "B": ("size", 1.0),
    "kB": ("size", 1e3),
    "MB": ("size", 1e6),
    "GB": ("size", 1e9),
    "KiB": ("size", 1024.0),
    "MiB": ("size", 1024.0 ** 2),
    "GiB": ("size", 1024.0 ** 3),
}

# dimension -> accepted unit spellings (for error messages)
DIMENSIONS: dict[str, tuple[str, ...]] = {}
for _u, (_d, _f) in _UNITS.items():
    DIMENSIONS.setdefault(_d, ())
    DIMENSIONS[_d] = DIMENSIONS[_d] + (_u,)

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RE = re.compile(rf"^\s*({_NUMBER})\s*([^\s\d].*?)?\s*$")


def accepted_units(*dimensions: str) -> str:
    """Human list of accepted unit spellings for the given dimensions."""
    units: list[str] = []
    for d in dimensions:
        units.extend(DIMENSIONS.get(d, ()))
    return ", ".join(units)


def pose_text(pose, digits: int = 2) -> str:
    """A pose (roll, pitch, yaw in rad, lift in m; a sequence or a Pose) in the units people
    read: ``roll 2.62 deg, pitch 0.00 deg, yaw 0.00 deg, lift 48.54 mm``."""
    r, p, y, lift = (float(x) for x in pose)
    d = math.degrees
    return (f"roll {d(r):.{digits}f} deg, pitch {d(p):.{digits}f} deg, yaw {d(y):.{digits}f} deg, "
            f"lift {lift * 1e3:.{digits}f} mm")


def parse_quantity(text: object, *dimensions: str) -> float:
    """Parse ``text`` ("5deg", "-3 deg", "74 mm") to an SI float of one of ``dimensions``.

    Raises UnitError naming the accepted units for a bare number, an unknown unit or a
    unit of another dimension. Non-finite values are refused.
    """
    if not dimensions:
        raise ValueError("parse_quantity needs at least one dimension")
    want = accepted_units(*dimensions)
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise UnitError(f"expected a quantity with a unit ({want}), got {text!r}")
    if isinstance(text, (int, float)):
        raise UnitError(f"{text!r} has no unit; expected a number with one of: {want}")
    m = _RE.match(text)
    if not m:
        raise UnitError(f"{text!r} is not a quantity; expected a number with one of: {want}")
    number, unit = m.group(1), m.group(2)
    if not unit:
        raise UnitError(f"{text!r} has no unit; expected a number with one of: {want}")
    unit = unit.replace("·", "*").replace(" ", "")
    if unit not in _UNITS:
        raise UnitError(f"{text!r}: unknown unit {unit!r}; expected one of: {want}")
    dim, factor = _UNITS[unit]
    if dim not in dimensions:
        raise UnitError(
            f"{text!r}: {unit!r} is a unit of {dim}, expected {' or '.join(dimensions)} ({want})"
        )
    value = float(number) * factor
    if not math.isfinite(value):
        raise UnitError(f"{text!r} is not a finite number")
    return value


def quantity_type(*dimensions: str):
    """An argparse ``type=``: a quantity of one of ``dimensions`` returned in SI; a bad one is an
    ``argparse.ArgumentTypeError`` naming the accepted units (argparse adds the option)."""
    import argparse

    def parse(text: str) -> float:
        try:
            return parse_quantity(text, *dimensions)
        except UnitError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    parse.__name__ = f"{'/'.join(dimensions)} quantity ({accepted_units(*dimensions)})"
    return parse
