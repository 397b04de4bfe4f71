"""The dynamic plant (drivers/sim/dynamics.py, servo.py, plant.py) against oracles it does not
share code with: the controller's statics (an independent implementation of docs/model.md),
energy conservation, closed-form capstan ratios and hand-derived payload effects."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.config import load_config, model_from_joint
from controller.model.kinematics import Pose, cable_vectors
from controller.model.statics import elastic_equilibrium, solve_statics, stiffness_matrix
from controller.sim_truth import truth_from_config
from drivers.sim.dynamics import Dynamics
from drivers.sim.plant import Plant
from drivers.sim.truth import TruthError, apply_overlay, load_truth

CFG = load_config()
MODEL = model_from_joint(CFG.joint)
TRUTH = truth_from_config(CFG)


def lossless(t=TRUTH):
    """No cable damping, no motor friction."""
    return replace(t, cables=tuple(replace(c, damping_s=0.0) for c in t.cables),
                   drives=tuple(replace(d, coulomb_nm=0.0, viscous_nm_s=0.0) for d in t.drives))


def settle(dyn: Dynamics, seconds: float) -> None:
    for _ in range(int(seconds / dyn.truth.step_s)):
        dyn.step(dyn.truth.step_s)


def rest_lengths(dyn: Dynamics) -> list[float]:
    return [dyn.u_total(i) for i in range(4)]          # no routing: the span's rest length


# --------------------------------------------------------------------------- loaders
def test_the_plants_own_reading_of_the_config_equals_the_converter():
    """Two independent readings of config/joint.yaml (the plant's loader and the controller's
    config + converter) give the same truth: the spring's solved free length included."""
    own = load_truth(CFG.source)
    assert own.joint == TRUTH.joint
    assert own.cables == TRUTH.cables
    assert [replace(d, eds_path="") for d in own.drives] == [replace(d, eds_path="") for d in TRUTH.drives]
    assert own.joint.free_length_m == pytest.approx(0.134923, abs=1e-6)   # README figure


def test_truth_file_overrides_only_what_it_names_and_refuses_bad_keys(tmp_path):
    t = apply_overlay(TRUTH, {"joint": {"payload": {"mass": "0.3 kg"}},
                              "cables": [{"name": "2", "axial_rigidity": "4 kN"}],
                              "plant": {"cables": [{"name": "3", "hole_friction": 0.2,
                                                    "routing_length": "1.5 m"}]}})
    assert t.joint.payload_mass_kg == pytest.approx(0.3)
    assert t.joint.free_length_m == TRUTH.joint.free_length_m     # the spring does not change
    assert t.cables[1].axial_rigidity_n == 4000.0 and t.cables[0] == TRUTH.cables[0]
    assert t.cables[2].hole_friction == 0.2 and t.cables[2].routing_length_m == 1.5
    for bad, key in (({"joint": {"payload": {"mass": "0.3"}}}, "joint.payload.mass"),
                     ({"joint": {"platfrom": {}}}, "joint.platfrom"),
                     ({"plant": {"cables": [{"name": "9"}]}}, "plant.cables[0].name"),
                     ({"plant": {"cables": [{"name": "1", "hole_friction": 0.2}]}}, "hole_friction"),
                     ({"plant": {"step": "1 ms"}}, "plant.step")):
        with pytest.raises(TruthError, match=key.replace("[", r"\[").replace("]", r"\]")):
            apply_overlay(TRUTH, bad)


# --------------------------------------------------------------------------- statics
@pytest.mark.parametrize("pose", [Pose(0.0, 0.0, 0.0, 0.050), Pose(0.06, -0.03, 0.1, 0.048),
                                  Pose(-0.1, 0.08, -0.3, 0.055)])
def test_rest_settles_to_the_controllers_elastic_equilibrium(pose):
    """Drums locked at the rest lengths that the controller's statics says hold ``pose``: the
    dynamics, released 2 mrad and 0.2 mm away, come to rest there (no friction, the cables'
    own damping) within 1 um and 0.05 N."""
    st = solve_statics(MODEL, pose)
    rest = [L / (1.0 + T / ea) for L, T, ea in zip(st.lengths_m, st.tensions_n, MODEL.axial_rigidity_n)]
    dyn = Dynamics(TRUTH)
    for i in range(4):
        dyn.th[i] = (rest[i] - dyn.u0[i]) / dyn.rg[i]
    dyn.locked = [True] * 4
    dyn.set_pose(pose.roll_rad + 2e-3, pose.pitch_rad - 2e-3, pose.yaw_rad + 2e-3, pose.lift_m + 2e-4)
    settle(dyn, 3.0)
    got = dyn.pose()
    eq, tens, _ = elastic_equilibrium(MODEL, rest_lengths(dyn), pose)
    L_dyn = dyn.lengths
    L_eq = cable_vectors(MODEL.geo, eq).lengths
    assert max(abs(a - b) for a, b in zip(L_dyn, L_eq)) < 1e-6
    assert abs(got[3] - eq.lift_m) < 1e-6
    assert max(abs(a - b) for a, b in zip(got[:3], eq[:3])) * CFG.joint.q_m < 1e-6   # at the holes
    assert dyn.tension_span == pytest.approx(list(tens), abs=0.05)
    assert dyn.tension_span == pytest.approx(list(st.tensions_n), abs=0.05)


def test_energy_is_conserved_without_damping_and_friction():
    """Closed system (drums locked, no damping): total energy has no drift; its fluctuation is
    the symplectic Euler's O(h) and halves with the step."""
    spread = []
    for h in (2e-4, 1e-4):
        t = replace(lossless(), step_s=h)
        dyn = Dynamics(t)
        dyn.locked = [True] * 4
        dyn.set_pose(0.02, -0.01, 0.01, 0.0505)
        dyn.vd = 0.01
        e_osc = dyn.energy()
        eq = Dynamics(t)
        eq.locked = [True] * 4
        e_osc -= eq.energy()                          # the oscillation's energy (~0.05 J)
        e0 = dyn.energy()
        es = []
        for _ in range(int(0.5 / h)):
            dyn.step(h)
            es.append(dyn.energy() - e0)
        n = len(es) // 10
        drift = abs(sum(es[-n:]) / n - sum(es[:n]) / n)
        assert drift < 2e-3 * e_osc, (h, drift, e_osc)
        spread.append(max(abs(e) for e in es) / e_osc)
    assert spread[0] < 0.15
    assert spread[1] == pytest.approx(spread[0] / 2, rel=0.1)


def test_small_oscillation_frequencies_match_the_statics_stiffness():
    """Free vibration about home (drums locked, no damping): the frequencies in the motion
    equal sqrt(eig(M^-1 K)) with K from controller.model.statics.stiffness_matrix and the rigid
    body's mass matrix at home, diag(Ixx + m d^2, Ixx + m d^2, Izz, m)."""
    j = TRUTH.joint
    d = j.home_lift_m
    M = np.diag([j.platform_inertia_xx_kg_m2 + j.platform_mass_kg * d * d] * 2 +
                [j.platform_inertia_zz_kg_m2, j.platform_mass_kg])
    K = np.array(stiffness_matrix(MODEL, MODEL.home))
    f_expect = np.sqrt(np.linalg.eigvals(np.linalg.solve(M, K)).real) / (2 * math.pi)
    # at home the four modes decouple (roll, pitch, yaw, lift): excite each one, count periods
    h = TRUTH.step_s
    for k, f in zip(range(4), np.diag(np.linalg.solve(M, K))):
        dyn = Dynamics(lossless())
        dyn.locked = [True] * 4
        x = [0.0, 0.0, 0.0, j.home_lift_m]
        x[k] += 2e-4 if k < 3 else 2e-6
        dyn.set_pose(*x)
        sig = []
        for _ in range(int(0.4 / h)):
            dyn.step(h)
            p = dyn.pose()
            sig.append(p[k] - (j.home_lift_m if k == 3 else 0.0))
        zc = [i for i in range(1, len(sig)) if sig[i - 1] < 0.0 <= sig[i]]
        f_meas = (len(zc) - 1) / ((zc[-1] - zc[0]) * h)
        assert f_meas == pytest.approx(math.sqrt(f) / (2 * math.pi), rel=0.01), k
    assert sorted(f_expect) == pytest.approx(sorted(math.sqrt(v) / (2 * math.pi)
                                                    for v in np.diag(np.linalg.solve(M, K))), rel=1e-6)


# --------------------------------------------------------------------------- truth != belief
def test_unknown_payload_changes_measured_tensions_by_the_independent_amount():
    """+0.3 kg at o the controller does not know about, the drives holding their home
    positions: the extra weight m g is carried by the spring (K) and the four cables
    (4 k cos^2 a along the shaft, k = EA/L) in parallel, so the lift sags by
    m g / (K_cables + K) and each cable, pulling the platform down, slackens by k cos a * sag:
    hand-derived from the home geometry, no model code."""
    heavy = apply_overlay(TRUTH, {"joint": {"payload": {"mass": "0.3 kg"}}})
    plants = {}
    for name, t in (("belief", TRUTH), ("truth", heavy)):
        p = Plant(t)
        for _ in range(300):
            p.step(0.002)
        plants[name] = p
    L = math.sqrt(0.074 ** 2 + 0.074 ** 2 + 0.1 ** 2)
    cos_a = 0.1 / L
    k = 4700.0 / (L / (1 + 23.5 / 4700.0))                 # EA / rest length
    sag = 0.3 * 9.81 / (4 * k * cos_a ** 2 + 2000.0)
    d_tension = -k * cos_a * sag
    measured = [plants["truth"].servos[i].tau_f / -TRUTH.drives[i].direction / 0.01 for i in range(4)]
    planned = [plants["belief"].servos[i].tau_f / -TRUTH.drives[i].direction / 0.01 for i in range(4)]
    assert planned == pytest.approx([23.5] * 4, abs=0.01)
    # the servo lets the drum yield a little (finite stiffness): within 3 % of the rigid-drum figure
    for m_, p_ in zip(measured, planned):
        assert m_ - p_ == pytest.approx(d_tension, rel=0.03)
    assert plants["truth"].pose.lift_m == pytest.approx(0.050 - sag, rel=0.03, abs=0.2e-6)


# --------------------------------------------------------------------------- hole friction
def test_hole_friction_measured_tension_deviates_by_the_capstan_ratio():
    """mu = 0.2 at the base holes, 1.5 m routing: while the drums wind in, the drum tension
    (what the drive measures) is the span tension times e^(mu beta); paying out, divided by it
    (beta = the wrap angle at P between the vertical routing and the span, at home 46.3 deg)."""
    t = apply_overlay(TRUTH, {"plant": {"cables": [{"routing_length": "1.5 m", "hole_friction": 0.2,
                                                     "stiction_ratio": 1.0}] * 4}})
    p = Plant(t)
    for _ in range(100):
        p.step(0.002)
    beta = math.acos(0.1 / math.sqrt(0.074 ** 2 + 0.074 ** 2 + 0.1 ** 2))
    assert math.degrees(beta) == pytest.approx(46.3, abs=0.05)
    c0 = [p.counts(i) for i in range(4)]
    cpm = [d.direction * d.counts_per_rev / (2 * math.pi * 0.010) for d in t.drives]
    ratios = {}
    # all four together at 2 mm/s (the lift follows): 3 mm in, then 6 mm out. The stuck hole
    # first stretches the 1.5 m routing (EA/1.5 m = 3.1 N/mm) until the ratio reaches the bound
    for sign, dist, name in ((-1.0, 3e-3, "in"), (1.0, 6e-3, "out")):
        for k in range(1, round(dist / 2e-3 / 0.002) + 1):
            for i in range(4):
                p.set_target_counts(i, c0[i] + round(sign * 2e-3 * k * 0.002 * cpm[i]), 0.002)
            p.step(0.002)
        ratios[name] = [p.tensions_n[i] / p.span_tensions_n[i] for i in range(4)]
        c0 = [p.counts(i) for i in range(4)]
    # damping and the slowly changing wrap angle aside, the ratio sits on the capstan bound
    assert ratios["in"] == pytest.approx([math.exp(0.2 * beta)] * 4, rel=0.01)
    assert ratios["out"] == pytest.approx([math.exp(-0.2 * beta)] * 4, rel=0.01)


def test_stiction_holds_a_tension_difference_inside_the_capstan_band():
    """Stuck in the hole: after a wind-in stops, the drum side keeps more than the span (a
    difference no frictionless model has) but no more than e^(mu_s beta)."""
    t = apply_overlay(TRUTH, {"plant": {"cables": [{"routing_length": "1.5 m", "hole_friction": 0.2,
                                                     "stiction_ratio": 1.5}] * 4}})
    p = Plant(t)
    c0 = [p.counts(i) for i in range(4)]
    cpm = [d.direction * d.counts_per_rev / (2 * math.pi * 0.010) for d in t.drives]
    for k in range(1, 751):          # 3 mm in at 2 mm/s
        for i in range(4):
            p.set_target_counts(i, c0[i] - round(2e-3 * k * 0.002 * cpm[i]), 0.002)
        p.step(0.002)
    for _ in range(100):
        p.step(0.002)
    beta = math.acos(0.1 / math.sqrt(0.074 ** 2 + 0.074 ** 2 + 0.1 ** 2))
    for i in range(4):
        r = p.tensions_n[i] / p.span_tensions_n[i]
        assert 1.01 < r <= math.exp(1.5 * 0.2 * beta) + 1e-9


# --------------------------------------------------------------------------- servo / drive
def test_torque_offset_feeds_forward_and_the_wrong_sign_costs_following():
    """The servo's velocity integrator starts from zero (as right after enabling), then a 2 mm
    pay-out of all four in 0.1 s, the offset 0x60B2 streamed every 2 ms as the holding torque
    of the cable's tension in the CiA 402 sign (-direction T r), none, or the wrong sign. The
    right offset carries the load at once; without it the integrator must build it up (the
    drum yields meanwhile, less than the P-only T r / (Kv Kp)), with the wrong sign about twice
    that (measured: 3, 110 and 203 counts)."""
    fe = {}
    for name, sgn in (("right", 1.0), ("none", 0.0), ("wrong", -1.0)):
        p = Plant(TRUTH)
        dirs = [d.direction for d in TRUTH.drives]
        c0 = [p.counts(i) for i in range(4)]
        cpm = [d.direction * d.counts_per_rev / (2 * math.pi * 0.010) for d in TRUTH.drives]
        for s in p.servos:
            s.integ = 0.0
        worst = 0
        for k in range(1, 151):
            s = 0.5 - 0.5 * math.cos(math.pi * min(max(k - 50, 0), 50) / 50)
            for i in range(4):
                p.set_target_counts(i, c0[i] + round(2e-3 * s * cpm[i]), 0.002)
                # a perfect plan: the true tension (feeding the measured torque back as the
                # offset would close a positive torque loop instead)
                p.set_torque_offset(i, sgn * -dirs[i] * p.tensions_n[i] * 0.010)
            p.step(0.002)
            worst = max(worst, max(p.following_error_counts(i) for i in range(4)))
        fe[name] = worst
    s0 = TRUTH.drives[0].servo
    yield_counts = 23.5 * 0.010 / (s0.velocity_gain_nm_s * s0.position_gain_1_s) * 65536 / (2 * math.pi)
    assert fe["right"] < 0.1 * fe["none"], fe
    # the integrator only shortens the P-only yield T r / (Kv Kp) (363 counts)
    assert 0.1 * yield_counts < fe["none"] < yield_counts, fe
    assert fe["wrong"] > 1.5 * fe["none"], fe


def test_torque_limit_caps_the_motor_and_slows_the_move():
    p = Plant(TRUTH)
    p.set_torque_limit(0, 0.3)                      # above the 0.235 N*m of 23.5 N
    c0 = p.counts(0)
    p.set_target_counts(0, c0 + 20000, 0.0)         # a jump: the servo saturates
    for _ in range(5):
        p.step(0.002)
        assert abs(p.servos[0].tau) <= 0.3 + 1e-12
    assert p.servos[0].saturated and p.saturated_steps > 0
    with pytest.raises(ValueError, match="torque limit of motor 2"):
        p.set_torque_limit(1, -1.0)


def test_stall_blocks_the_shaft_and_the_following_error_grows():
    p = Plant(TRUTH)
    p.set_stalled(1, True)
    c0 = p.counts(1)
    for k in range(1, 51):
        p.set_target_counts(1, c0 + 40 * k, 0.002)
        p.step(0.002)
    assert p.counts(1) == c0
    assert p.following_error_counts(1) == 2000
    # the blocked drive reports the torque holding its cable (CiA 402 sign: node 2 is direction -1)
    assert p.torque_actual_nm(1) == pytest.approx(p.tensions_n[1] * 0.010, rel=1e-9)


def test_step_is_fixed_and_the_remainder_carries_over():
    p = Plant(TRUTH)
    assert p.step(0.002) == 10                    # 5 kHz
    assert p.step(0.0003) == 1 and p.step(0.0001) == 1
    assert p.time_s == pytest.approx(0.0024)
    assert p.step(5.0) == round(TRUTH.max_advance_s / TRUTH.step_s) and p.clipped_steps == 1
