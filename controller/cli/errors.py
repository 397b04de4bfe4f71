"""cdpsctl's outcomes that are not results: one error shape, one exit code per error code, and
the quantities the user typed (so that a limit is reported in the user's unit).

Every error is ``{"ok": false, "error": {"code", "message", ...}}`` with ``--json`` (on stdout)
and ``cdpsctl <cmd>: error: <message>`` on stderr otherwise; the exit code comes from the code
(controller.service.codes.exit_code_for), never from the message text.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping
from typing import Any

from controller.service.codes import exit_code_for
from controller.units import UnitError, parse_quantity

__all__ = ["CliError", "UserQuantity", "quantity", "in_unit", "report", "error_object"]


class CliError(Exception):
    """An outcome for the user: ``code`` (a key of codes.EXIT_FOR_CODE: ``invalid`` for bad
    input, ``refused`` for a limit, ``failed``, ``not_running``), the message (it names the
    option and the allowed values) and structured details (option, limit, allowed, ...)."""

    def __init__(self, message: str, code: str = "invalid", **details: Any):
        super().__init__(message)
        self.message, self.code, self.details = message, code, details

    def error(self) -> dict:
        return error_object(self.code, self.message, **self.details)


class UserQuantity(float):
    """An SI value that remembers the unit the user wrote it in (``unit``, ``factor``: SI per
    unit), so that messages about it speak that unit."""

    unit: str
    factor: float

    def __new__(cls, si: float, unit: str, factor: float) -> UserQuantity:
        q = super().__new__(cls, si)
        q.unit, q.factor = unit, factor
        return q


def quantity(*dims: str) -> Callable[[str], UserQuantity]:
    """argparse type: a quantity with a unit of ``dims``, as a UserQuantity (SI)."""

    def parse(text: str) -> UserQuantity:
        try:
            si = parse_quantity(text, *dims)
        except UnitError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        unit = text.strip().lstrip("+-0123456789.eE").strip() or "?"
        try:
            factor = parse_quantity(f"1{unit}", *dims)
        except UnitError:  # pragma: no cover - the same unit parsed above
            factor = 1.0
        return UserQuantity(si, unit.replace("°", "deg"), factor)

    parse.__name__ = f"{'/'.join(dims)} quantity"
    return parse


_DISPLAY_SI = {"rad": ("deg", math.pi / 180.0), "m": ("mm", 1e-3), "s": ("s", 1.0)}


def in_unit(x_si: float | None, like: Any = None, si_unit: str = "") -> str:
    """``x_si`` in the unit of ``like`` (a UserQuantity), else in the display unit of the SI
    unit (deg for rad, mm for m): ``18 deg``. A unitless value is printed bare."""
    if x_si is None:
        return "unbounded"
    if isinstance(like, UserQuantity):
        unit, f = like.unit, like.factor
    else:
        unit, f = _DISPLAY_SI.get(si_unit, (si_unit, 1.0))
    v = x_si / f
    return f"{v:.4g} {unit}".strip() if unit else f"{v:.6g}"


def error_object(code: str, message: str, **details: Any) -> dict:
    err = {"code": code, "message": message}
    err.update({k: v for k, v in details.items() if v is not None})
    return err


def _jsonable(x: Any) -> Any:
    if isinstance(x, float):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def report(name: str, error: Mapping[str, Any], as_json: bool) -> int:
    """Print one error (JSON on stdout with ``as_json``, and always a line on stderr) and
    return its exit code."""
    if as_json:
        print(json.dumps({"ok": False, "error": _jsonable(dict(error))}), flush=True)
    sys.stderr.write(f"cdpsctl {name}: error: {error.get('message', '')}\n")
    return exit_code_for(error)
