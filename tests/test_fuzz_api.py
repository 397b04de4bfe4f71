"""Random sequences of API requests against a real `cdpsd --sim` (subprocess, Unix socket).

One daemon serves the module; it records a bus trace (bus.trace -> candump .log). Requests are
generated with the reply they must get: valid ones (answered ok, or refused with a message),
out-of-range numbers and wrong types (code "invalid", the field named in error.field and in the
message, range errors with the allowed range), malformed JSON ("bad_json"), bad versions
("bad_version"), unknown commands/fields ("invalid"), huge lines ("too_large", connection
closed), many clients at once. After every example the daemon is alive and its state sane; the
last test stops it (SIGTERM, exit 0) and decodes every RPDO it sent (0x201-0x204): rest lengths
inside the workspace-derived range, per-cycle steps inside the velocity bound, torque offsets
inside [0, tension ceiling]. The per-field checks of the protocol are in tests/test_api.py; this
module drives the whole daemon. Bounded: < 90 s.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles import Joint, step_bound

from controller.config import drive_scales, load_config, model_from_joint
from controller.control.interlocks import output_bounds
from controller.service import api
from controller.service.client import Client, ClientError

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config()
LIM = CFG.limits
MAX_MSG = CFG.daemon.max_message_bytes
api_struct = struct.Struct("<Hih")   # RPDO1: controlword, target position, torque offset (contract)


# ----------------------------------------------------------------------------- daemon
def fuzz_config(d: Path) -> Path:
    data = yaml.safe_load((ROOT / "config" / "joint.yaml").read_text())
    data["drives"]["units"]["eds"] = str(ROOT / "config" / data["drives"]["units"]["eds"])
    data["telemetry"]["postmortem_dir"] = str(d / "postmortem")
    data["bus"]["trace"] = str(d / "trace")
    # the API is under test, not the host's scheduling: a burst of late cycles on a loaded CI
    # host must not become a (correct, here irrelevant) soft fault
    data["control"]["deadline_miss_limit"] = 50
    data["control"]["max_stall"] = "150 ms"   # likewise a loaded host's 20-100 ms stall (seen at load 11)
    p = d / "joint-fuzz.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


class Daemon:
    def __init__(self, d: Path):
        self.dir = d
        self.sock = d / "cdpsd.sock"
        self.log = d / "cdpsd.log"
        env = dict(os.environ)
        env.pop("CDPS_SOCKET", None)
        with open(self.log, "wb") as f:
            self.proc = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--socket",
                                          str(self.sock), "--config", str(fuzz_config(d))],
                                         stdout=f, stderr=f, cwd=ROOT, env=env)
        end = time.monotonic() + 30
        while time.monotonic() < end:
            assert self.proc.poll() is None, self.log.read_text()[-3000:]
            try:
                with Client(self.sock, timeout_s=2) as c:
                    st_ = c.call("status")
                    if st_["state"] == "DISABLED" and st_["pose_measured"]:
                        return
            except (ClientError, OSError):
                pass
            time.sleep(0.1)
        self.proc.kill()
        raise AssertionError("cdpsd did not come up:\n" + self.log.read_text()[-3000:])

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("fuzzapi"))
    try:
        with Client(d.sock, timeout_s=60) as c:
            c.call("pretension")
            assert c.call("status")["state"] == "READY"
        yield d
    finally:  # a failed set-up must not leave the daemon running (it loads the host for the rest)
        if d.alive():
            d.proc.send_signal(signal.SIGTERM)
            try:
                d.proc.wait(20)
            except subprocess.TimeoutExpired:
                d.proc.kill()


class Conn:
    """A raw connection: send bytes, read one reply line."""

    def __init__(self, path: Path):
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.s.settimeout(20)
        self.s.connect(str(path))
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.s.sendall(data)

    def reply(self) -> dict:
        while b"\n" not in self.buf:
            chunk = self.s.recv(65536)
            if not chunk:
                raise ConnectionError("closed by the daemon")
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        r = json.loads(line)
        assert r["v"] == 1 and isinstance(r["ok"], bool), r
        return r

    def closed_by_peer(self, timeout_s: float = 5.0) -> bool:
        self.s.settimeout(timeout_s)
        try:
            return self.s.recv(1) == b""
        except (ConnectionError, OSError):
            return True

    def close(self) -> None:
        self.s.close()


# ----------------------------------------------------------------------------- requests
# Every generated request: (bytes, expectation). Expectation: ("ok_or_refused",),
# ("invalid", field), ("bad_json",), ("bad_version",), ("too_large",).
TILT = LIM.max_tilt_rad


def line(obj) -> bytes:
    return json.dumps(obj).encode() + b"\n"


def req(cmd, args=None, rid=None, **extra):
    o = {"v": 1, "id": rid, "cmd": cmd}
    if args is not None:
        o["args"] = args
    o.update(extra)
    return o


ids = st.one_of(st.none(), st.integers(-2**52, 2**52), st.text(max_size=20))
small_move = st.fixed_dictionaries(
    {"speed": st.floats(0.4, 1.0)},
    optional={"roll_rad": st.floats(-math.radians(4), math.radians(4)),
              "pitch_rad": st.floats(-math.radians(4), math.radians(4)),
              "yaw_rad": st.floats(-math.radians(4), math.radians(4))}).filter(
    lambda a: any(k in a for k in ("roll_rad", "pitch_rad", "yaw_rad")))


@st.composite
def valid_requests(draw):
    rid = draw(ids)
    kind = draw(st.sampled_from(["status", "info", "faults", "move", "move", "stop", "record", "fetch",
                                 "sim_clear", "enable", "reset", "relative"]))
    if kind == "faults":
        o = req("faults", {"limit": draw(st.integers(1, 1000))}, rid)
    elif kind == "move":
        o = req("move", draw(small_move), rid)
    elif kind == "relative":
        a = draw(small_move)
        a["relative"] = True
        o = req("move", a, rid)
    elif kind == "record":
        o = req("record", {"seconds": draw(st.floats(0.01, 0.5))}, rid)
    elif kind == "fetch":  # a well-formed token that names no recording: refused, naming it
        o = req("fetch", {"token": f"record-{draw(st.integers(0, 10**9))}-{draw(st.integers(0, 99))}.csv"}, rid)
    else:
        o = req(kind, None if draw(st.booleans()) else {}, rid)
    return line(o), ("ok_or_refused", kind)


NUMBER_FIELDS = {  # (cmd, field) -> (lo, hi) allowed
    ("move", "roll_rad"): (-TILT, TILT), ("move", "pitch_rad"): (-TILT, TILT),
    ("move", "yaw_rad"): (LIM.yaw_min_rad, LIM.yaw_max_rad), ("move", "lift_m"): (LIM.lift_min_m, LIM.lift_max_m),
    ("move", "speed"): (0.0, 1.0), ("record", "seconds"): (0.0, CFG.telemetry.ring_s),
    ("faults", "limit"): (1, 1000), ("fetch", "length"): (1, api.FETCH_MAX_BYTES),
    ("sim_inject", "drive"): (1, 127), ("sim_clear", "drive"): (1, 127),
}
REQUIRED = {"record": {"seconds": 1.0}, "fetch": {"token": "record-1-1.csv"}, "sim_inject": {"fault": "snap"}}


@st.composite
def out_of_range(draw):
    (cmd, f), (lo, hi) = draw(st.sampled_from(sorted(NUMBER_FIELDS.items())))
    span = (hi - lo) or 1.0
    if isinstance(lo, int) and isinstance(hi, int) and f != "speed":
        v = draw(st.one_of(st.integers(hi + 1, hi + 10**6), st.integers(lo - 10**6, lo - 1)))
    else:
        v = draw(st.one_of(st.floats(hi + 1e-6 * span + 1e-9, hi + 100 * span),
                           st.floats(lo - 100 * span, lo - 1e-6 * span - 1e-9),
                           st.sampled_from([1e308, -1e308])))
        if f == "speed" and draw(st.booleans()):
            v = 0.0                       # the open end of (0, 1]
    args = dict(REQUIRED.get(cmd, {}))
    args[f] = v
    if cmd == "move" and f == "speed":
        args["roll_rad"] = 0.0
    return line(req(cmd, args, draw(ids))), ("invalid", f"args.{f}", "range")


bad_values = st.one_of(st.text(max_size=10), st.booleans(), st.lists(st.integers(), max_size=3),
                       st.dictionaries(st.text(max_size=3), st.integers(), max_size=2), st.none())


@st.composite
def wrong_type(draw):
    cmd = draw(st.sampled_from(["move", "record", "faults", "fetch", "sim_inject"]))
    spec = api.build_schema(LIM)[cmd].fields
    f = draw(st.sampled_from(sorted(spec)))
    kind = spec[f].kind
    v = draw(bad_values)
    if v is None:
        v = "null-as-string" if kind in ("string", "enum", "token") else []
    if kind in ("string", "enum", "token") and isinstance(v, str):
        v = 12345                         # a string is the right type there
    if kind == "bool" and isinstance(v, bool):
        v = "yes"
    if kind == "integer" and draw(st.booleans()):
        v = 2.5                           # a float where an integer is needed
    args = dict(REQUIRED.get(cmd, {}))
    if cmd == "move":
        args["roll_rad"] = 0.0
    args[f] = v
    return line(req(cmd, args, draw(ids))), ("invalid", f"args.{f}", "type")


@st.composite
def envelope_errors(draw):
    k = draw(st.sampled_from(["unknown_cmd", "unknown_field", "unknown_arg", "no_version", "bad_version",
                              "cmd_type", "args_type", "bad_id"]))
    rid = draw(ids)
    if k == "unknown_cmd":
        name = draw(st.text(min_size=1, max_size=30).filter(lambda s: s not in api.build_schema(LIM)))
        return line(req(name, None, rid)), ("invalid", "cmd")
    if k == "unknown_field":
        key = draw(st.text(min_size=1, max_size=10).filter(lambda s: s not in ("v", "id", "cmd", "args")))
        o = req("status", None, rid)
        o[key] = 1
        return line(o), ("invalid", key[:64])
    if k == "unknown_arg":
        cmd = draw(st.sampled_from(["status", "stop", "move", "faults"]))
        key = draw(st.text(min_size=1, max_size=10).filter(
            lambda s: s not in api.build_schema(LIM)[cmd].fields))
        return line(req(cmd, {key: 1}, rid)), ("invalid", f"args.{key[:64]}")
    if k == "no_version":
        o = req("status", None, rid)
        del o["v"]
        return line(o), ("bad_version",)
    if k == "bad_version":
        o = req("status", None, rid)
        o["v"] = draw(st.one_of(st.integers().filter(lambda x: x != 1), st.text(max_size=4), st.just(True),
                                st.just(1.5)))
        return line(o), ("bad_version",)
    if k == "cmd_type":
        o = req("status", None, rid)
        o["cmd"] = draw(st.one_of(st.integers(), st.none(), st.lists(st.integers(), max_size=2)))
        return line(o), ("invalid", "cmd")
    if k == "args_type":
        junk = st.one_of(st.integers(), st.text(max_size=5), st.lists(st.integers(), max_size=2))
        return line(req("stop", draw(junk), rid)), ("invalid", "args")
    o = req("status")
    o["id"] = draw(st.one_of(st.text(min_size=65, max_size=80), st.floats(allow_nan=False, allow_infinity=False),
                             st.just(2**60), st.just(True),
                             st.lists(st.integers(), max_size=2)))
    return json.dumps(o, allow_nan=True).encode() + b"\n", ("invalid", "id")


@st.composite
def malformed(draw):
    k = draw(st.sampled_from(["bytes", "truncated", "nan", "dupe", "deep", "utf8", "notobj", "empty"]))
    if k == "bytes":
        b = draw(st.binary(min_size=1, max_size=200).filter(lambda b: b"\n" not in b))
        for cand in (b, b"{" + b, b"{{"):
            try:
                if isinstance(json.loads(cand), dict):
                    continue          # a JSON object is not malformed: try the next candidate
            except Exception:
                pass
            return cand + b"\n", ("bad_json",)
    if k == "truncated":
        full = json.dumps(req("move", {"roll_rad": 0.01}))
        return full[:draw(st.integers(1, len(full) - 1))].encode() + b"\n", ("bad_json",)
    if k == "nan":
        return b'{"v":1,"cmd":"move","args":{"roll_rad":' + draw(st.sampled_from([b"NaN", b"Infinity", b"-Infinity"])) \
            + b"}}\n", ("bad_json",)
    if k == "dupe":
        return b'{"v":1,"cmd":"move","cmd":"stop"}\n', ("bad_json",)
    if k == "deep":
        n = draw(st.integers(2000, 20000))
        return b'{"v":1,"cmd":"status","args":' + b"[" * n + b"]" * n + b"}\n", ("bad_json",)
    if k == "utf8":
        return b'{"v":1,"cmd":"st\xff\xfeatus"}\n', ("bad_json",)
    if k == "notobj":
        junk = st.one_of(st.integers(), st.lists(st.integers(), max_size=3), st.text(max_size=5))
        return line(draw(junk)), ("bad_json",)
    return draw(st.sampled_from([b"\n", b"   \n", b"\t\n"])), ("bad_json",)


@st.composite
def huge(draw):
    n = draw(st.integers(MAX_MSG + 1, MAX_MSG * 3))
    return b'{"v":1,"cmd":"status","id":"' + b"x" * n + b'"}\n', ("too_large",)


requests = st.one_of(valid_requests(), valid_requests(), out_of_range(), wrong_type(), envelope_errors(),
                     malformed())


# ----------------------------------------------------------------------------- checks
def check_reply(r: dict, exp: tuple, sent: bytes) -> None:
    what = f"{sent[:200]!r} -> {r}"
    if exp[0] == "ok_or_refused":
        if not r["ok"]:
            e = r["error"]
            assert e["code"] in ("refused", "busy", "timeout"), what
            assert len(e["message"]) > 10, what
            if exp[1] == "fetch":
                assert e.get("field") == "args.token" and "no recording" in e["message"], what
        return
    assert r["ok"] is False, what
    e = r["error"]
    assert e["code"] in api.ERROR_CODES and e["message"], what
    if exp[0] == "invalid":
        assert e["code"] == "invalid", what
        field = exp[1]
        assert e.get("field") == field, what
        assert field.split(".")[-1] in e["message"], what
        if len(exp) > 2 and exp[2] == "range":
            m = e["message"]
            assert "outside the allowed range" in m or "exceeds" in m, what
            assert "[" in m or "(" in m, what          # the range is given
    else:
        assert e["code"] == exp[0], what
        if exp[0] == "too_large":
            assert str(MAX_MSG) in e["message"], what


def sane(daemon) -> dict:
    assert daemon.alive(), daemon.tail()
    with Client(daemon.sock, timeout_s=20) as c:
        s = c.call("status")
    assert s["state"] in ("READY", "MOVING", "DISABLED"), s["active_fault"]
    assert s["active_fault"] is None, s["active_fault"]
    return s


STATS = {"requests": 0, "ok": 0, "errors": {}}


@settings(max_examples=250, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@given(st.lists(st.tuples(st.integers(0, 2),
                          st.one_of(requests, requests, requests, requests, requests, requests, huge())),
                min_size=1, max_size=12))
def test_random_request_sequences_get_clear_answers(daemon, seq):
    conns: dict[int, Conn] = {}
    try:
        for k, (data, exp) in seq:
            c = conns.get(k) or conns.setdefault(k, Conn(daemon.sock))
            try:
                c.send(data)
            except (BrokenPipeError, ConnectionResetError):
                # a too-large line: the daemon may answer and close before it has all of it
                assert exp[0] == "too_large", data[:200]
            r = c.reply()
            check_reply(r, exp, data)
            STATS["requests"] += 1
            if r["ok"]:
                STATS["ok"] += 1
            else:
                STATS["errors"][r["error"]["code"]] = STATS["errors"].get(r["error"]["code"], 0) + 1
            if exp[0] == "too_large":
                assert c.closed_by_peer(), "the connection stays open after a too-large request"
                c.close()
                del conns[k]
    finally:
        for c in conns.values():
            c.close()
    sane(daemon)


def test_many_clients_at_once_are_answered_or_refused(daemon):
    """2 x max_clients connections, each a thread sending random valid and bad requests."""
    n = 2 * CFG.daemon.max_clients
    results: list = [None] * n
    barrier = threading.Barrier(n)

    def worker(i):
        out = {"answered": 0, "too_many": False, "errors": []}
        try:
            c = Conn(daemon.sock)
            barrier.wait(10)
            for j in range(15):
                data = [line(req("status", None, j)), b"garbage\n", line(req("move", {"roll_rad": 9.0}, j)),
                        line(req("faults", {"limit": 3}))][j % 4]
                try:
                    c.send(data)
                except OSError:
                    pass          # refused at accept: the reply is already waiting to be read
                try:
                    r = c.reply()
                except (ConnectionError, OSError) as e:
                    out["errors"].append(f"request {j}: no reply ({e!r})")
                    break
                if not r["ok"] and r["error"]["code"] == "too_many_clients":
                    out["too_many"] = True
                    break
                out["answered"] += 1
                if j % 4 == 0:
                    assert r["ok"] and r["id"] == j, r
                elif j % 4 == 1:
                    assert r["error"]["code"] == "bad_json", r
                elif j % 4 == 2:
                    assert r["error"]["field"] == "args.roll_rad", r
            c.close()
        except Exception as e:  # noqa: BLE001 - reported below
            out["errors"].append(repr(e))
        results[i] = out

    ts = [threading.Thread(target=worker, args=(i,)) for i in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(60)
    assert all(r is not None for r in results)
    errs = [e for r in results for e in r["errors"]]
    assert not errs, errs
    full = [r for r in results if r["answered"] == 15]
    refused = [r for r in results if r["too_many"]]
    assert len(full) >= CFG.daemon.max_clients - 1, results   # (the fixture's own client may hold one)
    assert len(full) + len(refused) == n, results
    sane(daemon)


def test_zz_daemon_survived_and_the_bus_trace_carries_no_out_of_limit_setpoint(daemon):
    """Last (file order): SIGTERM -> exit 0; then every RPDO the master sent is decoded."""
    s = sane(daemon)
    assert s["faults"] == [], s["faults"]
    print("fuzz api:", STATS)
    # the random sequences above ran (file order) and valid requests among them were answered ok
    assert STATS["requests"] > 0 and STATS["ok"] > 0, STATS
    daemon.proc.send_signal(signal.SIGTERM)
    assert daemon.proc.wait(20) == 0, daemon.tail()
    traces = sorted((daemon.dir / "trace").glob("*.log"))
    assert traces, "no bus trace written"
    cfg = CFG
    model = model_from_joint(cfg.joint)
    period = 1.0 / cfg.control.rate_hz
    b = output_bounds(cfg, model, period)          # the rest-length range only
    # step and torque oracles independent of output_bounds: the oracle's cable speeds at the
    # trajectory limits, and the tension ceiling on each drum (by hand)
    step_max = step_bound(cfg, Joint(cfg), period)
    tq_max = [cfg.limits.tension_ceiling_n * c.drum_radius_m / n.gear_ratio
              for c, n in zip(cfg.joint.cables, cfg.drives.nodes)]
    direction = [n.direction for n in cfg.drives.nodes]
    scales = {0x200 + s.node_id: (i, s) for i, s in enumerate(drive_scales(cfg))}
    count_m = [abs(1.0 / sc.counts_per_m) for _, sc in scales.values()]
    prev: dict[int, float] = {}
    n_rpdo = 0
    moved = [0.0] * 4
    enabled_frames = 0
    tpdo_seen = [False] * 4       # a TPDO of that drive was received (its actual position known)
    unknown_hold = 0
    tpdo_ids = {0x180 + n.node_id: i for i, n in enumerate(cfg.drives.nodes)}
    for path in traces:
        for msg in can.CanutilsLogReader(str(path)):
            cid = msg.arbitration_id
            if msg.is_rx and cid in tpdo_ids:
                tpdo_seen[tpdo_ids[cid]] = True
            if cid not in scales or msg.is_rx:
                continue
            i, sc = scales[cid]
            if not tpdo_seen[i]:
                # before the drive's first TPDO the master holds an unknown position (counts 0,
                # controlword disable voltage: not followed)
                cw0 = api_struct.unpack(bytes(msg.data))[0]
                assert cw0 != 0x0F, f"cable {i + 1}: enable-operation RPDO before any TPDO of the drive"
                unknown_hold += 1
                continue
            assert len(msg.data) == 8, msg
            cw, counts, tq = api_struct.unpack(bytes(msg.data))
            rest = sc.length_from_counts(counts)
            n_rpdo += 1
            enabled_frames += cw == 0x0F
            q = count_m[i]
            assert b.rest_min_m[i] - q <= rest <= b.rest_max_m[i] + q, (
                f"cable {i + 1}: rest length {rest * 1e3:.4f} mm outside "
                f"[{b.rest_min_m[i] * 1e3:.3f}, {b.rest_max_m[i] * 1e3:.3f}] mm")
            if i in prev:
                step = rest - prev[i]
                moved[i] = max(moved[i], abs(step))
                assert abs(step) <= step_max[i] + 2 * q, \
                    f"cable {i + 1}: setpoint step {step * 1e6:.2f} um above {step_max[i] * 1e6:.2f} um per cycle"
            prev[i] = rest
            # CiA 402: + toward increasing counts; holding a taut cable is toward winding in,
            # i.e. toward -direction counts: holding torque = -direction x wire torque
            tq_nm = -direction[i] * tq * cfg.drives.nodes[i].rated_torque_nm / 1000.0
            assert -1e-9 <= tq_nm <= tq_max[i] + cfg.drives.nodes[i].rated_torque_nm / 1000.0, \
                f"cable {i + 1}: torque offset {tq} per mille = {tq_nm:.4f} N*m above the ceiling"
    assert unknown_hold <= 4 * 2, unknown_hold       # at most the first cycle or two
    assert n_rpdo > 4 * 500, n_rpdo                  # the whole run is in the trace
    assert enabled_frames > 4 * 250                  # ... including the enabled, moving part
    assert max(moved) > 0                            # the setpoints did move

