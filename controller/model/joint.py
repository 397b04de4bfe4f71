"""The joint model as plain data: geometry, spring, load and cables, built once from config.

Everything is SI and in the global frame of docs/model.md. Functions of kinematics/statics take a
JointModel; it carries no state and no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from controller.model.kinematics import Geometry, Pose

if TYPE_CHECKING:  # pragma: no cover
    from controller.config import JointConfig, Payload

__all__ = ["JointModel", "model_from_joint", "rest_length_m", "stretched_length_m"]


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

    def with_payload(self, mass_kg: float, com_along_shaft_m: float) -> "JointModel":
        """The same joint carrying a payload (added at its centre of mass); l0 unchanged."""
        m = self.platform_mass_kg + mass_kg
        com = (mass_kg * com_along_shaft_m) / m if m > 0 else 0.0
        return replace(self, mass_kg=m, com_along_shaft_m=com)

    def with_free_length(self, free_length_m: float) -> "JointModel":
        return replace(self, free_length_m=free_length_m)

    def with_gravity(self, g: tuple[float, float, float]) -> "JointModel":
        return replace(self, gravity_m_s2=g)


def rest_length_m(length_m: float, tension_n: float, axial_rigidity_n: float) -> float:
    """The one rule from stretched to rest (unstretched) cable length: L0 = L / (1 + T/EA) (m).

    A slack cable (T <= 0) is at its rest length."""
    return length_m / (1.0 + max(tension_n, 0.0) / axial_rigidity_n)


def stretched_length_m(rest_m: float, tension_n: float, axial_rigidity_n: float) -> float:
    """The inverse rule: L = L0 (1 + T/EA) (m); a slack cable (T <= 0) is at its rest length."""
    return rest_m * (1.0 + max(tension_n, 0.0) / axial_rigidity_n)


def model_from_joint(joint: "JointConfig", payload: "Payload | None" = None) -> JointModel:
    """Build the model of a validated JointConfig (payload defaults to the configured one)."""
    geo = Geometry.from_holes(joint.p_m, joint.q_m, joint.d1_m,
                              [(c.base_hole, c.platform_hole) for c in joint.cables])
    pl = payload if payload is not None else joint.payload
    base = JointModel(
        geo=geo, d1_m=joint.d1_m, spring_rate_n_per_m=joint.spring_rate_n_per_m,
        free_length_m=joint.free_length_m, mass_kg=joint.platform_mass_kg,
        com_along_shaft_m=0.0, gravity_m_s2=tuple(joint.gravity_m_s2),  # type: ignore[arg-type]
        axial_rigidity_n=tuple(c.axial_rigidity_n for c in joint.cables),  # type: ignore[arg-type]
        home=Pose(0.0, 0.0, 0.0, joint.home_lift_m), platform_mass_kg=joint.platform_mass_kg)
    if pl.mass_kg > 0.0:
        base = base.with_payload(pl.mass_kg, pl.com_along_shaft_m)
    if math.isnan(base.free_length_m):
        return base
    return base
