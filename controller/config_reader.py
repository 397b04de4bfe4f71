"""The configuration reader: one YAML mapping at a time, each value parsed with its unit into
SI and bounded, every error a ConfigError naming the key, the value and what was expected;
unknown keys are named with the nearest known one. Used by controller.config's section parsers."""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from controller import config_paths
from controller.config_types import ConfigError
from controller.units import UnitError, accepted_units, parse_quantity

__all__ = ["Section", "bound", "path_value", "count", "is_off", "flag"]


class Section:
    """Reads one mapping of the YAML tree, remembering which keys were used."""

    def __init__(self, path: str, data: Any):
        if not isinstance(data, dict):
            raise ConfigError(path or "<root>", data, "a mapping of keys")
        self.path, self.data, self.used = path, data, set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def raw(self, k: str) -> Any:
        if k not in self.data:
            raise ConfigError(self.key(k), None, "this key to be present (missing)")
        self.used.add(k)
        return self.data[k]

    def has(self, k: str) -> bool:
        return k in self.data

    def sub(self, k: str) -> Section:
        return Section(self.key(k), self.raw(k))

    def q(self, k: str, dim: str, *, lo: float | None = None, hi: float | None = None,
          lo_open: bool = True, value: Any = ..., key: str | None = None) -> float:
        """A quantity of dimension ``dim`` in SI, optionally bounded (lo exclusive by default)."""
        v = self.raw(k) if value is ... else value
        name = key or self.key(k)
        try:
            x = parse_quantity(v, dim)
        except UnitError as e:
            raise ConfigError(name, v, f"a {dim} with a unit ({accepted_units(dim)}): {e}") from None
        bound(name, v, x, lo, hi, lo_open)
        return x

    def number(self, k: str, *, lo: float | None = None, hi: float | None = None,
               integer: bool = False, lo_open: bool = False) -> float:
        v = self.raw(k)
        ok = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok or not math.isfinite(float(v)):
            raise ConfigError(self.key(k), v, "an integer" if integer else "a plain number")
        bound(self.key(k), v, float(v), lo, hi, lo_open)
        return int(v) if integer else float(v)

    def string(self, k: str, choices: Iterable[str] | None = None) -> str:
        v = self.raw(k)
        if not isinstance(v, str) or not v:
            raise ConfigError(self.key(k), v, "a non-empty string")
        if choices is not None and v not in choices:
            raise ConfigError(self.key(k), v, "one of " + ", ".join(choices))
        return v

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used, key=str)
        if unknown:
            known = sorted(self.used)
            near = difflib.get_close_matches(str(unknown[0]), known, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]}? " if near else ""
            raise ConfigError(self.key(str(unknown[0])), self.data[unknown[0]],
                              f"no such key here (unknown; {hint}known keys: " + ", ".join(known) + ")")


def bound(name: str, raw: Any, x: float, lo: float | None, hi: float | None, lo_open: bool) -> None:
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise ConfigError(name, raw, f"a value {'>' if lo_open else '>='} {lo:g} (SI)")
    if hi is not None and x > hi:
        raise ConfigError(name, raw, f"a value <= {hi:g} (SI)")


def path_value(sec: Section, k: str, base_dir: Path, state_sub: str, *, none_ok: bool = False) -> str | None:
    """A path value, one rule for every path key: absolute, or relative to the configuration
    file's directory; ``default``: ``state_sub`` in the state directory (config_paths.state_dir);
    ``none`` (if allowed): None."""
    v = sec.raw(k)
    if none_ok and v in (None, "none"):
        return None
    if not isinstance(v, str) or not v:
        raise ConfigError(sec.key(k), v, ("'none', " if none_ok else "")
                          + "'default' (the state directory) or a directory path (relative to the configuration file)")
    if v == "default":
        return str(config_paths.state_dir() / state_sub)
    return str(Path(v)) if os.path.isabs(v) else str((Path(base_dir) / v).resolve())


def count(sec: Section, k: str, lo: int, hi: int) -> int:
    v = sec.raw(k)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ConfigError(sec.key(k), v, f"a whole number of files in [{lo}, {hi}]")
    return int(v)


def is_off(v: Any) -> bool:
    """``off`` as the comments write it: YAML 1.1 reads a bare off as false, quoted "off" as text."""
    return v is False or v == "off"


def flag(sec: Section, k: str) -> bool:
    v = sec.raw(k)
    if not isinstance(v, bool):
        raise ConfigError(sec.key(k), v, "true or false")
    return v
