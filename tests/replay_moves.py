"""A fixed sequence of moves through the Controller on the simulated drives (the simulated clock,
Controller.run_cycles), recorded cycle by cycle: what the loop sent to the drives (rest-length
setpoints m, torque feed-forward N m) and the pose it measured by FK (rad, m).

The reference file tests/data/replay_moves.json.gz was recorded by this module from the code
before the cycle's fast paths (issue 17) and is compared by tests/test_replay.py. Regenerate it
only on purpose, from the code whose behaviour is the reference:

    .venv/bin/python tests/replay_moves.py tests/data/replay_moves.json.gz

Move validation runs in the cycle's slack by wall-clock budget (runtime.validator), which would
make the cycle a move starts in depend on the host's speed: here the validator's clock is held
still, so each validation finishes in the cycle it starts and the record is the same on every
host and run.
"""

from __future__ import annotations

import gzip
import json
import math
import sys
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

D = math.radians
# the script: ("move", (roll, pitch, yaw) deg, speed fraction) waits for the move's answer;
# ("run", n) runs n cycles; ("idle",) runs until the joint rests READY; ("stop",) a Stop
SCRIPT = (
    ("move", (5.0, 0.0, 0.0), 1.0), ("idle",),
    ("move", (-4.0, 6.0, 10.0), 0.6), ("idle",),
    ("move", (0.0, -8.0, -15.0), 1.0), ("run", 120),
    ("move", (3.0, 3.0, 0.0), 0.4), ("idle",),            # a retarget while moving
    ("move", (8.0, -2.0, 20.0), 1.0), ("run", 150), ("stop",), ("idle",),
    ("move", (0.0, 0.0, 0.0), 0.8), ("idle",), ("run", 50),
)


# recorded but not kept in the reference: the simulated plant is stepped on the simulated clock,
# which starts at the host's monotonic time after the drives' start-up (in real time), so the
# measured motion differs from run to run (by up to 0.3 mrad while moving); the setpoints do not (they follow
# the plan). tests/test_replay.py checks the pose measured by FK against the generic solver.
MEASURED = ("lengths_m", "pose_measured")


def record() -> dict:
    """Run the sequence; per cycle (each drives.send): the rest-length setpoints (m), the torque
    feed-forward (N m), the state, and the stretched lengths (m) and the pose FK made of them."""
    from sim_rig import sim_controller, wait

    import controller.runtime.validator as validator_mod
    from controller.config import load_config
    from controller.control import commands as C

    # the validator's budget clock held still: each validation runs to its end in one cycle
    still = types.SimpleNamespace(perf_counter=lambda: 0.0)
    saved = validator_mod.time
    validator_mod.time = still
    rec = {"rest_cmd_m": [], "torque_ff_nm": [], "state": [], "lengths_m": [], "pose_measured": []}
    try:
        cfg = load_config()
        with sim_controller(cfg, "replay") as (ctl, _sim, _m, _c):
            drives = ctl.drives
            send = drives.send

            def recording_send(now, cmd, tq):
                rec["rest_cmd_m"].append([float(x) for x in cmd])
                rec["torque_ff_nm"].append([float(x) for x in tq])
                rec["state"].append(ctl.state.value)
                pm = ctl.pose_measured
                rec["lengths_m"].append([float(x) for x in ctl.estimator.lengths_m])
                rec["pose_measured"].append(None if pm is None else [float(x) for x in pm])
                return send(now, cmd, tq)

            drives.send = recording_send
            res = wait(ctl, ctl.submit(C.Pretension()))
            assert res.ok, res.error
            for step in SCRIPT:
                if step[0] == "move":
                    (r, p, y), speed = step[1], step[2]
                    res = wait(ctl, ctl.submit(C.Move(roll_rad=D(r), pitch_rad=D(p), yaw_rad=D(y), speed=speed)))
                    assert res.ok, res.error
                elif step[0] == "run":
                    ctl.run_cycles(step[1])
                elif step[0] == "stop":
                    assert wait(ctl, ctl.submit(C.Stop())).ok
                else:
                    for _ in range(20000):
                        if ctl.state.value == "READY" and ctl.planner.mode == "idle" and ctl._pending is None:
                            break
                        ctl.run_cycles(1)
                    else:
                        raise AssertionError("the move did not end")
            assert ctl.state.value == "READY", ctl.history.active
    finally:
        validator_mod.time = saved
    return rec


def main(argv: list[str]) -> int:
    out = Path(argv[1])
    rec = record()
    for k in MEASURED:
        del rec[k]
    with gzip.open(out, "wt", encoding="utf-8") as f:
        json.dump(rec, f)     # json writes floats as repr: they read back bit for bit
    print(f"{out}: {len(rec['state'])} cycles recorded")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
