"""`cdpsctl sim inject FAULT [--drive N]` / `sim clear` through the daemon's path: the API
schema, the dispatcher (ControllerDispatcher), the real Controller and the simulated drives'
fault switches (drivers.sim.faults) on a virtual bus. Every simulator fault is reachable;
real mode refuses the commands and changes nothing."""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest
from sim_rig import sim_controller

from controller.cli.offline import build_parser
from controller.config import load_config, master_settings
from controller.control import commands as C
from controller.daemon import build_sim, sim_config
from controller.runtime.loop import Controller
from controller.service import api
from controller.service.dispatcher import ControllerDispatcher
from drivers.cia402 import Cia402Master
from drivers.sim.faults import BUS_FAULTS, DRIVE_FAULTS, FAULT_NAMES
from drivers.sim.network import SimNetwork

_chan = itertools.count()


@pytest.fixture
def rig(tmp_path):
    c = load_config()
    c = replace(c, telemetry=replace(c.telemetry, postmortem_dir=str(tmp_path / "pm")))
    with sim_controller(c, "siminject") as (ctl, sim, _, c2):
        yield c2, ctl, sim


def dispatch(disp: ControllerDispatcher, ctl: Controller, cmd: str, args: dict) -> dict:
    """One request through schema validation and the dispatcher; the loop runs until answered."""
    try:
        req = api.parse_request(api.encode_request(cmd, args, 1), disp.schema)
    except api.RequestError as e:
        return api.error_reply(1, e.code, e.message, e.field)
    out = disp.handle(req)
    for _ in range(200):
        if isinstance(out, dict):
            return out
        rep = out.poll()
        if rep is not None:
            return rep
        ctl.run_cycles(1)
    raise AssertionError(f"{cmd} {args}: no reply")


def switches(sim: SimNetwork, node: int) -> dict:
    d = sim.faults.drive(node)
    return {"heartbeat_stop": d.heartbeat_stop, "snap": d.snap, "stall": d.stall, "tpdo_stop": d.tpdo_stop,
            "garbage": d.garbage, "spike": d.spike_n, "emcy": d.emcy_pending, "silent": sim.faults.silent}


def test_every_simulator_fault_is_accepted_by_the_daemon_schema():
    handle, names = build_sim(sim_config(load_config(), f"siminject{next(_chan)}"))
    handle.close()
    schema = api.build_schema(load_config().limits, sim_faults=FAULT_NAMES)
    assert set(schema["sim_inject"].fields["fault"].choices) == set(FAULT_NAMES) == set(names)
    assert set(schema["sim_clear"].fields["fault"].choices) == set(FAULT_NAMES)
    assert schema["sim_inject"].sim_only and schema["sim_clear"].sim_only
    # cdpsctl accepts every name and passes drive and value through
    p = build_parser()
    for f in FAULT_NAMES:
        a = p.parse_args(["sim", "inject", f, "--drive", "2", "--value", "7"])
        assert (a.fault, a.drive, a.value) == (f, 2, 7.0)


@pytest.mark.parametrize("fault", DRIVE_FAULTS + BUS_FAULTS)
def test_sim_inject_reaches_the_simulated_drives_and_clear_undoes_it(rig, fault):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    before = {n: switches(sim, n) for n in (1, 2, 3, 4)}
    args: dict = {"fault": fault}
    if fault in DRIVE_FAULTS:
        args["drive"] = 2
    if fault == "spike":
        args["value"] = 80.0
    if fault == "emcy":
        args["value"] = float(0x4310)
    if fault == "emcy":
        # one shot: consumed by the drive at its next tick; check the EMCY reached the master
        rep = dispatch(disp, ctl, "sim_inject", args)
        assert rep["ok"], rep
        ctl.run_cycles(5)
        fb = ctl.drives.feedback[1]
        assert fb.last_emcy is not None and fb.last_emcy.error_code == 0x4310
        assert ctl.state.value == "FAULT" and ctl.history.active.drive == 2
        return
    if fault == "reboot":
        # one shot: the drive power-cycles (boot-up frame): the master counts it, homing is lost
        assert ctl.homed
        rep = dispatch(disp, ctl, "sim_inject", args)
        assert rep["ok"], rep
        ctl.run_cycles(5)
        assert [fb.boots for fb in ctl.drives.feedback] == [0, 1, 0, 0]
        assert not ctl.homed and "drive node 2" in ctl.homed_how and not sim.faults.drive(2).reboot_pending
        return
    rep = dispatch(disp, ctl, "sim_inject", args)
    assert rep["ok"] and fault in rep["result"]["sim"], rep
    after = switches(sim, 2)
    expect = {"heartbeat_stop": True, "snap": True, "stall": True, "tpdo_stop": True, "garbage": True, "spike": 80.0,
              "silent": True}[fault]
    assert after[fault] == expect, after
    for n in (1, 3, 4):  # only the named drive (or the bus) changed
        if fault != "silent":
            assert switches(sim, n) == before[n]
    rep = dispatch(disp, ctl, "sim_clear", {})
    assert rep["ok"], rep
    assert all(switches(sim, n) == before[n] for n in (1, 2, 3, 4))


def test_sim_clear_of_one_fault_on_one_drive(rig):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    for n in (2, 3):
        assert dispatch(disp, ctl, "sim_inject", {"fault": "garbage", "drive": n})["ok"]
    assert dispatch(disp, ctl, "sim_inject", {"fault": "stall", "drive": 2})["ok"]
    rep = dispatch(disp, ctl, "sim_clear", {"fault": "garbage", "drive": 2})
    assert rep["ok"], rep
    assert switches(sim, 2)["garbage"] is False and switches(sim, 2)["stall"] is True
    assert switches(sim, 3)["garbage"] is True


def test_sim_inject_bad_input_is_refused_with_the_field(rig):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    rep = dispatch(disp, ctl, "sim_inject", {"fault": "meteor", "drive": 2})
    assert not rep["ok"] and rep["error"]["field"] == "args.fault" and "heartbeat_stop" in rep["error"]["message"]
    rep = dispatch(disp, ctl, "sim_inject", {"fault": "snap", "drive": 9})
    assert not rep["ok"] and "1,2,3,4" in rep["error"]["message"], rep  # no such drive: refused by the sim
    rep = dispatch(disp, ctl, "sim_inject", {"fault": "spike", "drive": 2, "value": 1e6})
    assert not rep["ok"] and rep["error"]["field"] == "args.value", rep
    assert all(not any(v for v in switches(sim, n).values()) for n in (1, 2, 3, 4))


def test_real_mode_refuses_sim_commands_and_changes_nothing(rig):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg)
    for cmd, args in (("sim_inject", {"fault": "snap", "drive": 2}), ("sim_clear", {}), ("sim_status", {})):
        rep = dispatch(disp, ctl, cmd, args)
        assert not rep["ok"] and rep["error"]["code"] == "unavailable", rep
        assert "cdpsd --sim" in rep["error"]["message"]
    assert not switches(sim, 2)["snap"]
    # and the controller has no simulator commands: the simulator is not its business
    assert not {"sim_inject", "sim_clear", "sim_status"} & set(C.COMMANDS)
    nosim = replace(cfg, bus=replace(cfg.bus, channel="nosim"))
    ctl2 = Controller(cfg, Cia402Master(master_settings(nosim), 1 / cfg.control.rate_hz),
                      realtime=False)
    rep = ctl2.submit(("sim_inject", "snap", 2))
    assert rep.done() and not rep.wait(0).ok and rep.wait(0).code == "bad_request", rep.wait(0)
    ctl2.drives.close()


def test_sim_config_forces_the_virtual_bus():
    cfg = sim_config(load_config(), "x")
    assert cfg.bus.interface == "virtual" and cfg.bus.channel == "x"


def test_sim_inject_without_drive_means_every_drive(rig):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    rep = dispatch(disp, ctl, "sim_inject", {"fault": "garbage"})
    assert rep["ok"], rep
    assert all(switches(sim, n)["garbage"] for n in (1, 2, 3, 4))


def test_sim_clear_of_one_drive(rig):
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    for n in (2, 3):
        assert dispatch(disp, ctl, "sim_inject", {"fault": "garbage", "drive": n})["ok"]
    rep = dispatch(disp, ctl, "sim_clear", {"drive": 2})
    assert rep["ok"], rep
    assert not switches(sim, 2)["garbage"] and switches(sim, 3)["garbage"]


def test_garbage_frames_are_counted_in_the_status(rig):
    """Undecodable frames on a drive's COB-IDs are counted per drive in the status (the API's
    `drives` list and the CLI's status lines), not only logged."""
    from controller.cli.text import format_status
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES)
    before = {d["node_id"]: d["garbage_frames"] for d in ctl.status().drives}
    assert before == {1: 0, 2: 0, 3: 0, 4: 0}
    assert dispatch(disp, ctl, "sim_inject", {"fault": "garbage", "drive": 3})["ok"]
    ctl.run_cycles(60)
    after = {d["node_id"]: d["garbage_frames"] for d in ctl.status().drives}
    assert after[3] > 0 and after[1] == after[2] == after[4] == 0, after
    text = format_status(ctl.status().to_dict())
    assert "undecodable frames" in text and f"{after[3]} undecodable frames" in text, text


def test_sim_status_reports_the_plants_own_pose_and_tensions(rig):
    """The simulator's truth (cdpsd --sim's sim_status): at power-on the plant rests at the
    configuration's home pose; a snapped cable's drum tension is 0 N (the plant's, not an estimate)."""
    cfg, ctl, sim = rig
    disp = ControllerDispatcher(ctl, cfg, sim=sim.faults, sim_faults=FAULT_NAMES, sim_truth=sim.truth_status)
    rep = dispatch(disp, ctl, "sim_status", {})
    assert rep["ok"], rep
    t = rep["result"]
    assert t["pose"] == pytest.approx({"roll_rad": 0.0, "pitch_rad": 0.0, "yaw_rad": 0.0,
                                       "lift_m": cfg.joint.home_lift_m}, abs=1e-9)
    assert len(t["tensions_n"]) == 4 and t["pose_status"] == "ok"
    assert dispatch(disp, ctl, "sim_inject", {"fault": "snap", "drive": 3})["ok"]
    ctl.run_cycles(5)
    assert dispatch(disp, ctl, "sim_status", {})["result"]["tensions_n"][2] == 0.0
    assert not dispatch(disp, ctl, "sim_status", {"pose": 1})["ok"]  # no arguments taken
