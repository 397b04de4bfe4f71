"""The excitation's port (controller.cli.calibrate) on an in-process controller + simulated plant
(tests/sim_rig.py) on the simulated clock: the same calls as through the socket API, faster."""

from __future__ import annotations

from controller.control import commands as C


class InProcessPort:
    """move/status/wait of controller.cli.calibrate.ClientPort on ``ctl`` (run_cycles)."""

    def __init__(self, ctl, poll_every: int = 2):
        self.ctl, self.every = ctl, poll_every
        self.period = 1.0 / ctl.cfg.control.rate_hz

    def move(self, pose, speed: float = 1.0, on_status=None):
        r = self.ctl.submit(C.Move(roll_rad=pose[0], pitch_rad=pose[1], yaw_rad=pose[2], lift_m=pose[3], speed=speed))
        for _ in range(5000):
            if r.done():
                break
            self.ctl.run_cycles(1)
        res = r.wait(0)
        if not res.ok:
            return res.error
        for _ in range(200000):
            st = self.ctl.status()
            if st.state == "FAULT":
                return f"fault: {st.active_fault}"
            if not st.move.get("active"):
                return None if st.move.get("result") == "arrived" else f"move {st.move.get('result')}"
            if on_status is not None:
                on_status(st.to_dict())
            self.ctl.run_cycles(self.every)
        return "the move did not finish"

    def status(self) -> dict:
        return self.ctl.status().to_dict()

    def wait(self, seconds: float) -> None:
        self.ctl.run_cycles(max(1, round(seconds / self.period)))

    def _call(self, cmd, max_cycles: int):
        r = self.ctl.submit(cmd)
        for _ in range(max_cycles):
            if r.done():
                break
            self.ctl.run_cycles(1)
        return r.wait(0)

    def session(self, active: bool, timeout_s: float = 900.0) -> None:
        res = self._call(C.Calibration(active=active, timeout_s=timeout_s), 100)
        assert res is not None and res.ok, res

    def pretension(self):
        res = self._call(C.Pretension(), 400000)
        return None if res is not None and res.ok else (res.error if res is not None else "no reply")
