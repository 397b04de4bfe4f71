"""Each drive event is logged once, when it happens (issue 12: the loop logged the master's
events again), against the CiA 402 master and the simulated drives on a virtual bus."""

import logging
from dataclasses import replace

import pytest
from sim_rig import sim_controller
from test_loop import pretension, run_until

from controller.config import load_config
from controller.control import commands as C


@pytest.fixture
def rig(tmp_path):
    c = load_config()
    c = replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm"), ring_s=20.0))
    with sim_controller(c, "evlog") as (ctl, sim, master, _):
        yield ctl, sim, master
        ctl.shutdown()


def test_an_emcy_is_logged_once_and_names_its_drive(rig, caplog):
    ctl, sim, master = rig
    pretension(ctl)
    node = master.feedback[2].node_id
    caplog.clear()
    with caplog.at_level(logging.DEBUG):
        assert "emcy" in sim.faults.inject("emcy", node)
        run_until(ctl, lambda: ctl.state.value == "FAULT", 500)
        ctl.run_cycles(300)
    emcy = [r for r in caplog.records if "EMCY" in r.getMessage() and r.levelno >= logging.WARNING]
    assert emcy, "the EMCY was not logged"
    drive_side = [r for r in emcy if r.name.startswith("drivers")]
    assert len(drive_side) == 1, [r.getMessage() for r in drive_side]
    assert f"node {node}" in drive_side[0].getMessage() or f"drive {node}" in drive_side[0].getMessage()
    loop_side = [r for r in emcy if not r.name.startswith("drivers")]
    assert len(loop_side) <= 1, [r.getMessage() for r in loop_side]   # the fault itself, once
    ctl.submit(C.Reset())
