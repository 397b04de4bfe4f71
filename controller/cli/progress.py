"""cdpsctl's running commentary: what enable/pretension/reset are doing while they run (a second
connection polls the daemon's status), and the text of ``cdpsctl info``."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from controller.cli.text import tensions_text
from controller.service.client import Client, ClientError

__all__ = ["call_with_progress", "info_text", "progress_line"]


def progress_line(st: dict, t_s: float) -> str:
    """One line of progress: time since the command started, state (and why), drives, tensions."""
    drives = st.get("drives") or []
    dtext = " ".join(f"{d.get('node_id')}:{d.get('cia402_state')}" for d in drives)
    reason = f" ({st['state_reason']})" if st.get("state_reason") else ""
    return (f"  {t_s:5.1f} s  {st.get('state')}{reason}" + (f"  drives {dtext}" if dtext else "")
            + f"  tensions {tensions_text(st.get('tensions_measured_n'))}")


def call_with_progress(c: Client, cmd: str, timeout_s: float, period_s: float = 0.25, out=None,
                       args: dict | None = None) -> Any:
    """``c.call(cmd)`` on a worker thread while this one prints a progress line whenever the
    daemon's state, reason or drive states change (and at least every 2 s). Returns the result
    or raises what the call raised."""
    import sys

    out = out or sys.stdout
    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["result"] = c.call(cmd, args or {}, timeout_s=timeout_s)
        except BaseException as e:  # handed to the caller's thread
            box["error"] = e

    th = threading.Thread(target=work, name=f"cdpsctl-{cmd}", daemon=True)
    t0 = time.monotonic()
    th.start()
    last_key, last_t = None, -math.inf
    watcher = Client(c.path, timeout_s=2.0)
    try:
        while th.is_alive():
            th.join(period_s)
            if not th.is_alive():
                break
            try:
                st = watcher.call("status")
            except ClientError:
                continue  # the command's own connection reports what went wrong
            key = (st.get("state"), st.get("state_reason"),
                   tuple(d.get("cia402_state") for d in st.get("drives") or []))
            now = time.monotonic()
            if key != last_key or now - last_t >= 2.0:
                print(progress_line(st, now - t0), file=out, flush=True)
                last_key, last_t = key, now
    finally:
        watcher.close()
    if "error" in box:
        raise box["error"]
    return box.get("result")


def info_text(info: dict, socket: str) -> str:
    """``cdpsctl info``: what the running daemon loaded (SI values shown in deg, mm, N)."""
    lim = info.get("limits") or {}
    d = math.degrees
    yaw, lift = lim.get("yaw_rad") or [None, None], lim.get("lift_m") or [None, None]
    bus = info.get("bus") or {}
    lines = [f"daemon       {info.get('daemon', 'cdpsd')} {info.get('version')} (API protocol {info.get('protocol')}), "
             f"pid {info.get('pid')}, mode {info.get('mode')}, socket {socket}",
             f"config       {info.get('config')} ({info.get('config_origin')})",
             f"rate         {info.get('rate_hz'):g} Hz" if isinstance(info.get("rate_hz"), (int, float))
             else f"rate         {info.get('rate_hz')}",
             f"bus          {bus.get('interface')} {bus.get('channel')}",
             f"cables       {', '.join(str(c) for c in info.get('cables') or [])}",
             f"nodes        {', '.join(str(n) for n in info.get('nodes') or [])}"]
    if isinstance(info.get("pretension_n"), (int, float)):
        lines.append(f"pretension   {info['pretension_n']:g} N")
    if lim:
        lines.append(f"limits       tilt <= {d(lim['max_tilt_rad']):g} deg, yaw {d(yaw[0]):g}..{d(yaw[1]):g} deg, "
                     f"lift {lift[0] * 1e3:g}..{lift[1] * 1e3:g} mm, tension "
                     f"{lim.get('tension_floor_n'):g}..{lim.get('tension_ceiling_n'):g} N")
    if isinstance(info.get("telemetry_ring_s"), (int, float)):
        lines.append(f"telemetry    ring {info['telemetry_ring_s']:g} s")
    return "\n".join(lines)
