"""Feedback -> measured input: tensions, rest lengths, drive health, and the pose by forward
kinematics of the stretched lengths L = L0 (1 + T/EA) (model.kinematics.FKSolver, warm-started
from the last pose; the numbers of forward_kinematics, without allocating)."""

from __future__ import annotations

import math

from controller.control.interlocks import MeasuredInput
from controller.model.joint import JointModel, stretched_length_m
from controller.model.kinematics import FKError, FKSolver

__all__ = ["Estimator"]


class Estimator:
    """Fills ``meas`` (a MeasuredInput, updated in place) from each cycle's feedback."""

    def __init__(self, model: JointModel, node_ids, tension_bias_n=(0.0, 0.0, 0.0, 0.0)):
        self.model = model
        self.ea = model.axial_rigidity_n
        self.bias = tuple(tension_bias_n)  # calibrated tension-reading bias (N), subtracted
        self.meas = MeasuredInput(tensions_n=[math.nan] * 4, rest_m=[math.nan] * 4,
                                  commanded_rest_m=[math.nan] * 4, drive_fault=[False] * 4,
                                  emcy=[None] * 4, heartbeat_ok=[True] * 4, missed_tpdo=[0] * 4,
                                  node_ids=list(node_ids))
        self.lengths_m = [math.nan] * 4
        self.torque_nm = [0.0] * 4
        self._emcy_seen = [0] * 4
        self.fk = FKSolver(model.geo, model.home, tol_m=1e-10, max_iter=12)

    def update(self, fb, heartbeat_grace: bool) -> list | None:
        """Read the feedback of the four drives; the measured pose (roll, pitch, yaw rad, lift m:
        the solver's list, overwritten by the next update: copy it to keep it), or None
        (``meas.fk_error`` says why). ``heartbeat_grace``: the drives' heartbeats are not judged yet."""
        m = self.meas
        ok_lengths = True
        for i in range(4):
            f = fb[i]
            t = f.tension_n - self.bias[i]
            m.tensions_n[i] = t
            m.rest_m[i] = f.rest_length_m
            self.torque_nm[i] = f.torque_nm
            L = stretched_length_m(f.rest_length_m, t if t > 0.0 else 0.0, self.ea[i])
            self.lengths_m[i] = L
            if not L > 0.0:
                ok_lengths = False
            m.drive_fault[i] = f.fault
            if f.emcy_count != self._emcy_seen[i]:
                self._emcy_seen[i] = f.emcy_count
                e = f.last_emcy
                # EMCY 0x0000 is "error reset / no error": the end of an error, not a new one
                m.emcy[i] = None if (e is not None and e.error_code == 0) else (
                    e.text() if e is not None else "EMCY")
            else:
                m.emcy[i] = None
            m.heartbeat_ok[i] = f.heartbeat_ok or heartbeat_grace
            m.missed_tpdo[i] = f.missed_consecutive
        if not ok_lengths:
            m.fk_error = "no valid position/tension from the drives yet"
            return None
        fk = self.fk
        try:
            fk.solve(self.lengths_m)      # a failure keeps the last pose as the next guess
        except FKError as e:
            m.fk_error = str(e)
            return None
        m.fk_error = None
        m.fk_residual_m = fk.residual_m
        return fk.pose
