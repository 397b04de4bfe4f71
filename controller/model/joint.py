"""The joint model as plain data: geometry, spring, load and cables, built once from config.

Everything is SI and in the global frame of docs/model.md. Functions of kinematics/statics take a
JointModel; it carries no state and no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from controller.model.kinematics import Geometry, Pose

__all__ = ["JointModel", "Payload", "rest_length_m", "stretched_length_m"]


@dataclass(frozen=True, slots=True)
class Payload:
    """A load carried by the upper platform: mass (kg) and its centre of mass above o along
    the upper shaft (m, platform frame +z)."""

    mass_kg: float = 0.0
    com_along_shaft_m: float = 0.0


@dataclass(frozen=True, slots=True)
class JointModel:
    """Model parameters (SI): geometry, spring K and free length l0, total moving mass and its
    centre of mass above o along the shaft, gravity vector, cable axial rigidities E*A."""

    geo: Geometry
    d1_m: float
    spring_rate_n_per_m: float
    free_length_m: float
    mass_kg: float                 # platform + payload
    com_along_shaft_m: float       # combined centre of mass above o (platform frame +z)
    gravity_m_s2: tuple[float, float, float]
    axial_rigidity_n: tuple[float, float, float, float]
    home: Pose
    platform_mass_kg: float

    def with_payload(self, mass_kg: float, com_along_shaft_m: float) -> JointModel:
        """The same joint carrying a payload (added at its centre of mass); l0 unchanged."""
        m = self.platform_mass_kg + mass_kg
        com = (mass_kg * com_along_shaft_m) / m if m > 0 else 0.0
        return replace(self, mass_kg=m, com_along_shaft_m=com)

    def with_free_length(self, free_length_m: float) -> JointModel:
        return replace(self, free_length_m=free_length_m)

    def with_gravity(self, g: tuple[float, float, float]) -> JointModel:
        return replace(self, gravity_m_s2=g)


def rest_length_m(length_m: float, tension_n: float, axial_rigidity_n: float) -> float:
    """The one rule from stretched to rest (unstretched) cable length: L0 = L / (1 + T/EA) (m).

    A slack cable (T <= 0) is at its rest length."""
    return length_m / (1.0 + max(tension_n, 0.0) / axial_rigidity_n)


def stretched_length_m(rest_m: float, tension_n: float, axial_rigidity_n: float) -> float:
    """The inverse rule: L = L0 (1 + T/EA) (m); a slack cable (T <= 0) is at its rest length."""
    return rest_m * (1.0 + max(tension_n, 0.0) / axial_rigidity_n)
