"""cdpsctl's text output: SI values in, human units (deg, mm, N) out. No I/O here; the commands
print what these functions return.
"""

from __future__ import annotations

import math
import time
from typing import Any

from controller.units import pose_text as pose_units_text

_AXES = ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")

__all__ = ["pose_inline", "deg_text", "mm_text", "pose_text", "tensions_text", "fault_text", "format_status",
           "ik_text", "fk_text", "workspace_text", "move_text"]


def deg_text(x: Any) -> str:
    return "   n/a" if x is None else f"{math.degrees(x):8.3f}"


def mm_text(x: Any) -> str:
    return "   n/a" if x is None else f"{x * 1e3:8.3f}"


def pose_text(p: dict | None) -> str:
    if not p:
        return "n/a"
    return (f"roll {deg_text(p.get('roll_rad'))} deg  pitch {deg_text(p.get('pitch_rad'))} deg  "
            f"yaw {deg_text(p.get('yaw_rad'))} deg  lift {mm_text(p.get('lift_m'))} mm")


def pose_inline(p: dict | None) -> str:
    """A pose of the API (SI) for a sentence: ``roll 5.839 deg, pitch 0.000 deg, ... mm``."""
    if not p or any(p.get(k) is None for k in _AXES):
        return "an unknown pose"
    return pose_units_text([p[k] for k in _AXES], digits=3)


def tensions_text(t: list | None) -> str:
    if not t:
        return "n/a"
    return "  ".join("  n/a" if v is None else f"{v:7.2f}" for v in t) + "  N"


def fault_text(f: dict) -> str:
    where = []
    if f.get("cable"):
        where.append(f"cable {f['cable']}")
    if f.get("drive") is not None:
        where.append(f"drive {f['drive']}")
    wall = f.get("wall_time")
    if isinstance(wall, (int, float)):
        wall = time.strftime("%H:%M:%S", time.localtime(wall))
    t = f.get("time_s")
    head = f"{wall or ''} t={t:.3f}s" if isinstance(t, (int, float)) else f"{wall or ''}"
    pm = f"  post-mortem {f['postmortem']}" if f.get("postmortem") else ""
    return (f"{head.strip()}  {f.get('class', '?'):7s} {f.get('code', '')}: {f.get('cause', '')}"
            f"{(' (' + ', '.join(where) + ')') if where else ''}{pm}")


def _homed_line(h: dict) -> str:
    if not h:
        return "homed        ?"
    return f"homed        {'yes' if h.get('homed') else 'NO'}  ({h.get('how', '')})" + (
        "" if h.get("homed") or h.get("running") else "  -> `cdpsctl home --fixture` or `cdpsctl home`")


def move_text(mv: dict) -> str:
    """A move of the status: ``#4 active 1.20/3.70 s`` (time since it started / expected in
    all), ``#4 stopped after 2.75 s (3.70 s planned)``, ``#3 arrived after 0.71 s``."""
    el, dur = mv.get("elapsed_s") or 0.0, mv.get("duration_s") or 0.0
    if mv.get("active"):
        return f"#{mv.get('id')} active {el:.2f}/{dur:.2f} s"
    planned = mv.get("planned_s")
    tail = f" ({planned:.2f} s planned)" if isinstance(planned, (int, float)) and mv.get("result") != "arrived" else ""
    return f"#{mv.get('id')} {mv.get('result') or 'ended'} after {el:.2f} s{tail}"


def format_status(st: dict) -> str:
    """Human-readable status (SI values shown in deg, mm, N)."""
    lines = [f"state        {st.get('state')}" + (f"  ({st['state_reason']})" if st.get("state_reason") else ""),
             f"pretensioned {'yes' if st.get('pretensioned') else 'no'}",
             _homed_line(st.get("homing") or {}),
             f"pose planned  {pose_text(st.get('pose_planned'))}",
             f"pose measured {pose_text(st.get('pose_measured'))}",
             f"tensions planned  {tensions_text(st.get('tensions_planned_n'))}",
             f"tensions measured {tensions_text(st.get('tensions_measured_n'))}"]
    mv = st.get("move") or {}
    if mv.get("id"):
        lines.append("move         " + move_text(mv))
    drives = st.get("drives") or []
    if drives:
        lines.append("drives       " + "  ".join(
            f"{d.get('node_id')}:{d.get('cia402_state')}{'' if d.get('heartbeat_ok') else ' (no heartbeat)'}"
            for d in drives))
        bad = [f"{d.get('node_id')}: {d.get('missed_tpdo_total') or 0} missed TPDOs, "
               f"{d.get('garbage_frames') or 0} undecodable frames" for d in drives
               if d.get("missed_tpdo_total") or d.get("garbage_frames")]
        if bad:
            lines.append("bus          " + "; ".join(bad))
        off = [f"{d.get('node_id')}: no torque feed-forward" for d in drives if d.get("torque_ff") is False]
        if off:
            lines.append("drives note  " + "; ".join(off))
    pl = st.get("plausibility") or {}
    if pl.get("state") in ("ok", "warning", "fault"):
        ex = pl.get("excess_n") or []
        lines.append(f"plausibility {pl['state']}: measured - statics of the measured pose "
                     + " ".join("-" if x is None else f"{x:+.2f}" for x in ex) + " N"
                     + f" (warn {pl.get('warn_n'):g} N, fault {pl.get('fault_n'):g} N)"
                     + ("; calibration session open: warns only" if pl.get("calibrating") else ""))
    dr = pl.get("drift") or {}
    if dr.get("rest_s"):
        lines.append("drift        tension residual mean " + " ".join(f"{x:+.2f}" for x in dr.get("mean_n") or [])
                     + f" N over {dr['rest_s']:.0f} s at rest (bound {dr.get('bound_n'):g} N)"
                     + (f"; RECALIBRATE: {dr.get('reason')}" if dr.get("recalibrate") else ""))
    cy = st.get("cycle") or {}
    if cy:
        lat, comp = cy.get("lateness_p99_s"), cy.get("compute_p99_s")
        lines.append(f"cycle        {cy.get('rate_hz')} Hz, {cy.get('misses_total')} deadline misses so far"
                     + (f", p99 lateness {lat * 1e6:.0f} us" if isinstance(lat, (int, float)) else "")
                     + (f", p99 compute {comp * 1e6:.0f} us" if isinstance(comp, (int, float)) else "")
                     + (f"; realtime: {cy['realtime']}" if cy.get("realtime") else ""))
    faults = st.get("faults") or []
    af = st.get("active_fault")
    if af:
        lines.append("ACTIVE FAULT " + fault_text(af) + "   -> `cdpsctl reset`, then `cdpsctl pretension`")
    lines.append(f"faults       {len(faults)} in history" + ("" if not faults else f"; last: {fault_text(faults[-1])}"))
    return "\n".join(lines)


def ik_text(out: dict, cable_names: list[str], limits: Any) -> str:
    """The table of ``cdpsctl ik`` (``out``: its JSON object, SI)."""
    d = math.degrees
    lift = out["lift_m"]
    lines = [
        f"pose      roll {d(out['roll_rad']):8.3f} deg   pitch {d(out['pitch_rad']):8.3f} deg   "
        f"yaw {d(out['yaw_rad']):8.3f} deg   lift {lift*1e3:7.3f} mm ({out['lift_source']})",
        f"paper     theta_m {d(out['theta_m_rad']):8.3f} deg  theta_b {d(out['theta_b_rad']):8.3f} deg  "
        f"theta_r {d(out['theta_r_rad']):8.3f} deg  d2 {lift*1e3:7.3f} mm",
        f"spring    {out['spring_force_n']:8.3f} N (compression)   payload {out['payload_kg']:g} kg   "
        f"condition {out['condition']:.3g}",
        f"{'cable':>5} {'length mm':>10} {'rest mm':>10} {'tension N':>10} {'motor deg':>10} {'torque N*m':>11}"]
    for i in range(4):
        lines.append(f"{cable_names[i]:>5} {out['lengths_m'][i]*1e3:10.3f} {out['rest_lengths_m'][i]*1e3:10.3f} "
                     f"{out['tensions_n'][i]:10.3f} {d(out['motor_angles_rad'][i]):10.3f} "
                     f"{out['motor_torques_nm'][i]:11.4f}")
    lines.append(f"limits    tension [{limits.tension_floor_n:g}, {limits.tension_ceiling_n:g}] N, "
                 f"tilt <= {d(limits.max_tilt_rad):g} deg")
    lines.append("verdict   " + ("FEASIBLE" if out["feasible"] else "NOT FEASIBLE: " + "; ".join(out["reasons"])))
    return "\n".join(lines)


def fk_text(pose: Any, residual_m: float, iterations: int) -> str:
    """The line of ``cdpsctl fk``."""
    d = math.degrees
    return (f"roll {d(pose.roll_rad):.4f} deg  pitch {d(pose.pitch_rad):.4f} deg  "
            f"yaw {d(pose.yaw_rad):.4f} deg  lift {pose.lift_m*1e3:.4f} mm  "
            f"(residual {residual_m*1e9:.3g} nm, {iterations} iterations)")


def workspace_text(yaw_rad: float, lift_text: str, fraction: float, grid: int, counts: dict[str, int],
                   plot: str | None) -> str:
    """The summary of ``cdpsctl workspace``: feasible fraction and the count per reason."""
    lines = [f"workspace at yaw {math.degrees(yaw_rad):g} deg, {lift_text}: "
             f"{fraction*100:.1f} % of a {grid}x{grid} grid feasible"]
    lines += [f"  {k:24s} {v} points" for k, v in counts.items() if v]
    if plot:
        lines.append(f"plot written to {plot}")
    return "\n".join(lines)
