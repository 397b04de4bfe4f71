"""The calibration file: what ``cdpsctl calibrate --apply`` identified, applied on top of the
configuration when cdpsd loads it (before the model is built).

YAML with units at the edge (``spring_free_length: 0.13057 m``), the date, the drives'
identities and the geometry it was measured on, the samples it came from and the residuals.
:func:`apply_calibration` refuses (ConfigError naming what differs) a file made on other drives
or another geometry. SI inside.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from controller.config_types import Config, ConfigError

__all__ = ["identity", "calibration_document", "write_calibration", "read_calibration",
           "apply_calibration", "load_applied", "FORMAT"]

FORMAT = "cdps-calibration/1"

# parameter name -> SI unit printed in the file
_UNIT = {"spring_free_length": "m", "spring_rate": "N/m", "mass": "kg", "com_along_shaft": "m",
         "axial_rigidity": "N", "hole_friction": "1", "drive_friction": "N", "routing_length": "m"}


def _unit(name: str) -> str:
    for prefix, u in (("axial_rigidity", "N"), ("zero_offset", "m"), ("tension_bias", "N")):
        if name.startswith(prefix):
            return u
    return _UNIT.get(name, "1")


def identity(cfg: Config) -> dict:
    """What a calibration is only valid for: the drives (node, cable, direction, encoder, gear,
    drum) and the geometry (hole radii, lower shaft, hole pairings), SI."""
    j = cfg.joint
    return {
        "drives": [{"cable": d.cable, "node_id": d.node_id, "direction": d.direction,
                    "counts_per_rev": d.counts_per_rev, "gear_ratio": d.gear_ratio,
                    "drum_radius_m": d.drum_radius_m} for d in cfg.drives.nodes],
        "geometry": {"base_hole_radius_m": j.p_m, "platform_hole_radius_m": j.q_m, "lower_shaft_m": j.d1_m,
                     "cables": [[c.name, c.base_hole, c.platform_hole] for c in j.cables]},
    }


def calibration_document(cfg: Config, summary: dict, samples: list[dict], plan: dict) -> dict:
    """The file's content: fitted values with units and sigma, identity, samples, residuals."""
    params = {}
    for p in summary["parameters"]:
        params[p["name"]] = {"value": f"{p['value']:.9g} {_unit(p['name'])}",
                             "sigma": None if p["sigma"] is None else f"{p['sigma']:.3g} {_unit(p['name'])}",
                             "fixed": bool(p["fixed"]), **({"reason": p["reason"]} if p.get("reason") else {})}
    return {"format": FORMAT, "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "config": cfg.source, "identity": identity(cfg), "parameters": params,
            "residual_before_n": summary["residual_before_n"], "residual_after_n": summary["residual_after_n"],
            "plan": plan, "samples": samples,
            **({"fixture": {"pose_si": list(summary["anchor"]["pose"]),
                            "rest_m": [float(x) for x in summary["anchor"]["fixture_rest_m"]]}}
               if summary.get("anchor") and summary["anchor"].get("fixture_rest_m") else {})}


def write_calibration(path: str | os.PathLike, doc: dict) -> Path:
    """Write atomically (a partial file is never read by a starting daemon)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".part")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    os.replace(tmp, p)
    return p


def read_calibration(path: str | os.PathLike) -> dict:
    """Parse a calibration file; ConfigError naming the file and the key on anything wrong."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError("calibration.file", str(p), f"a readable calibration file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError("calibration.file", str(p), f"valid YAML ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigError("calibration.file", str(p), f"a calibration file (format: {FORMAT})")
    if not isinstance(doc.get("parameters"), dict) or not isinstance(doc.get("identity"), dict):
        raise ConfigError("calibration.file", str(p), "parameters and identity mappings")
    return doc


def _si(name: str, raw: Any) -> float:
    unit = _unit(name)
    if isinstance(raw, dict):
        raw = raw.get("value")
    text = str(raw).split()
    try:
        v = float(text[0])
    except (ValueError, IndexError):
        v = math.nan
    if len(text) != 2 or text[1] != unit or not math.isfinite(v):
        raise ConfigError(f"calibration.parameters.{name}", raw, f"a finite number in {unit}, e.g. '1.5 {unit}'")
    return v


# plausible ranges (SI): a value outside is refused, never applied
_RANGE = {"spring_free_length": (0.0, 2.0), "spring_rate": (0.0, 1e7), "mass": (0.0, 100.0),
          "com_along_shaft": (-1.0, 1.0), "axial_rigidity": (1.0, 1e9), "zero_offset": (-0.05, 0.05),
          "tension_bias": (-50.0, 50.0), "hole_friction": (0.0, 2.0), "drive_friction": (-50.0, 50.0),
          "routing_length": (0.0, 100.0)}


def _checked(name: str, v: float) -> float:
    key = next(k for k in _RANGE if name.startswith(k))
    lo, hi = _RANGE[key]
    if not lo < v <= hi if key not in ("zero_offset", "tension_bias", "com_along_shaft", "hole_friction",
                                       "drive_friction", "routing_length") \
            else not lo <= v <= hi:
        raise ConfigError(f"calibration.parameters.{name}", v, f"a value in [{lo:g}, {hi:g}] (SI)")
    return v


def _compare(path: str, got: Any, want: Any, out: list[str]) -> None:
    if isinstance(want, dict):
        for k in want:
            _compare(f"{path}.{k}", (got or {}).get(k) if isinstance(got, dict) else None, want[k], out)
    elif isinstance(want, list):
        g = got if isinstance(got, list) else []
        if len(g) != len(want):
            out.append(f"{path}: {len(g)} entries in the calibration, {len(want)} configured")
            return
        for i, (a, b) in enumerate(zip(g, want)):
            _compare(f"{path}[{i}]", a, b, out)
    elif isinstance(want, float):
        if not isinstance(got, (int, float)) or abs(got - want) > 1e-9 * max(1.0, abs(want)):
            out.append(f"{path}: {got!r} in the calibration, {want!r} configured")
    elif got != want:
        out.append(f"{path}: {got!r} in the calibration, {want!r} configured")


def apply_calibration(cfg: Config, doc: dict, source: str = "") -> Config:
    """``cfg`` with the calibrated values; ConfigError when its identity differs (naming what)."""
    diff: list[str] = []
    _compare("identity", doc.get("identity"), identity(cfg), diff)
    if diff:
        raise ConfigError("calibration.file", source or "<calibration>",
                          "a calibration of these drives and this geometry; it differs in "
                          + "; ".join(diff[:4]) + (" ..." if len(diff) > 4 else ""))
    vals = {n: _checked(n, _si(n, raw)) for n, raw in doc["parameters"].items()}
    j = cfg.joint
    pl = j.payload
    m_total = vals.get("mass", j.platform_mass_kg + pl.mass_kg)
    h_total = vals.get("com_along_shaft", (pl.mass_kg * pl.com_along_shaft_m) / (j.platform_mass_kg + pl.mass_kg))
    m_plat = m_total - pl.mass_kg
    if not m_plat > 0.0:
        raise ConfigError("calibration.parameters.mass", m_total,
                          f"a moving mass above the configured payload ({pl.mass_kg:g} kg)")
    c_plat = (m_total * h_total - pl.mass_kg * pl.com_along_shaft_m) / m_plat
    cables = list(j.cables)
    for i, c in enumerate(cables):
        ea = vals.get(f"axial_rigidity_{i + 1}", vals.get("axial_rigidity", c.axial_rigidity_n))
        cables[i] = replace(c, axial_rigidity_n=ea)
    joint = replace(j, spring_rate_n_per_m=vals.get("spring_rate", j.spring_rate_n_per_m),
                    free_length_m=vals.get("spring_free_length", j.free_length_m), free_length_solved=False,
                    platform_mass_kg=m_plat, platform_com_m=c_plat,
                    cables=tuple(cables))  # type: ignore[arg-type]
    joint = _home_for(joint, cfg)
    nodes = tuple(replace(d, zero_length_m=d.zero_length_m + vals.get(f"zero_offset_{i + 1}", 0.0),
                          tension_bias_n=vals.get(f"tension_bias_{i + 1}", 0.0))
                  for i, d in enumerate(cfg.drives.nodes))
    fixture = doc.get("fixture") or {}
    rest = fixture.get("rest_m")
    if rest is not None and (not isinstance(rest, list) or len(rest) != 4
                             or not all(isinstance(x, (int, float)) and 0.0 < x < 100.0 for x in rest)):
        raise ConfigError("calibration.fixture.rest_m", rest, "4 rest lengths in m, each in (0, 100)")
    applied = {"file": source, "date": doc.get("date"), "home_lift_configured_m": j.home_lift_m,
               "fixture_rest_m": None if rest is None else [float(x) for x in rest],
               "parameters": {n: v for n, v in vals.items()},
               "residual_after_n": doc.get("residual_after_n")}
    return replace(cfg, joint=joint, drives=replace(cfg.drives, nodes=nodes),  # type: ignore[arg-type]
                   calibration=replace(cfg.calibration, applied=applied))


def _home_for(joint, cfg: Config):
    """The home lift at which the calibrated joint carries the pretension (auto-lift at zero
    attitude), so that pretension starts where it will end."""
    from controller.config import model_from_joint
    from controller.config_types import Payload
    from controller.model.statics import PretensionError, auto_lift
    lim = cfg.limits
    try:
        lift = auto_lift(model_from_joint(joint, Payload()), 0.0, 0.0, 0.0, joint.pretension_n,
                         lim.lift_min_m, lim.lift_max_m)
    except PretensionError as e:
        raise ConfigError("calibration.parameters.spring_free_length", joint.free_length_m,
                          f"a free length whose pretension is reachable inside limits.lift ({e})") from None
    return replace(joint, home_lift_m=lift)


def load_applied(cfg: Config) -> Config:
    """cdpsd's step: the calibration of ``cfg.calibration.file`` applied if that file exists
    (a missing default file is no calibration; a configured one that is bad is refused)."""
    path = cfg.calibration.file
    if path is None or not Path(path).exists():
        return cfg
    return apply_calibration(cfg, read_calibration(path), str(path))

