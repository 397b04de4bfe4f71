"""cdps-insulation: the joint's insulation design check (charge simulation method).

    cdps-insulation [run] [--config F] [--thickness 5mm ...] [--line axial|radial]
                    [--distance 10mm] [--json] [--plot DIR] [--convergence]
    cdps-insulation validate [--json]

Exit codes: 0 ok (run: every thickness passes the air-strength check; validate: every case
within tolerance), 1 a check failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from controller.units import UnitError, parse_quantity

from .config import InsulationConfigError, check_geometry, load_insulation_config

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cdps-insulation", description=__doc__.split("\n")[0])
    from controller.version import add_version_option
    add_version_option(p, "cdps-insulation")
    sub = p.add_subparsers(dest="cmd")
    run = sub.add_parser("run", help="field along the evaluation line over the plate-thickness sweep")
    val = sub.add_parser("validate", help="analytic validation cases of the CSM solver")
    val.add_argument("--json", action="store_true", help="machine-readable output")
    for q in (p, run):
        q.add_argument("--config", type=Path, default=None, help="insulation YAML (default config/insulation.yaml)")
        q.add_argument("--thickness", action="append", default=None,
                       help="plate thickness with unit (repeatable; default: the config's sweep)")
        q.add_argument("--line", choices=("axial", "radial"), default=None, help="evaluation line")
        q.add_argument("--distance", default=None, help="evaluation distance from the plate, e.g. 10mm")
        q.add_argument("--json", action="store_true", help="machine-readable output")
        q.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write PNG plots to DIR")
        q.add_argument("--convergence", action="store_true",
                       help="also print a convergence table (spacing halved, factor changed)")
        q.add_argument("--profile", action="store_true", help="include the line profiles in --json")
    return p


def _err(msg: str) -> int:
    print(f"cdps-insulation: error: {msg}", file=sys.stderr)
    return 2


def _validate(args) -> int:
    from .validation import run_all

    results = run_all()
    ok = all(r["passed"] for r in results)
    if args.json:
        print(json.dumps({"passed": ok, "cases": results}, indent=2))
    else:
        for r in results:
            print(f"{'PASS' if r['passed'] else 'FAIL'}  {r['case']}: {r['quantity']}  "
                  f"rel. error {r['rel_error']:.2e} (tolerance {r['tolerance']:.0e})")
        print("all cases within tolerance" if ok else "SOME CASES FAILED")
    return 0 if ok else 1


def _run(args) -> int:
    from .analysis import convergence_table, sweep
    from .geometry import evaluation_line

    try:
        cfg = load_insulation_config(args.config)
        thick = cfg.sweep_thickness_m
        if args.thickness:
            thick = tuple(parse_quantity(t, "length") for t in args.thickness)
            for i, t in enumerate(thick):
                if not (0 < t <= 0.2):
                    return _err(f"--thickness {args.thickness[i]!r}: expected a length in (0, 200 mm]")
                check_geometry(cfg.geometry, t, "--thickness")
        ev = cfg.evaluation
        if args.line:
            ev = replace(ev, line=args.line)
        if args.distance is not None:
            d = parse_quantity(args.distance, "length")
            if not (0 < d <= 0.5):
                return _err(f"--distance {args.distance!r}: expected a length in (0, 500 mm]")
            ev = replace(ev, distance_m=d)
        cfg = replace(cfg, evaluation=ev)
    except UnitError as e:
        return _err(str(e))
    except InsulationConfigError as e:
        return _err(str(e))
    t0 = time.perf_counter()
    results, sols = sweep(cfg, thick)
    t_solve = time.perf_counter() - t0
    plots = []
    if args.plot is not None:
        from .plots import plot_field_map, plot_profiles

        try:
            args.plot.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            return _err(f"--plot {str(args.plot)!r}: cannot create directory ({e.strerror})")
        plots.append(str(plot_profiles(results, cfg.electrical.air_strength_rms_v_per_m,
                                       args.plot / "insulation_line.png")))
        for res, sol in zip(results, sols):
            t = res["thickness_m"]
            r, z, _, _ = evaluation_line(cfg.geometry, t, ev.line, ev.distance_m, ev.points,
                                         cfg.electrical.energized_platform)
            plots.append(str(plot_field_map(cfg, sol, t, (r, z),
                                            args.plot / f"insulation_map_{t * 1e3:g}mm.png")))
    conv = convergence_table(cfg, thick[-1]) if args.convergence else None
    elapsed = time.perf_counter() - t0
    ok = all(r["verdict"] == "pass" for r in results)
    if args.json:
        out_res = []
        for r in results:
            r = dict(r)
            if not args.profile:
                r.pop("profile")
            out_res.append(r)
        doc = {"voltage_interpretation": cfg.electrical.describe(), "results": out_res,
               "plots": plots, "runtime_s": elapsed, "solve_runtime_s": t_solve}
        if conv is not None:
            doc["convergence"] = conv
        print(json.dumps(doc, indent=2))
    else:
        print(f"voltage: {cfg.electrical.describe()}")
        print(f"line: {results[0]['line_description'] if results else ''}")
        for r in results:
            loc = r["max_location_m"]
            acc = r["accuracy"]
            print(f"plate {r['thickness_m'] * 1e3:5.1f} mm: max |E| {r['max_field_v_per_m'] / 1e6:.3f} kV/mm RMS "
                  f"at r={loc['r'] * 1e3:.1f} mm z={loc['z'] * 1e3:.1f} mm; spring at "
                  f"{r['spring_potential_rms_v'] / 1e3:.2f} kV; air {r['air_strength_rms_v_per_m'] / 1e6:g} kV/mm: "
                  f"{r['verdict'].upper()} (margin {r['margin_v_per_m'] / 1e6:+.3f} kV/mm, x{r['margin_ratio']:.2f}); "
                  f"BC error away from corners {acc['conductor_potential_rel_away_from_corners']:.1e}")
        if conv is not None:
            print("convergence (thickest plate): spacing_mm factor n_charges max_kV/mm spring_kV pot_err flux_err")
            for c in conv:
                print(f"  {c['spacing_m'] * 1e3:6.2f} {c['assignment_factor']:5.2f} {c['n_charges']:6d} "
                      f"{c['max_field_v_per_m'] / 1e6:8.4f} {c['spring_potential_v'] / 1e3:8.3f} "
                      f"{c['conductor_potential_rel_away']:.1e} {c['interface_flux_rel_away']:.1e}")
        for p in plots:
            print(f"wrote {p}")
        print(f"runtime {elapsed:.1f} s")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.cmd == "validate":
        return _validate(args)
    return _run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
