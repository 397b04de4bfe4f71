"""Validated API requests -> the controller (and, with cdpsd --sim, the simulator's faults).

status/faults/info read the controller's published snapshot (lock-free); the loop's commands
(``commands.COMMANDS``) go through its bounded queue and are answered when the loop resolves
their reply; sim_inject/sim_clear go straight to the simulator's fault switches (they are
not the controller's business); record/fetch spool recordings for the client to read.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

from controller.config import Config
from controller.control import commands as C
from controller.service import api
from controller.version import package_version

__all__ = ["ControllerDispatcher", "LoopPending"]


class LoopPending:
    """A command submitted to the loop's queue; the API thread polls it (never blocks)."""

    __slots__ = ("reply", "rid", "deadline_s", "cmd", "on_ok")

    def __init__(self, reply: Any, rid: Any, deadline_s: float, cmd: str, on_ok=None):
        self.reply, self.rid, self.deadline_s, self.cmd = reply, rid, deadline_s, cmd
        self.on_ok = on_ok  # data dict -> result dict (e.g. record: path -> token)

    def abandon(self) -> bool:
        """The API's deadline passed: answer the loop's reply ourselves so that a move not yet
        started is dropped by the loop, never started after the client was told 'timeout'."""
        return self.reply.abandon(f"{self.cmd} abandoned: the controller did not answer in time")

    def poll(self) -> dict | None:
        if not self.reply.done():
            return None
        res = self.reply.wait(0)
        if res is None:
            return None
        if res.ok:
            data = dict(res.data or {})
            return api.ok_reply(self.rid, self.on_ok(data) if self.on_ok else data)
        return api.error_reply(self.rid, res.code or "refused", str(res.error or f"{self.cmd} refused"),
                               None, data=dict(res.data or {}))


class ControllerDispatcher:
    """The API's side of the controller. ``sim``: the simulator's fault switches
    (``inject(fault, drive, value)``, ``clear(fault, drive)``; cdpsd --sim), else None."""

    SPOOL_KEEP = 4            # recordings kept in the spool at most
    SPOOL_MAX_AGE_S = 600.0   # an unfetched recording is removed after this long

    def __init__(self, ctl: Any, cfg: Config, *, sim: Any = None, sim_faults: tuple[str, ...] = (),
                 sim_truth: Any = None, spool_dir: str | os.PathLike | None = None, clock=time.monotonic):
        self.ctl, self.cfg, self.sim = ctl, cfg, sim
        self._sim_truth = sim_truth  # a callable: the plant's own state (cdpsd --sim)
        self.sim_mode = sim is not None
        self._sim_faults = tuple(sim_faults)
        self.schema = api.build_schema(cfg.limits, sim_faults=sim_faults,
                                       telemetry_max_s=cfg.telemetry.ring_s)
        self._clock = clock
        self.spool_dir = Path(spool_dir) if spool_dir is not None else None
        self._record_seq = 0
        self.shutting_down = False
        self._status_snap: Any = None
        self._status_json = b""
        self._prefix_null = api.encode_reply(api.ok_reply(None, None))[:-len(b"null}\n")]
        power_s = 4 * cfg.drives.state_timeout_s + 5.0
        # a reset after a start-up fault retries the whole start-up (cdpsd waits as long at start)
        reset_s = max(power_s, 4 * cfg.drives.boot_timeout_s + 10.0)
        self._deadline_s = {"enable": power_s, "disable": power_s, "reset": reset_s,
                            "pretension": cfg.interlocks.pretension_timeout_s + power_s + 5.0,
                            "move": 10.0, "stop": 5.0, "record": 30.0, "home": cfg.homing.timeout_s + power_s + 5.0}
        missing = set(C.COMMANDS) ^ set(self._deadline_s)
        if missing:  # pragma: no cover - the command table and this one are kept in step
            raise RuntimeError(f"dispatcher deadlines and commands.COMMANDS differ: {sorted(missing)}")

    @property
    def mode(self) -> str:
        return "sim" if self.sim_mode else "real"

    def _info(self) -> dict:
        cfg = self.cfg
        lim = cfg.limits
        return {
            "protocol": api.PROTOCOL_VERSION, "daemon": "cdpsd", "pid": os.getpid(),
            "mode": self.mode, "config": cfg.source, "config_origin": cfg.origin, "version": package_version(),
            "rate_hz": cfg.control.rate_hz,
            "bus": {"interface": cfg.bus.interface, "channel": cfg.bus.channel},
            "cables": [c.name for c in cfg.joint.cables],
            "nodes": [d.node_id for d in cfg.drives.nodes],
            "pretension_n": cfg.joint.pretension_n,
            "limits": {"tension_floor_n": lim.tension_floor_n, "tension_ceiling_n": lim.tension_ceiling_n,
                       "max_tilt_rad": lim.max_tilt_rad, "yaw_rad": [lim.yaw_min_rad, lim.yaw_max_rad],
                       "lift_m": [lim.lift_min_m, lim.lift_max_m]},
            "telemetry_ring_s": cfg.telemetry.ring_s,
            "sim_faults": list(self._sim_faults),
            "commands": sorted(self.schema),
            "calibration": self._calibration(),
        }

    def _calibration(self) -> dict | None:
        """The applied calibration (file, date, values in SI), None without one."""
        a = self.cfg.calibration.applied
        return None if a is None else dict(a)

    def _status_line(self, rid: Any) -> bytes:
        """The status reply, its result encoded once per published snapshot (the loop
        publishes at control.status_rate; a poll storm costs only the envelope)."""
        snap = self.ctl.status()
        if snap is not self._status_snap:
            d = snap.to_dict()
            d["mode"] = self.mode
            a = self.cfg.calibration.applied
            d["calibration"] = None if a is None else {"file": a["file"], "date": a.get("date")}
            self._status_json = api.encode_reply(api.ok_reply(None, d))[len(self._prefix_null):]
            self._status_snap = snap
        head = api.encode_reply(api.ok_reply(rid, None))
        # '{"v":1,"id":<rid>,"ok":true,"result":' + cached result + '}\n'
        return head[:-len(b"null}\n")] + self._status_json

    def handle(self, r: api.Request) -> dict | bytes | LoopPending:
        cmd, a = r.cmd, r.args
        if cmd == "info":
            return api.ok_reply(r.id, self._info())
        if cmd == "status":
            return self._status_line(r.id)
        if cmd == "faults":
            faults = list(self.ctl.faults())[-a["limit"]:]
            return api.ok_reply(r.id, {"faults": [f if isinstance(f, dict) else _as_dict(f) for f in faults]})
        if cmd == "fetch":
            return self._fetch(r)
        if self.shutting_down:
            return api.error_reply(r.id, "shutting_down", "cdpsd is shutting down (SIGTERM); no new commands")
        if cmd in ("sim_inject", "sim_clear", "sim_status"):
            return self._sim(r)
        cls = C.COMMANDS.get(cmd)
        if cls is None:
            return api.error_reply(r.id, "invalid", f"cmd: {cmd} is not served by this daemon", "cmd")
        deadline = self._clock() + self._deadline_s[cmd]
        if cmd == "record":
            if self.spool_dir is None:
                return api.error_reply(r.id, "unavailable", "this daemon has no spool directory for recordings")
            self._spool_cleanup()
            self._record_seq += 1
            token = f"record-{os.getpid()}-{self._record_seq}.csv"
            c = C.Record(seconds=a["seconds"], path=str(self.spool_dir / token))
            on_ok = lambda data, _t=token: self._recorded(_t, data)  # noqa: E731
            return LoopPending(self.ctl.submit(c), r.id, deadline, cmd, on_ok)
        return LoopPending(self.ctl.submit(cls(**a)), r.id, deadline, cmd)

    def _sim(self, r: api.Request) -> dict:
        """sim_inject / sim_clear on the simulator's fault switches, sim_status its truth (thread-safe;
        answered now)."""
        if self.sim is None:
            return api.error_reply(r.id, "unavailable",
                                   "sim commands need cdpsd --sim; this daemon drives real hardware")
        a = r.args
        if r.cmd == "sim_status":
            if self._sim_truth is None:
                return api.error_reply(r.id, "unavailable", "sim_status: this simulator does not report its truth")
            return api.ok_reply(r.id, self._sim_truth())
        try:
            if r.cmd == "sim_inject":
                text = self.sim.inject(a["fault"], a.get("drive"), a.get("value"))
            else:
                text = self.sim.clear(a.get("fault"), a.get("drive"))
        except Exception as e:
            return api.error_reply(r.id, "refused", f"sim: {e}")
        return api.ok_reply(r.id, {"sim": text})

    # ------------------------------------------------------------------ recordings
    def _recorded(self, token: str, data: dict) -> dict:
        path = self.spool_dir / token  # type: ignore[operator]
        try:
            size = path.stat().st_size
        except OSError:
            size = None
        return {"token": token, "rows": data.get("rows"), "bytes": size}

    def _spool_cleanup(self) -> None:
        assert self.spool_dir is not None
        try:
            files = sorted((p for p in self.spool_dir.iterdir() if api.TOKEN_RE.match(p.name)),
                           key=lambda p: p.stat().st_mtime)
        except OSError:
            return
        now = time.time()
        for i, p in enumerate(files):
            try:
                if i < len(files) - (self.SPOOL_KEEP - 1) or now - p.stat().st_mtime > self.SPOOL_MAX_AGE_S:
                    p.unlink()
            except OSError:
                pass

    def _fetch(self, r: api.Request) -> dict:
        """One chunk of a spooled recording, read on the API thread (small, bounded reads).
        Bytes travel as a latin-1 string so that any byte round-trips exactly."""
        a = r.args
        if self.spool_dir is None:
            return api.error_reply(r.id, "unavailable", "this daemon has no spool directory for recordings")
        path = self.spool_dir / a["token"]
        try:
            with open(path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                f.seek(a["offset"])
                chunk = f.read(a["length"])
        except FileNotFoundError:
            return api.error_reply(r.id, "refused", f"args.token: no recording {a['token']!r} (fetched "
                                   f"completely already, or expired after {self.SPOOL_MAX_AGE_S:g} s)", "args.token")
        except OSError as e:
            return api.error_reply(r.id, "refused", f"recording {a['token']}: {e.strerror}")
        nxt = a["offset"] + len(chunk)
        eof = nxt >= size
        if eof:
            try:
                path.unlink()
            except OSError:
                pass
        return api.ok_reply(r.id, {"data": chunk.decode("latin-1"), "offset": a["offset"], "next_offset": nxt,
                                   "size": size, "eof": eof})


def _as_dict(x: Any) -> dict:
    if hasattr(x, "to_dict"):
        return x.to_dict()
    if hasattr(x, "_asdict"):
        return x._asdict()
    if is_dataclass(x):
        return asdict(x)
    return {"cause": str(x)}
