"""The simulated plant's truth from the controller's configuration (the in-process wiring).

``cdpsd --sim`` and the tests build the simulated joint from the :class:`Config` they already
hold; the plant itself (``drivers/sim``) never imports the controller. Without a truth file the
truth *is* the configuration; with one (``--truth FILE``, a partial YAML with the
configuration's keys and units) only what it names differs (:func:`drivers.sim.truth.apply_overlay`).
"""

from __future__ import annotations

import os
from dataclasses import replace

from drivers.sim.truth import CableTruth, DriveTruth, Truth, overlay_file, prototype, validate

from .config import Config

__all__ = ["truth_from_config"]


def truth_from_config(cfg: Config, truth_file: str | os.PathLike | None = None) -> Truth:
    """The plant's :class:`Truth` equal to ``cfg`` (SI values copied), then the truth file's
    overrides. Raises drivers.sim.truth.TruthError naming the truth file's key."""
    j = cfg.joint
    base = prototype()   # the plant-only parameters (inertias, friction, servo) keep their defaults
    joint = replace(base.joint, p_m=j.p_m, q_m=j.q_m, d1_m=j.d1_m, home_lift_m=j.home_lift_m,
                    pretension_n=j.pretension_n, spring_rate_n_per_m=j.spring_rate_n_per_m,
                    free_length_m=j.free_length_m, platform_mass_kg=j.platform_mass_kg,
                    payload_mass_kg=j.payload.mass_kg, payload_com_m=j.payload.com_along_shaft_m,
                    gravity_m_s2=tuple(j.gravity_m_s2))
    cables = tuple(CableTruth(name=c.name, base_hole=c.base_hole, platform_hole=c.platform_hole,
                              drum_radius_m=c.drum_radius_m, axial_rigidity_n=c.axial_rigidity_n)
                   for c in j.cables)
    drives = tuple(DriveTruth(node_id=d.node_id, cable=d.cable, direction=d.direction,
                              counts_per_rev=d.counts_per_rev, gear_ratio=d.gear_ratio,
                              rated_torque_nm=d.rated_torque_nm, zero_length_m=d.zero_length_m,
                              eds_path=d.eds_path)
                   for d in cfg.drives.nodes)
    truth = validate(replace(base, joint=joint, cables=cables, drives=drives,  # type: ignore[arg-type]
                             source=str(cfg.source)))
    if truth_file is None:
        return truth
    return overlay_file(truth, truth_file)
