"""The CAN side's own settings: plain frozen dataclasses (SI units) that the composition root
builds from whatever configuration it reads (controller.config.master_settings for cdpsd), so
that drivers/ never imports the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

from .pdo import DriveScale

__all__ = ["BusSettings", "DriveNode", "MasterSettings"]


@dataclass(frozen=True, slots=True)
class BusSettings:
    """A CAN bus: python-can interface ("socketcan" | "virtual") and channel, bitrate (bit/s),
    the bus-load ceiling (fraction of the bitrate) and a trace directory (None: no trace) whose
    files rotate at trace_max_bytes (0: never) and of which trace_keep are kept (None: all)."""

    interface: str
    channel: str
    bitrate_bps: int
    load_ceiling: float
    trace_dir: str | None = None
    trace_max_bytes: int = 0
    trace_keep: int | None = None


@dataclass(frozen=True, slots=True)
class DriveNode:
    """One CiA 402 drive of the master: its cable name, device description (EDS path),
    scaling (which carries the node id) and the integrator's extra start-up SDO writes."""

    cable: str
    eds_path: str
    scale: DriveScale
    sdo_writes: tuple[tuple[int, int, int, str], ...] = ()   # (index, sub, value, name), drivers.startup

    @property
    def node_id(self) -> int:
        return self.scale.node_id


@dataclass(frozen=True, slots=True)
class MasterSettings:
    """What the CiA 402 master needs: the drives in cable order, the master's node id, the
    heartbeat timing and the start-up timeouts (s), and the bus."""

    nodes: tuple[DriveNode, ...]
    master_node_id: int
    master_heartbeat_period_s: float
    drive_consumer_timeout_s: float
    drive_heartbeat_period_s: float
    drive_heartbeat_timeout_s: float
    boot_timeout_s: float
    sdo_timeout_s: float
    state_timeout_s: float
    bus: BusSettings
