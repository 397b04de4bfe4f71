"""The joint model from a validated configuration, and the load-time completion of the joint
(spring free length solved from the home pretension, reachability and conditioning checks).
The configuration's glue to the physics; controller.config re-exports what its callers use."""

from __future__ import annotations

from dataclasses import replace

from controller.config_types import Config, ConfigError, JointConfig, LimitsConfig, Payload
from controller.model.joint import JointModel
from controller.model.kinematics import Geometry, Pose
from controller.model.statics import PretensionError, auto_lift, solve_free_length, solve_statics

__all__ = ["with_payload", "model_from_joint", "complete_joint"]


def with_payload(cfg: Config, payload: Payload) -> Config:
    """A copy of ``cfg`` whose default payload is ``payload`` (l0 is not re-solved)."""
    return replace(cfg, joint=replace(cfg.joint, payload=payload))


def _home_pose(joint: JointConfig) -> Pose:
    return Pose(0.0, 0.0, 0.0, joint.home_lift_m)


def model_from_joint(joint: JointConfig, payload: Payload | None = None) -> JointModel:
    """The joint model of a validated JointConfig (payload defaults to the configured one)."""
    geo = Geometry.from_holes(joint.p_m, joint.q_m, joint.d1_m,
                              [(c.base_hole, c.platform_hole) for c in joint.cables])
    pl = payload if payload is not None else joint.payload
    base = JointModel(
        geo=geo, d1_m=joint.d1_m, spring_rate_n_per_m=joint.spring_rate_n_per_m,
        free_length_m=joint.free_length_m, mass_kg=joint.platform_mass_kg,
        com_along_shaft_m=joint.platform_com_m, gravity_m_s2=tuple(joint.gravity_m_s2),  # type: ignore[arg-type]
        axial_rigidity_n=tuple(c.axial_rigidity_n for c in joint.cables),  # type: ignore[arg-type]
        home=_home_pose(joint), platform_mass_kg=joint.platform_mass_kg, platform_com_m=joint.platform_com_m)
    if pl.mass_kg > 0.0:
        base = base.with_payload(pl.mass_kg, pl.com_along_shaft_m)
    return base


def complete_joint(joint: JointConfig, limits: LimitsConfig) -> JointConfig:
    """Solve l0 from the home pretension (or check a given l0 reaches it inside the lift
    range), and check the home statics are well conditioned. Returns the completed JointConfig."""
    model = model_from_joint(replace(joint, free_length_m=1.0), Payload())
    home = _home_pose(joint)
    if joint.free_length_solved:
        try:
            l0 = solve_free_length(model, home, joint.pretension_n)
        except PretensionError as e:
            raise ConfigError("joint.pretension", joint.pretension_n, str(e)) from None
        joint = replace(joint, free_length_m=l0)
    else:
        m = model.with_free_length(joint.free_length_m)
        try:
            lift = auto_lift(m, 0.0, 0.0, 0.0, joint.pretension_n, limits.lift_min_m, limits.lift_max_m)
        except PretensionError as e:
            raise ConfigError("joint.spring.free_length", f"{joint.free_length_m * 1e3:g} mm",
                              f"a free length whose home pretension is reachable inside "
                              f"limits.lift [{limits.lift_min_m*1e3:g}, {limits.lift_max_m*1e3:g}] mm "
                              f"({e})") from None
        if abs(lift - joint.home_lift_m) > 1e-4:
            raise ConfigError("joint.spring.free_length", f"{joint.free_length_m * 1e3:g} mm",
                              f"a free length giving {joint.pretension_n:g} N at joint.home_lift "
                              f"{joint.home_lift_m*1e3:g} mm (it gives it at {lift*1e3:.2f} mm); "
                              "or 'solve'")
    res = solve_statics(model_from_joint(joint, Payload()), home)
    if not res.condition <= limits.max_condition:
        raise ConfigError("limits.max_condition", limits.max_condition,
                          f"a bound above the home pose's condition number {res.condition:.3g}")
    for i, t in enumerate(res.tensions_n):
        if not t > 0:
            raise ConfigError(f"cables[{i}]", joint.cables[i].name, "a topology that is taut at home")
    return joint
