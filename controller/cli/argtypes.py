"""cdpsctl's argument types for the daemon commands: a speed fraction, a duration, a bounded
count or rate, a simulator fault value. Each bad value is an ``argparse.ArgumentTypeError``
naming what was expected, with its unit (argparse adds the option)."""

from __future__ import annotations

import argparse
import math

from controller.units import UnitError, parse_quantity

__all__ = ["fraction", "positive_seconds", "bounded", "sim_value", "SimValue"]


_SPEED_TEXT = ("expected a percentage of the configured velocity/acceleration/jerk limits in (0, 100] % "
               "(e.g. 50%), or the same as a fraction 0.5")


def fraction(text: str) -> float:
    """--speed: 0.5 or 50% (a ratio has no other unit)."""
    t = text.strip()
    try:
        x = float(t[:-1]) / 100.0 if t.endswith("%") else float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {_SPEED_TEXT}") from None
    if not (math.isfinite(x) and 0.0 < x <= 1.0):
        raise argparse.ArgumentTypeError(f"{text!r}: {_SPEED_TEXT}")
    return x


def positive_seconds(text: str) -> float:
    """A duration: ``5s``, ``500ms`` or a bare number of seconds (the options that take it are
    durations, whose one SI unit is the second; README "Operating the joint")."""
    try:
        x = parse_quantity(text, "time")
    except UnitError:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a duration, e.g. 5, 5s or 500ms") from None
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a duration > 0 s")
    return x


def bounded(kind, lo, hi, unit: str, what: str = ""):
    """argparse type: an int or float in lo..hi; ``unit`` (Hz) or what it counts (faults),
    ``what`` what it is (a node id), for the message."""
    def parse(text: str):
        rng = f"{what + ' ' if what else ''}{lo:g}..{hi:g} {unit}".strip()
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {'a whole number' if kind is int else 'a number'}: "
                                             f"{rng}") from None
        if not (lo <= x <= hi):  # NaN fails too
            raise argparse.ArgumentTypeError(f"{text!r}: expected {rng}")
        return x
    parse.__name__ = f"{kind.__name__} in {lo:g}..{hi:g}"
    return parse


class SimValue(float):
    """--value of sim inject: a force (``30N``, a spike) or a bare number (an EMCY code,
    ``0x8611``); ``has_unit`` tells which the user wrote."""

    has_unit: bool


def sim_value(text: str) -> SimValue:
    try:
        x, unit = parse_quantity(text, "force"), True
    except UnitError:
        try:
            x, unit = float(int(text, 0)), False
        except ValueError:
            try:
                x, unit = float(text), False
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r}: expected a force for spike (e.g. 30N) or an "
                                                 f"EMCY error code for emcy (e.g. 0x8611)") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite value (e.g. 30N or 0x8611)")
    v = SimValue(x)
    v.has_unit = unit
    return v
