"""MCAP recordings with ROS 2 schemas (``cdpsctl record --format mcap``, ``cdpsctl mcap``, and the
post-mortems with telemetry.postmortem_format mcap: cdpsd injects a ``SnapshotWriter`` into the loop's
writer thread), readable by Foxglove, PlotJuggler and ``ros2 bag`` (MCAP storage), and back (``cdpsctl plot``).

Channels (ros2msg schemas, CDR messages, one message per control cycle):

- ``/cdps/joint_states``  sensor_msgs/msg/JointState: measured roll, pitch, yaw, lift
- ``/cdps/cable_states``  sensor_msgs/msg/JointState: cable_1..4, position = planned length (m),
  effort = measured tension (N)
- ``/cdps/telemetry``     cdps_msgs/msg/Telemetry: every telemetry column (controller.runtime.telemetry),
  field names lower-cased (``tension_meas_1_N`` -> ``tension_meas_1_n``, ``torque_ff_1_N*m`` ->
  ``torque_ff_1_nm``); ``cdpsctl plot`` reads it back.

Times: the loop's monotonic ``t_s`` is anchored to the wall clock at the recording's "written"
time (its last row), so log times are UNIX-epoch nanoseconds.
"""

from __future__ import annotations

import calendar
import os
import re
import tempfile
import time

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.typesys import get_types_from_msg

from controller.runtime.telemetry import COLUMNS, read_csv

from .messages import CABLE_NAMES, JOINT_NAMES, Messages

__all__ = ["TELEMETRY_TYPE", "is_mcap", "csv_to_mcap", "write_mcap", "SnapshotWriter", "read_mcap", "field_name",
           "McapError"]

TELEMETRY_TYPE = "cdps_msgs/msg/Telemetry"
MAGIC = b"\x89MCAP0\r\n"
_JS = "sensor_msgs/msg/JointState"


class McapError(ValueError):
    """A file that is not an MCAP recording of cdpsctl (names the file and what is missing)."""


def field_name(column: str) -> str:
    """A ROS 2 field name (lower case, letters/digits/_) for a telemetry column."""
    return re.sub(r"[^a-z0-9_]", "", column.lower().replace("n*m", "nm"))


def _messages() -> Messages:
    m = Messages()
    text = "std_msgs/Header header\n" + "".join(f"float64 {field_name(n)}\n" for n, _ in COLUMNS)
    m.ts.register(get_types_from_msg(text, TELEMETRY_TYPE))
    return m


def is_mcap(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def _anchor(meta: dict[str, str], path: str) -> float:
    """Wall time (s) of the recording's last row: its 'written' header, else the file's mtime."""
    for k in meta:
        m = re.search(r"written (\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d)([+-]\d{4})", k)
        if m:
            t = calendar.timegm(time.strptime(m.group(1), "%Y-%m-%dT%H:%M:%S"))
            off = int(m.group(2)[:3]) * 3600 + (1 if m.group(2)[0] == "+" else -1) * int(m.group(2)[3:]) * 60
            return float(t - off)
    return os.path.getmtime(path)


def csv_to_mcap(csv_path: str, out_path: str) -> int:
    """Convert a telemetry CSV (a recording or a post-mortem) to MCAP. Returns the cycles."""
    meta, cols = read_csv(csv_path)
    missing = [n for n, _ in COLUMNS if n not in cols]
    if missing:
        raise McapError(f"{csv_path}: not a cdpsctl telemetry CSV (missing columns: {', '.join(missing[:5])})")
    return write_mcap(out_path, cols, _anchor(meta, csv_path), meta)


class SnapshotWriter:
    """The post-mortem writer of telemetry.postmortem_format mcap (cdpsd injects one into the loop's
    writer thread): writes a telemetry snapshot (controller.runtime.telemetry.Snapshot, its last
    row taken now) as MCAP. The type store is built and its CDR serializers generated here, at
    start-up (~0.5 s of Python), not in the writer thread after a fault, where that would compete
    with the loop for the GIL in one long piece."""

    def __init__(self) -> None:
        self._m = _messages()
        with tempfile.TemporaryDirectory(prefix="cdps-mcap-") as d:  # first use generates the serializers
            write_mcap(os.path.join(d, "warm.mcap"), {c: [0.0] for c, _ in COLUMNS}, 0.0, messages=self._m)

    def __call__(self, path: str, snap, meta: dict | None = None, pause=None) -> int:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        now = time.time()
        info = {"written": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(now)), **(meta or {})}
        return write_mcap(path, dict(zip(snap.columns, snap.data)), now, info, pause=pause, messages=self._m)


def write_mcap(out_path: str, cols: dict[str, list[float]], wall_at_end_s: float,
               meta: dict[str, str] | None = None, pause=None, messages: Messages | None = None) -> int:
    """Write telemetry columns as MCAP (log times anchored: the last row at ``wall_at_end_s``, UNIX s).
    ``pause`` (if given) is called every 10 rows (the loop's writer thread yields to the loop): a row
    costs ~0.4 ms here (three CDR messages), ten times a CSV row, so pieces stay as short as write_csv's.
    ``messages``: a prepared type store (SnapshotWriter), else one is built."""
    m = messages if messages is not None else _messages()
    t = cols["t_s"]
    n = len(t)
    t_end = t[-1] if n else 0.0
    tmp = out_path + ".part"
    with open(tmp, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="cdps-joint")
        chans = {}
        for topic, typ in (("/cdps/joint_states", _JS), ("/cdps/cable_states", _JS),
                           ("/cdps/telemetry", TELEMETRY_TYPE)):
            sid = w.register_schema(name=typ, encoding="ros2msg", data=m.msgdef(typ).encode())
            chans[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        if meta:
            w.add_metadata("cdps_recording", {str(k)[:200]: str(v)[:500] for k, v in meta.items()})
        JS, Tm = m.ts.types[_JS], m.ts.types[TELEMETRY_TYPE]
        empty = np.array([], dtype=np.float64)
        names = [c for c, _ in COLUMNS]
        fields = [field_name(c) for c in names]
        end_ns = int(round(wall_at_end_s * 1e9))
        for i in range(n):
            if pause is not None and i % 10 == 0:
                pause()
            ns = end_ns - int(round((t_end - t[i]) * 1e9))  # integer ns: no float rounding at 1e18
            wall = ns * 1e-9
            hdr = m.header(wall)
            pose = np.array([cols[f"measured_{a}"][i] for a in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")])
            js = JS(header=hdr, name=list(JOINT_NAMES), position=pose, velocity=empty, effort=empty)
            cs = JS(header=hdr, name=list(CABLE_NAMES),
                    position=np.array([cols[f"length_planned_{k}_m"][i] for k in (1, 2, 3, 4)]), velocity=empty,
                    effort=np.array([cols[f"tension_meas_{k}_N"][i] for k in (1, 2, 3, 4)]))
            tm = Tm(header=hdr, **{fn: float(cols[c][i]) for c, fn in zip(names, fields)})
            for topic, msg, typ in (("/cdps/joint_states", js, _JS), ("/cdps/cable_states", cs, _JS),
                                    ("/cdps/telemetry", tm, TELEMETRY_TYPE)):
                w.add_message(channel_id=chans[topic], log_time=ns, publish_time=ns, sequence=i,
                              data=m.serialize(msg, typ))
        w.finish()
    os.replace(tmp, out_path)
    return n


def read_mcap(path: str) -> tuple[dict[str, str], dict[str, list[float]]]:
    """(metadata, telemetry columns by their original names) of an MCAP written here."""
    m = _messages()
    names = [c for c, _ in COLUMNS]
    cols: dict[str, list[float]] = {c: [] for c in names}
    meta: dict[str, str] = {}
    try:
        with open(path, "rb") as f:
            r = make_reader(f)
            for rec in r.iter_metadata():
                meta.update(rec.metadata)
            for _schema, _channel, message in r.iter_messages(topics=["/cdps/telemetry"]):
                msg = m.deserialize(message.data, TELEMETRY_TYPE)
                for c in names:
                    cols[c].append(float(getattr(msg, field_name(c))))
    except McapError:
        raise
    except Exception as e:  # the mcap reader raises its own errors on a damaged file
        raise McapError(f"{path}: not a readable MCAP recording ({str(e)[:200]})") from None
    if not cols["t_s"]:
        raise McapError(f"{path}: no /cdps/telemetry messages (not written by cdpsctl record --format mcap)")
    return meta, cols

