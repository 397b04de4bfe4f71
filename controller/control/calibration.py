"""Identification of the joint from its own static measurements (``cdpsctl calibrate``).

Pure functions: an excitation plan (static poses, each approached from both sides), the
measurement model and a least-squares fit with identifiability checks. SI units inside.

Measurement model at a settled sample j (docs/model.md frames):
  true rest length   u_ij = r_ij + o_i      r: the drive's reading (configured zero), o: zero offset
  pose, span tension x_j, T_ij = elastic equilibrium of the model with rest lengths u_j
  drum tension       t_ij = T_ij exp(s_ij mu beta_ij) + b_i
with s_ij = +1 when cable i was last wound in (the drum pulls through the hole), -1 when paid
out, beta_ij the wrap angle at the base hole between +Z and the span (capstan friction mu) and
b_i a tension-reading bias. Parameters: spring free length and rate, moving mass and its centre
of mass along the shaft, cable E*A (common or per cable), o_i, mu, b_i.

The fit (scipy.optimize.least_squares) reports sigma = sqrt(diag((J^T J)^-1) s^2) and the
correlation matrix; a parameter that the data cannot separate from another (|corr| above a
bound) or whose sigma is beyond its plausible range is held at its prior value, with the
reason, and the fit is repeated without it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from controller.model.friction import drum_from_span
from controller.model.friction import wrap_angles as _wrap_angles
from controller.model.joint import JointModel
from controller.model.kinematics import Pose, cable_vectors, jacobian
from controller.model.statics import auto_lift, elastic_equilibrium

__all__ = ["Sample", "ParamSpec", "FitParameter", "FitResult", "param_specs", "prior_values",
           "default_plan", "predict", "fit", "apply_values", "wrap_angles", "approach_signs",
           "anchor_misfit_m"]

ANCHORED = ("derived from the fixture homing's sample (the joint pinned at a known pose): the yaw-like "
            "combination of the four offsets, which no tension shows (the platform turns), is the one the "
            "span rest lengths there need (fitted E*A, measured tensions); sigma propagated")
CORRELATION_LIMIT = 0.99   # |corr| above this: the two cannot be separated by the poses (at 0.98 the centre
                           # of mass was held at -0.981 with the mass, which then took 8 sigma to make up for it)
_NO_EQUILIBRIUM_N = 1e3    # predicted tension where the model has no equilibrium (a wall for the fit)
_TOL = 1e-10              # least_squares x/f/g tolerances (1e-8 gave the same fit to 1e-3 sigma)
_DIFF_STEP = 1e-5         # forward-difference step of the Jacobian (scaled units)


@dataclass(frozen=True, slots=True)
class Sample:
    """One measurement: commanded pose (rad, m; the equilibrium's starting guess), the four
    rest lengths measured by the drives (m, configured zero), measured drum tensions (N),
    approach signs (+1 wound in, -1 paid out, 0 unknown) and whether the drums were turning
    (a sweep sample: the capstan slips on its bound and the motor's Coulomb friction acts)."""

    pose: tuple[float, float, float, float]
    rest_m: tuple[float, float, float, float]
    tensions_n: tuple[float, float, float, float]
    signs: tuple[int, int, int, int] = (0, 0, 0, 0)
    moving: bool = False

    def to_dict(self) -> dict:
        return {"pose": list(self.pose), "rest_m": list(self.rest_m),
                "tensions_n": list(self.tensions_n), "signs": list(self.signs), "moving": self.moving}

    @classmethod
    def from_dict(cls, d: dict) -> Sample:
        return cls(tuple(float(x) for x in d["pose"]), tuple(float(x) for x in d["rest_m"]),  # type: ignore[arg-type]
                   tuple(float(x) for x in d["tensions_n"]), tuple(int(x) for x in d.get("signs", (0,) * 4)),  # type: ignore[arg-type]
                   bool(d.get("moving", False)))


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """A parameter: name, unit (printed), scale (SI; the fit's step unit), the plausible
    half-range (SI; a sigma beyond it means unidentifiable), and a priority (higher: kept
    when two cannot be separated)."""

    name: str
    unit: str
    scale: float
    plausible: float
    priority: int


def param_specs(model: JointModel, *, per_cable_ea: bool = True) -> tuple[ParamSpec, ...]:
    """The parameters of ``model`` that the fit may estimate, in a fixed order."""
    ea0 = model.axial_rigidity_n[0]
    out = [ParamSpec("spring_free_length", "m", 1e-3, 0.02, 90),
           ParamSpec("spring_rate", "N/m", 0.02 * model.spring_rate_n_per_m, 0.5 * model.spring_rate_n_per_m, 80),
           ParamSpec("mass", "kg", 0.02, 0.5, 70),
           ParamSpec("com_along_shaft", "m", 2e-3, 0.05, 60)]
    if per_cable_ea:
        out += [ParamSpec(f"axial_rigidity_{i + 1}", "N", 0.05 * ea0, 0.8 * ea0, 50) for i in range(4)]
    else:
        out.append(ParamSpec("axial_rigidity", "N", 0.05 * ea0, 0.8 * ea0, 50))
    out += [ParamSpec(f"zero_offset_{i + 1}", "m", 1e-4, 3e-3, 85) for i in range(4)]
    out.append(ParamSpec("hole_friction", "1", 0.01, 0.5, 40))
    out.append(ParamSpec("drive_friction", "N", 0.1, 3.0, 35))
    out.append(ParamSpec("routing_length", "m", 5e-3, 0.5, 45))
    out += [ParamSpec(f"tension_bias_{i + 1}", "N", 0.1, 3.0, 10) for i in range(4)]
    return tuple(out)


def prior_values(model: JointModel, specs: Sequence[ParamSpec]) -> dict[str, float]:
    """The believed value of each parameter (SI): the configuration's; offsets, friction and
    biases are believed zero."""
    v: dict[str, float] = {}
    for s in specs:
        n = s.name
        if n == "spring_free_length":
            v[n] = model.free_length_m
        elif n == "spring_rate":
            v[n] = model.spring_rate_n_per_m
        elif n == "mass":
            v[n] = model.mass_kg
        elif n == "com_along_shaft":
            v[n] = model.com_along_shaft_m
        elif n == "axial_rigidity":
            v[n] = sum(model.axial_rigidity_n) / 4.0
        elif n.startswith("axial_rigidity_"):
            v[n] = model.axial_rigidity_n[int(n[-1]) - 1]
        else:
            v[n] = 0.0
    return v


def apply_values(model: JointModel, values: dict[str, float]) -> JointModel:
    """``model`` with the physical parameters of ``values`` (offsets, friction and biases are
    not part of the model; the caller applies them to the drives)."""
    ea = list(model.axial_rigidity_n)
    if values.get("axial_rigidity") is not None:
        ea = [values["axial_rigidity"]] * 4
    for i in range(4):
        ea[i] = values.get(f"axial_rigidity_{i + 1}", ea[i])
    return replace(model, free_length_m=values.get("spring_free_length", model.free_length_m),
                   spring_rate_n_per_m=values.get("spring_rate", model.spring_rate_n_per_m),
                   mass_kg=values.get("mass", model.mass_kg),
                   com_along_shaft_m=values.get("com_along_shaft", model.com_along_shaft_m),
                   axial_rigidity_n=tuple(ea))


def wrap_angles(model: JointModel, pose: Pose) -> list[float]:
    """Wrap angle (rad) at each base hole (controller.model.friction.wrap_angles)."""
    return _wrap_angles(model.geo, pose)


def approach_signs(rest_before_m: Sequence[float], rest_after_m: Sequence[float],
                   min_step_m: float = 2e-5) -> tuple[int, ...]:
    """+1 for a cable wound in on the way (rest length fell), -1 paid out, 0 not moved."""
    out = []
    for a, b in zip(rest_before_m, rest_after_m):
        d = b - a
        out.append(0 if abs(d) < min_step_m else (1 if d < 0 else -1))
    return tuple(out)


# ----------------------------------------------------------------------------- plan
def default_plan(model: JointModel, n_poses: int, *, pretension_n: float, lift_min_m: float,
                 lift_max_m: float, max_tilt_rad: float = math.radians(12.0),
                 max_yaw_rad: float = math.radians(25.0), approach_m: float = 0.004,
                 seed: int = 15, lift_offsets_m: Sequence[float] = (-0.010, 0.0, -0.005, 0.003),
                 lift_margin_m: float = 0.008) -> list[tuple[Pose, Pose, Pose]]:
    """``n_poses`` static poses over tilt, yaw and lift, each as (target, from-above,
    from-below): the joint is moved to target + approach lift, then to the target (every
    cable wound in), and later from target - approach lift (every cable paid out).

    Tilt azimuths are spread evenly, tilt and yaw over their ranges, the lift alternates below,
    at and above the believed auto-lift (spring rate and free length separate through it)."""
    rng = np.random.default_rng(seed)
    out = []
    tilts = (0.0, 0.5, 1.0)
    lifts = tuple(lift_offsets_m)
    for k in range(n_poses):
        az = 2.0 * math.pi * ((k * 0.618034) % 1.0)
        tilt = max_tilt_rad * tilts[k % 3]
        yaw = max_yaw_rad * float(rng.uniform(-1.0, 1.0)) if k % 4 else 0.0
        roll, pitch = -tilt * math.sin(az), tilt * math.cos(az)
        try:
            base = auto_lift(model, roll, pitch, yaw, pretension_n, lift_min_m, lift_max_m)
        except ValueError:
            continue
        # keep clear of the lift range's ends (the plant's low-lift equilibria are the least damped)
        lift = min(max(base + lifts[(k // 3) % len(lifts)], lift_min_m + lift_margin_m), lift_max_m - lift_margin_m)
        t = Pose(roll, pitch, yaw, lift)
        out.append((t, Pose(roll, pitch, yaw, lift + approach_m), Pose(roll, pitch, yaw, lift - approach_m)))
    return out


# ----------------------------------------------------------------------------- model
def predict(model: JointModel, values: dict[str, float], samples: Sequence[Sample],
            guesses: list | None = None, *, pretension_n: float = 0.0) -> np.ndarray:
    """Predicted drum tensions (N), shape (len(samples), 4). ``guesses``: per-sample starting
    poses, updated in place with the solutions (warm start). ``pretension_n``: the tension at
    which the encoders were zeroed (the routing's stretch there is inside the zero)."""
    m = apply_values(model, values)
    off = [values.get(f"zero_offset_{i + 1}", 0.0) for i in range(4)]
    bias = [values.get(f"tension_bias_{i + 1}", 0.0) for i in range(4)]
    mu = values.get("hole_friction", 0.0)
    fd = values.get("drive_friction", 0.0)
    lr = values.get("routing_length", 0.0)
    ea = m.axial_rigidity_n
    out = np.empty((len(samples), 4))
    for j, s in enumerate(samples):
        u = [s.rest_m[i] + off[i] for i in range(4)]
        g = guesses[j] if guesses is not None else Pose(*s.pose)
        k, T, pose, beta = (1.0,) * 4, (pretension_n,) * 4, g, (0.0,) * 4
        # the routing (drum to base hole) stretches too: its material moves into the span as
        # the drum tension k T rises above the zeroing tension (fixed point; the coupling is
        # the routing's share of the compliance, a few per cent, so three passes converge)
        for _pass in range(3 if lr else 1):
            ue = [u[i] + lr * (1.0 / (1.0 + pretension_n / ea[i]) - 1.0 / (1.0 + max(k[i] * T[i], 0.0) / ea[i]))
                  for i in range(4)] if lr else u
            try:
                pose, T, _n = elastic_equilibrium(m, ue, pose)
            except RuntimeError:
                try:
                    pose, T, _n = elastic_equilibrium(m, ue, Pose(*s.pose), max_iter=80)
                except RuntimeError:  # no equilibrium for these values: far from the data
                    T = None
                    break
            beta = wrap_angles(m, pose) if mu else (0.0,) * 4
            k = tuple(drum_from_span(1.0, s.signs[i], mu, beta[i]) for i in range(4))
        if T is None:
            out[j, :] = _NO_EQUILIBRIUM_N
            continue
        if guesses is not None:
            guesses[j] = pose
        for i in range(4):
            out[j, i] = drum_from_span(T[i], s.signs[i], mu, beta[i]) + bias[i] + (s.signs[i] * fd if s.moving else 0.0)
    return out


@dataclass(frozen=True, slots=True)
class FitParameter:
    name: str
    value: float
    unit: str
    sigma: float          # 1 sigma (SI); nan when fixed
    fixed: bool
    prior: float
    reason: str = ""      # why it was held fixed

    def to_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "unit": self.unit,
                "sigma": None if math.isnan(self.sigma) else self.sigma, "fixed": self.fixed,
                "prior": self.prior, "reason": self.reason}


@dataclass(frozen=True, slots=True)
class FitResult:
    parameters: tuple[FitParameter, ...]
    correlation: dict                       # {"names": [...], "matrix": [[...]]} of the free ones
    residual_before_n: np.ndarray           # (samples, 4) measured - predicted, prior values
    residual_after_n: np.ndarray
    rms_n: float                            # residual standard error s of the final fit
    held: tuple[tuple[str, str], ...] = field(default=())

    @property
    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    def summary(self) -> dict:
        def stats(r):
            return {"max": float(np.max(np.abs(r))) if r.size else 0.0,
                    "rms": float(np.sqrt(np.mean(r ** 2))) if r.size else 0.0}
        return {"parameters": [p.to_dict() for p in self.parameters],
                "correlation": self.correlation,
                "residual_before_n": stats(self.residual_before_n),
                "residual_after_n": stats(self.residual_after_n),
                "residual_per_sample_n": {"before": self.residual_before_n.round(4).tolist(),
                                          "after": self.residual_after_n.round(4).tolist()},
                "residual_std_n": self.rms_n}


def anchor_misfit_m(model: JointModel, values: dict[str, float], anchor: dict | None,
                    pretension_n: float = 0.0) -> np.ndarray:
    """The fixture homing's sample (``anchor``: {"pose", "rest_m", "tensions_n"}, SI; the
    joint pinned at that pose): the span rest length the model needs there minus the one the
    drives held (reading + zero offset, the routing's stretch as in :func:`predict`), m. Empty
    without an anchor."""
    if not anchor:
        return np.zeros(0)
    m = apply_values(model, values)
    ea = m.axial_rigidity_n
    lr = values.get("routing_length", 0.0)
    L = cable_vectors(m.geo, Pose(*anchor["pose"])).lengths
    out = np.empty(4)
    for i in range(4):
        t = max(float(anchor["tensions_n"][i]), 0.0)
        need = L[i] / (1.0 + t / ea[i])
        held = (anchor["rest_m"][i] + values.get(f"zero_offset_{i + 1}", 0.0)
                + lr * (1.0 / (1.0 + pretension_n / ea[i]) - 1.0 / (1.0 + t / ea[i])))
        out[i] = need - held
    return out


def anchored_offsets(model: JointModel, values: dict[str, float], anchor: dict,
                     pretension_n: float = 0.0) -> dict[str, float]:
    """``values`` with zero_offset_4 such that the yaw-like combination of the offsets,
    sum_i (dL_i/dyaw) o_i at the anchor's pose, is the one the fixture sample needs (the
    combination the tensions cannot see: the platform turns instead; the other three are fitted).
    From the fixture sample, the E*A and the routing of ``values``."""
    v = dict(values)
    bare = dict(v)
    for i in range(4):
        bare[f"zero_offset_{i + 1}"] = 0.0
    need = anchor_misfit_m(model, bare, anchor, pretension_n)       # the offsets meeting the anchor
    w = [row[2] for row in jacobian(model.geo, Pose(*anchor["pose"]))]
    have = sum(w[i] * v.get(f"zero_offset_{i + 1}", 0.0) for i in range(3))
    v["zero_offset_4"] = float((sum(w[i] * need[i] for i in range(4)) - have) / w[3])
    return v


def _solve(model, specs, free, fixed_vals, samples, meas, x0, pretension_n=0.0, anchor=None):
    from scipy.optimize import least_squares

    names = [specs[k].name for k in free]
    scale = np.array([specs[k].scale for k in free])
    base = np.array([fixed_vals[n] for n in names])
    guesses = [Pose(*s.pose) for s in samples]

    def values_of(x):
        v = dict(fixed_vals)
        v.update({n: float(b + xi * sc) for n, b, xi, sc in zip(names, base, x, scale)})
        return anchored_offsets(model, v, anchor, pretension_n) if anchor else v

    cache: dict = {}

    def residuals(v, g):
        return (meas - predict(model, v, samples, g, pretension_n=pretension_n)).ravel()

    def fun(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residuals(values_of(x), guesses)
        return cache[key]

    bound = np.array([specs[k].plausible / specs[k].scale for k in free])
    # tension biases and the drive friction enter the prediction linearly, outside the
    # equilibrium: their Jacobian columns are exact constants; the others by forward differences
    n_s = len(samples)
    n_a = 0
    lin = np.zeros((n_s * 4 + n_a, len(free)))
    moving = np.array([[s.signs[i] if s.moving else 0 for i in range(4)] for s in samples], dtype=float).ravel()
    structural = []
    for a, n in enumerate(names):
        if n.startswith("tension_bias_"):
            lin[int(n[-1]) - 1:n_s * 4:4, a] = -scale[a]
        elif n == "drive_friction":
            lin[:n_s * 4, a] = -scale[a] * moving
        else:
            structural.append(a)

    def jac(x):
        f0 = fun(x)
        J = lin.copy()
        for a in structural:
            h = _DIFF_STEP * max(1.0, abs(x[a]))
            if x[a] + h > bound[a]:
                h = -h
            xa = x.copy()
            xa[a] += h
            J[:, a] = (residuals(values_of(xa), guesses) - f0) / h
        return J

    x0 = np.clip(x0, -0.999 * bound, 0.999 * bound)
    r = least_squares(fun, x0, jac=jac, method="trf", bounds=(-bound, bound), x_scale=1.0,
                      xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=100 * (len(free) + 1))
    return r, values_of(r.x), scale, values_of


def fit(model: JointModel, samples: Sequence[Sample], *, specs: Sequence[ParamSpec] | None = None,
        hold: dict[str, str] | None = None, correlation_limit: float = CORRELATION_LIMIT,
        pretension_n: float = 0.0, known: dict[str, tuple[float, str]] | None = None,
        anchor: dict | None = None) -> FitResult:
    """Fit the parameters of ``specs`` (default: all of :func:`param_specs`) to ``samples``.
    ``hold``: names held at their prior from the start, with the reason. ``known``: measured
    inputs, name -> (value SI, where it comes from), held at that value. ``anchor``: the fixture
    homing's sample (:func:`anchor_misfit_m`): with it the zero offsets are tied to a known pose
    (a yaw-like pattern of them barely changes any tension: the platform turns instead).
    Parameters the data cannot separate are held too (the lower priority of a correlated pair),
    one at a time."""
    specs = tuple(specs) if specs is not None else param_specs(model)
    prior = prior_values(model, specs)
    held: dict[str, str] = dict(hold or {})
    for name, (value, source) in (known or {}).items():
        if name in prior:
            prior[name] = float(value)
            held[name] = f"a measured input ({source})"
    meas = np.array([s.tensions_n for s in samples], dtype=float)
    before = meas - predict(model, prior, samples, pretension_n=pretension_n)
    if anchor:
        held["zero_offset_4"] = ANCHORED
        prior = anchored_offsets(model, prior, anchor, pretension_n)
    if not any(s.signs[i] for s in samples for i in range(4)) and "hole_friction" not in held:
        held["hole_friction"] = "no sample was approached from a known side"
    if not any(s.moving for s in samples):
        held.setdefault("drive_friction", "no sample was taken with the drums turning")
    last: dict[str, float] = {}
    while True:
        free = [k for k, s in enumerate(specs) if s.name not in held]
        n_res = meas.size
        if not free or n_res <= len(free):
            for k in free:
                held.setdefault(specs[k].name, f"{n_res} residuals cannot fit {len(free)} parameters")
            vals, sig, corr_names, corr = dict(prior), {}, [], np.zeros((0, 0))
            after = meas - predict(model, vals, samples, pretension_n=pretension_n)
            s2 = float(np.mean(after ** 2))
            break
        # warm start from the previous round's solution (a round only holds one more parameter)
        x0 = np.array([(last.get(specs[k].name, prior[specs[k].name]) - prior[specs[k].name]) / specs[k].scale
                       for k in free])
        r, vals, scale, values_of = _solve(model, specs, free, prior, samples, meas, x0, pretension_n, anchor)
        last = vals
        J = r.jac
        dof = max(1, n_res - len(free))
        s2 = float(np.sum(r.fun ** 2) / dof)
        # covariance in the scaled coordinates, by SVD (a singular direction is not inverted)
        U, sv, Vt = np.linalg.svd(J, full_matrices=False)
        tiny = sv < sv.max() * 1e-9
        inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, sv) ** 2)
        cov = (Vt.T * inv) @ Vt * s2
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(sd, sd)
        corr = np.nan_to_num(corr)
        sig = {specs[k].name: float(sd[a] * scale[a]) for a, k in enumerate(free)}
        corr_names = [specs[k].name for k in free]
        # a singular direction: hold the lowest-priority parameter taking part in it
        if tiny.any():
            v = np.abs(Vt[np.argmax(tiny)])
            part = [free[a] for a in range(len(free)) if v[a] > 1e-3 * v.max()]
            k = min(part, key=lambda q: specs[q].priority)
            others = [specs[q].name for q in part if q != k]
            held[specs[k].name] = (f"correlation +-1 with {', '.join(others)}: the poses cannot separate them "
                                   "(singular direction of the Jacobian); held at its prior" if others else
                                   "the poses do not constrain it (singular direction of the Jacobian)")
            continue
        # an inseparable pair: hold the lower priority one
        a_idx, b_idx = np.triu_indices(len(free), 1)
        if a_idx.size:
            c = np.abs(corr[a_idx, b_idx])
            w = int(np.argmax(c))
            if c[w] > correlation_limit:
                ka, kb = free[a_idx[w]], free[b_idx[w]]
                lo, hi = (ka, kb) if specs[ka].priority < specs[kb].priority else (kb, ka)
                held[specs[lo].name] = (f"correlation {corr[a_idx[w], b_idx[w]]:+.3f} with {specs[hi].name}: "
                                        "the poses cannot separate them; held at its prior")
                continue
        # a parameter whose sigma exceeds its plausible range
        bad = [k for k in free if sig[specs[k].name] > specs[k].plausible]
        if bad:
            k = min(bad, key=lambda q: specs[q].priority)
            held[specs[k].name] = (f"sigma {sig[specs[k].name]:.3g} {specs[k].unit} beyond its plausible "
                                   f"range {specs[k].plausible:.3g} {specs[k].unit}")
            continue
        after = meas - predict(model, vals, samples, pretension_n=pretension_n)
        break
    if anchor and free and "zero_offset_4" in held and sig:
        # the derived offset's sigma: its gradient in the fitted parameters through the covariance
        x = r.x
        f0 = values_of(x)["zero_offset_4"]
        g = np.zeros(len(free))
        for a in range(len(free)):
            xa = x.copy()
            xa[a] += 1e-4
            g[a] = (values_of(xa)["zero_offset_4"] - f0) / 1e-4
        sig["zero_offset_4"] = float(math.sqrt(max(g @ cov @ g, 0.0)))
    derived = {n for n, why in held.items() if why == ANCHORED}
    params = tuple(FitParameter(s.name, float(vals[s.name]), s.unit,
                                math.nan if s.name in held and s.name not in derived else sig.get(s.name, math.nan),
                                s.name in held and s.name not in derived, float(prior[s.name]),
                                held.get(s.name, ""))
                   for s in specs)
    return FitResult(params, {"names": corr_names, "matrix": np.round(corr, 4).tolist()},
                     before, after, math.sqrt(s2), tuple(held.items()))
