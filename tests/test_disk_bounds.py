"""Bounded disk use: bus traces rotate at a size cap with a file count, post-mortems have a
retention count, and every fault gets its own post-mortem file (four simultaneous EMCYs: four
files, not one path written four times)."""

from __future__ import annotations

import os
import time
from dataclasses import replace

import can
import pytest
from sim_rig import sim_controller

from controller.config import load_config
from controller.runtime.telemetry import postmortem_path, prune_postmortems, read_csv, unique_path
from drivers.bus import open_bus
from drivers.retention import prune_oldest


def _touch(path, mtime):
    with open(path, "w") as f:
        f.write("x")
    os.utime(path, (mtime, mtime))


def test_prune_oldest_keeps_the_newest_and_the_excluded(tmp_path):
    for i in range(6):
        _touch(tmp_path / f"cdps-{i}.log", 1000 + i)
    _touch(tmp_path / "other.log", 1)                      # not matching the pattern: untouched
    removed = prune_oldest(str(tmp_path), "cdps-*.log", 3, exclude=[str(tmp_path / "cdps-0.log")])
    assert sorted(os.path.basename(p) for p in removed) == ["cdps-1.log", "cdps-2.log", "cdps-3.log"]
    assert sorted(os.listdir(tmp_path)) == ["cdps-0.log", "cdps-4.log", "cdps-5.log", "other.log"]
    with pytest.raises(ValueError):
        prune_oldest(str(tmp_path), "*", 0)


def _bus_cfg(tmp_path, max_bytes, keep, channel):
    cfg = load_config()
    return replace(cfg.bus, interface="virtual", channel=channel, trace_dir=str(tmp_path / "tr"),
                   trace_max_bytes=max_bytes, trace_keep=keep)


def test_trace_rotates_and_the_directory_stays_bounded(tmp_path):
    (tmp_path / "tr").mkdir()
    for i in range(4):                                     # traces of earlier runs
        _touch(tmp_path / "tr" / f"cdps-old{i}.log", 1000 + i)
    bc = _bus_cfg(tmp_path, 4000, 3, "rot-trace")
    bus = open_bus(bc, [1])
    peer = can.Bus(interface="virtual", channel="rot-trace")
    try:
        n = 1000
        for i in range(n):
            bus.send(can.Message(arbitration_id=0x201, data=i.to_bytes(4, "little") + b"\0" * 4, is_extended_id=False))
    finally:
        bus.shutdown()
        peer.shutdown()
    files = sorted(os.listdir(tmp_path / "tr"))
    assert len(files) == 3, files                          # trace_keep, old runs' files removed first
    assert not any(f.startswith("cdps-old") for f in files)
    sizes = [os.path.getsize(tmp_path / "tr" / f) for f in files]
    assert max(sizes) < 4000 + 200                         # the cap, plus at most one line
    # 1000 frames of ~60 bytes are ~15 segments: only the newest survive, the last frame in the live file
    live = bus.path
    assert os.path.basename(live) in files
    last = open(live).read().splitlines()[-1]
    assert "201#E703000000000000" in last                  # frame 999, candump format


def test_trace_without_a_cap_does_not_rotate(tmp_path):
    bus = open_bus(_bus_cfg(tmp_path, 0, 2, "norot-trace"), [1])
    try:
        for _ in range(300):
            bus.send(can.Message(arbitration_id=0x201, data=b"\1" * 8, is_extended_id=False))
    finally:
        bus.shutdown()
    assert len(os.listdir(tmp_path / "tr")) == 1


def test_postmortem_names_differ_per_drive_and_never_overwrite(tmp_path):
    t = 1_700_000_000.123
    names = {postmortem_path(str(tmp_path), "emcy", t, drive=n) for n in (1, 2, 3, 4)}
    assert len(names) == 4 and all(p.endswith(f"-emcy-node{p[-5]}.csv") for p in names)
    p = postmortem_path(str(tmp_path), "emcy", t)
    assert unique_path(p) == p
    open(p, "w").close()
    p2 = unique_path(p)
    assert p2 == p[:-4] + "-2.csv"
    open(p2, "w").close()
    assert unique_path(p) == p[:-4] + "-3.csv"


def test_prune_postmortems_keeps_count(tmp_path):
    for i in range(5):
        _touch(tmp_path / f"postmortem-2024010{i}-x.csv", 1000 + i)
    _touch(tmp_path / "record-1.csv", 1)
    new = tmp_path / "postmortem-20240109-new.csv"
    _touch(new, 10)                                        # just written (an old clock): kept anyway
    prune_postmortems(str(new), 2)
    assert sorted(os.listdir(tmp_path)) == ["postmortem-20240104-x.csv", "postmortem-20240109-new.csv", "record-1.csv"]


def test_four_simultaneous_emcys_write_four_postmortems(tmp_path):
    cfg = load_config()
    cfg = replace(cfg, telemetry=replace(cfg.telemetry, postmortem_dir=str(tmp_path / "pm"), postmortem_keep=3))
    for i in range(2):                                     # an earlier run's post-mortems
        (tmp_path / "pm").mkdir(exist_ok=True)
        _touch(tmp_path / "pm" / f"postmortem-19700101-00000{i}.000-old.csv", 1000 + i)
    with sim_controller(cfg, "pm4") as (ctl, sim, _master, _c):
        sim.faults.execute("inject emcy all")
        recs = []
        for _ in range(3000):
            ctl.run_cycles(1)
            recs = [f for f in ctl.history.entries if f.code == "emcy"]
            if len(recs) >= 4 and all(f.postmortem for f in ctl.history.entries):
                break
            if len(recs) >= 4:
                time.sleep(0.001)                          # the writer thread works in real time
    assert sorted(f.drive for f in recs) == [1, 2, 3, 4], [(f.code, f.drive) for f in ctl.history.entries]
    paths = [f.postmortem for f in recs]
    assert len(set(paths)) == 4                            # one file per fault record
    for f in recs:
        assert f"node{f.drive}" in os.path.basename(f.postmortem)
    newest = max((os.path.join(tmp_path, "pm", n) for n in os.listdir(tmp_path / "pm")), key=os.path.getmtime)
    meta, cols = read_csv(newest)
    assert meta["fault"] in {f.code for f in ctl.history.entries} and len(cols["t_s"]) > 0
    files = sorted(os.listdir(tmp_path / "pm"))
    # retention: postmortem_keep = 3 of the 6 files (2 old + 4 new); the old ones went first
    assert len(files) == 3 and not any("old" in n for n in files), files
