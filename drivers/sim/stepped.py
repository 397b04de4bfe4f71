"""The simulated drives as a DriveSet: the CiA 402 master in front of an in-process SimNetwork.

The controller sees only the DriveSet port and never knows it is simulated. Stepping:
- "cycle": ``poll`` steps the network to ``now_s`` first, then reads the master's feedback
  (deterministic: the drives answer the previous cycle's SYNC before the controller reads);
- "thread": the network runs in its own thread and answers each SYNC as hardware does, so
  the loop thread carries only the controller and the master.
``start`` runs the network in a thread while the master's blocking start-up (NMT, SDO) needs
answers, in both modes.
"""
from __future__ import annotations

from collections.abc import Sequence

from drivers.base import DriveEvent, DriveFeedback, DriveSet, PowerStatus

__all__ = ["SteppedDrives", "STEPPINGS"]

STEPPINGS = ("cycle", "thread")


class SteppedDrives(DriveSet):
    """``master`` (a DriveSet on the simulator's bus) + ``network`` (poll / start_thread /
    stop_thread, e.g. drivers.sim.network.SimNetwork)."""

    def __init__(self, master: DriveSet, network, stepping: str = "cycle") -> None:
        if stepping not in STEPPINGS:
            raise ValueError(f"stepping: got {stepping!r}; expected one of {STEPPINGS}")
        self.master = master
        self.network = network
        self.stepping = stepping

    @property
    def feedback(self) -> Sequence[DriveFeedback]:
        return self.master.feedback  # type: ignore[attr-defined]

    def start(self) -> None:
        self.network.start_thread()
        try:
            self.master.start()
        finally:
            if self.stepping == "cycle":
                self.network.stop_thread()

    def poll(self, now_s: float) -> Sequence[DriveFeedback]:
        if self.stepping == "cycle":
            self.network.poll(now_s)
        return self.master.poll(now_s)

    def send(self, now_s: float, rest_lengths_m: Sequence[float], torque_ff_nm: Sequence[float]) -> None:
        self.master.send(now_s, rest_lengths_m, torque_ff_nm)

    def set_zero_lengths(self, zero_lengths_m: Sequence[float]) -> None:
        self.master.set_zero_lengths(zero_lengths_m)

    def drive_homing_offered(self) -> tuple[bool, ...]:
        return self.master.drive_homing_offered()

    def start_drive_homing(self, position_counts: Sequence[int | None]) -> None:
        self.master.start_drive_homing(position_counts)

    @property
    def drive_homing_busy(self) -> bool:
        return self.master.drive_homing_busy

    @property
    def drive_homing_results(self):
        return self.master.drive_homing_results

    def request_power(self, target: str) -> None:
        self.master.request_power(target)

    def fault_reset(self) -> None:
        self.master.fault_reset()

    def power_state(self) -> PowerStatus:
        return self.master.power_state()

    def events(self) -> Sequence[DriveEvent]:
        return self.master.events()

    def close(self) -> None:
        try:
            self.master.close()
        finally:
            if self.stepping == "thread":
                self.network.stop_thread()
