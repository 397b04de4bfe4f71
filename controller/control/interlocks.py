"""Safety interlocks: pure decisions on plain data (no I/O, no clocks).

- ``workspace_violation``: a pose against the workspace box (tilt, yaw, lift).
- ``check_move``: the one planned-move check, a generator over the samples of a move
  (workspace, tension window, condition number, sparser elastic stability in short steps);
  the refusal names the axis or cable, the value, the limit and the time along the move.
  ``check_planned_move`` runs it to its end over a list of samples.
- ``check_measured``: the per-cycle checks of measurements (tensions, following error, drive
  fault / EMCY / heartbeat / TPDO timeout, consecutive deadline misses, FK failure).
- ``OutputBounds`` / ``check_output``: the last line of defence on every setpoint.
- ``pretension_step``: one decision of the pretension procedure (lift + per-cable trims).

Units SI: m, rad, N, s. Cable indices are 0-3 (names from config for messages).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from controller.config_types import Config, LimitsConfig
from controller.model.joint import JointModel, rest_length_m, stretched_length_m
from controller.model.kinematics import FKError, Pose, cable_vectors, forward_kinematics, jacobian
from controller.model.statics import (
    PretensionError,
    Stability,
    auto_lift,
    check_tensions,
    elastic_equilibrium,
    solve_statics,
    stability,
    stability_steps,
)

__all__ = ["Violation", "workspace_violation", "check_sample", "check_move", "check_planned_move", "auto_lift_target",
           "MeasuredInput", "check_measured", "OutputBounds", "output_bounds", "check_output",
           "PretensionDecision", "pretension_step", "pretension_compliance", "SOFT_MODE_RATIO",
           "rest_length_compliance", "geometric_lengths", "rest_lengths",
           "estimate_pose", "stability_violation", "at_move_time"]

_AXES = ("roll", "pitch", "yaw", "lift")


class Violation(NamedTuple):
    """A refused move or a tripped interlock: fault/refusal code, message naming the quantity,
    value and limit; the cable index / drive node when there is one; the time along the move
    (s, planned-move check) when there is one."""

    code: str
    message: str
    cable: int = -1
    drive: int = -1
    value: float = math.nan
    limit: float = math.nan
    time_s: float = math.nan
    axis: str = ""              # a workspace violation: "tilt" | "yaw" | "lift" ("" not finite)


def _deg(x: float) -> str:
    return f"{math.degrees(x):.2f} deg"


# ----------------------------------------------------------------------------- workspace
def workspace_violation(pose: Sequence[float], limits: LimitsConfig) -> Violation | None:
    """The first workspace limit the pose breaks (tilt = hypot(roll, pitch), yaw, lift)."""
    roll, pitch, yaw, lift = pose
    if not all(math.isfinite(x) for x in pose):
        return Violation("workspace", f"pose {list(pose)!r} is not finite")
    tilt = math.hypot(roll, pitch)
    if tilt > limits.max_tilt_rad + 1e-12:
        return Violation("workspace", f"tilt {_deg(tilt)} exceeds limits.max_tilt {_deg(limits.max_tilt_rad)}",
                         value=tilt, limit=limits.max_tilt_rad, axis="tilt")
    if yaw < limits.yaw_min_rad - 1e-12:
        return Violation("workspace", f"yaw {_deg(yaw)} below limits.yaw min {_deg(limits.yaw_min_rad)}",
                         value=yaw, limit=limits.yaw_min_rad, axis="yaw")
    if yaw > limits.yaw_max_rad + 1e-12:
        return Violation("workspace", f"yaw {_deg(yaw)} above limits.yaw max {_deg(limits.yaw_max_rad)}",
                         value=yaw, limit=limits.yaw_max_rad, axis="yaw")
    if lift < limits.lift_min_m - 1e-12:
        return Violation("workspace",
                         f"lift {lift * 1e3:.2f} mm below limits.lift min {limits.lift_min_m * 1e3:.2f} mm",
                         value=lift, limit=limits.lift_min_m, axis="lift")
    if lift > limits.lift_max_m + 1e-12:
        return Violation("workspace",
                         f"lift {lift * 1e3:.2f} mm above limits.lift max {limits.lift_max_m * 1e3:.2f} mm",
                         value=lift, limit=limits.lift_max_m, axis="lift")
    return None


# Planned moves keep limits.planning_margin inside [tension_floor, tension_ceiling]: the measured
# interlock trips at the limits themselves, and measured tensions differ from planned ones by the
# torque resolution (1 per mille of 2.12 N*m at a 10 mm drum = 0.21 N), friction and tracking (up
# to 0.65 N seen in tests/test_fuzz_moves.py).


def _tension_violation(model: JointModel, pose: Pose, limits: LimitsConfig, names: Sequence[str],
                       margin_n: float = 0.0):
    res = solve_statics(model, pose)
    v = check_tensions(res, limits.tension_floor_n, limits.tension_ceiling_n, limits.max_condition,
                       names=names, margin_n=margin_n)
    return (None if v.ok else Violation(v.code, v.reason, cable=v.cable, value=v.value, limit=v.limit)), res


def auto_lift_target(model: JointModel, roll: float, pitch: float, yaw: float,
                     pretension_n: float, limits: LimitsConfig) -> tuple[float | None, Violation | None]:
    """The lift keeping min tension = pretension at this attitude, or a Violation."""
    try:
        return auto_lift(model, roll, pitch, yaw, pretension_n, limits.lift_min_m, limits.lift_max_m), None
    except PretensionError as e:
        return None, Violation("auto_lift", f"auto-lift at roll {_deg(roll)}, pitch {_deg(pitch)}, "
                                            f"yaw {_deg(yaw)}: {e}")


def workspace_excess(pose: Sequence[float], limits: LimitsConfig) -> tuple[float, float, float]:
    """How far the pose is outside the workspace: (tilt rad, yaw rad, lift m), 0 inside (with
    workspace_violation's tolerance)."""
    roll, pitch, yaw, lift = pose
    tol = 1e-12
    return (max(0.0, math.hypot(roll, pitch) - limits.max_tilt_rad - tol),
            max(0.0, limits.yaw_min_rad - tol - yaw, yaw - limits.yaw_max_rad - tol),
            max(0.0, limits.lift_min_m - tol - lift, lift - limits.lift_max_m - tol))


_RETURN_TOL = 1e-12


def check_sample(model: JointModel, t_s: float, pose: Pose, limits: LimitsConfig,
                 names: Sequence[str], *, check_stability: bool = False,
                 returning: bool = False) -> Violation | None:
    """One sample of a planned move: workspace, condition, tension window and (optionally)
    elastic stability. The violation's message ends with the time along the move.
    ``returning``: the sample lies on a move's way back into the workspace (the workspace is
    not checked, the tension window is)."""
    v = None if returning else workspace_violation(pose, limits)
    if v is None:
        v, res = _tension_violation(model, pose, limits, names, limits.planning_margin_n)
        if v is None and check_stability:
            v = stability_violation(stability(model, pose, res.tensions_n))
    return at_move_time(v, t_s)


def stability_violation(st: Stability) -> Violation | None:
    """The violation of an unstable equilibrium (``statics.stability``'s verdict), or None."""
    if st.stable:
        return None
    return Violation("unstable", f"equilibrium unstable (stiffness eigenvalue {min(st.eigenvalues):.3g} <= 0)",
                     value=min(st.eigenvalues), limit=0.0)


def at_move_time(v: Violation | None, t_s: float) -> Violation | None:
    """A planned-move violation with the time along the move (s) in its message."""
    if v is not None:
        return v._replace(message=f"{v.message} at t={t_s:.3f} s of the move", time_s=t_s)
    return None


def check_move(model: JointModel, samples: Iterable[tuple[float, Pose]], end_s: float,
               limits: LimitsConfig, names: Sequence[str], stability_every_s: float | None):
    """Generator over the (t, pose) samples of a move ending at ``end_s`` (s); returns the
    first Violation (its message ends with the time along the move) or None.

    A move that starts outside the workspace (a joint pushed out while disabled, or left there
    for any reason) is its way back: while outside, no axis may get further out (tilt, yaw and
    lift excess never grow), and once inside it stays inside; the tension window holds
    throughout. A refusal then says what to do."""
    next_stab = 0.0
    excess = None                # the workspace excess of the last sample while returning
    for t, pose in samples:
        last = t >= end_s
        stab = stability_every_s is not None and (t >= next_stab or last)
        if stab:
            next_stab = t + stability_every_s
        returning = False
        ex = workspace_excess(pose, limits)
        if excess is None and t <= 0.0 and any(ex):
            excess = ex
        if excess:
            if not any(ex):
                excess = ()          # back inside: from here on the workspace is checked
            elif all(ex[i] <= excess[i] + _RETURN_TOL for i in range(3)):
                excess, returning = ex, True
            else:
                v = workspace_violation(pose, limits)
                return at_move_time(Violation(v.code, f"{v.message}: the joint is outside the workspace, "
                                              "only a move back toward it is accepted (e.g. toward home: "
                                              "`cdpsctl move --roll 0 --pitch 0 --yaw 0`)",
                                              value=v.value, limit=v.limit, axis=v.axis), t)
        v = check_sample(model, t, pose, limits, names, returning=returning)
        if v is None and stab:
            yield
            st = yield from stability_steps(model, pose)
            v = at_move_time(stability_violation(st), t)
        if v is not None:
            return v
        if last:
            return None
        yield
    return None


def check_planned_move(model: JointModel, samples: Sequence[tuple[float, Pose]],
                       limits: LimitsConfig, names: Sequence[str], *,
                       stability_every_s: float | None = None,
                       pause: Callable[[], None] | None = None) -> Violation | None:
    """``check_move`` over a list of samples (t, pose), run to its end. Returns the first
    violation, or None. ``pause`` (if given) is called between the steps."""
    if not samples:
        return None
    gen = check_move(model, samples, samples[-1][0], limits, names, stability_every_s)
    while True:
        try:
            next(gen)
        except StopIteration as e:
            return e.value
        if pause is not None:
            pause()


# ----------------------------------------------------------------------------- elastic cords
def geometric_lengths(rest_m: Sequence[float], tension_n: Sequence[float],
                      ea_n: Sequence[float]) -> tuple[float, float, float, float]:
    """L = L0 (1 + T/EA) per cable (m); negative tensions count as 0."""
    return tuple(stretched_length_m(rest_m[i], tension_n[i], ea_n[i]) for i in range(4))  # type: ignore[return-value]


def rest_lengths(length_m: Sequence[float], tension_n: Sequence[float],
                 ea_n: Sequence[float]) -> tuple[float, float, float, float]:
    """L0 = L / (1 + T/EA) per cable (m)."""
    return tuple(rest_length_m(length_m[i], tension_n[i], ea_n[i]) for i in range(4))  # type: ignore[return-value]


def estimate_pose(model: JointModel, lengths_m: Sequence[float], guess: Pose | None):
    """(pose, residual_m) by forward kinematics with a warm start, or (None, message)."""
    try:
        r = forward_kinematics(model.geo, lengths_m, guess, max_iter=12)
    except FKError as e:
        return None, str(e)
    return r.pose, r.residual_m


# ----------------------------------------------------------------------------- measured state
@dataclass(slots=True)
class MeasuredInput:
    """Per-cycle measurements given to ``check_measured`` (filled in place by the loop).

    enabled: drives are expected to follow setpoints and carry tension (tension and following
    checks apply); taut: the tension floor applies (after pretension). ``tension_run``: per
    cable, the consecutive samples so far below the floor (negative) or above the ceiling
    (positive), kept by ``check_measured`` (call it once per sample)."""

    tensions_n: list
    rest_m: list
    commanded_rest_m: list          # the setpoint the drives are following (m)
    drive_fault: list               # bool per drive
    emcy: list                      # str | None per drive: last EMCY not yet reported
    heartbeat_ok: list              # bool per drive
    missed_tpdo: list               # consecutive missed TPDOs per drive
    node_ids: list
    consecutive_misses: int = 0
    fk_error: str | None = None
    fk_residual_m: float = 0.0
    enabled: bool = False
    taut: bool = False
    resetting: bool = False         # a fault reset is in progress: drive health judged at its end
    tension_run: list = field(default_factory=lambda: [0] * 4)


def _drive_health(m: MeasuredInput, i: int, tpdo_timeout_cycles: int, names: Sequence[str]) -> list[Violation]:
    """Drive ``i``'s health violations: CiA 402 Fault, EMCY, heartbeat lost, TPDO timeout."""
    node = m.node_ids[i]
    who = f"drive {node} (cable {names[i]})"
    out = []
    if m.drive_fault[i]:
        out.append(Violation("drive_fault", f"{who} in CiA 402 Fault", cable=i, drive=node))
    if m.emcy[i]:
        out.append(Violation("emcy", f"{who} EMCY: {m.emcy[i]}", cable=i, drive=node))
    if not m.heartbeat_ok[i]:
        out.append(Violation("heartbeat_lost", f"{who} heartbeat lost", cable=i, drive=node))
    if m.missed_tpdo[i] >= tpdo_timeout_cycles:
        out.append(Violation("tpdo_timeout", f"{who} missed {m.missed_tpdo[i]} consecutive TPDOs (limit "
                             f"interlocks.tpdo_timeout_cycles {tpdo_timeout_cycles})",
                             cable=i, drive=node, value=m.missed_tpdo[i], limit=tpdo_timeout_cycles))
    return out


def reset_blockers(m: MeasuredInput, tpdo_timeout_cycles: int, names: Sequence[str]) -> list[str]:
    """Causes still present that would fault again at once if a reset completed now (the
    drive-health interlocks but EMCY, an event that a reset acknowledges)."""
    return [v.message for i in range(4) for v in _drive_health(m, i, tpdo_timeout_cycles, names)
            if v.code != "emcy"]


def _samples(n: int, needed: int) -> str:
    return f" for {n} consecutive samples (interlocks.tension_samples {needed} samples)" if needed > 1 else ""


def _add(out: list | None, v: Violation) -> list:
    """``out`` with ``v`` appended (a new list when None): check_measured's common case makes
    no list and no closure."""
    if out is None:
        out = []
    out.append(v)
    return out


def check_measured(m: MeasuredInput, limits: LimitsConfig, *, following_error_m: float,
                   tpdo_timeout_cycles: int, deadline_miss_limit: int, fk_residual_m: float,
                   names: Sequence[str], tension_samples: int = 1) -> list[Violation] | None:
    """Every measured-state interlock; None when all pass (the cheap common case). A measured
    tension outside [floor, ceiling] faults once it has been outside on ``tension_samples``
    consecutive samples (interlocks.tension_samples; NaN counts as outside), so a single
    noisy sample never trips it; ``m.tension_run`` carries the count between calls."""
    out: list[Violation] | None = None     # made only when something is violated
    for i in range(4):
        node = m.node_ids[i]
        # while a fault reset runs, drive health is judged at its end (reset_blockers)
        if not m.resetting and (m.drive_fault[i] or m.emcy[i] or not m.heartbeat_ok[i]
                                or m.missed_tpdo[i] >= tpdo_timeout_cycles):
            for v in _drive_health(m, i, tpdo_timeout_cycles, names):
                out = _add(out, v)
        if not m.enabled:
            m.tension_run[i] = 0
        else:
            t = m.tensions_n[i]
            run = m.tension_run[i]
            if m.taut and not t >= limits.tension_floor_n:
                run = run - 1 if run < 0 else -1
                if -run >= tension_samples:
                    out = _add(out, Violation("tension_low", f"cable {names[i]} measured tension {t:.2f} N below "
                                  f"limits.tension_floor {limits.tension_floor_n:.2f} N"
                                  f"{_samples(-run, tension_samples)}",
                                  cable=i, drive=node, value=t, limit=limits.tension_floor_n))
            elif not t <= limits.tension_ceiling_n:
                run = run + 1 if run > 0 else 1
                if run >= tension_samples:
                    out = _add(out, Violation("tension_high", f"cable {names[i]} measured tension {t:.2f} N above "
                                  f"limits.tension_ceiling {limits.tension_ceiling_n:.2f} N"
                                  f"{_samples(run, tension_samples)}",
                                  cable=i, drive=node, value=t, limit=limits.tension_ceiling_n))
            else:
                run = 0
            m.tension_run[i] = run
            fe = m.rest_m[i] - m.commanded_rest_m[i]
            if not abs(fe) <= following_error_m:
                out = _add(out, Violation("following_error", f"cable {names[i]} following error {fe * 1e3:.3f} mm "
                              f"beyond interlocks.following_error {following_error_m * 1e3:.3f} mm",
                              cable=i, drive=node, value=fe, limit=following_error_m))
    if deadline_miss_limit and m.consecutive_misses >= deadline_miss_limit:
        out = _add(out, Violation("deadline_misses", f"{m.consecutive_misses} consecutive deadline misses "
                      f"(limit control.deadline_miss_limit {deadline_miss_limit})",
                      value=m.consecutive_misses, limit=deadline_miss_limit))
    if m.enabled:
        if m.fk_error is not None:
            out = _add(out, Violation("fk_failed", f"forward kinematics failed: {m.fk_error}"))
        elif not m.fk_residual_m <= fk_residual_m:
            out = _add(out, Violation("fk_failed", f"forward kinematics residual {m.fk_residual_m * 1e3:.4f} mm "
                          f"above interlocks.fk_residual {fk_residual_m * 1e3:.4f} mm",
                          value=m.fk_residual_m, limit=fk_residual_m))
    return out


# ----------------------------------------------------------------------------- output check
class OutputBounds(NamedTuple):
    """Setpoint bounds derived from the workspace: rest length range (m), largest step per
    cycle (m), largest torque offset (N*m at the motor) per cable."""

    rest_min_m: tuple[float, ...]
    rest_max_m: tuple[float, ...]
    step_max_m: tuple[float, ...]
    torque_max_nm: tuple[float, ...]


def output_bounds(cfg: Config, model: JointModel, period_s: float, *, grid: int = 5,
                  trim_m: float | None = None) -> OutputBounds:
    """Sample the workspace box (tilt x azimuth x yaw x lift) for the range of geometric lengths
    and the largest cable speed sum_k |dL_i/dx_k| v_k; turn them into rest-length bounds with
    the tension window (floor/ceiling) and the pretension trim, and a per-cycle step bound
    (speed x period x 1.5 + the rest-length change of the full tension window over 0.1 s)."""
    lim, tr = cfg.limits, cfg.trajectory
    trim = cfg.interlocks.pretension_max_trim_m if trim_m is None else trim_m
    vmax = [a.velocity for a in tr.axes]
    lo, hi, sp = [math.inf] * 4, [-math.inf] * 4, [0.0] * 4
    for a in range(grid):
        tilt = lim.max_tilt_rad * a / (grid - 1)
        for b in range(8 if a else 1):
            az = 2 * math.pi * b / 8
            for c in range(grid):
                yaw = lim.yaw_min_rad + (lim.yaw_max_rad - lim.yaw_min_rad) * c / (grid - 1)
                for d in range(grid):
                    lift = lim.lift_min_m + (lim.lift_max_m - lim.lift_min_m) * d / (grid - 1)
                    pose = Pose(-tilt * math.sin(az), tilt * math.cos(az), yaw, lift)
                    L = cable_vectors(model.geo, pose).lengths
                    J = jacobian(model.geo, pose)
                    for i in range(4):
                        lo[i] = min(lo[i], L[i])
                        hi[i] = max(hi[i], L[i])
                        sp[i] = max(sp[i], sum(abs(J[i][k]) * vmax[k] for k in range(4)))
    ea = model.axial_rigidity_n
    margin = 1e-3  # the box is sampled; tilt between grid points can reach slightly further
    rmin = tuple(rest_length_m(lo[i], lim.tension_ceiling_n, ea[i]) - trim - margin for i in range(4))
    rmax = tuple(rest_length_m(hi[i], lim.tension_floor_n, ea[i]) + trim + margin for i in range(4))
    elastic = [hi[i] * (lim.tension_ceiling_n - lim.tension_floor_n) / ea[i] * period_s / 0.1
               for i in range(4)]
    step = tuple(1.5 * sp[i] * period_s + elastic[i] + 1e-6 for i in range(4))
    tq = tuple(lim.tension_ceiling_n * n.drum_radius_m / n.gear_ratio for n in cfg.drives.nodes)
    return OutputBounds(rmin, rmax, step, tq)


def check_output(rest_m: Sequence[float], prev_rest_m: Sequence[float] | None,
                 torque_nm: Sequence[float], b: OutputBounds, names: Sequence[str]) -> Violation | None:
    """None when the setpoint may leave the process; else the violation (the caller holds the
    last safe setpoint and faults). ``prev_rest_m`` None: no step check (first setpoint)."""
    for i in range(4):
        x = rest_m[i]
        if not b.rest_min_m[i] <= x <= b.rest_max_m[i]:
            return Violation("output_check", f"cable {names[i]} rest-length setpoint {x * 1e3:.3f} mm "
                             f"outside the workspace range [{b.rest_min_m[i] * 1e3:.3f}, "
                             f"{b.rest_max_m[i] * 1e3:.3f}] mm", cable=i, value=x)
        if prev_rest_m is not None:
            d = x - prev_rest_m[i]
            if not abs(d) <= b.step_max_m[i]:
                return Violation("output_check", f"cable {names[i]} setpoint step {d * 1e6:.1f} um "
                                 f"exceeds {b.step_max_m[i] * 1e6:.1f} um per cycle (velocity limit)",
                                 cable=i, value=d, limit=b.step_max_m[i])
        tq = torque_nm[i]
        if not -1e-9 <= tq <= b.torque_max_nm[i]:
            return Violation("output_check", f"cable {names[i]} torque offset {tq:.4f} N*m outside "
                             f"[0, {b.torque_max_nm[i]:.4f}] N*m (tension ceiling)",
                             cable=i, value=tq, limit=b.torque_max_nm[i])
    return None


# ----------------------------------------------------------------------------- pretension
class PretensionDecision(NamedTuple):
    """done: all within tolerance; failed: a Violation naming the cable; else the new trims (m,
    added to the commanded rest lengths) and the new lift (m) to apply before measuring again."""

    done: bool
    failed: Violation | None
    trims_m: tuple[float, ...]
    lift_m: float


def rest_length_compliance(model: JointModel, pose: Pose, *, h_m: float = 1e-6):
    """C = (dT/dL0)^-1 (m/N, 4x4 rows) at the elastic equilibrium holding ``pose``: the
    rest-length changes that produce unit tension changes. Tilt has negative geometric
    stiffness, so lengthening one cable can *raise* its own tension; the pretension procedure
    therefore steps with C, never cable by cable."""
    import numpy as np

    res = solve_statics(model, pose)
    ea = model.axial_rigidity_n
    L0 = [rest_length_m(res.lengths_m[i], res.tensions_n[i], ea[i]) for i in range(4)]
    S = np.zeros((4, 4))
    for j in range(4):
        a, b = list(L0), list(L0)
        a[j] += h_m
        b[j] -= h_m
        ta = elastic_equilibrium(model, a, pose, tol=1e-11)[1]
        tb = elastic_equilibrium(model, b, pose, tol=1e-11)[1]
        for i in range(4):
            S[i, j] = (ta[i] - tb[i]) / (2.0 * h_m)
    return tuple(tuple(float(x) for x in row) for row in np.linalg.inv(S))


SOFT_MODE_RATIO = 0.25
"""A rest-length pattern whose tension stiffness is below this share of the stiffest one is left
alone by the pretension: at home that is the yaw-like pattern (+ - - + on cables 1..4, ~7x
softer), which the platform absorbs by turning; a drum-reading difference along it is hole
friction or reading bias, and "correcting" it turned the platform by most of a degree."""


def pretension_compliance(model: JointModel, pose: Pose, soft_ratio: float = SOFT_MODE_RATIO):
    """(C, P): the rest-length compliance at ``pose`` without its soft modes (m/N, 4x4 rows), and
    the projector P onto the tension patterns C corrects (the pretension judges P (T - target))."""
    import numpy as np

    S = np.linalg.inv(np.array(rest_length_compliance(model, pose)))
    U, sv, Vt = np.linalg.svd(S)
    keep = sv >= soft_ratio * sv.max()
    C = (Vt.T[:, keep] / sv[keep]) @ U[:, keep].T
    P = U[:, keep] @ U[:, keep].T
    return (tuple(tuple(float(x) for x in row) for row in C), tuple(tuple(float(x) for x in row) for row in P))


def pretension_step(tensions_n: Sequence[float], target_n: float, tol_n: float,
                    trims_m: Sequence[float], lift_m: float, *, compliance_m_per_n,
                    dlength_dlift: Sequence[float], max_trim_m: float, lift_min_m: float,
                    lift_max_m: float, elapsed_s: float, timeout_s: float,
                    names: Sequence[str], gain: float = 0.7, correctable=None) -> PretensionDecision:
    """One iteration of the pretension procedure at home.

    The rest lengths are corrected by gain * C (target - T) (C: ``rest_length_compliance``);
    the common part of the corrections is taken by the lift (dL_i/dlift), the rest stays as
    per-cable trims. Fails naming the cable when a trim would exceed ``max_trim_m``, the lift
    would leave its range, or the time is up."""
    errs = [tensions_n[i] - target_n for i in range(4)]
    if correctable is not None:   # the part the trims and the lift can correct (pretension_compliance)
        Pm = correctable
        errs = [sum(Pm[i][k] * errs[k] for k in range(4)) for i in range(4)]
    worst = max(range(4), key=lambda i: abs(errs[i]))
    if all(abs(e) <= tol_n for e in errs):
        return PretensionDecision(True, None, tuple(trims_m), lift_m)
    if elapsed_s >= timeout_s:
        return PretensionDecision(False, Violation(
            "pretension", f"pretension failed: cable {names[worst]} at {tensions_n[worst]:.2f} N, "
            f"not within {tol_n:.2f} N of {target_n:.2f} N after {timeout_s:.1f} s "
            f"(interlocks.pretension_timeout)", cable=worst, value=tensions_n[worst], limit=target_n),
            tuple(trims_m), lift_m)
    C = compliance_m_per_n
    dl = [-gain * (C[i][0] * errs[0] + C[i][1] * errs[1] + C[i][2] * errs[2] + C[i][3] * errs[3])
          for i in range(4)]
    dlift = sum(dl) / sum(dlength_dlift)
    new_lift = lift_m + dlift
    if not lift_min_m <= new_lift <= lift_max_m:
        return PretensionDecision(False, Violation(
            "pretension", f"pretension failed: lift {new_lift * 1e3:.2f} mm needed outside limits.lift "
            f"[{lift_min_m * 1e3:.1f}, {lift_max_m * 1e3:.1f}] mm (cable {names[worst]} at "
            f"{tensions_n[worst]:.2f} N)", cable=worst, value=new_lift), tuple(trims_m), lift_m)
    new = [trims_m[i] + dl[i] - dlength_dlift[i] * dlift for i in range(4)]
    i = max(range(4), key=lambda c: abs(new[c]))
    if abs(new[i]) > max_trim_m:
        return PretensionDecision(False, Violation(
            "pretension", f"pretension failed: cable {names[i]} needs a trim of {new[i] * 1e3:.2f} mm, "
            f"beyond interlocks.pretension_max_trim {max_trim_m * 1e3:.2f} mm (measured "
            f"{tensions_n[i]:.2f} N, target {target_n:.2f} N)", cable=i, value=new[i], limit=max_trim_m),
            tuple(trims_m), lift_m)
    return PretensionDecision(False, None, tuple(new), new_lift)
