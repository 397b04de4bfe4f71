"""Soak run: `cdpsd --sim` performing random bounded moves through the socket API for N minutes.

Usage: tools/soak --minutes N [--rate HZ] [--seed S] [--json] [--out DIR] [--max-rss-growth-mb MB]

The daemon runs as a subprocess on its own socket (a fresh temporary directory) with its own
configuration and output directory (default out/soak-<stamp>/: config, daemon log, post-mortems,
report.json). After pretension it performs random moves inside the workspace (a fraction
``--reach`` of the tilt/yaw limits, auto-lift, random speeds), some of them retargeted or stopped
midway, until the time is up; then it returns home (the pretension's pose), lets the joint settle
and measures the drift of the measured pose and tensions.

Reported: cycles run, deadline misses (total, per 10k cycles), worst windowed lateness/compute
p99, faults (must be 0), daemon RSS (VmRSS of /proc/<pid>/status) at start, after the warm-up and
at the end, growth after the warm-up, end-pose drift (measured pose vs home; tensions vs the
pretension), moves accepted/refused/retargeted/stopped.

Exit status: 0 ok; 1 a fault occurred, the daemon died or exited non-zero, or the RSS growth after
the warm-up exceeded --max-rss-growth-mb; 2 usage or start-up failure.

RSS bound (default 16 MB): the daemon's steady state allocates nothing that lives: the telemetry
ring (telemetry.ring, ~12 MB at 500 Hz) and every per-cycle buffer are preallocated at start, the
fault history (64) and event queues are bounded, and per-request objects (JSON lines, status
snapshots) are freed. What remains after the warm-up is allocator noise (pymalloc arenas of
256 KB, a few MB at most). 16 MB is a few times that noise, and is crossed within 30 minutes by a
leak of ~20 bytes per cycle at 500 Hz (0.9 M cycles), or ~3 KB per API request at the ~5 requests/s
of this tool. The growth rate (MB/h, least squares over the samples after the warm-up) is printed
as well, for longer runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.service.client import Client, ClientError, CommandFailed  # noqa: E402

DEFAULT_MAX_RSS_GROWTH_MB = 16.0
SETTLE_S = 1.5                 # at home before the drift is measured
STATUS_PERIOD_S = 0.05         # status polling while waiting for a move
RSS_PERIOD_S = 2.0


# ----------------------------------------------------------------------------- helpers
def rss_mb(pid: int) -> float | None:
    """VmRSS of a process in MB (1 MB = 2^20 bytes), None when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def soak_config(out: Path, rate_hz: float | None, miss_limit: int | None) -> Path:
    """config/joint.yaml with absolute paths, post-mortems under ``out``; optional rate and
    deadline-miss limit."""
    data = yaml.safe_load((ROOT / "config" / "joint.yaml").read_text())
    data["drives"]["units"]["eds"] = str(ROOT / "config" / data["drives"]["units"]["eds"])
    data["telemetry"]["postmortem_dir"] = str(out / "postmortem")
    if rate_hz is not None:
        data["control"]["rate"] = f"{rate_hz:g} Hz"
    if miss_limit is not None:
        data["control"]["deadline_miss_limit"] = int(miss_limit)
    path = out / "soak-joint.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def slope_per_hour(samples: list[tuple[float, float]]) -> float | None:
    """Least-squares slope (MB/h) of (t_s, MB) samples."""
    if len(samples) < 3:
        return None
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    den = sum((t - mt) ** 2 for t, _ in samples)
    if den <= 0:
        return None
    return sum((t - mt) * (v - mv) for t, v in samples) / den * 3600.0


class Soak:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.rng = random.Random(args.seed)
        self.duration_s = max(0.0, args.minutes * 60.0)
        self.warmup_s = min(60.0, 0.25 * self.duration_s)
        self.out = Path(args.out) if args.out else ROOT / "out" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        self.out.mkdir(parents=True, exist_ok=True)
        self.rundir = Path(tempfile.mkdtemp(prefix="cdps-soak."))
        self.sock = self.rundir / "cdpsd.sock"
        self.proc: subprocess.Popen | None = None
        self.client: Client | None = None
        self.counts = {"moves_accepted": 0, "moves_refused": 0, "retargets": 0, "stops": 0,
                       "holds": 0, "arrived": 0, "stopped": 0, "status_polls": 0,
                       "recoveries": 0}
        self.refusals: dict[str, int] = {}
        self.rss: list[tuple[float, float]] = []
        self.rss_start: float | None = None
        self.t0 = 0.0
        self.last_status: dict | None = None
        self.faults: list[dict] = []      # every fault entry seen (all episodes)
        self._fault_keys: set = set()
        self.fault_wall_s: list[float] = []   # when each fault was seen (s since the soak start)
        self.new_fault = False
        self.problems: list[str] = []
        self.problems_soft: list[str] = []
        self.worst_lateness_p99_s = 0.0
        self.worst_compute_p99_s = 0.0
        self.compute_max_s = 0.0
        self.home: dict | None = None
        self.pretension_n = 0.0
        self.limits: dict = {}
        self.injected = False
        self.rate_hz = None
        self.pretension: dict | None = None
        self.final: dict | None = None
        self.home_measured0: dict = {}

    # ------------------------------------------------------------------ daemon
    def start_daemon(self) -> None:
        cfg = soak_config(self.out, self.args.rate, self.args.miss_limit)
        env = dict(os.environ)
        env["CDPS_SOCKET"] = str(self.sock)
        log = open(self.out / "cdpsd.log", "ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--socket",
                                      str(self.sock), "--config", str(cfg), "--log-level", "WARNING",
                                      *(["--sim-strict-timing"] if self.args.strict_timing else [])],
                                     stdout=log, stderr=log, cwd=ROOT, env=env)
        log.close()
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"cdpsd exited {self.proc.returncode} during start-up "
                                   f"(log: {self.out / 'cdpsd.log'})")
            try:
                c = Client(self.sock, timeout_s=5.0).connect()
                st = c.call("status")
                if st["state"] == "FAULT":
                    raise RuntimeError(f"cdpsd came up in FAULT: {st.get('active_fault')}")
                if st["state"] == "DISABLED" and st["pose_measured"]:
                    self.client = c
                    return
                c.close()
            except (ClientError, OSError):
                pass
            time.sleep(0.1)
        raise RuntimeError("cdpsd did not come up DISABLED within 60 s")

    def stop_daemon(self) -> int | None:
        if self.client is not None:
            self.client.close()
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                return self.proc.wait(20.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
                self.problems.append("cdpsd did not exit within 20 s of SIGTERM (killed)")
                return None
        return self.proc.returncode

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    # ------------------------------------------------------------------ API
    def call(self, cmd: str, args: dict | None = None, timeout_s: float = 30.0):
        assert self.client is not None
        return self.client.call(cmd, args or {}, timeout_s=timeout_s)

    def status(self) -> dict:
        st = self.call("status", timeout_s=10.0)
        self.counts["status_polls"] += 1
        self.last_status = st
        cyc = st.get("cycle") or {}
        self.worst_lateness_p99_s = max(self.worst_lateness_p99_s, cyc.get("lateness_p99_s") or 0.0)
        self.worst_compute_p99_s = max(self.worst_compute_p99_s, cyc.get("compute_p99_s") or 0.0)
        self.compute_max_s = max(self.compute_max_s, cyc.get("compute_max_s") or 0.0)
        for f in st.get("faults") or ():
            key = (f.get("time_s"), f.get("code"), f.get("cable"), f.get("drive"))
            if key not in self._fault_keys:
                self._fault_keys.add(key)
                self.faults.append(f)
                self.fault_wall_s.append(time.monotonic() - self.t0)
                self.new_fault = True
        return st

    def sample_rss(self, force: bool = False) -> None:
        t = time.monotonic() - self.t0
        if not force and self.rss and t - self.rss[-1][0] < RSS_PERIOD_S:
            return
        v = rss_mb(self.proc.pid) if self.proc is not None else None
        if v is not None:
            self.rss.append((t, v))

    def check(self) -> bool:
        """False when the run must end (fault, daemon gone)."""
        if not self.alive():
            self.problems.append(f"cdpsd died (exit {self.proc.returncode if self.proc else None})")
            return False
        if self.new_fault or (self.last_status is not None and self.last_status["state"] == "FAULT"):
            return False
        return True

    def recover(self) -> bool:
        """After a fault: wait for the reaction, reset, pretension again (True: READY)."""
        self.counts["recoveries"] += 1
        time.sleep(1.0)                      # the reaction and the post-mortem (0.5 s)
        for attempt in range(5):
            try:
                st = self.status()
                if st["state"] == "FAULT":
                    self.call("reset")
                time.sleep(0.5)
                st = self.status()
                if st["state"] == "DISABLED":
                    self.call("pretension", timeout_s=60.0)
                    st = self.status()
                    if st["state"] == "READY":
                        self.new_fault = False
                        return True
            except CommandFailed as e:
                self.problems_soft.append(f"recovery attempt {attempt + 1}: {e}")
            time.sleep(0.5)
        self.problems.append("could not recover from the fault (reset + pretension failed 5 times)")
        return False

    # ------------------------------------------------------------------ motion
    def random_target(self) -> dict:
        lim, reach, rng = self.limits, self.args.reach, self.rng
        tilt = lim["max_tilt_rad"] * reach * math.sqrt(rng.random())
        az = rng.uniform(-math.pi, math.pi)
        ylo, yhi = lim["yaw_rad"]
        mid, half = 0.5 * (ylo + yhi), 0.5 * (yhi - ylo) * reach
        return {"roll_rad": -tilt * math.sin(az), "pitch_rad": tilt * math.cos(az),
                "yaw_rad": rng.uniform(mid - half, mid + half)}

    def move(self, args: dict) -> dict | None:
        try:
            res = self.call("move", args)
        except CommandFailed as e:
            self.counts["moves_refused"] += 1
            key = e.message.split(":")[0][:60] if e.message else e.code
            for pat in ("tension", "tilt", "validating the retarget", "superseded", "planner busy"):
                if pat in e.message:
                    key = pat
                    break
            self.refusals[key] = self.refusals.get(key, 0) + 1
            return None
        self.counts["moves_accepted"] += 1
        return res

    def wait_move(self, move_id: int, max_s: float, end_s: float | None = None) -> dict | None:
        """Poll until the move ended, the time (max_s) passed, or the run must end."""
        until = time.monotonic() + max_s
        while time.monotonic() < until:
            st = self.status()
            self.sample_rss()
            if not self.check():
                return None
            mv = st["move"]
            if mv["id"] == move_id and not mv["active"]:
                if mv["result"] == "arrived":
                    self.counts["arrived"] += 1
                elif mv["result"] == "stopped":
                    self.counts["stopped"] += 1
                return st
            time.sleep(STATUS_PERIOD_S)
        return None

    def maybe_inject(self, t: float) -> None:
        inj = self.args.inject
        if inj and not self.injected and t >= self.args.inject_at * self.duration_s:
            fault, _, drive = inj.partition(":")
            a = {"fault": fault}
            if drive:
                a["drive"] = int(drive)
            self.call("sim_inject", a)
            self.injected = True

    def run_moves(self) -> None:
        rng = self.rng
        end = self.t0 + self.duration_s
        while time.monotonic() < end:
            self.maybe_inject(time.monotonic() - self.t0)
            if not self.check():
                return
            r = rng.random()
            if r < 0.08:  # hold still a moment
                self.counts["holds"] += 1
                hold_until = time.monotonic() + rng.uniform(0.1, 1.0)
                while time.monotonic() < min(hold_until, end):
                    self.status()
                    self.sample_rss()
                    if not self.check():
                        return
                    time.sleep(STATUS_PERIOD_S)
                continue
            args = self.random_target()
            args["speed"] = round(rng.uniform(0.15, 1.0), 3)
            res = self.move(args)
            if res is None:
                self.status()
                continue
            dur = float(res["duration_s"])
            mid = rng.random()
            if mid < 0.15 and dur > 0.3:      # stop midway
                if self.wait_move(res["move_id"], rng.uniform(0.1, 0.8) * dur) is None and self.check():
                    self.call("stop")
                    self.counts["stops"] += 1
                    self.wait_move(res["move_id"], 15.0)
            elif mid < 0.35 and dur > 0.3:    # retarget midway (the next iteration's move)
                if self.wait_move(res["move_id"], rng.uniform(0.1, 0.8) * dur) is None and self.check():
                    self.counts["retargets"] += 1
            else:
                self.wait_move(res["move_id"], dur + 15.0)

    def go_home(self) -> dict | None:
        """Stop, wait for rest, move to the pretension's pose, settle; the final status."""
        if not self.check():
            return None
        self.call("stop")
        end = time.monotonic() + 15.0
        while time.monotonic() < end:
            st = self.status()
            if not st["move"]["active"] and st["state"] == "READY":
                break
            if not self.check():
                return None
            time.sleep(STATUS_PERIOD_S)
        h = self.home
        res = self.move({"roll_rad": h["roll_rad"], "pitch_rad": h["pitch_rad"], "yaw_rad": h["yaw_rad"],
                         "lift_m": h["lift_m"], "speed": 0.5})
        if res is None:
            self.problems.append("the move home was refused")
            return None
        if self.wait_move(res["move_id"], float(res["duration_s"]) + 15.0) is None:
            self.problems.append("the move home did not end")
            return None
        time.sleep(SETTLE_S)
        return self.status()

    # ------------------------------------------------------------------ main
    def run(self) -> None:
        """The procedure; its figures accumulate in self (build_report works at any point)."""
        self.start_daemon()
        self.t0 = time.monotonic()
        self.sample_rss(force=True)
        self.rss_start = self.rss[-1][1] if self.rss else None
        info = self.call("info")
        self.limits = info["limits"]
        self.pretension_n = float(info["pretension_n"])
        self.rate_hz = info["rate_hz"]
        pt = self.call("pretension", timeout_s=60.0)
        st = self.status()
        self.home = dict(st["pose_planned"])
        self.home_measured0 = dict(st["pose_measured"])
        self.pretension = {"lift_m": pt.get("lift_m"), "tensions_n": pt.get("tensions_n"),
                           "iterations": pt.get("iterations")}
        self.t0 = time.monotonic()  # the soak proper starts here
        self.rss = []
        self.sample_rss(force=True)
        while True:
            self.run_moves()
            faulted = self.new_fault or (self.last_status or {}).get("state") == "FAULT"
            if not self.alive() or not faulted or self.args.stop_on_fault:
                break
            if not self.recover() or time.monotonic() >= self.t0 + self.duration_s:
                break
        self.final = self.go_home()
        self.sample_rss(force=True)

    def build_report(self) -> dict:
        report: dict = {"minutes": self.args.minutes, "seed": self.args.seed, "out": str(self.out),
                        "rate_hz": self.rate_hz, "pretension": self.pretension}
        final = self.final
        report["elapsed_s"] = time.monotonic() - self.t0 if self.t0 else 0.0
        st = self.last_status or {}
        cyc = st.get("cycle") or {}
        cycles = int(cyc.get("count") or 0)
        misses = int(cyc.get("misses_total") or 0)
        report["cycles"] = cycles
        report["misses_total"] = misses
        report["misses_per_10k"] = (misses / cycles * 1e4) if cycles else None
        report["lateness_p99_worst_s"] = self.worst_lateness_p99_s
        report["compute_p99_worst_s"] = self.worst_compute_p99_s
        report["compute_max_s"] = self.compute_max_s
        report["realtime"] = cyc.get("realtime")
        report["faults"] = [{k: f.get(k) for k in ("time_s", "class", "code", "cause", "cable", "drive", "postmortem")}
                            for f in self.faults]
        report["state_end"] = st.get("state")
        report.update(self.counts)
        report["recovery_notes"] = list(self.problems_soft)
        report["refusals"] = dict(self.refusals)
        # RSS
        after = [(t, v) for t, v in self.rss if t >= self.warmup_s]
        report["rss_mb"] = {
            "start": self.rss_start,
            "after_warmup": after[0][1] if after else None,
            "end": self.rss[-1][1] if self.rss else None,
            "max": max((v for _, v in self.rss), default=None),
            "warmup_s": self.warmup_s,
            "growth_after_warmup": (after[-1][1] - after[0][1]) if len(after) >= 2 else None,
            "growth_total": (self.rss[-1][1] - self.rss_start) if self.rss and self.rss_start else None,
            "slope_mb_per_h": slope_per_hour(after),
            "samples": len(self.rss),
            "bound_growth": self.args.max_rss_growth_mb,
            # (s since the start of the soak, MB), at most ~240 points: steps at faults are the
            # post-mortem writes' high-water mark (mlockall keeps freed pages resident), a slope a leak
            "series": [[round(t, 1), round(v, 3)] for t, v in self.rss[::max(1, len(self.rss) // 240)]],
        }
        report["fault_soak_times_s"] = [round(t, 1) for t in self.fault_wall_s]
        # drift
        if final is not None and final.get("pose_measured") and self.home is not None:
            pm, h = final["pose_measured"], self.home
            tm = final["tensions_measured_n"]
            report["drift"] = {
                "roll_deg": math.degrees(pm["roll_rad"] - h["roll_rad"]),
                "pitch_deg": math.degrees(pm["pitch_rad"] - h["pitch_rad"]),
                "yaw_deg": math.degrees(pm["yaw_rad"] - h["yaw_rad"]),
                "lift_mm": (pm["lift_m"] - h["lift_m"]) * 1e3,
                "tilt_vs_start_deg": math.degrees(math.hypot(pm["roll_rad"] - self.home_measured0["roll_rad"],
                                                             pm["pitch_rad"] - self.home_measured0["pitch_rad"])),
                "tensions_n": tm,
                "tension_max_dev_n": max(abs(t - self.pretension_n) for t in tm),
                "pretension_n": self.pretension_n,
            }
        else:
            report["drift"] = None
        return report


def verdict(report: dict, rc: int | None, problems: list[str]) -> list[str]:
    """The reasons the soak failed (empty: passed)."""
    why = list(problems)
    if report.get("faults"):
        f = report["faults"][0]
        why.append(f"{len(report['faults'])} fault(s); first: {f.get('code')} ({f.get('class')}): {f.get('cause')}")
    if rc not in (0, None):
        why.append(f"cdpsd exited {rc} after SIGTERM")
    g = (report.get("rss_mb") or {}).get("growth_after_warmup")
    bound = (report.get("rss_mb") or {}).get("bound_growth")
    if g is not None and bound is not None and g > bound:
        why.append(f"RSS grew {g:.1f} MB after the warm-up, above the bound {bound:g} MB (--max-rss-growth-mb)")
    if report.get("drift") is None and not why:
        why.append("no end-pose measurement")
    return why


def _ms(x):
    return None if x is None else x * 1e3


def _f(x, fmt: str, unit: str = "") -> str:
    return "n/a" if x is None else (format(x, fmt) + (f" {unit}" if unit else ""))


def table(report: dict) -> str:
    r = report
    rss = r.get("rss_mb") or {}
    d = r.get("drift") or {}
    rows = [
        ("duration", f"{_f(r.get('elapsed_s'), '.1f', 's')} (requested {r['minutes']:g} min, seed {r['seed']})"),
        ("control rate", _f(r.get("rate_hz"), "g", "Hz") + f", {r.get('realtime')}"),
        ("cycles run", _f(r.get("cycles"), "d")),
        ("deadline misses", f"{_f(r.get('misses_total'), 'd')} total, "
                            f"{_f(r.get('misses_per_10k'), '.2f')} per 10k cycles"),
        ("lateness p99 (worst window)", _f(_ms(r.get("lateness_p99_worst_s")), ".3f", "ms")),
        ("compute p99 / max", f"{_f(_ms(r.get('compute_p99_worst_s')), '.3f')} / "
                              f"{_f(_ms(r.get('compute_max_s')), '.3f')} ms"),
        ("faults", f"{len(r.get('faults') or [])}"
                   + (f" (first {r['faults'][0]['code']}: {r['faults'][0]['cause']}; "
                      f"{r.get('recoveries', 0)} recoveries by reset + pretension)" if r.get("faults") else "")),
        ("moves", f"{r.get('moves_accepted')} accepted ({r.get('arrived')} arrived, {r.get('stopped')} stopped), "
                  f"{r.get('retargets')} retargeted, {r.get('stops')} stops, {r.get('moves_refused')} refused"),
        ("refusals", ", ".join(f"{k}: {v}" for k, v in (r.get("refusals") or {}).items()) or "none"),
        ("RSS start / after warm-up / end", f"{_f(rss.get('start'), '.1f')} / {_f(rss.get('after_warmup'), '.1f')} / "
                                            f"{_f(rss.get('end'), '.1f')} MB (warm-up {rss.get('warmup_s', 0):.0f} s)"),
        ("RSS growth after warm-up", f"{_f(rss.get('growth_after_warmup'), '+.2f', 'MB')} "
                                     f"(bound {_f(rss.get('bound_growth'), 'g')} MB), "
                                     f"slope {_f(rss.get('slope_mb_per_h'), '+.2f', 'MB/h')}"),
        ("end-pose drift (vs home)", "n/a" if not d else
         f"roll {d['roll_deg']:+.4f} deg, pitch {d['pitch_deg']:+.4f} deg, yaw {d['yaw_deg']:+.4f} deg, "
         f"lift {d['lift_mm']:+.4f} mm"),
        ("end tensions", "n/a" if not d else
         " ".join(f"{t:.2f}" for t in d["tensions_n"])
         + f" N (max |T - {d['pretension_n']:g} N| = {d['tension_max_dev_n']:.2f} N)"),
        ("result", "PASS" if not r.get("failed") else "FAIL: " + "; ".join(r["failed"])),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tools/soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, required=True, help="soak duration (after pretension)")
    ap.add_argument("--rate", type=float, default=None, metavar="HZ",
                    help="control.rate of the daemon (default: config/joint.yaml)")
    ap.add_argument("--seed", type=int, default=1, help="random seed of the moves (default 1)")
    ap.add_argument("--json", action="store_true", help="print the report as JSON (stdout) instead of the table")
    ap.add_argument("--out", metavar="DIR", help="output directory (default out/soak-<stamp>)")
    ap.add_argument("--reach", type=float, default=0.85,
                    help="fraction of the tilt and yaw limits the random targets use (default 0.85)")
    ap.add_argument("--max-rss-growth-mb", type=float, default=DEFAULT_MAX_RSS_GROWTH_MB,
                    help=f"fail above this RSS growth after the warm-up (default {DEFAULT_MAX_RSS_GROWTH_MB:g} MB)")
    ap.add_argument("--miss-limit", type=int, default=None,
                    help="control.deadline_miss_limit of the daemon (default: config/joint.yaml); "
                         "in force with --strict-timing (desktop --sim timing counts misses without faulting)")
    ap.add_argument("--strict-timing", action="store_true",
                    help="run cdpsd --sim --sim-strict-timing: the configuration's (hardware) timing bounds")
    ap.add_argument("--stop-on-fault", action="store_true",
                    help="end the run at the first fault (default: reset, pretension again and go on; "
                         "the exit status is non-zero either way)")
    ap.add_argument("--inject", metavar="FAULT[:NODE]", help="(tests) inject a simulator fault during the run")
    ap.add_argument("--inject-at", type=float, default=0.5, help="(tests) ... at this fraction of the run")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.minutes > 0 or not math.isfinite(args.minutes):
        print(f"tools/soak: --minutes must be > 0, got {args.minutes}", file=sys.stderr)
        return 2
    if args.rate is not None and not (args.rate > 0 and math.isfinite(args.rate)):
        print(f"tools/soak: --rate must be > 0 Hz, got {args.rate}", file=sys.stderr)
        return 2
    if not 0 < args.reach <= 1:
        print(f"tools/soak: --reach must be in (0, 1], got {args.reach}", file=sys.stderr)
        return 2
    s = Soak(args)
    rc = None
    code = 0
    try:
        try:
            s.run()
        except RuntimeError as e:   # start-up
            s.problems.append(str(e))
            code = 2
        except (ClientError, OSError) as e:
            s.problems.append(f"API: {e}")
    except KeyboardInterrupt:
        s.problems.append("interrupted")
    finally:
        s.sample_rss(force=True)
        report = s.build_report()
        rc = s.stop_daemon()
        shutil.rmtree(s.rundir, ignore_errors=True)
    report["daemon_exit"] = rc
    failed = verdict(report, rc, s.problems)
    report["failed"] = failed
    if failed and code == 0:
        code = 1
    (s.out / "report.json").write_text(json.dumps(report, indent=2))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(table(report))
        print(f"(report: {s.out / 'report.json'}, daemon log: {s.out / 'cdpsd.log'})")
    return code


if __name__ == "__main__":
    sys.exit(main())
