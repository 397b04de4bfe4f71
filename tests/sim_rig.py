"""The controller on the CiA 402 master + simulated drives on a python-can virtual bus, run on a
simulated clock (Controller.run_cycles): shared by the loop, sim-inject and fuzz tests."""

from __future__ import annotations

import itertools
from contextlib import contextmanager
from dataclasses import replace

import can

from controller.config import master_settings
from controller.runtime.loop import Controller

_chan = itertools.count()


@contextmanager
def sim_controller(cfg, prefix: str = "rig", boot_timeout_s: float = 2.0, truth_file=None, profile=None,
                   prepare=None, prepare_master=None, writers=None):
    """Yield (ctl, sim, master, cfg) connected and DISABLED, on a fresh virtual channel; the
    simulated joint is ``cfg``'s, overlaid by ``truth_file`` if given; the drives' ``profile``
    (drivers.sim.profile.DriveProfile); ``prepare(sim)`` and ``prepare_master(master)`` run before
    the connection; ``writers``: the Controller's post-mortem writers (controller.daemon.telemetry_writers)."""
    from controller.sim_truth import truth_from_config
    from drivers.cia402 import Cia402Master
    from drivers.sim.network import SimNetwork
    from drivers.sim.stepped import SteppedDrives
    c = replace(cfg, bus=replace(cfg.bus, interface="virtual", channel=f"{prefix}{next(_chan)}"),
                drives=replace(cfg.drives, boot_timeout_s=boot_timeout_s))
    sim_bus = can.Bus(interface="virtual", channel=c.bus.channel)
    sim = SimNetwork(truth_from_config(c, truth_file), sim_bus, profile=profile)
    if prepare is not None:
        prepare(sim)
    master = Cia402Master(master_settings(c), 1.0 / c.control.rate_hz)
    if prepare_master is not None:
        prepare_master(master)
    ctl = Controller(c, SteppedDrives(master, sim), realtime=False, writers=writers)
    try:
        assert ctl.connect(), ctl.history.active
        ctl.run_cycles(5)
        assert ctl.state.value == "DISABLED"
        yield ctl, sim, master, c
    finally:
        ctl.shutdown()
        sim_bus.shutdown()


def wait(ctl, reply, max_cycles: int = 5000):
    """Run cycles until ``reply`` is answered; its Result."""
    for _ in range(max_cycles):
        if reply.done():
            return reply.wait(0)
        ctl.run_cycles(1)
    raise AssertionError("no reply")
