"""A fake DriveSet for controller tests: drives follow their setpoint one cycle late and the
joint is the elastic equilibrium of the (offset) rest lengths. Faults are switchable."""

from __future__ import annotations

from controller.model.statics import elastic_equilibrium, solve_statics
from drivers.base import DriveFeedback, DriveSet, EmcyInfo, PowerStatus


class FakeDrives(DriveSet):
    def __init__(self, cfg, model, *, power_cycles=3, zero_offset_m=(0.0,) * 4):
        self.cfg, self.model = cfg, model
        self.feedback = tuple(DriveFeedback(node_id=n.node_id, cable=n.cable) for n in cfg.drives.nodes)
        res = solve_statics(model, model.home)
        ea = model.axial_rigidity_n
        self.rest = [res.lengths_m[i] / (1 + res.tensions_n[i] / ea[i]) for i in range(4)]
        self.offset = list(zero_offset_m)   # true cable = reported + offset
        self.pose = model.home
        self.target, self.power_cycles, self._count = "disabled", power_cycles, 0
        self.sent = []                      # (now, rest, torque)
        self.started = self.closed = False
        self.missing_tpdo = [False] * 4
        self.hb_lost = [False] * 4
        self.spike = [0.0] * 4
        self.stall = [False] * 4
        self.power_error = None
        self._events = []
        self.last_cmd = None
        self._solve()

    def _solve(self):
        true = [self.rest[i] + self.offset[i] for i in range(4)]
        self.pose, self.tens, _ = elastic_equilibrium(self.model, true, self.pose)

    def start(self):
        # the master's bus-budget guard (drivers.busload), as Cia402Master applies it
        from drivers.base import DriveError
        from drivers.busload import BusLoadError, check_cycle_rate
        c = self.cfg
        try:
            check_cycle_rate(c.control.rate_hz, c.bus.bitrate_bps, 4, c.bus.load_ceiling,
                             drive_heartbeat_period_s=c.drives.drive_heartbeat_period_s,
                             master_heartbeat_period_s=c.drives.master_heartbeat_period_s)
        except BusLoadError as e:
            raise DriveError(str(e), step="bus load") from None
        self.started = True
        for f in self.feedback:
            f.heartbeat_ok = True
            f.state = "Switch on disabled"

    def poll(self, now_s):
        if self.target == "enabled" and self._count >= self.power_cycles and self.last_cmd is not None:
            for i in range(4):
                if not self.stall[i]:
                    self.rest[i] = self.last_cmd[i]
            self._solve()
        for i, f in enumerate(self.feedback):
            if self.missing_tpdo[i]:
                f.missed_consecutive += 1
                f.missed_total += 1
                continue
            f.missed_consecutive = 0
            f.rest_length_m = self.rest[i]
            f.tension_n = self.tens[i] + self.spike[i]
            f.torque_nm = f.tension_n * f_r(self.cfg, i)
            f.heartbeat_ok = not self.hb_lost[i]
        self._count += 1
        return self.feedback

    def send(self, now_s, rest_lengths_m, torque_ff_nm):
        self.last_cmd = list(rest_lengths_m)
        self.sent.append((now_s, tuple(rest_lengths_m), tuple(torque_ff_nm), self.target))

    def request_power(self, target):
        self.target, self._count = target, 0

    def fault_reset(self):
        for f in self.feedback:
            f.fault = False
        self.target, self._count = "disabled", 0

    def power_state(self):
        reached = self._count >= self.power_cycles
        for f in self.feedback:
            if reached:
                f.state = {"enabled": "Operation enabled", "disabled": "Switch on disabled",
                           "quick_stop": "Quick stop active"}[self.target]
        return PowerStatus(self.target, reached and self.power_error is None,
                           tuple(f.state for f in self.feedback), self.power_error)

    def emcy(self, i, code=0x8611, name="following error"):
        f = self.feedback[i]
        f.last_emcy = EmcyInfo(0.0, code, name, 0x01, ("generic",), code, b"")
        f.emcy_count += 1
        f.fault = True

    def events(self):
        ev, self._events = self._events, []
        return ev

    def close(self):
        self.closed = True


def f_r(cfg, i):
    n = cfg.drives.nodes[i]
    return n.drum_radius_m / n.gear_ratio
