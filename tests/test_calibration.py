"""controller.control.calibration (the fit) and controller.calibration_file (apply/refuse).

Oracle of the recovery test: data generated from known parameter values (the truth is known,
the fit does not see it), with noise of the torque reading's resolution; the fit must land
within 3 sigma. The identifiability test uses a plan that cannot separate mass from spring."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.calibration_file import apply_calibration, calibration_document, identity
from controller.config import ConfigError, load_config, model_from_joint
from controller.control import calibration as K
from controller.model.joint import rest_length_m
from controller.model.kinematics import Pose, jacobian
from controller.model.statics import solve_statics


@pytest.fixture(scope="module")
def model():
    return model_from_joint(load_config().joint)


def _samples(model, plan, truth, noise=0.06, seed=1):
    out = []
    for t, _a, _b in plan:
        r = solve_statics(model, t)
        rest = tuple(rest_length_m(r.lengths_m[i], r.tensions_n[i], model.axial_rigidity_n[i]) for i in range(4))
        for sg in (1, -1):
            out.append(K.Sample(tuple(t), rest, (0.0,) * 4, (sg,) * 4))
    meas = K.predict(model, truth, out) + np.random.default_rng(seed).normal(0.0, noise, (len(out), 4))
    return [K.Sample(s.pose, s.rest_m, tuple(meas[j]), s.signs) for j, s in enumerate(out)]


def test_recovers_known_parameters_within_3_sigma(model):
    specs = [s for s in K.param_specs(model)
             if not s.name.startswith("tension_bias") and s.name not in ("drive_friction", "routing_length")]
    truth = K.prior_values(model, specs)
    truth.update(spring_free_length=model.free_length_m - 0.004, spring_rate=model.spring_rate_n_per_m * 1.1,
                 mass=0.8, com_along_shaft=0.02, axial_rigidity_1=4000.0, axial_rigidity_2=3500.0,
                 axial_rigidity_3=5000.0, axial_rigidity_4=4200.0, zero_offset_1=3e-4,
                 zero_offset_2=-2e-4, zero_offset_3=1e-4, hole_friction=0.05)
    plan = K.default_plan(model, 24, pretension_n=23.5, lift_min_m=0.03, lift_max_m=0.07,
                          lift_offsets_m=(-0.016, 0.0, -0.008, 0.003), lift_margin_m=0.003)
    res = K.fit(model, _samples(model, plan, truth), specs=specs)
    s = res.summary()
    assert s["residual_before_n"]["max"] > 2.0 and s["residual_after_n"]["max"] < 0.3
    for p in res.parameters:
        assert not p.fixed, p
        assert abs(p.value - truth[p.name]) <= 3.0 * p.sigma, p


def test_a_plan_that_cannot_separate_holds_one_and_reports_the_correlation(model):
    # only the home attitude at one lift: the moving mass and the spring's free length both
    # act only along the shaft there, so the data cannot tell them apart
    specs = [s for s in K.param_specs(model) if s.name in ("spring_free_length", "mass")]
    t = Pose(0.0, 0.0, 0.0, 0.05)
    truth = {"spring_free_length": model.free_length_m, "mass": 0.6}
    res = K.fit(model, _samples(model, [(t, t, t)] * 4, truth), specs=specs)
    held = {p.name: p for p in res.parameters if p.fixed}
    assert list(held) == ["mass"], res.parameters        # the lower priority of the pair
    assert "correlation" in held["mass"].reason and "spring_free_length" in held["mass"].reason
    assert held["mass"].value == pytest.approx(model.mass_kg)   # its prior, not nonsense
    free = [p for p in res.parameters if not p.fixed]
    assert free and all(math.isfinite(p.sigma) for p in free)


def test_approach_signs():
    assert K.approach_signs([0.15] * 4, [0.1499, 0.1501, 0.15, 0.15]) == (1, -1, 0, 0)


def _doc(cfg, **values):
    params = [{"name": n, "value": v, "sigma": 0.0, "fixed": False} for n, v in values.items()]
    summary = {"parameters": params, "residual_before_n": {}, "residual_after_n": {}}
    return calibration_document(cfg, summary, [], {})


def test_calibration_applies_on_top_of_the_configuration():
    cfg = load_config()
    doc = _doc(cfg, spring_rate=2200.0, spring_free_length=0.130, mass=0.75, com_along_shaft=0.01,
               axial_rigidity_2=3000.0, zero_offset_1=2e-4, tension_bias_3=0.5)
    c = apply_calibration(cfg, doc, "x.yaml")
    m = model_from_joint(c.joint)
    assert m.spring_rate_n_per_m == 2200.0 and m.free_length_m == 0.130
    assert m.mass_kg == pytest.approx(0.75) and m.com_along_shaft_m == pytest.approx(0.01)
    assert m.axial_rigidity_n == (4700.0, 3000.0, 4700.0, 4700.0)
    assert c.drives.nodes[0].zero_length_m == pytest.approx(cfg.drives.nodes[0].zero_length_m + 2e-4)
    assert c.drives.nodes[2].tension_bias_n == 0.5
    # the pretension is reached at the (new) home lift by the calibrated model
    assert min(solve_statics(m, m.home).tensions_n) == pytest.approx(cfg.joint.pretension_n, abs=1e-6)
    assert c.calibration.applied["file"] == "x.yaml"


def test_a_full_fit_report_applies(model):
    # every parameter the fit reports (drive friction and routing length included) has its
    # unit and range in the file: --apply of a real report must load in cdpsd
    cfg = load_config()
    specs = K.param_specs(model)
    params = [{"name": s.name, "value": K.prior_values(model, specs)[s.name] + (0.3 if s.unit == "N" and
               s.name != "spring_rate" and not s.name.startswith("axial") else 0.0), "sigma": 0.01, "fixed": False}
              for s in specs]
    doc = calibration_document(cfg, {"parameters": params, "residual_before_n": {}, "residual_after_n": {}}, [], {})
    c = apply_calibration(cfg, doc, "x.yaml")
    assert c.calibration.applied["parameters"]["drive_friction"] == pytest.approx(0.3)
    assert c.drives.nodes[3].tension_bias_n == pytest.approx(0.3)


def test_calibration_of_other_drives_or_geometry_is_refused_naming_what_differs():
    cfg = load_config()
    doc = _doc(cfg, spring_rate=2200.0)
    other = replace(cfg, drives=replace(cfg.drives, nodes=(replace(cfg.drives.nodes[0], node_id=9),)
                                        + cfg.drives.nodes[1:]))
    with pytest.raises(ConfigError, match=r"identity.drives\[0\].node_id: 9 in the calibration, 1 configured"):
        apply_calibration(cfg, _doc(other, spring_rate=2200.0))
    geo = replace(cfg, joint=replace(cfg.joint, p_m=0.080))
    with pytest.raises(ConfigError, match="base_hole_radius_m"):
        apply_calibration(geo, doc)
    doc["parameters"]["spring_rate"]["value"] = "2.2 N/mm"
    with pytest.raises(ConfigError, match=r"calibration.parameters.spring_rate.*N/m"):
        apply_calibration(cfg, doc)
    assert identity(cfg) == doc["identity"]


def _row(lift, v, rest, ten):
    return {"velocity_planned": [0.0, 0.0, 0.0, v], "rest_lengths_measured_m": list(rest),
            "tensions_measured_n": list(ten),
            "pose_planned": {"roll_rad": 0.0, "pitch_rad": 0.0, "yaw_rad": 0.0, "lift_m": lift}}


def test_sweep_samples_are_the_cruise_past_the_skip_averaged_with_the_motion_sign():
    from controller.cli.calibrate import _windows
    rows = [_row(0.040 + 1e-4 * k, 0.004 if 5 <= k <= 95 else 0.001, [0.15 + 1e-5 * k] * 4, [20.0 + 0.01 * k] * 4)
            for k in range(101)]
    got = _windows(rows, 2, 1e-3)
    # cruise k = 5..95, skip 1 mm (10 rows): k = 15..95, two windows 15..55 and 56..95
    assert len(got) == 2 and all(s.moving and s.signs == (-1, -1, -1, -1) for s in got)
    assert got[0].tensions_n[0] == pytest.approx(20.0 + 0.01 * 35.0)
    assert got[1].pose[3] == pytest.approx(0.040 + 1e-4 * 75.5)
    down = [_row(r["pose_planned"]["lift_m"], -r["velocity_planned"][3], r["rest_lengths_measured_m"],
                 r["tensions_measured_n"]) for r in reversed(rows)]
    assert all(s.signs == (1, 1, 1, 1) for s in _windows(down, 2, 1e-3))
    assert _windows(rows[:12], 2, 1e-3) == []          # too short a cruise: nothing, not a guess


def test_the_fixture_anchor_ties_the_zero_offsets_to_the_known_pose(model):
    # a yaw-like pattern of zero offsets (+ - - + on cables 1..4) barely changes any tension (the
    # platform turns instead): the tensions alone leave it loose; the fixture homing's sample
    # (the joint pinned at home, its readings and tensions) pins it. Oracle: the known truth.
    specs = [s for s in K.param_specs(model)
             if not s.name.startswith("tension_bias") and s.name not in ("drive_friction", "routing_length")]
    truth = K.prior_values(model, specs)
    truth.update(spring_free_length=model.free_length_m - 0.004, axial_rigidity_1=4000.0,
                 axial_rigidity_2=5500.0, axial_rigidity_3=4200.0, axial_rigidity_4=3500.0,
                 zero_offset_1=4e-4, zero_offset_2=-3e-4, zero_offset_3=-2e-4, zero_offset_4=3e-4,
                 hole_friction=0.03)
    plan = K.default_plan(model, 12, pretension_n=23.5, lift_min_m=0.03, lift_max_m=0.07)
    samples = _samples(model, plan, truth)
    home = model.home
    L = solve_statics(model, home).lengths_m
    t_h = [23.5] * 4
    ea = [truth[f"axial_rigidity_{i + 1}"] for i in range(4)]
    anchor = {"pose": list(home), "tensions_n": t_h,
              "rest_m": [L[i] / (1.0 + t_h[i] / ea[i]) - truth[f"zero_offset_{i + 1}"] for i in range(4)]}
    assert np.allclose(K.anchor_misfit_m(model, truth, anchor), 0.0, atol=1e-12)
    res = K.fit(model, samples, specs=specs, anchor=anchor)
    tied = {p.name: p for p in res.parameters}
    # the yaw-like combination of the offsets meets the known pose exactly (the others are fitted)
    w = [row[2] for row in jacobian(model.geo, home)]
    assert abs(sum(a * b for a, b in zip(w, K.anchor_misfit_m(model, res.values, anchor)))) < 1e-10
    for p in tied.values():
        assert not p.fixed, p
        assert abs(p.value - truth[p.name]) <= 3.0 * p.sigma, p
    assert tied["zero_offset_4"].reason == K.ANCHORED
    # without the anchor that combination is loose: the fitted joint would stand turned at home
    # (its yaw error there: the misfit along dL/dyaw), by 0.05 deg with this data
    loose = K.fit(model, samples, specs=specs)
    ww = sum(a * a for a in w)
    yaw_err = [abs(sum(a * b for a, b in zip(w, K.anchor_misfit_m(model, r.values, anchor)))) / ww
               for r in (loose, res)]
    assert yaw_err[0] > math.radians(0.02) > 1e3 * yaw_err[1], yaw_err


def test_the_fixture_rest_lengths_travel_in_the_file_and_are_checked():
    cfg = load_config()
    rest = [0.1438, 0.1444, 0.1442, 0.1436]
    summary = {"parameters": [{"name": "spring_rate", "value": 2200.0, "sigma": 1.0, "fixed": False}],
               "residual_before_n": {}, "residual_after_n": {},
               "anchor": {"pose": [0.0, 0.0, 0.0, 0.05], "fixture_rest_m": rest}}
    doc = calibration_document(cfg, summary, [], {})
    assert doc["fixture"]["rest_m"] == rest
    c = apply_calibration(cfg, doc, "x.yaml")
    assert c.calibration.applied["fixture_rest_m"] == rest
    assert c.calibration.applied["home_lift_configured_m"] == cfg.joint.home_lift_m
    assert apply_calibration(cfg, _doc(cfg, spring_rate=2200.0)).calibration.applied["fixture_rest_m"] is None
    doc["fixture"]["rest_m"] = rest[:3]
    with pytest.raises(ConfigError, match="calibration.fixture.rest_m"):
        apply_calibration(cfg, doc, "x.yaml")
