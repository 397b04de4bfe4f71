"""The planned pose -> the drives' setpoints: IK + statics (model.statics.StaticsSolver), rest
lengths L0 = L / (1 + T/EA) plus the pretension trims (m), torque feed-forward (N m at the
motor). Written into two pairs of lists used in turn: nothing is allocated per cycle, and the
list being filled is never one the loop still holds (the last sent, the last safe)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from controller.model.joint import JointModel, rest_length_m
from controller.model.statics import StaticsSolver

__all__ = ["SetpointMap"]


class SetpointMap:
    """``compute`` fills and returns a free (rest lengths, torques) pair; the cable lengths and
    tensions it came from stay in ``statics.lengths_m`` / ``statics.tensions_n`` until the next
    call (copy them to keep them)."""

    __slots__ = ("statics", "ea", "scales", "_cmd", "_tq")

    def __init__(self, model: JointModel, scales) -> None:
        self.statics = StaticsSolver(model)
        self.ea = model.axial_rigidity_n
        self.scales = scales
        self._cmd = ([math.nan] * 4, [math.nan] * 4)
        self._tq = ([0.0] * 4, [0.0] * 4)

    def compute(self, pose: Sequence[float], trims: Sequence[float], held_a, held_b, held_tq) -> tuple[list, list]:
        """Setpoints at ``pose`` (rad, m) with ``trims`` (m) added; ``held_a``, ``held_b``: rest-length
        lists the caller still holds, ``held_tq`` its torque list (none of them is written)."""
        st = self.statics
        st.solve(pose)
        L, T = st.lengths_m, st.tensions_n
        cmd, other = self._cmd
        if cmd is held_a or cmd is held_b:
            cmd = other
        tq, other = self._tq
        if tq is held_tq:
            tq = other
        ea, sc = self.ea, self.scales
        for i in range(4):
            cmd[i] = rest_length_m(L[i], T[i], ea[i]) + trims[i]
            tq[i] = sc[i].torque_from_tension(T[i])
        return cmd, tq
