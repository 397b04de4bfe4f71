"""The socket protocol (controller.service.api) and the server (controller.service.server) without a loop:
schema validation of every field, envelope errors, and the server's bounds against bad clients."""

from __future__ import annotations

import json
import math
import os
import socket
import stat
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.config import load_config
from controller.service import api
from controller.service.client import Client, CommandFailed, DaemonNotRunning
from controller.service.server import ApiServer, ServerError

LIMITS = load_config().limits
SCHEMA = api.build_schema(LIMITS, sim_faults=("heartbeat_stop", "emcy", "spike"))


def req(cmd, args=None, **extra):
    obj = {"v": 1, "id": 1, "cmd": cmd}
    if args is not None:
        obj["args"] = args
    obj.update(extra)
    return json.dumps(obj).encode()


def err(line: bytes) -> api.RequestError:
    with pytest.raises(api.RequestError) as ei:
        api.parse_request(line, SCHEMA)
    return ei.value


# ----------------------------------------------------------------------------- envelope
def test_valid_move_fills_defaults_and_keeps_si():
    r = api.parse_request(req("move", {"roll_rad": math.radians(5)}), SCHEMA)
    assert r.cmd == "move" and r.id == 1
    assert r.args == {"roll_rad": pytest.approx(math.radians(5)), "relative": False, "replace": False,
                      "speed": 1.0}


def test_commands_without_args_accept_missing_or_empty_args():
    for cmd in ("status", "enable", "disable", "pretension", "stop", "reset", "info", "sim_clear"):
        assert api.parse_request(req(cmd), SCHEMA).args == {}
        assert api.parse_request(req(cmd, {}), SCHEMA).cmd == cmd


@pytest.mark.parametrize("line,code,field", [
    (b"not json", "bad_json", None),
    (b"", "bad_json", None),
    (b"\xff\xfe{}", "bad_json", None),
    (b"[1,2,3]", "bad_json", None),
    (b'{"v":1,"cmd":"status","v":1}', "bad_json", None),            # duplicate key
    (b'{"v":1,"cmd":"move","args":{"roll_rad":NaN}}', "bad_json", None),
    (b'{"v":1,"cmd":"move","args":{"roll_rad":Infinity}}', "bad_json", None),
    (b"[" * 5000 + b"]" * 5000, "bad_json", None),                  # deep nesting
    (b'{"cmd":"status"}', "bad_version", "v"),
    (b'{"v":2,"cmd":"status"}', "bad_version", "v"),
    (b'{"v":true,"cmd":"status"}', "bad_version", "v"),
    (b'{"v":1.0,"cmd":"status"}', "bad_version", "v"),
    (b'{"v":1}', "invalid", "cmd"),
    (b'{"v":1,"cmd":5}', "invalid", "cmd"),
    (b'{"v":1,"cmd":"fly"}', "invalid", "cmd"),
    (b'{"v":1,"cmd":"status","extra":1}', "invalid", "extra"),
    (b'{"v":1,"cmd":"status","args":[]}', "invalid", "args"),
    (b'{"v":1,"cmd":"status","args":{"x":1}}', "invalid", "args.x"),
    (b'{"v":1,"id":[1],"cmd":"status"}', "invalid", "id"),
    (b'{"v":1,"id":true,"cmd":"status"}', "invalid", "id"),
    (b'{"v":1,"id":"' + b"x" * 65 + b'","cmd":"status"}', "invalid", "id"),
])
def test_envelope_errors(line, code, field):
    e = err(line)
    assert e.code == code
    assert e.field == field
    assert e.message


def test_error_keeps_a_valid_request_id():
    e = err(b'{"v":1,"id":"abc","cmd":"move","args":{"roll_rad":"5deg"}}')
    assert e.request_id == "abc" and e.field == "args.roll_rad"


def test_too_large_is_refused_before_decoding():
    e = err(b'{"v":1,"cmd":"status","args":{"x":"' + b"a" * api.MAX_MESSAGE_BYTES + b'"}}')
    assert e.code == "too_large" and str(api.MAX_MESSAGE_BYTES) in e.message


# ----------------------------------------------------------------------------- every field
TILT_DEG = math.degrees(LIMITS.max_tilt_rad)


@pytest.mark.parametrize("axis", ["roll_rad", "pitch_rad"])
def test_tilt_axes_out_of_range_name_the_tilt_limit(axis):
    e = err(req("move", {axis: math.radians(40)}))
    assert e.code == "invalid" and e.field == f"args.{axis}"
    assert "tilt limit limits.max_tilt" in e.message
    assert f"{TILT_DEG:.4g} deg" in e.message and "40 deg" in e.message
    # edges are allowed
    assert api.parse_request(req("move", {axis: LIMITS.max_tilt_rad}), SCHEMA)
    assert api.parse_request(req("move", {axis: -LIMITS.max_tilt_rad}), SCHEMA)


def test_combined_tilt_is_checked_for_absolute_moves():
    a = LIMITS.max_tilt_rad * 0.8
    e = err(req("move", {"roll_rad": a, "pitch_rad": a}))
    assert e.field == "args.roll_rad" and "hypot(roll, pitch)" in e.message and "limits.max_tilt" in e.message
    # relative increments are checked by the loop against the current target instead
    assert api.parse_request(req("move", {"roll_rad": a, "pitch_rad": a, "relative": True}), SCHEMA)


def test_yaw_range():
    e = err(req("move", {"yaw_rad": math.radians(50)}))
    assert e.field == "args.yaw_rad" and "limits.yaw" in e.message and "-45 deg" in e.message
    assert api.parse_request(req("move", {"yaw_rad": LIMITS.yaw_min_rad}), SCHEMA)


def test_lift_range():
    e = err(req("move", {"lift_m": 0.080}))
    assert e.field == "args.lift_m" and "limits.lift" in e.message and "30 mm" in e.message and "70 mm" in e.message
    e = err(req("move", {"lift_m": 0.029}))
    assert e.field == "args.lift_m"
    assert api.parse_request(req("move", {"lift_m": 0.030}), SCHEMA).args["lift_m"] == 0.030


@pytest.mark.parametrize("speed,ok", [(0.0, False), (-0.1, False), (1.0001, False), (1e-6, True), (1.0, True),
                                      (1, True)])
def test_speed_range(speed, ok):
    line = req("move", {"roll_rad": 0.01, "speed": speed})
    if ok:
        assert api.parse_request(line, SCHEMA).args["speed"] == float(speed)
    else:
        e = err(line)
        assert e.field == "args.speed" and "(0, 1]" in e.message


@pytest.mark.parametrize("value", ["5deg", None, True, [1], {"a": 1}])
def test_number_fields_refuse_wrong_types(value):
    for fname in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m", "speed"):
        args = {"roll_rad": 0.01, fname: value}
        e = err(req("move", args))
        assert e.code == "invalid" and e.field == f"args.{fname}" and "expected a number" in e.message


@pytest.mark.parametrize("value", [1, 0, "true", None])
def test_relative_must_be_boolean(value):
    e = err(req("move", {"roll_rad": 0.01, "relative": value}))
    assert e.field == "args.relative" and "true or false" in e.message


def test_move_needs_an_axis_and_refuses_unknown_fields():
    assert err(req("move", {})).field == "args"
    assert err(req("move", {"speed": 0.5})).field == "args"
    e = err(req("move", {"roll": 0.1}))
    assert e.field == "args.roll" and "roll_rad" in e.message


def test_faults_limit():
    assert api.parse_request(req("faults"), SCHEMA).args == {"limit": 100}
    for bad in (0, 1001, 2.5, "3"):
        assert err(req("faults", {"limit": bad})).field == "args.limit"


def test_record_and_fetch_fields():
    r = api.parse_request(req("record", {"seconds": 2.5}), SCHEMA)
    assert r.args == {"seconds": 2.5}
    assert err(req("record", {})).field == "args.seconds"
    assert err(req("record", {"seconds": 0})).field == "args.seconds"
    e = err(req("record", {"seconds": 61}))
    assert e.field == "args.seconds" and "telemetry.ring" in e.message
    assert err(req("record", {"seconds": 1, "path": "/tmp/x"})).field == "args.path"  # client writes files
    r = api.parse_request(req("fetch", {"token": "record-12-3.csv"}), SCHEMA)
    assert r.args == {"token": "record-12-3.csv", "offset": 0, "length": api.FETCH_MAX_BYTES}
    for bad in ("../etc/passwd", "/etc/passwd", "record-1-1.csv/..", "record-1-1.csvx", "", 5, None):
        assert err(req("fetch", {"token": bad})).field == "args.token", bad
    assert err(req("fetch", {"token": "record-1-1.csv", "offset": -1})).field == "args.offset"
    assert err(req("fetch", {"token": "record-1-1.csv", "length": api.FETCH_MAX_BYTES + 1})).field == "args.length"


def test_sim_inject_fields():
    r = api.parse_request(req("sim_inject", {"fault": "emcy", "drive": 2}), SCHEMA)
    assert r.args == {"fault": "emcy", "drive": 2}
    r = api.parse_request(req("sim_inject", {"fault": "spike", "value": 80}), SCHEMA)
    assert r.args == {"fault": "spike", "value": 80.0}
    assert err(req("sim_inject", {"fault": "spike", "value": -1})).field == "args.value"
    e = err(req("sim_inject", {"fault": "meteor"}))
    assert e.field == "args.fault" and "heartbeat_stop" in e.message
    assert err(req("sim_inject", {})).field == "args.fault"
    for bad in (0, 128, "1", 1.5, True):
        assert err(req("sim_inject", {"fault": "emcy", "drive": bad})).field == "args.drive"


def test_every_field_of_every_command_has_a_checked_type():
    """Each field refuses a value of the wrong JSON type with its own name in the error."""
    for cmd, spec in SCHEMA.items():
        for fname, fs in spec.fields.items():
            wrong = "x" if fs.kind in ("number", "integer", "bool") else 12345
            args = {"roll_rad": 0.01} if cmd == "move" else {}
            for k, other in spec.fields.items():  # fill other required fields validly
                if other.required and k != fname:
                    args[k] = {"number": 1.0, "integer": 1, "bool": True, "string": "x", "path": "/tmp/x",
                               "token": "record-1-1.csv",
                               "enum": (other.choices or ("a",))[0]}[other.kind]
            args[fname] = wrong
            e = err(req(cmd, args))
            assert e.field == f"args.{fname}", (cmd, fname, e.message)


# ----------------------------------------------------------------------------- replies, paths
def test_replies_are_one_json_line_and_nan_becomes_null():
    line = api.encode_reply(api.ok_reply(3, {"x": float("nan"), "t": (1.0, 2.0)}))
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert json.loads(line) == {"v": 1, "id": 3, "ok": True, "result": {"x": None, "t": [1.0, 2.0]}}
    e = json.loads(api.encode_reply(api.error_reply(None, "invalid", "m", "args.x")))
    assert e["error"] == {"code": "invalid", "message": "m", "field": "args.x"}


def test_default_socket_path_resolution():
    assert api.default_socket_path({}, 0) == Path("/run/cdps/cdpsd.sock")
    assert api.default_socket_path({"XDG_RUNTIME_DIR": "/run/user/1000"}, 1000) == \
        Path("/run/user/1000/cdps/cdpsd.sock")
    assert api.default_socket_path({}, 1000) == Path("/tmp/cdps-1000/cdpsd.sock")
    assert api.default_socket_path({"CDPS_SOCKET": "/x/s.sock"}, 0) == Path("/x/s.sock")
    assert api.resolve_socket_path("/a.sock", "/b.sock", {}, 0) == Path("/a.sock")
    assert api.resolve_socket_path(None, "/b.sock", {}, 0) == Path("/b.sock")
    assert api.resolve_socket_path(None, "default", {}, 0) == Path("/run/cdps/cdpsd.sock")
    # systemd RuntimeDirectory=cdps (the unit runs as an unprivileged user)
    assert api.default_socket_path({"RUNTIME_DIRECTORY": "/run/cdps"}, 998) == Path("/run/cdps/cdpsd.sock")
    # a user's cdpsctl: its own daemon first, then the system service
    assert api.client_socket_candidates({"XDG_RUNTIME_DIR": "/run/user/1000"}, 1000) == [
        Path("/run/user/1000/cdps/cdpsd.sock"), Path("/run/cdps/cdpsd.sock")]
    assert api.client_socket_candidates({"CDPS_SOCKET": "/x.sock"}, 1000) == [Path("/x.sock")]
    assert api.client_socket_candidates({}, 0) == [Path("/run/cdps/cdpsd.sock")]


def test_client_finds_the_first_existing_candidate(tmp_path):
    user = tmp_path / "user"
    env = {"XDG_RUNTIME_DIR": str(user)}
    assert api.resolve_socket_path(env=env, euid=1000, client=True) in (
        user / "cdps" / "cdpsd.sock", Path("/run/cdps/cdpsd.sock"))
    (user / "cdps").mkdir(parents=True)
    (user / "cdps" / "cdpsd.sock").write_text("")  # exists -> chosen
    assert api.resolve_socket_path(env=env, euid=1000, client=True) == user / "cdps" / "cdpsd.sock"
    # the daemon never probes: it always takes its own default
    assert api.resolve_socket_path(env={"XDG_RUNTIME_DIR": "/nope"}, euid=1000) == Path("/nope/cdps/cdpsd.sock")


# ----------------------------------------------------------------------------- the server
class _Later:
    def __init__(self, reply, after_s, deadline_s=5.0):
        self.reply, self.t = reply, time.monotonic() + after_s
        self.deadline_s = time.monotonic() + deadline_s

    def poll(self):
        return self.reply if time.monotonic() >= self.t else None


class FakeDispatcher:
    def __init__(self):
        self.schema = SCHEMA
        self.handled = []

    def handle(self, r):
        self.handled.append(r.cmd)
        if r.cmd == "status":
            return api.ok_reply(r.id, {"state": "DISABLED"})
        if r.cmd == "move":
            return _Later(api.ok_reply(r.id, {"move_id": 1}), 0.05)
        if r.cmd == "pretension":  # never answered: the server must time out
            return _Later(None, 99, deadline_s=0.2)
        if r.cmd == "reset":
            raise RuntimeError("boom")
        return api.error_reply(r.id, "refused", f"{r.cmd} refused")


@pytest.fixture
def server(tmp_path):
    d = FakeDispatcher()
    srv = ApiServer(tmp_path / "s" / "cdpsd.sock", d, max_clients=3, max_message_bytes=4096,
                    max_output_bytes=64 * 1024, rate_per_s=2000, burst=50)
    srv.start()
    yield srv
    srv.close()


def raw(path):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(3)
    s.connect(str(path))
    return s


def readline(s):
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = s.recv(65536)
        if not chunk:
            break
        buf += chunk
    return json.loads(buf) if buf else None


def test_server_socket_mode_and_round_trip(server):
    assert stat.S_IMODE(os.stat(server.path).st_mode) == 0o660
    with Client(server.path) as c:
        assert c.call("status") == {"state": "DISABLED"}
        assert c.call("move", {"roll_rad": 0.01}) == {"move_id": 1}
        with pytest.raises(CommandFailed) as ei:
            c.call("move", {"roll_rad": 1.0})
        assert ei.value.code == "invalid" and ei.value.field == "args.roll_rad"
        assert c.call("status") == {"state": "DISABLED"}  # still usable after an error


def test_bad_lines_get_errors_and_the_connection_survives(server):
    s = raw(server.path)
    for line in (b"garbage\n", b"\x00\x01\x02\n", b"{}\n", b'{"v":1,"cmd":"fly"}\n'):
        s.sendall(line)
        r = readline(s)
        assert r["ok"] is False and r["error"]["code"] in ("bad_json", "bad_version", "invalid")
    s.sendall(req("status") + b"\n")
    assert readline(s)["ok"] is True
    s.close()


def test_dispatch_exception_is_an_internal_error_not_a_crash(server):
    with Client(server.path) as c:
        with pytest.raises(CommandFailed) as ei:
            c.call("reset")
        assert ei.value.code == "internal"
        assert c.call("status")["state"] == "DISABLED"


def test_error_replies_carry_the_structured_details_through_the_socket(server, tmp_path):
    """Every client gets the facts of a refusal (field, value, allowed range, unit, limit key,
    choices), not only the message: the oracle is the configuration's limits and the schema's
    fault list, not the server."""
    s = raw(server.path)
    s.sendall(req("move", {"lift_m": 0.080}) + b"\n")
    e = readline(s)["error"]
    assert e["code"] == "invalid" and e["field"] == "args.lift_m" and e["value"] == 0.080
    assert e["allowed"] == [LIMITS.lift_min_m, LIMITS.lift_max_m] and e["unit"] == "m" and e["limit"] == "limits.lift"
    s.sendall(req("move", {"roll_rad": 0.8 * LIMITS.max_tilt_rad, "pitch_rad": 0.8 * LIMITS.max_tilt_rad}) + b"\n")
    e = readline(s)["error"]
    assert e["quantity"] == "tilt" and e["allowed"] == [None, LIMITS.max_tilt_rad] and e["limit"] == "limits.max_tilt"
    assert e["value"] == pytest.approx(math.hypot(0.8, 0.8) * LIMITS.max_tilt_rad)
    s.sendall(req("sim_inject", {"fault": "nosuch"}) + b"\n")
    e = readline(s)["error"]
    assert e["field"] == "args.fault" and e["choices"] == ["heartbeat_stop", "emcy", "spike"]
    s.close()
    with Client(server.path) as c:  # the client library hands them on (cdpsctl words its message from them)
        with pytest.raises(CommandFailed) as ei:
            c.call("move", {"yaw_rad": math.radians(50)})
        assert ei.value.error["limit"] == "limits.yaw" and ei.value.error["allowed"] == [LIMITS.yaw_min_rad,
                                                                                      LIMITS.yaw_max_rad]

    class Refusing(FakeDispatcher):  # a RequestError raised by the dispatcher keeps its details too
        def handle(self, r):
            raise api.RequestError("invalid", "args.drive: no such drive", "args.drive", value=9, allowed=[1, 4])

    srv = ApiServer(tmp_path / "r" / "cdpsd.sock", Refusing(), max_clients=2)
    srv.start()
    try:
        with Client(srv.path) as c:
            with pytest.raises(CommandFailed) as ei:
                c.call("status")
        assert ei.value.error == {"code": "invalid", "message": "args.drive: no such drive", "field": "args.drive",
                                  "value": 9, "allowed": [1, 4]}
    finally:
        srv.close()


def test_pending_command_times_out(server):
    with Client(server.path) as c:
        with pytest.raises(CommandFailed) as ei:
            c.call("pretension")
        assert ei.value.code == "timeout"


def test_too_large_request_closes_the_connection(server):
    s = raw(server.path)
    s.sendall(b'{"v":1,"cmd":"status","x":"' + b"a" * 10000)
    r = readline(s)
    assert r["error"]["code"] == "too_large" and "4096" in r["error"]["message"]
    assert s.recv(10) == b""  # closed
    s.close()
    with Client(server.path) as c:
        assert c.call("status")["state"] == "DISABLED"


def test_client_count_is_bounded(server):
    socks = [raw(server.path) for _ in range(3)]
    for s in socks:  # make sure all three are accepted
        s.sendall(req("status") + b"\n")
        assert readline(s)["ok"]
    # a fourth gets through (stop/status must): the longest idle one is told why and closed
    extra = raw(server.path)
    extra.sendall(req("status") + b"\n")
    assert readline(extra)["ok"]
    r = readline(socks[0])
    assert r["error"]["code"] == "too_many_clients" and "3" in r["error"]["message"]
    extra.close()
    socks[0].close()
    time.sleep(0.1)
    with Client(server.path) as c:
        assert c.call("status")["state"] == "DISABLED"
    for s in socks[1:]:
        s.close()


def test_disconnect_mid_command_is_harmless(server):
    s = raw(server.path)
    s.sendall(req("move", {"roll_rad": 0.01}) + b"\n")
    s.close()  # before the reply
    time.sleep(0.15)
    with Client(server.path) as c:
        assert c.call("status")["state"] == "DISABLED"
        # the dropped connection is gone: only this client is counted
        t_end = time.monotonic() + 2.0
        while server.client_count != 1 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert server.client_count == 1


def test_a_client_that_never_reads_is_dropped_and_others_are_served(server):
    s = raw(server.path)
    s.setblocking(False)
    line = req("status") + b"\n"
    sent = 0
    t_end = time.monotonic() + 3
    while time.monotonic() < t_end:  # flood without reading replies
        try:
            sent += s.send(line * 100)
        except BlockingIOError:
            time.sleep(0.005)
        except OSError:
            break  # dropped by the server
        with Client(server.path, timeout_s=2) as c:  # others keep being served meanwhile
            assert c.call("status")["state"] == "DISABLED"
        if server.stats["dropped_slow"]:
            break
    assert server.stats["dropped_slow"] >= 1
    s.close()


def test_pipelined_requests_are_answered_in_order_and_rate_limited(tmp_path):
    d = FakeDispatcher()
    srv = ApiServer(tmp_path / "r.sock", d, rate_per_s=200, burst=10)
    srv.start()
    try:
        s = raw(srv.path)
        n = 60
        s.sendall(b"".join(json.dumps({"v": 1, "id": i, "cmd": "status"}).encode() + b"\n" for i in range(n)))
        t0 = time.monotonic()
        f = s.makefile("rb")
        ids = [json.loads(f.readline())["id"] for _ in range(n)]
        dt = time.monotonic() - t0
        assert ids == list(range(n))
        assert dt >= (n - 10) / 200 * 0.8  # the burst, then 200/s
        s.close()
    finally:
        srv.close()


def test_live_socket_is_not_stolen_and_stale_socket_is_replaced(server, tmp_path):
    with pytest.raises(ServerError, match="already listening"):
        ApiServer(server.path, FakeDispatcher()).bind()
    stale = tmp_path / "stale.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(stale))
    s.close()  # file remains, nobody listens
    srv = ApiServer(stale, FakeDispatcher())
    srv.start()
    try:
        with Client(stale) as c:
            assert c.call("status")
    finally:
        srv.close()
    assert not stale.exists()
    notsock = tmp_path / "file"
    notsock.write_text("x")
    with pytest.raises(ServerError, match="not a socket"):
        ApiServer(notsock, FakeDispatcher()).bind()


def test_bad_group_is_refused(tmp_path):
    with pytest.raises(ServerError, match="no such group"):
        ApiServer(tmp_path / "g.sock", FakeDispatcher(), group="no-such-group-xyz").bind()


def test_client_reports_daemon_not_running(tmp_path):
    with pytest.raises(DaemonNotRunning) as ei:
        Client(tmp_path / "none.sock").call("status")
    assert "cdpsd --sim" in str(ei.value) and "not running" in str(ei.value)


def test_many_concurrent_clients_all_answered(server):
    errors = []

    def worker():
        try:
            with Client(server.path) as c:
                for _ in range(20):
                    assert c.call("status")["state"] == "DISABLED"
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    ts = [threading.Thread(target=worker) for _ in range(3)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert not errors


def test_a_trickling_request_is_cut_off_and_an_idle_client_dropped(tmp_path):
    srv = ApiServer(tmp_path / "t.sock", FakeDispatcher(), request_timeout_s=0.3, idle_timeout_s=0.6)
    srv.start()
    try:
        s = raw(srv.path)
        t0 = time.monotonic()
        for ch in b'{"v":1,"cmd":"sta':  # one byte every 50 ms, never a newline
            try:
                s.send(bytes([ch]))
            except OSError:
                break
            time.sleep(0.05)
        r = readline(s)
        assert r["error"]["code"] == "timeout" and "not completed" in r["error"]["message"]
        assert 0.25 < time.monotonic() - t0 < 3
        s.close()
        idle = raw(srv.path)
        t0 = time.monotonic()
        assert idle.recv(10) == b""  # closed by the server, no request ever sent
        assert 0.5 < time.monotonic() - t0 < 3
        idle.close()
        with Client(srv.path) as c:
            assert c.call("status")["state"] == "DISABLED"
    finally:
        srv.close()


_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
                     lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=10), ch, max_size=4),
                     max_leaves=20)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_random_bytes_only_ever_raise_request_error(data):
    try:
        api.parse_request(data, SCHEMA)
    except api.RequestError as e:
        assert e.code in api.ERROR_CODES and e.message


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(sorted(SCHEMA)), st.dictionaries(st.sampled_from(
    ["roll_rad", "pitch_rad", "yaw_rad", "lift_m", "relative", "speed", "limit", "seconds", "path",
     "fault", "drive", "value", "token", "offset", "length", "x"]), _json, max_size=5), _json)
def test_fuzz_requests_are_valid_or_refused_with_a_field(cmd, args, rid):
    line = json.dumps({"v": 1, "id": rid, "cmd": cmd, "args": args}).encode()
    try:
        r = api.parse_request(line, SCHEMA)
    except api.RequestError as e:
        assert e.code in ("invalid", "bad_json") and e.message
        assert e.field is not None or e.code == "bad_json"
        return
    # accepted: every value is in its declared range
    spec = SCHEMA[cmd].fields
    for k, v in r.args.items():
        fs = spec[k]
        if fs.kind in ("number", "integer"):
            assert math.isfinite(v)
            assert fs.lo is None or v >= fs.lo
            assert fs.hi is None or v <= fs.hi
    if cmd == "move" and not r.args["relative"] and "roll_rad" in r.args and "pitch_rad" in r.args:
        assert math.hypot(r.args["roll_rad"], r.args["pitch_rad"]) <= LIMITS.max_tilt_rad + 1e-12


def test_socket_group_is_applied(tmp_path):
    import grp
    gname = grp.getgrgid(os.getgid()).gr_name
    srv = ApiServer(tmp_path / "grp" / "g.sock", FakeDispatcher(), group=gname)
    srv.bind()
    try:
        st = os.stat(srv.path)
        assert st.st_gid == os.getgid() and stat.S_IMODE(st.st_mode) == 0o660
        assert stat.S_IMODE(os.stat(srv.path.parent).st_mode) == 0o750
    finally:
        srv.close()
