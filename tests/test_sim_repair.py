"""A snapped cable, then ``clear``: the simulated drives replace the cable physically
(drivers/sim/dynamics.py ``Dynamics.reattach``). Oracles: the closed-form cable law
T = EA ((L + L_R)/u - 1) at the geometry the platform swung to, the energy of the closed system
(an attachment does no work), the configuration's pretension at home and the state the plant
held before the snap (the plant's own equilibrium, reached without any repair code)."""

from __future__ import annotations

import math

import pytest

from controller.config import load_config
from controller.sim_truth import truth_from_config
from drivers.sim.dynamics import REPAIR_SLACK_M, REPAIR_SPEED_M_S, Dynamics
from drivers.sim.plant import Plant
from drivers.sim.truth import apply_overlay

CFG = load_config()
TRUTH = truth_from_config(CFG)
SNAPPED = 1                       # cable 2 (drive 2, the fault matrix's)


def _run(p: Plant, seconds: float, dt: float = 0.002, watch: list | None = None) -> None:
    for _ in range(round(seconds / dt)):
        p.step(dt)
        if watch is not None:
            watch.append(max(p.tensions_n + p.span_tensions_n))


def _holding_plant(t=TRUTH) -> Plant:
    p = Plant(t)
    for i in range(4):
        p.hold(i)
    _run(p, 0.3)
    return p


def _swung(p: Plant) -> dict:
    """Snap cable 2 and let the platform come to rest where the other three and the spring
    put it (the drives holding their positions, as after the controller's quick stop)."""
    before = {"pose": p.pose, "tensions": list(p.tensions_n)}
    p.set_snapped(SNAPPED, True)
    _run(p, 1.5)
    return before


def test_snap_lets_the_platform_swing_far_from_the_cables_commissioned_length():
    """The premise: after the snap the path of cable 2 is far longer than its rest length, so
    re-attaching the old rest length (the behaviour this replaces) is a cable stretched by the
    swing: by the closed-form law a tension far above limits.tension_ceiling."""
    p = _holding_plant()
    _swung(p)
    dyn = p.dyn
    dyn._forces()
    path = dyn.lengths[SNAPPED] + dyn.LR[SNAPPED]
    old = dyn.ea[SNAPPED] * (path / dyn.u_total(SNAPPED) - 1.0)
    assert path - dyn.u_total(SNAPPED) > 0.02           # tens of mm (the platform at an end stop)
    assert old > 5 * CFG.limits.tension_ceiling_n


def test_cleared_snap_attaches_slack_without_work_then_draws_in_to_the_commissioned_state():
    p = _holding_plant()
    before = _swung(p)
    dyn = p.dyn
    dyn._forces()
    e0 = dyn.energy()
    state0 = (list(dyn.R), dyn.d, list(dyn.w), dyn.vd, list(dyn.th), list(dyn.om))
    path = dyn.lengths[SNAPPED] + dyn.LR[SNAPPED]
    p.set_snapped(SNAPPED, False)
    # attached slack at the current geometry: by the closed form it carries nothing, the
    # attachment did no work and nothing jumped
    u = dyn.u_total(SNAPPED)
    assert u == pytest.approx(path + REPAIR_SLACK_M, abs=1e-12)
    assert dyn.ea[SNAPPED] * (path / u - 1.0) < 0.0
    assert p.tensions_n[SNAPPED] == 0.0 and p.span_tensions_n[SNAPPED] == 0.0
    assert dyn.energy() == pytest.approx(e0, abs=1e-9)
    assert (list(dyn.R), dyn.d, list(dyn.w), dyn.vd, list(dyn.th), list(dyn.om)) == state0
    # drawn in at the fitter's speed: every tension stays below the ceiling (the old rest
    # length gave 1.2 kN), and it takes (u - u_commissioned) / speed
    peak: list[float] = []
    draw_s = (dyn.u0[SNAPPED] - dyn.u0_commissioned[SNAPPED]) / REPAIR_SPEED_M_S
    _run(p, 0.5 * draw_s, watch=peak)
    assert dyn.repairing[SNAPPED]
    _run(p, 0.5 * draw_s + 0.01, watch=peak)
    assert not dyn.repairing[SNAPPED]
    assert dyn.u0[SNAPPED] == dyn.u0_commissioned[SNAPPED]
    _run(p, 2.0, watch=peak)
    assert max(peak) < CFG.limits.tension_ceiling_n
    # ... and the joint is back where it was before the snap: home, every cable at the
    # configuration's pretension
    assert p.tensions_n == pytest.approx([CFG.joint.pretension_n] * 4, abs=0.05)
    assert p.tensions_n == pytest.approx(before["tensions"], abs=0.05)
    got = p.pose
    assert max(abs(a) for a in got[:3]) * CFG.joint.q_m < 1e-6
    assert got.lift_m == pytest.approx(CFG.joint.home_lift_m, abs=1e-6)


def test_repair_returns_a_tilted_pose_held_by_locked_drums_to_its_equilibrium():
    """Drums locked at a tilted pose: snap, clear, draw-in, settle -> the plant's own pre-snap
    equilibrium (pose within 1 um at the holes, tensions within 0.05 N)."""
    t = TRUTH
    dyn = Dynamics(t)
    dyn.locked = [True] * 4
    # wind the drums to a tilted state and let the platform settle there
    for i, du in enumerate((-1.5e-3, 1.0e-3, 0.5e-3, -0.5e-3)):
        dyn.th[i] += du / dyn.rg[i]
    h = t.step_s

    def settle(s):
        for _ in range(round(s / h)):
            dyn.step(h)
    settle(3.0)
    pose0, tens0 = dyn.pose(), list(dyn.tension_span)
    assert math.hypot(pose0[0], pose0[1]) > math.radians(0.5)
    assert min(tens0) > CFG.limits.tension_floor_n
    dyn.snapped[SNAPPED] = True
    settle(1.0)
    assert max(abs(a - b) for a, b in zip(dyn.pose()[:3], pose0[:3])) > math.radians(5)
    dyn.reattach(SNAPPED)
    assert dyn.tension_span[SNAPPED] == 0.0
    settle(3.0)
    assert not dyn.repairing[SNAPPED]
    got = dyn.pose()
    assert max(abs(a - b) for a, b in zip(got[:3], pose0[:3])) * CFG.joint.q_m < 1e-6
    assert got[3] == pytest.approx(pose0[3], abs=1e-6)
    assert dyn.tension_span == pytest.approx(tens0, abs=0.05)


def test_with_hole_friction_the_replacement_is_slack_on_both_sides_of_the_hole():
    """mu = 0.2, 1.5 m routing: attached, neither the span nor the routing carries anything;
    the draw-in keeps every tension below the ceiling and ends with the cable taut again,
    inside the capstan band of the pretension (stiction decides where)."""
    t = apply_overlay(TRUTH, {"plant": {"cables": [{"routing_length": "1.5 m", "hole_friction": 0.2}] * 4}})
    p = _holding_plant(t)
    _swung(p)
    p.set_snapped(SNAPPED, False)
    assert p.tensions_n[SNAPPED] == 0.0 and p.span_tensions_n[SNAPPED] == 0.0
    peak: list[float] = []
    _run(p, 2.5, watch=peak)
    assert not p.dyn.repairing[SNAPPED]
    assert max(peak) < CFG.limits.tension_ceiling_n
    band = math.exp(0.2 * t.cables[SNAPPED].stiction_ratio * math.radians(90))
    for i in range(4):
        assert CFG.joint.pretension_n / band ** 2 < p.tensions_n[i] < CFG.joint.pretension_n * band ** 2


def test_snapping_again_during_the_draw_in_stops_it():
    p = _holding_plant()
    _swung(p)
    p.set_snapped(SNAPPED, False)
    _run(p, 0.02)
    assert p.dyn.repairing[SNAPPED]
    p.set_snapped(SNAPPED, True)
    _run(p, 0.02)
    assert not p.dyn.repairing[SNAPPED] and p.tensions_n[SNAPPED] == 0.0
    p.set_snapped(SNAPPED, False)                 # a second replacement works the same way
    assert p.tensions_n[SNAPPED] == 0.0 and p.dyn.repairing[SNAPPED]
