"""The simulated drives' load (drivers/sim/plant.py): motors, elastic cables, joint, faults."""

from __future__ import annotations

import math

import pytest

from controller.config import load_config
from controller.model.kinematics import Pose, cable_lengths
from controller.model.statics import solve_statics
from drivers.sim.plant import (
    Plant,
    PlantConfig,
    counts_from_rest_length,
    counts_from_theta,
    home_rest_lengths,
    motors_from_config,
    plant_from_config,
    rest_length_from_counts,
    theta_from_counts,
)

CFG = load_config()


@pytest.fixture
def plant() -> Plant:
    return plant_from_config(CFG)


def rest_for_pose(model, pose: Pose) -> list[float]:
    """The controller's command: rest lengths L0 = L / (1 + T/EA) from IK + statics."""
    st = solve_statics(model, pose)
    return [L / (1.0 + t / ea) for L, t, ea in zip(st.lengths_m, st.tensions_n, model.axial_rigidity_n)]


def command_rest(plant: Plant, rest: list[float]) -> None:
    for i, m in enumerate(plant.motors):
        plant.set_setpoint(i, (rest[i] - m.zero_length_m) * m.gear_ratio / m.drum_radius_m)


def run(plant: Plant, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(dt)


def test_home_rest_lengths_hold_the_home_pose_with_the_pretension(plant: Plant) -> None:
    assert plant.pose_status == "ok"
    assert all(abs(a - b) < 1e-9 for a, b in zip(plant.pose, plant.model.home))
    for t in plant.tensions_n:
        assert t == pytest.approx(23.5, abs=1e-6)
    # torque actual = tension * r / gear at rest (no motion, no friction)
    for i in range(4):
        assert plant.reported_torque_nm(i) == pytest.approx(23.5 * 0.01, abs=1e-8)
    # rest lengths are the geometric ones shortened by the elastic stretch 23.5/4700
    L = cable_lengths(plant.model.geo, plant.model.home)
    for i in range(4):
        assert plant.rest_length_m(i) == pytest.approx(L[i] / (1 + 23.5 / 4700), abs=1e-12)
    run(plant, 0.5)  # stays there
    assert all(abs(a - b) < 1e-9 for a, b in zip(plant.pose, plant.model.home))


def test_motors_converge_and_the_joint_reaches_the_commanded_pose(plant: Plant) -> None:
    target = Pose(0.12, -0.06, 0.1, 0.048)
    command_rest(plant, rest_for_pose(plant.model, target))
    run(plant, 1.0)
    for i in range(4):
        assert plant.theta_rad[i] == pytest.approx(plant.setpoint_rad[i], abs=1e-7)
        assert abs(plant.omega_rad_s[i]) < 1e-5
    assert plant.pose_status == "ok"
    for a, b in zip(plant.pose, target):
        assert a == pytest.approx(b, abs=1e-7)
    st = solve_statics(plant.model, target)
    for t, t_model in zip(plant.tensions_n, st.tensions_n):
        assert t == pytest.approx(t_model, abs=1e-3)
    for i in range(4):
        assert plant.reported_torque_nm(i) == pytest.approx(plant.tensions_n[i] * 0.01, abs=1e-6)


def test_tensions_match_the_statics_within_the_elastic_correction(plant: Plant) -> None:
    # Commanding the geometric lengths as rest lengths (no elastic correction) tightens
    # every cable: the pose moves a little and the tensions rise, but the plant's tensions
    # are still the statics' tensions at the pose it actually reached.
    target = Pose(-0.08, 0.1, -0.05, 0.052)
    L = cable_lengths(plant.model.geo, target)
    command_rest(plant, list(L))
    run(plant, 1.0)
    at_pose = solve_statics(plant.model, plant.pose).tensions_n
    for t, t_model in zip(plant.tensions_n, at_pose):
        assert t == pytest.approx(t_model, rel=1e-5, abs=1e-4)
    nominal = solve_statics(plant.model, target).tensions_n
    assert max(abs(a - b) for a, b in zip(plant.tensions_n, nominal)) > 0.3  # slacker cables
    assert max(abs(a - b) for a, b in zip(plant.pose[:3], target[:3])) < 0.05


def test_small_step_follows_the_second_order_response(plant: Plant) -> None:
    cfg = plant.config
    wn = 2 * math.pi * cfg.natural_frequency_hz
    z = cfg.damping
    wd = wn * math.sqrt(1 - z * z)
    step = 0.05  # rad: far below the torque limit
    th0 = plant.theta_rad[0]
    plant.set_setpoint(0, th0 + step)
    t = 0.0
    for _ in range(30):
        plant.step(0.002)
        t += 0.002
        expect = step * (1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z * wn / wd * math.sin(wd * t)))
        assert plant.theta_rad[0] - th0 == pytest.approx(expect, abs=1e-9)
    assert plant.saturated_steps == 0
    # the other motors did not move
    assert plant.theta_rad[1] == pytest.approx(plant.setpoint_rad[1], abs=1e-12)


def test_setpoint_ramp_is_interpolated_over_the_period(plant: Plant) -> None:
    th0 = plant.theta_rad[0]
    plant.set_setpoint(0, th0 + 0.01, ramp_s=0.01)
    plant.step(0.004)
    assert plant.setpoint_rad[0] == pytest.approx(th0 + 0.004, abs=1e-12)
    plant.step(0.01)  # the ramp ends inside this step: setpoint at its target
    assert plant.setpoint_rad[0] == pytest.approx(th0 + 0.01, abs=1e-12)
    assert plant.ramp_left_s[0] == 0.0
    run(plant, 0.5, dt=0.002)
    assert plant.theta_rad[0] == pytest.approx(th0 + 0.01, abs=1e-9)


def test_torque_limit_is_respected_and_slows_a_large_move() -> None:
    fast = plant_from_config(CFG)
    limited = plant_from_config(CFG)
    limited.set_torque_limit(0, 0.5)
    for p in (fast, limited):
        p.set_setpoint(0, p.theta_rad[0] - 3.0)  # reel 30 mm in: needs a large acceleration
    peak_fast = 0.0
    for k in range(100):
        if k == 10:  # after 20 ms the limited motor lags far behind
            err_fast = abs(fast.theta_rad[0] - fast.setpoint_rad[0])
            err_lim = abs(limited.theta_rad[0] - limited.setpoint_rad[0])
            assert err_lim > err_fast + 0.2
        fast.step(0.002)
        limited.step(0.002)
        peak_fast = max(peak_fast, abs(fast.motor_torque_nm[0]))
        assert abs(limited.motor_torque_nm[0]) <= 0.5 + 1e-12
        assert abs(fast.motor_torque_nm[0]) <= fast.torque_limit_nm[0] + 1e-12
    assert peak_fast > 0.5  # the unlimited motor needed more than the limit
    assert limited.saturated_steps > 0
    run(limited, 1.0, dt=0.002)  # it gets there in the end
    assert limited.theta_rad[0] == pytest.approx(limited.setpoint_rad[0], abs=1e-6)


def test_load_above_the_torque_limit_pulls_the_cable_out(plant: Plant) -> None:
    plant.set_torque_limit(2, 0.1)  # < 23.5 N * 10 mm = 0.235 N*m
    th0 = plant.theta_rad[2]
    run(plant, 0.05, dt=0.002)
    assert plant.theta_rad[2] > th0 + 1e-4  # paid out by the cable
    assert plant.motor_torque_nm[2] == pytest.approx(0.1)


def test_friction_opposes_motion_in_the_reported_torque(plant: Plant) -> None:
    f = plant.config.friction_nm
    th = plant.theta_rad[0]
    for k in range(40):  # pay-out ramp interpolated over each 10 ms cycle, omega > 0
        plant.set_setpoint(0, th + 0.02 * (k + 1), ramp_s=0.01)
        plant.step(0.01)
    assert plant.omega_rad_s[0] > 0
    load = plant.tensions_n[0] * 0.01
    assert plant.motor_torque_nm[0] == pytest.approx(load - f, abs=1e-5)
    assert plant.omega_rad_s[0] == pytest.approx(2.0, rel=1e-3)  # velocity feedforward: no lag
    assert plant.theta_rad[0] == pytest.approx(plant.setpoint_rad[0], abs=1e-4)
    th = plant.theta_rad[0]
    for k in range(60):  # reel in, omega < 0
        plant.set_setpoint(0, th - 0.02 * (k + 1), ramp_s=0.01)
        plant.step(0.01)
    assert plant.omega_rad_s[0] < 0
    load = plant.tensions_n[0] * 0.01
    assert plant.motor_torque_nm[0] == pytest.approx(load + f, abs=1e-5)


def test_snapped_cable_carries_nothing_and_clears(plant: Plant) -> None:
    before = list(plant.tensions_n)
    plant.set_snapped(1, True)
    plant.step(0.01)
    assert plant.tensions_n[1] == 0.0
    assert plant.pose_status in ("held", "degraded")
    assert plant.pose_status == "held"  # three cables cannot hold this joint: pose kept
    assert plant.solve_failures >= 1
    # the intact cables keep their stretch at the held pose
    for i in (0, 2, 3):
        assert plant.tensions_n[i] == pytest.approx(before[i], abs=1e-6)
    assert abs(plant.reported_torque_nm(1)) < 1e-9
    plant.set_snapped(1, False)
    plant.step(0.01)
    assert plant.pose_status == "ok"
    assert plant.tensions_n[1] == pytest.approx(23.5, abs=1e-6)


def test_tension_spike_adds_to_the_reported_torque_only(plant: Plant) -> None:
    plant.set_spike(3, 80.0)
    plant.step(0.01)
    assert plant.reported_torque_nm(3) == pytest.approx((23.5 + 80.0) * 0.01, abs=1e-8)
    assert plant.tensions_n[3] == pytest.approx(23.5, abs=1e-6)
    assert plant.motor_torque_nm[3] == pytest.approx(0.235, abs=1e-8)
    plant.set_spike(3, 0.0)
    assert plant.reported_torque_nm(3) == pytest.approx(0.235, abs=1e-8)


def test_stalled_motor_freezes_its_position(plant: Plant) -> None:
    th0 = plant.theta_rad[0]
    plant.set_stalled(0, True)
    plant.set_setpoint(0, th0 + 0.5)
    plant.set_setpoint(1, plant.theta_rad[1] + 0.5)
    run(plant, 0.3)
    assert plant.theta_rad[0] == th0
    assert plant.setpoint_rad[0] - plant.theta_rad[0] == pytest.approx(0.5)
    assert plant.theta_rad[1] == pytest.approx(plant.setpoint_rad[1], abs=1e-3)  # others move
    assert plant.motor_torque_nm[0] == pytest.approx(plant.tensions_n[0] * 0.01)
    plant.set_stalled(0, False)
    run(plant, 0.5)
    assert plant.theta_rad[0] == pytest.approx(th0 + 0.5, abs=1e-5)


def test_counts_conversion_follows_the_contract() -> None:
    d1, d2 = CFG.drives.nodes[0], CFG.drives.nodes[1]
    assert (d1.direction, d2.direction) == (1, -1)
    r, zero = d1.drum_radius_m, d1.zero_length_m
    one_rev = zero + 2 * math.pi * r
    assert counts_from_rest_length(one_rev, zero, r, 1.0, 65536, 1) == 65536
    assert counts_from_rest_length(one_rev, zero, r, 1.0, 65536, -1) == -65536
    assert counts_from_rest_length(one_rev, zero, r, 2.0, 65536, 1) == 131072
    for c in (-123456, -1, 0, 7, 98765):
        for direction in (1, -1):
            L0 = rest_length_from_counts(c, zero, r, 1.0, 65536, direction)
            assert counts_from_rest_length(L0, zero, r, 1.0, 65536, direction) == c
            th = theta_from_counts(c, 65536, direction)
            assert counts_from_theta(th, 65536, direction) == c
            assert zero + th * r == pytest.approx(L0, abs=1e-15)
    # the plant's home: rest lengths below zero_length (= home geometric length)
    home = home_rest_lengths(plant_from_config(CFG).model)
    c = counts_from_rest_length(home[0], zero, r, 1.0, 65536, 1)
    assert c == round((home[0] - zero) / (2 * math.pi * r) * 65536) < 0


def test_long_steps_are_clipped(plant: Plant) -> None:
    plant.step(5.0)
    assert plant.clipped_steps == 1
    assert plant.time_s == pytest.approx(plant.config.max_step_s)
    plant.step(0.0)
    plant.step(-1.0)
    assert plant.time_s == pytest.approx(plant.config.max_step_s)


def test_bad_parameters_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="natural_frequency_hz"):
        PlantConfig(natural_frequency_hz=0.0)
    with pytest.raises(ValueError, match="friction_nm"):
        PlantConfig(friction_nm=-1.0)
    model = plant_from_config(CFG).model
    motors = motors_from_config(CFG)
    with pytest.raises(ValueError, match="4 motors"):
        Plant(model, motors[:3])
    with pytest.raises(ValueError, match="initial_rest_lengths_m"):
        Plant(model, motors, initial_rest_lengths_m=[0.1, 0.1, -0.1, 0.1])
    p = Plant(model, motors)
    with pytest.raises(ValueError, match="torque limit of motor 2"):
        p.set_torque_limit(1, -0.5)


def test_payload_changes_the_tensions() -> None:
    # a heavier joint with the home rest lengths: tensions rise, plant still solves
    model = plant_from_config(CFG).model
    heavy = Plant(model.with_payload(1.0, 0.0), motors_from_config(CFG),
                  initial_rest_lengths_m=home_rest_lengths(model))
    assert heavy.pose_status == "ok"
    assert all(abs(t - 23.5) > 0.1 for t in heavy.tensions_n)
    at_pose = solve_statics(heavy.model, heavy.pose).tensions_n
    for t, t_model in zip(heavy.tensions_n, at_pose):
        assert t == pytest.approx(t_model, abs=1e-4)
