"""A recorded set of moves replays with the same setpoints: the cycle's fast paths (issue 17)
change no behaviour. The reference (tests/data/replay_moves.json.gz) was recorded by
tests/replay_moves.py from the code before them (main at 1ab70b5, solve_statics and
forward_kinematics in the loop); see that module for how to regenerate it."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import model_before as before
import pytest
from replay_moves import record

from controller.config import load_config, model_from_joint
from controller.model.kinematics import Pose

REF = Path(__file__).parent / "data" / "replay_moves.json.gz"


@pytest.fixture(scope="module")
def replay():
    return record()


@pytest.fixture(scope="module")
def reference():
    with gzip.open(REF, "rt", encoding="utf-8") as f:
        return json.load(f)


def test_setpoints_bit_identical(replay, reference):
    """Every cycle's rest-length setpoints and torque feed-forward equal the reference bit for
    bit (the statics changed no floating-point order), and the states follow the same sequence."""
    assert len(reference["state"]) > 2500      # the sequence ran: pretension and six moves
    assert "MOVING" in reference["state"]
    assert replay["state"] == reference["state"]
    for key in ("rest_cmd_m", "torque_ff_nm"):
        got, ref = replay[key], reference[key]
        assert len(got) == len(ref)
        bad = [(k, g, r) for k, (g, r) in enumerate(zip(got, ref)) if g != r]
        assert not bad, f"{key}: {len(bad)} cycles differ, first {bad[0]}"


def test_measured_pose_matches_the_generic_fk(replay):
    """The pose the loop measured each cycle is the one the implementation before issue 17
    finds from the same lengths, warm-started at the previous cycle's pose, to 1e-12 (rad, m):
    both converge to 1e-10 m of length residual, the loop's solver from another start (its
    Newton iterates differ; the converged poses do not, beyond rounding)."""
    model = model_from_joint(load_config().joint)
    worst, n, prev = 0.0, 0, None
    for L, pose in zip(replay["lengths_m"], replay["pose_measured"]):
        if pose is not None and prev is not None:
            ref = before.forward_kinematics(model.geo, L, Pose(*prev), tol_m=1e-10, max_iter=12).pose
            worst = max(worst, max(abs(a - b) for a, b in zip(pose, ref)))
            n += 1
        prev = pose
    assert n > 2500
    assert worst <= 1e-12, worst
    assert math.isfinite(worst)
