"""config/insulation.yaml -> frozen dataclasses in SI units (validated once, here).

Every error is an ``InsulationConfigError`` naming the key, the value and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from controller.config_paths import packaged
from controller.units import UnitError, accepted_units, parse_quantity

__all__ = [
    "InsulationConfigError", "GeometryConfig", "ElectricalConfig", "EvaluationConfig",
    "SolverConfig", "InsulationConfig", "load_insulation_config", "parse_insulation_config",
    "DEFAULT_PATH", "VOLTAGE_MEANINGS",
]

DEFAULT_PATH = packaged("insulation.yaml")  # shipped in the package (config/insulation.yaml)
VOLTAGE_MEANINGS = ("rms", "peak", "line_to_line_rms")


class InsulationConfigError(ValueError):
    """A key of the insulation configuration is missing, unknown, malformed or inconsistent."""

    def __init__(self, key: str, value: Any, expected: str):
        self.key, self.value, self.expected = key, value, expected
        super().__init__(f"insulation config key '{key}': got {value!r}; expected {expected}")


@dataclass(frozen=True)
class GeometryConfig:
    """Axisymmetric joint geometry [m]; see config/insulation.yaml for the assumptions."""

    platform_radius_m: float
    platform_thickness_m: float
    platform_separation_m: float
    plate_radius_m: float
    plate_thickness_m: float
    spring_mean_radius_m: float
    spring_wire_diameter_m: float
    plate_eps_r: float
    plate_material: str


@dataclass(frozen=True)
class ElectricalConfig:
    """Applied voltage [V] with its meaning, energised side, air strength [V/m] and meaning."""

    applied_voltage_v: float
    voltage_meaning: str
    energized_platform: str
    air_strength_v_per_m: float
    air_strength_meaning: str

    @property
    def electrode_rms_v(self) -> float:
        """RMS potential of the energised platform to ground [V]."""
        if self.voltage_meaning == "rms":
            return self.applied_voltage_v
        if self.voltage_meaning == "peak":
            return self.applied_voltage_v / math.sqrt(2.0)
        return self.applied_voltage_v / math.sqrt(3.0)

    @property
    def air_strength_rms_v_per_m(self) -> float:
        s = self.air_strength_v_per_m
        return s if self.air_strength_meaning == "rms" else s / math.sqrt(2.0)

    def describe(self) -> str:
        v = self.applied_voltage_v / 1e3
        return {
            "rms": f"{v:g} kV RMS between the energised platform and ground (50 Hz AC, quasi-static)",
            "peak": f"{v:g} kV peak between the energised platform and ground",
            "line_to_line_rms": (f"{v:g} kV line-to-line RMS system voltage; the energised platform is at "
                                 f"{v / math.sqrt(3):.3f} kV RMS phase-to-ground"),
        }[self.voltage_meaning]


@dataclass(frozen=True)
class EvaluationConfig:
    line: str
    distance_m: float
    points: int


@dataclass(frozen=True)
class SolverConfig:
    contour_spacing_m: float
    assignment_factor: float


@dataclass(frozen=True)
class InsulationConfig:
    geometry: GeometryConfig
    electrical: ElectricalConfig
    evaluation: EvaluationConfig
    sweep_thickness_m: tuple[float, ...]
    solver: SolverConfig


class _Section:
    def __init__(self, data: Any, path: str, keys: tuple[str, ...]):
        if not isinstance(data, dict):
            raise InsulationConfigError(path or "<root>", data, "a mapping of keys")
        unknown = [k for k in data if k not in keys]
        if unknown:
            raise InsulationConfigError(self._join(path, str(unknown[0])), data[unknown[0]],
                                        "one of the known keys: " + ", ".join(keys))
        self.data, self.path = data, path

    @staticmethod
    def _join(path: str, k: str) -> str:
        return f"{path}.{k}" if path else k

    def key(self, k: str) -> str:
        return self._join(self.path, k)

    def raw(self, k: str) -> Any:
        if k not in self.data:
            raise InsulationConfigError(self.key(k), None, "this key to be present (missing)")
        return self.data[k]

    def quantity(self, k: str, dim: str, lo: float, hi: float, lo_open: bool = True) -> float:
        v = self.raw(k)
        return _quantity(self.key(k), v, dim, lo, hi, lo_open)

    def number(self, k: str, lo: float, hi: float, integer: bool = False) -> float:
        v = self.raw(k)
        ok = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok or not math.isfinite(float(v)):
            raise InsulationConfigError(self.key(k), v, "an integer" if integer else "a plain number")
        if not (lo <= v <= hi):
            raise InsulationConfigError(self.key(k), v, f"a value in [{lo:g}, {hi:g}]")
        return v

    def choice(self, k: str, choices: tuple[str, ...]) -> str:
        v = self.raw(k)
        if v not in choices:
            raise InsulationConfigError(self.key(k), v, "one of " + ", ".join(choices))
        return v

    def text(self, k: str) -> str:
        v = self.raw(k)
        if not isinstance(v, str) or not v.strip():
            raise InsulationConfigError(self.key(k), v, "a non-empty string")
        return v


def _quantity(key: str, v: Any, dim: str, lo: float, hi: float, lo_open: bool = True) -> float:
    try:
        x = parse_quantity(v, dim)
    except UnitError as e:
        raise InsulationConfigError(key, v, f"a {dim} with a unit ({accepted_units(dim)}): {e}") from None
    if (x <= lo) if lo_open else (x < lo):
        raise InsulationConfigError(key, v, f"a {dim} {'>' if lo_open else '>='} {lo:g} (SI)")
    if x > hi:
        raise InsulationConfigError(key, v, f"a {dim} <= {hi:g} (SI)")
    return x


def parse_insulation_config(data: Any) -> InsulationConfig:
    """Validate a parsed YAML mapping; raises InsulationConfigError naming the key."""
    root = _Section(data, "", ("geometry", "materials", "electrical", "evaluation", "sweep", "solver"))
    g = _Section(root.raw("geometry"), "geometry", (
        "platform_radius", "platform_thickness", "platform_separation", "plate_radius",
        "plate_thickness", "spring_mean_radius", "spring_wire_diameter"))
    mat = _Section(root.raw("materials"), "materials", ("plate_material", "plate_relative_permittivity"))
    el = _Section(root.raw("electrical"), "electrical", (
        "applied_voltage", "voltage_meaning", "energized_platform", "air_strength",
        "air_strength_meaning"))
    ev = _Section(root.raw("evaluation"), "evaluation", ("line", "distance", "points"))
    sw = _Section(root.raw("sweep"), "sweep", ("plate_thickness",))
    so = _Section(root.raw("solver"), "solver", ("contour_spacing", "assignment_factor"))

    geom = GeometryConfig(
        platform_radius_m=g.quantity("platform_radius", "length", 0.0, 1.0),
        platform_thickness_m=g.quantity("platform_thickness", "length", 0.0, 0.1),
        platform_separation_m=g.quantity("platform_separation", "length", 0.0, 1.0),
        plate_radius_m=g.quantity("plate_radius", "length", 0.0, 1.0),
        plate_thickness_m=g.quantity("plate_thickness", "length", 0.0, 0.2),
        spring_mean_radius_m=g.quantity("spring_mean_radius", "length", 0.0, 1.0),
        spring_wire_diameter_m=g.quantity("spring_wire_diameter", "length", 0.0, 0.1),
        plate_eps_r=float(mat.number("plate_relative_permittivity", 1.0, 100.0)),
        plate_material=mat.text("plate_material"),
    )
    sweep_raw = sw.raw("plate_thickness")
    if not isinstance(sweep_raw, list) or not sweep_raw:
        raise InsulationConfigError("sweep.plate_thickness", sweep_raw,
                                    "a non-empty list of lengths, e.g. [5 mm, 10 mm, 15 mm]")
    sweep = tuple(_quantity(f"sweep.plate_thickness[{i}]", v, "length", 0.0, 0.2)
                  for i, v in enumerate(sweep_raw))
    for i, t in enumerate((geom.plate_thickness_m,) + sweep):
        key = "geometry.plate_thickness" if i == 0 else f"sweep.plate_thickness[{i - 1}]"
        check_geometry(geom, t, key)
    elec = ElectricalConfig(
        applied_voltage_v=el.quantity("applied_voltage", "voltage", 0.0, 1e7),
        voltage_meaning=el.choice("voltage_meaning", VOLTAGE_MEANINGS),
        energized_platform=el.choice("energized_platform", ("upper", "lower")),
        air_strength_v_per_m=el.quantity("air_strength", "field", 0.0, 1e9),
        air_strength_meaning=el.choice("air_strength_meaning", ("rms", "peak")),
    )
    evc = EvaluationConfig(
        line=ev.choice("line", ("axial", "radial")),
        distance_m=ev.quantity("distance", "length", 0.0, 0.5),
        points=int(ev.number("points", 11, 20001, integer=True)),
    )
    if evc.line == "radial":
        gap = geom.platform_separation_m - 2 * max((geom.plate_thickness_m,) + sweep)
        if evc.distance_m >= gap:
            raise InsulationConfigError("evaluation.distance", ev.raw("distance"),
                                        f"a distance < the air gap between the plates ({gap * 1e3:g} mm)")
    solver = SolverConfig(
        contour_spacing_m=so.quantity("contour_spacing", "length", 0.0, 0.05),
        assignment_factor=float(so.number("assignment_factor", 0.5, 4.0)),
    )
    return InsulationConfig(geom, elec, evc, sweep, solver)


def check_geometry(geom: GeometryConfig, plate_thickness_m: float, key: str) -> None:
    """Consistency of the joint geometry for one plate thickness (raises naming ``key``)."""
    t = plate_thickness_m
    gap = geom.platform_separation_m - 2 * t
    if gap < 5e-3:
        raise InsulationConfigError(key, f"{t * 1e3:g} mm",
                                    f"two plates leaving >= 5 mm of air between them "
                                    f"(platform_separation {geom.platform_separation_m * 1e3:g} mm)")
    inner = geom.spring_mean_radius_m - geom.spring_wire_diameter_m / 2
    outer = geom.spring_mean_radius_m + geom.spring_wire_diameter_m / 2
    if inner <= 0:
        raise InsulationConfigError("geometry.spring_wire_diameter", f"{geom.spring_wire_diameter_m * 1e3:g} mm",
                                    "a wire thinner than twice the spring's mean radius")
    if outer >= geom.plate_radius_m - 1e-3:
        raise InsulationConfigError("geometry.spring_mean_radius", f"{geom.spring_mean_radius_m * 1e3:g} mm",
                                    "a spring whose outer radius is >= 1 mm inside the plate radius")


def load_insulation_config(path: str | Path | None = None) -> InsulationConfig:
    """Read and validate a YAML file (default config/insulation.yaml)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InsulationConfigError("<file>", str(p), f"a readable YAML file ({e.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InsulationConfigError("<file>", str(p), f"valid YAML ({e})") from None
    return parse_insulation_config(data)
