"""telemetry.postmortem_format mcap: the loop's writer thread writes each post-mortem directly as
MCAP with the ROS 2 schemas of `cdpsctl record --format mcap` (the writer cdpsd injects, not a
conversion afterwards); read back with the mcap library and mcap-ros2-support's decoder (not our
reader), and by `cdpsctl plot`. The default stays CSV (the HIL fault matrix reads it)."""

from __future__ import annotations

import os
import time
from dataclasses import replace

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from sim_rig import sim_controller

from controller.cli.plots import plot_recording
from controller.config import load_config
from controller.daemon import telemetry_writers
from controller.runtime.recorder import Recorder
from controller.runtime.telemetry import Ring, prune_postmortems


def _faulted_postmortem(tmp_path, fmt: str):
    cfg = load_config()
    cfg = replace(cfg, telemetry=replace(cfg.telemetry, postmortem_dir=str(tmp_path / "pm"), postmortem_s=1.0,
                                         postmortem_format=fmt))
    with sim_controller(cfg, f"pm{fmt}", writers=telemetry_writers(cfg)) as (ctl, sim, _m, _c):
        ctl.run_cycles(300)                                # some history before the fault
        sim.faults.execute("inject emcy 2")
        rec = None
        for _ in range(3000):
            ctl.run_cycles(1)
            rec = next((f for f in ctl.history.entries if f.code == "emcy" and f.postmortem), None)
            if rec is not None:
                break
            if any(f.code == "emcy" for f in ctl.history.entries):
                time.sleep(0.001)                          # the writer thread works in real time
        assert rec is not None, [(f.code, f.postmortem) for f in ctl.history.entries]
        return cfg, rec


def test_postmortem_written_as_mcap_reads_back_with_ros2_decoder(tmp_path):
    cfg, rec = _faulted_postmortem(tmp_path, "mcap")
    path = rec.postmortem                                  # the fault's entry names the file
    assert path.endswith(".mcap") and os.path.dirname(path) == str(tmp_path / "pm"), path
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = r.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == {"/cdps/joint_states": "sensor_msgs/msg/JointState",
                           "/cdps/cable_states": "sensor_msgs/msg/JointState",
                           "/cdps/telemetry": "cdps_msgs/msg/Telemetry"}
        meta = {}
        for m in r.iter_metadata():
            meta.update(m.metadata)
        joints, tele = [], []
        for _s, ch, msg, ros in r.iter_decoded_messages(topics=["/cdps/joint_states", "/cdps/telemetry"]):
            (joints if ch.topic == "/cdps/joint_states" else tele).append((msg.log_time, ros))
    assert meta["fault"] == "emcy" and meta["kind"] == "postmortem" and float(meta["rate_hz"]) == cfg.control.rate_hz
    want = int(cfg.telemetry.postmortem_s * cfg.control.rate_hz)
    assert len(joints) == len(tele) == want                # one message per cycle, postmortem_s of them
    assert list(joints[0][1].name) == ["roll", "pitch", "yaw", "lift"]
    # the post-mortem covers the fault: its time lies inside the recorded cycles
    ts = [m.t_s for _t, m in tele]
    assert ts[0] < rec.time_s <= ts[-1], (ts[0], rec.time_s, ts[-1])
    # log times: one control period apart (wall clock, ns), ending about now
    dt = (tele[-1][0] - tele[0][0]) / (len(tele) - 1) * 1e-9
    assert dt == pytest.approx(1.0 / cfg.control.rate_hz, rel=1e-6)
    assert abs(tele[-1][0] * 1e-9 - time.time()) < 30.0
    info = plot_recording(path, str(tmp_path / "pm.png"))  # cdpsctl plot reads it
    assert os.path.getsize(tmp_path / "pm.png") > 10_000 and info


def test_postmortem_default_stays_csv():
    # CSV post-mortems themselves: tests/test_disk_bounds.py (four EMCYs, read back with read_csv)
    cfg = load_config()
    assert cfg.telemetry.postmortem_format == "csv" and telemetry_writers(cfg) == {}


def test_a_format_without_its_writer_is_refused_at_construction():
    with pytest.raises(ValueError, match="telemetry.postmortem_format 'mcap'"):
        Recorder(Ring(10), rate_hz=500.0, config_source="x", postmortem_dir="/nonexistent", postmortem_s=0.01,
                 postmortem_format="mcap")


def test_retention_counts_csv_and_mcap_post_mortems_together(tmp_path):
    for i, ext in enumerate(("csv", "mcap", "csv", "mcap")):
        p = tmp_path / f"postmortem-2024010{i}-x.{ext}"
        p.write_text("x")
        os.utime(p, (1000 + i, 1000 + i))
    (tmp_path / "postmortem-20240109-y.mcap.part").write_text("x")   # being written: not a post-mortem yet
    new = tmp_path / "postmortem-20240109-new.mcap"
    new.write_text("x")
    prune_postmortems(str(new), 2)
    assert sorted(os.listdir(tmp_path)) == ["postmortem-20240103-x.mcap", "postmortem-20240109-new.mcap",
                                            "postmortem-20240109-y.mcap.part"]
