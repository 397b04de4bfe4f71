"""The simulated joint's true parameters (frozen, SI) and their YAML loader (the plant's own).

The plant is the stand-in for hardware: it never asks the controller what the joint is. Its
parameters come from YAML with the configuration's keys and units (``config/joint.yaml``),
optionally overlaid by a *truth file*: a partial YAML with the same keys, giving only what
differs from what the controller believes (e.g. ``joint: {payload: {mass: 0.3 kg}}``), plus a
``plant:`` section for what the configuration has no key for (inertias, friction, servo gains,
cable routing and damping, hole friction). :func:`load_truth` reads both; the result is a
:class:`Truth`. Every error names its key and the allowed range (:class:`TruthError`).

Keys read from the configuration (the rest of it is ignored): ``joint.*`` (geometry, spring,
platform mass, payload, gravity, pretension), ``cables[*]`` (holes, ``drum_radius``,
``axial_rigidity``, ``motor_torque``), ``drives.units`` and ``drives.nodes`` (node id,
direction, counts per rev, gear ratio, rated torque, ``zero_length`` = the encoder offset).
Two derived values are solved by the plant itself from its own geometry: ``free_length:
solve`` (home pose, platform only, every cable at the pretension) and ``zero_length: home``
(the home pose's span length), both from the *configuration's* values, never the truth
overlay's: the spring does not change length because the payload does.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = ["TruthError", "JointTruth", "CableTruth", "DriveTruth", "ServoTruth", "Truth",
           "load_truth", "apply_overlay", "overlay_file", "validate", "parse_si", "home_geometry",
           "solved_free_length", "prototype"]


class TruthError(ValueError):
    """A truth/config value the plant cannot use (the message names the key and the range)."""

    def __init__(self, key: str, value: Any, expected: str):
        super().__init__(f"{key}: got {value!r}, expected {expected}")
        self.key = key


# --------------------------------------------------------------------------- units (edge only)
_UNITS: dict[str, tuple[str, float]] = {
    "m": ("length", 1.0), "mm": ("length", 1e-3), "cm": ("length", 1e-2), "um": ("length", 1e-6),
    "kg": ("mass", 1.0), "g": ("mass", 1e-3),
    "N": ("force", 1.0), "kN": ("force", 1e3),
    "N*m": ("torque", 1.0), "Nm": ("torque", 1.0), "N.m": ("torque", 1.0), "mN*m": ("torque", 1e-3),
    "N/m": ("stiffness", 1.0), "N/mm": ("stiffness", 1e3),
    "N*s/m": ("damping", 1.0),
    "m/s^2": ("acceleration", 1.0), "m/s2": ("acceleration", 1.0),
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6),
    "Hz": ("frequency", 1.0), "kHz": ("frequency", 1e3),
    "1/s": ("rate", 1.0),
    "rad/s": ("angular_velocity", 1.0),
    "deg": ("angle", math.pi / 180.0), "rad": ("angle", 1.0),
    "kg*m^2": ("inertia", 1.0), "g*cm^2": ("inertia", 1e-7),
    "N*m*s/rad": ("rot_damping", 1.0), "mN*m*s/rad": ("rot_damping", 1e-3),
    "N*m/rad": ("rot_stiffness", 1.0),
    "%": ("ratio", 1e-2),
}
_Q = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s\d].*?)?\s*$")


def parse_si(key: str, raw: Any, dim: str) -> float:
    """``"74 mm"`` -> 0.074 (SI) for dimension ``dim``; a plain number only for ``"number"``."""
    if dim == "number":
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise TruthError(key, raw, "a finite number")
        return float(raw)
    m = _Q.match(raw) if isinstance(raw, str) else None
    unit = m.group(2) if m else None
    if unit is None or unit not in _UNITS or _UNITS[unit][0] != dim:
        ok = ", ".join(u for u, (d, _) in _UNITS.items() if d == dim)
        raise TruthError(key, raw, f"a {dim} with its unit ({ok}), e.g. '1.5 {ok.split(', ')[0]}'")
    v = float(m.group(1)) * _UNITS[unit][1]
    if not math.isfinite(v):
        raise TruthError(key, raw, f"a finite {dim}")
    return v


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True, slots=True)
class JointTruth:
    """Geometry (docs/model.md frames), spring and moving masses. The platform is a body of mass
    ``platform_mass_kg`` with its centre of mass ``platform_com_m`` above o along the shaft and
    principal inertias about that centre (x = y by symmetry, z along the shaft); the payload a
    point mass ``payload_com_m`` above o."""

    p_m: float = 0.074
    q_m: float = 0.074
    d1_m: float = 0.050
    home_lift_m: float = 0.050
    pretension_n: float = 23.5
    spring_rate_n_per_m: float = 2000.0
    free_length_m: float = math.nan          # nan: solved at load (see module doc)
    spring_damping_n_s_per_m: float = 0.0
    platform_mass_kg: float = 0.5
    platform_com_m: float = 0.0
    # ASSUMPTION: a 0.5 kg disc of 90 mm radius (holes at 74 mm): Ixx = m R^2/4, Izz = m R^2/2
    platform_inertia_xx_kg_m2: float = 1.0125e-3
    platform_inertia_zz_kg_m2: float = 2.025e-3
    payload_mass_kg: float = 0.0
    payload_com_m: float = 0.0
    gravity_m_s2: tuple[float, float, float] = (0.0, 0.0, -9.81)
    # mechanical end stops (the linear bearing's travel, the universal joint's tilt)
    lift_stop_m: tuple[float, float] = (0.020, 0.080)
    tilt_stop_rad: float = math.radians(35.0)
    stop_stiffness_n_per_m: float = 2.0e5     # lift stop; tilt stop = this * q^2 per rad
    stop_damping_ratio: float = 0.5


@dataclass(frozen=True, slots=True)
class CableTruth:
    """One cable: holes, drum, elasticity (E*A, Kelvin-Voigt time constant), the routing from
    the drum to the base hole (its stretched length at the pretension; 0 = drum at the hole)
    and the capstan friction coefficient where it passes the base hole (kinetic; static =
    ``stiction_ratio`` x kinetic)."""

    name: str
    base_hole: str
    platform_hole: str
    drum_radius_m: float = 0.010
    axial_rigidity_n: float = 4700.0
    damping_s: float = 2.5e-4
    routing_length_m: float = 0.0
    hole_friction: float = 0.0
    stiction_ratio: float = 1.3


@dataclass(frozen=True, slots=True)
class ServoTruth:
    """A drive's CSP servo: position loop P (1/s), velocity loop PI (N*m*s/rad, integral time
    s), velocity estimate from encoder counts low-pass filtered at ``velocity_filter_hz``,
    torque actual (0x6077) reported through a low-pass at ``torque_filter_hz``."""

    position_gain_1_s: float = 150.0
    velocity_gain_nm_s: float = 0.045
    integral_time_s: float = 0.004
    velocity_filter_hz: float = 800.0
    torque_filter_hz: float = 200.0


@dataclass(frozen=True, slots=True)
class DriveTruth:
    """One drive and its motor: CANopen units, the encoder offset (``zero_length_m``: span rest
    length at count 0), rotor + drum inertia and friction at the motor shaft."""

    node_id: int
    cable: str
    direction: int
    counts_per_rev: int = 65536
    gear_ratio: float = 1.0
    rated_torque_nm: float = 2.12
    zero_length_m: float = math.nan
    eds_path: str = ""
    # ASSUMPTION: a 2.12 N*m servo motor (rotor ~3.5e-5 kg m^2) + a 10 mm aluminium drum
    inertia_kg_m2: float = 5.0e-5
    coulomb_nm: float = 0.003
    coulomb_transition_rad_s: float = 0.02
    viscous_nm_s: float = 1.0e-5
    servo: ServoTruth = field(default_factory=ServoTruth)


@dataclass(frozen=True, slots=True)
class Truth:
    """Everything the plant is. ``step_s``: the fixed internal step (s)."""

    joint: JointTruth
    cables: tuple[CableTruth, CableTruth, CableTruth, CableTruth]
    drives: tuple[DriveTruth, DriveTruth, DriveTruth, DriveTruth]
    step_s: float = 2.0e-4
    max_advance_s: float = 0.25
    source: str = ""

    @property
    def node_ids(self) -> tuple[int, ...]:
        return tuple(d.node_id for d in self.drives)


def _pos(key: str, v: float, *, zero_ok: bool = False, hi: float = math.inf) -> None:
    ok = (v >= 0.0 if zero_ok else v > 0.0) and v <= hi and math.isfinite(v)
    if not ok:
        raise TruthError(key, v, f"a finite value {'>=' if zero_ok else '>'} 0" +
                         (f" and <= {hi:g}" if hi < math.inf else "") + " (SI)")


def validate(t: Truth) -> Truth:
    """``t`` if every value is usable, else TruthError naming the key (called once at load)."""
    j = t.joint
    for k in ("p_m", "q_m", "d1_m", "home_lift_m", "spring_rate_n_per_m", "platform_mass_kg",
              "platform_inertia_xx_kg_m2", "platform_inertia_zz_kg_m2", "free_length_m",
              "tilt_stop_rad", "stop_stiffness_n_per_m"):
        _pos(f"joint.{k}", getattr(j, k))
    for k in ("pretension_n", "spring_damping_n_s_per_m", "payload_mass_kg", "stop_damping_ratio"):
        _pos(f"joint.{k}", getattr(j, k), zero_ok=True)
    if len(t.cables) != 4 or len(t.drives) != 4:
        raise TruthError("cables/drives", (len(t.cables), len(t.drives)), "4 cables and 4 drives")
    for i, c in enumerate(t.cables):
        if c.base_hole not in ("P1", "P2") or c.platform_hole not in ("Q1", "Q2"):
            raise TruthError(f"cables[{i}].base_hole/platform_hole", (c.base_hole, c.platform_hole),
                             "P1|P2 and Q1|Q2")
        _pos(f"cables[{i}].drum_radius", c.drum_radius_m, hi=1.0)
        _pos(f"cables[{i}].axial_rigidity", c.axial_rigidity_n)
        _pos(f"plant.cables[{i}].damping", c.damping_s, zero_ok=True, hi=0.01)
        _pos(f"plant.cables[{i}].routing_length", c.routing_length_m, zero_ok=True, hi=100.0)
        _pos(f"plant.cables[{i}].hole_friction", c.hole_friction, zero_ok=True, hi=2.0)
        if c.hole_friction > 0.0 and not c.routing_length_m > 0.0:
            raise TruthError(f"plant.cables[{i}].hole_friction", c.hole_friction,
                             "0 unless plant.cables[*].routing_length > 0 (friction needs the "
                             "elastic routing on the drum's side of the hole)")
        if not c.stiction_ratio >= 1.0:
            raise TruthError(f"plant.cables[{i}].stiction_ratio", c.stiction_ratio, "a ratio >= 1")
    for i, d in enumerate(t.drives):
        if d.direction not in (1, -1):
            raise TruthError(f"drives.nodes[{i}].direction", d.direction, "1 or -1")
        if not 1 <= d.node_id <= 127:
            raise TruthError(f"drives.nodes[{i}].node_id", d.node_id, "1..127")
        _pos(f"drives.nodes[{i}].zero_length", d.zero_length_m, hi=10.0)
        for k in ("gear_ratio", "rated_torque_nm", "inertia_kg_m2"):
            _pos(f"drives[{i}].{k}", getattr(d, k))
        for k in ("coulomb_nm", "viscous_nm_s"):
            _pos(f"plant.drives[{i}].{k}", getattr(d, k), zero_ok=True)
        _pos(f"plant.drives[{i}].coulomb_transition", d.coulomb_transition_rad_s)
        s = d.servo
        for k in ("position_gain_1_s", "velocity_gain_nm_s", "integral_time_s", "velocity_filter_hz",
                  "torque_filter_hz"):
            _pos(f"plant.drives[{i}].servo.{k}", getattr(s, k))
    if len(set(t.node_ids)) != 4:
        raise TruthError("drives.nodes[*].node_id", t.node_ids, "4 distinct node ids")
    if not 1e-6 <= t.step_s <= 2.0e-4:
        raise TruthError("plant.step", t.step_s, "an internal step in [1 us, 200 us] (>= 5 kHz)")
    _pos("plant.max_advance", t.max_advance_s, hi=10.0)
    return t


# --------------------------------------------------------------------------- derived values
def home_geometry(j: JointTruth, base_hole: str, platform_hole: str) -> tuple[float, float]:
    """(span length L (m), cos of the angle between the span and the shaft) at the home pose."""
    P = (0.0, -j.p_m if base_hole == "P1" else j.p_m, -j.d1_m)
    Q = (-j.q_m if platform_hole == "Q1" else j.q_m, 0.0, j.home_lift_m)
    v = (P[0] - Q[0], P[1] - Q[1], P[2] - Q[2])
    L = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    return L, v[2] / L


def solved_free_length(j: JointTruth, cables: tuple[CableTruth, ...]) -> float:
    """Spring free length l0 (m) holding the home pose with every cable at the pretension and
    the platform's own weight (axial balance along the shaft, which is +Z at home)."""
    cable_axial = sum(j.pretension_n * home_geometry(j, c.base_hole, c.platform_hole)[1] for c in cables)
    fk = -cable_axial - j.platform_mass_kg * j.gravity_m_s2[2]   # spring force, > 0 compressing
    return j.d1_m + j.home_lift_m + fk / j.spring_rate_n_per_m


# --------------------------------------------------------------------------- YAML
class _Sec:
    def __init__(self, path: str, data: Any):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise TruthError(path or "<top>", data, "a mapping")
        self.path, self.data = path, data

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def sub(self, k: str) -> _Sec:
        return _Sec(self.key(k), self.data.get(k))

    def get(self, k: str, dim: str, default: float) -> float:
        return parse_si(self.key(k), self.data[k], dim) if k in self.data else default

    def only(self, allowed: set[str]) -> None:
        extra = set(self.data) - allowed
        if extra:
            raise TruthError(self.key(sorted(extra)[0]), self.data[sorted(extra)[0]],
                             f"one of the keys {', '.join(sorted(allowed))}")


def _joint(sec: _Sec, j: JointTruth, strict: bool) -> JointTruth:
    kw: dict[str, Any] = {}
    for k, f, dim in (("base_hole_radius", "p_m", "length"), ("platform_hole_radius", "q_m", "length"),
                      ("lower_shaft", "d1_m", "length"), ("home_lift", "home_lift_m", "length"),
                      ("pretension", "pretension_n", "force")):
        kw[f] = sec.get(k, dim, getattr(j, f))
    sp = sec.sub("spring")
    kw["spring_rate_n_per_m"] = sp.get("rate", "stiffness", j.spring_rate_n_per_m)
    if "free_length" in sp.data:
        kw["free_length_m"] = math.nan if sp.data["free_length"] == "solve" else \
            parse_si(sp.key("free_length"), sp.data["free_length"], "length")
    pl = sec.sub("platform")
    kw["platform_mass_kg"] = pl.get("mass", "mass", j.platform_mass_kg)
    pay = sec.sub("payload")
    kw["payload_mass_kg"] = pay.get("mass", "mass", j.payload_mass_kg)
    kw["payload_com_m"] = pay.get("com_along_shaft", "length", j.payload_com_m)
    if "gravity" in sec.data:
        g = sec.data["gravity"]
        if not isinstance(g, list) or len(g) != 3:
            raise TruthError(sec.key("gravity"), g, "a list of 3 accelerations")
        kw["gravity_m_s2"] = tuple(parse_si(f"{sec.key('gravity')}[{i}]", v, "acceleration")
                                   for i, v in enumerate(g))
    if not strict:
        sec.only({"base_hole_radius", "platform_hole_radius", "lower_shaft", "home_lift", "pretension",
                  "spring", "platform", "payload", "gravity"})
        sp.only({"rate", "free_length"})
        pl.only({"mass"})
        pay.only({"mass", "com_along_shaft"})
    return replace(j, **kw)


def _list_items(path: str, raw: Any, names: list[str], by: str) -> list[tuple[int, _Sec]]:
    """Items of a list, matched to the existing entries by position (full list) or by ``by``."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise TruthError(path, raw, f"a list of mappings (each naming its {by})")
    out = []
    for k, item in enumerate(raw):
        sec = _Sec(f"{path}[{k}]", item)
        if by in sec.data:
            name = str(sec.data[by])
            if name not in names:
                raise TruthError(sec.key(by), sec.data[by], f"one of {', '.join(names)}")
            out.append((names.index(name), sec))
        elif len(raw) == len(names):
            out.append((k, sec))
        else:
            raise TruthError(sec.key(by), None, f"the {by} this entry overrides")
    return out


def _merge_yaml(truth: Truth, data: Any, base_dir: Path, *, is_config: bool) -> Truth:
    root = _Sec("", data)
    if not is_config:
        root.only({"joint", "cables", "drives", "plant"})
    joint = _joint(root.sub("joint"), truth.joint, strict=is_config)
    cables = list(truth.cables)
    cnames = [c.name for c in cables]
    for i, sec in _list_items("cables", root.data.get("cables"), cnames, "name"):
        c = cables[i]
        kw: dict[str, Any] = {"drum_radius_m": sec.get("drum_radius", "length", c.drum_radius_m),
                              "axial_rigidity_n": sec.get("axial_rigidity", "force", c.axial_rigidity_n)}
        for k in ("base_hole", "platform_hole"):
            if k in sec.data:
                kw[k] = str(sec.data[k])
        if not is_config:
            sec.only({"name", "drum_radius", "axial_rigidity", "base_hole", "platform_hole"})
        cables[i] = replace(c, **kw)
    drives = list(truth.drives)
    dsec = root.sub("drives")
    units = dsec.sub("units")
    zl_home = units.data.get("zero_length") == "home"
    for i, d in enumerate(drives):
        kw = {"gear_ratio": units.get("gear_ratio", "number", d.gear_ratio),
              "rated_torque_nm": units.get("rated_torque", "torque", d.rated_torque_nm)}
        if "counts_per_rev" in units.data:
            kw["counts_per_rev"] = int(units.get("counts_per_rev", "number", 0))
        if "zero_length" in units.data and not zl_home:
            kw["zero_length_m"] = parse_si(units.key("zero_length"), units.data["zero_length"], "length")
        elif zl_home:
            kw["zero_length_m"] = math.nan
        if "eds" in units.data:
            eds = str(units.data["eds"])
            kw["eds_path"] = eds if os.path.isabs(eds) else str((base_dir / eds).resolve())
        drives[i] = replace(d, **kw)
    for i, sec in _list_items("drives.nodes", dsec.data.get("nodes"), [d.cable for d in drives], "cable"):
        d = drives[i]
        kw = {}
        if "node_id" in sec.data:
            kw["node_id"] = int(sec.get("node_id", "number", 0))
        if "direction" in sec.data:
            kw["direction"] = int(sec.get("direction", "number", 0))
        if "zero_length" in sec.data:
            kw["zero_length_m"] = parse_si(sec.key("zero_length"), sec.data["zero_length"], "length")
        if not is_config:
            sec.only({"cable", "node_id", "direction", "zero_length"})
        drives[i] = replace(d, **kw)
    if not is_config:
        dsec.only({"units", "nodes"})
        units.only({"gear_ratio", "rated_torque", "counts_per_rev", "zero_length"})
    step, adv = truth.step_s, truth.max_advance_s
    psec = root.sub("plant")
    if psec.data:
        joint, cables, drives, step, adv = _plant(psec, joint, cables, drives, step, adv)
    return Truth(joint=joint, cables=tuple(cables), drives=tuple(drives), step_s=step,  # type: ignore[arg-type]
                 max_advance_s=adv, source=truth.source)


def _plant(sec: _Sec, joint, cables, drives, step, adv):
    sec.only({"step", "max_advance", "platform", "spring", "stops", "cables", "drives"})
    step = sec.get("step", "time", step)
    adv = sec.get("max_advance", "time", adv)
    pl = sec.sub("platform")
    pl.only({"com_along_shaft", "inertia_xx", "inertia_zz"})
    sp = sec.sub("spring")
    sp.only({"damping"})
    st = sec.sub("stops")
    st.only({"tilt", "lift", "stiffness", "damping_ratio"})
    kw = {"platform_com_m": pl.get("com_along_shaft", "length", joint.platform_com_m),
          "platform_inertia_xx_kg_m2": pl.get("inertia_xx", "inertia", joint.platform_inertia_xx_kg_m2),
          "platform_inertia_zz_kg_m2": pl.get("inertia_zz", "inertia", joint.platform_inertia_zz_kg_m2),
          "spring_damping_n_s_per_m": sp.get("damping", "damping", joint.spring_damping_n_s_per_m),
          "tilt_stop_rad": st.get("tilt", "angle", joint.tilt_stop_rad),
          "stop_stiffness_n_per_m": st.get("stiffness", "stiffness", joint.stop_stiffness_n_per_m),
          "stop_damping_ratio": st.get("damping_ratio", "number", joint.stop_damping_ratio)}
    if "lift" in st.data:
        lo_hi = st.data["lift"]
        if not isinstance(lo_hi, list) or len(lo_hi) != 2:
            raise TruthError(st.key("lift"), lo_hi, "[min, max] lengths")
        kw["lift_stop_m"] = tuple(parse_si(st.key("lift"), v, "length") for v in lo_hi)
    joint = replace(joint, **kw)
    cnames = [c.name for c in cables]
    for i, cs in _list_items(sec.key("cables"), sec.data.get("cables"), cnames, "name"):
        cs.only({"name", "damping", "routing_length", "hole_friction", "stiction_ratio"})
        c = cables[i]
        cables[i] = replace(c, damping_s=cs.get("damping", "time", c.damping_s),
                            routing_length_m=cs.get("routing_length", "length", c.routing_length_m),
                            hole_friction=cs.get("hole_friction", "number", c.hole_friction),
                            stiction_ratio=cs.get("stiction_ratio", "number", c.stiction_ratio))
    dnames = [d.cable for d in drives]
    raw = sec.data.get("drives")
    if isinstance(raw, dict):   # one mapping: every drive
        raw = [dict(raw, cable=n) for n in dnames]
    for i, ds in _list_items(sec.key("drives"), raw, dnames, "cable"):
        ds.only({"cable", "inertia", "coulomb", "coulomb_transition", "viscous", "servo"})
        d = drives[i]
        sv = ds.sub("servo")
        sv.only({"position_gain", "velocity_gain", "integral_time", "velocity_filter", "torque_filter"})
        s = d.servo
        servo = replace(s, position_gain_1_s=sv.get("position_gain", "rate", s.position_gain_1_s),
                        velocity_gain_nm_s=sv.get("velocity_gain", "rot_damping", s.velocity_gain_nm_s),
                        integral_time_s=sv.get("integral_time", "time", s.integral_time_s),
                        velocity_filter_hz=sv.get("velocity_filter", "frequency", s.velocity_filter_hz),
                        torque_filter_hz=sv.get("torque_filter", "frequency", s.torque_filter_hz))
        drives[i] = replace(d, inertia_kg_m2=ds.get("inertia", "inertia", d.inertia_kg_m2),
                            coulomb_nm=ds.get("coulomb", "torque", d.coulomb_nm),
                            coulomb_transition_rad_s=ds.get("coulomb_transition", "angular_velocity",
                                                            d.coulomb_transition_rad_s),
                            viscous_nm_s=ds.get("viscous", "rot_damping", d.viscous_nm_s), servo=servo)
    return joint, cables, drives, step, adv


def prototype() -> Truth:
    """docs/model.md's prototype (used as the base the configuration file overrides)."""
    holes = (("1", "P1", "Q2"), ("2", "P1", "Q1"), ("3", "P2", "Q2"), ("4", "P2", "Q1"))
    j = JointTruth()
    cables = tuple(CableTruth(name=n, base_hole=b, platform_hole=q) for n, b, q in holes)
    drives = tuple(DriveTruth(node_id=k + 1, cable=n, direction=1 if k % 2 == 0 else -1,
                              zero_length_m=home_geometry(j, b, q)[0])
                   for k, (n, b, q) in enumerate(holes))
    return validate(Truth(joint=replace(j, free_length_m=solved_free_length(j, cables)),
                          cables=cables, drives=drives))  # type: ignore[arg-type]


def _complete(t: Truth, belief: Truth | None) -> Truth:
    """Solve the derived values (free length, zero lengths) from ``belief`` where they are nan."""
    ref = belief or t
    j = t.joint
    if math.isnan(j.free_length_m):
        j = replace(j, free_length_m=solved_free_length(ref.joint, ref.cables))
    drives = tuple(replace(d, zero_length_m=home_geometry(ref.joint, c.base_hole, c.platform_hole)[0])
                   if math.isnan(d.zero_length_m) else d for d, c in zip(t.drives, ref.cables))
    return replace(t, joint=j, drives=drives)


def apply_overlay(truth: Truth, data: Any, base_dir: Path | str = ".", source: str = "") -> Truth:
    """``truth`` with a truth file's values (a parsed partial YAML) applied; the derived values
    keep following the configuration (``truth``)."""
    out = _merge_yaml(truth, data, Path(base_dir), is_config=False)
    return validate(_complete(replace(out, source=source or truth.source), truth))


def _read_yaml(path: str | os.PathLike, what: str) -> Any:
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except OSError as e:
        raise TruthError(what, str(path), f"a readable YAML file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise TruthError(what, str(path), f"valid YAML ({e})") from None


_REQUIRED = ("joint.base_hole_radius", "joint.platform_hole_radius", "joint.lower_shaft", "joint.home_lift",
             "joint.pretension", "joint.spring.rate", "joint.spring.free_length", "joint.platform.mass",
             "joint.gravity", "cables", "drives.units.eds", "drives.units.counts_per_rev",
             "drives.units.gear_ratio", "drives.units.rated_torque", "drives.units.zero_length", "drives.nodes")


def _require(data: Any) -> None:
    """A configuration file must name every key the plant reads (a truth file need not)."""
    for key in _REQUIRED:
        node = data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise TruthError(key, None, "present in the configuration file")
            node = node[part]
    for k in ("cables", "drives.nodes"):
        v = data["cables"] if k == "cables" else data["drives"]["nodes"]
        if not isinstance(v, list) or len(v) != 4:
            raise TruthError(k, v, "a list of 4 entries")


def load_truth(config_path: str | os.PathLike, truth_path: str | os.PathLike | None = None) -> Truth:
    """The plant's truth: the configuration file (its keys the plant uses), then the truth
    file's overrides if given. Raises TruthError naming the key."""
    cfg_data = _read_yaml(config_path, "--config")
    _require(cfg_data)
    base_dir = Path(config_path).resolve().parent
    belief = _merge_yaml(prototype(), cfg_data, base_dir, is_config=True)
    belief = validate(_complete(replace(belief, source=str(config_path)), None))
    if truth_path is None:
        return belief
    return overlay_file(belief, truth_path)


def overlay_file(truth: Truth, truth_path: str | os.PathLike) -> Truth:
    """``truth`` with the truth file ``truth_path`` applied (see :func:`apply_overlay`)."""
    data = _read_yaml(truth_path, "--truth")
    return apply_overlay(truth, data, Path(truth_path).resolve().parent,
                         source=f"{truth.source} + {truth_path}")
