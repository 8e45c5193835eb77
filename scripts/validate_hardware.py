"""The simulator at each realism level beside hardware: the figures of docs/validation.md's
table "Hardware, and the simulator before and after realism levels".

    python scripts/validate_hardware.py [--seeds 1 2 3 4 5 6 7 8] [--levels ideal hardware]
        [--designs fmos 4most-aesop despec-mohawk desi-echidna] [--field-cap-factor F]
        [--json-out FILE] [--golf KEY=VALUE ...] [--exposure-s S] [--zeniths Z ...]
        [--no-drive-figures] [--mujoco-spines N]

``--golf`` (golf's settings, e.g. ``golf_moves=2 error_fraction=0.15 calibration_cycles=0``)
and ``--exposure-s`` (the designs' metrology step) are for sensitivity studies; the defaults
are the designs'.  ``--mujoco-spines N`` runs instead each field's N central spines on MuJoCo
and on the fast model side by side (the shares at 60 s, within and lost).

Whole fields on the fast move model (fitted to MuJoCo at the same level), each seed a fresh
instrument (its failure population), allocation (Poisson targets) and metrology:

* FMOS (its design: gantry metrology, FMOS's failure rates), 7 iterations to 12 um as FMOS
  configured: the share of spines within 12 um as measured after 3 and 7 iterations, the spines
  lost (known dead, or not converged) at 0 and 60 deg zenith distance, the final rms on the
  plate (true positions: the residual distortion included), the reconfiguration time;
* 4MOST AESOP, 10 um: the share within 10 um as measured by the last exposure up to 60 s, the
  share golf had stopped as converged by then (``converged_by_60s_pct``: a later exposure's
  noise does not move a positioned fibre), the share whose tip is within 10 um in the
  metrology's frame at 60 s (``frame_within_at_60s_pct``: the true error plus the camera's
  static distortion, the positioning error without the exposure's noise), the time and the
  final rms;
* DESpec Mohawk, 10 um, as AESOP (its design stays at ``ideal``; ``--levels hardware`` shows
  why); DESI Echidna, 10 um, as AESOP on fields of the demo's size;

and on MuJoCo, one spine per design: the 10-cycle burst's repeatability at full drive and
near the threshold (and at full drive over 12 drawn spines), the step against the drive
amplitude (the threshold), the two axes' step ratio and the direction asymmetry over the fit's
spines, the fits' spread of steps, and the steps' drift over a day (MuJoCo and the fast
model); per field the share of driven spines golf gave up on, by fault.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys

import numpy as np

from allocator import AllocationConfig, AnnealSettings, InputError, run_allocation
from echidna_sim.artifacts import allocation_of
from echidna_sim.design import load_spine_preset
from echidna_sim.hardware.failures import on_hardware
from echidna_sim.physics.fast_model import load_fast_model
from echidna_sim.physics.golf import GolfSettings
from echidna_sim.physics.patch import at_seconds, measured_within, step_drift
from echidna_sim.physics.position import PositionConfig, run_position
from echidna_sim.physics.stepsize import burst_scatter, drive_response, threshold_fraction

FIELDS = {  # design: (field deg, tolerance um, iterations, zenith distances)
    "fmos": (0.5, 12.0, 7, (0.0, 60.0)),
    "4most-aesop": (0.6, 10.0, 12, (0.0, 60.0)),
    "despec-mohawk": (0.5, 10.0, 12, (0.0,)),
    "desi-echidna": (0.4, 10.0, 12, (0.0,)),  # the demo's design and field size
}


@functools.cache
def _allocated(design: str, seed: int, level: str):
    """The field's allocation (Poisson targets) and its hardware (failure population) at
    ``level``: the same for each zenith distance and backend it is positioned with, so made
    once (positioning only reads it)."""
    base = AllocationConfig(
        geometry=design,
        catalog="poisson",
        field_deg=FIELDS[design][0],
        passes=1,
        seed=seed,
        anneal=AnnealSettings(trials_per_sp=300),
    )
    cfg, hardware = on_hardware(base, level)
    run = run_allocation(cfg)
    return allocation_of(run, {"hardware": hardware} if hardware else None), hardware


def _zeniths(design: str, wanted) -> list[float]:
    """The design's zenith distances, only those in ``wanted`` (``--zeniths``) if given."""
    return [z for z in FIELDS[design][3] if wanted is None or z in wanted]


def field_run(design: str, seed: int, level: str, zenith: float, field_cap=None,
              golf_values=None, exposure_s: float | None = None, backend: str = "fast",
              spines: int | None = None) -> dict:  # fmt: skip
    _, tol, iterations, _ = FIELDS[design]
    alloc, hardware = _allocated(design, seed, level)
    boxed = {} if field_cap is None else {"field_cap_factor": field_cap}  # None: golf's own
    golf = GolfSettings(tolerance_um=tol, max_iterations=iterations, **boxed,
                        **(golf_values or {}))  # fmt: skip
    study = {} if exposure_s is None else {"exposure_s": exposure_s}
    pos = run_position(PositionConfig(allocation="(memory)", pass_number=1, seed=seed,
                                      backend=backend, spines=spines, zenith_deg=zenith,
                                      realism=level,
                                      golf=golf), fast_options=study,
                       allocation=alloc)  # fmt: skip
    r, sel = pos.result, pos.selection
    targets = sel.target_xy_mm - sel.pivot_xy_mm
    driven = sel.role == "allocated"
    n_all = len(sel.spine)
    err = np.hypot(*(r.true_xy_mm[-1] - targets).T)[driven] * 1e3
    conv = r.converged[driven]
    dead = int(np.sum(sel.role == "disabled"))
    kinds = [{f.split(":")[0] for f in fs} for fs, d in zip(r.faults, driven, strict=True) if d]
    at60 = at_seconds(r, targets, driven, tol, 60.0, pos.metrology)
    return {
        "spines": n_all,
        "allocated": int(driven.sum()),
        "known_dead": dead,
        "weak": len(hardware["failures"]["weak"]) if hardware else 0,
        "within_after_3_pct": 100 * measured_within(r, targets, driven, tol, 3),
        "within_after_7_pct": 100 * measured_within(r, targets, driven, tol, 7),
        "within_final_measured_pct": 100 * measured_within(r, targets, driven, tol, iterations),
        "not_converged_pct": 100 * float(np.mean(~conv)),
        "lost_pct": 100 * (dead + int(np.sum(~conv))) / n_all,
        "final_rms_um": float(np.sqrt(np.mean(err[conv] ** 2))),  # of the positioned fibres
        "final_rms_all_um": float(np.sqrt(np.mean(err**2))),
        "within_tol_true_pct": 100 * float(np.mean(err <= tol)),
        "instrument_s": r.instrument_s,
        "within_at_60s_pct": at60["within"],
        "frame_within_at_60s_pct": at60["frame"],
        "converged_by_60s_pct": at60["converged"],
        "iterations_median": float(np.median(r.iterations_used[driven])),
        **{
            f"fault_{k}_pct": 100 * float(np.mean([k in f for f in kinds]))
            for k in ("no_progress", "not_converged", "dead_axis")
        },  # fmt: skip
    }


def drive_figures(design: str, level: str) -> dict:
    preset = load_spine_preset(design).replace("realism", level=level)
    t = threshold_fraction(preset)
    fractions = [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2]
    out = {"threshold_fraction": t,
           "step_um_at_fraction": dict(zip(map(str, fractions),
                                           drive_response(preset, fractions).round(3).tolist(),
                                           strict=True)),
           "burst_cv_full_pct": 100 * burst_scatter(preset, 1.0, 10, 11, 0.03),
           "burst_cv_near_threshold_pct": 100 * burst_scatter(preset, min(t + 0.1, 0.95),
                                                              10, 11, 0.03)}  # fmt: skip
    spines = [100 * burst_scatter(preset, 1.0, 10, seed, 0.03) for seed in range(1, 13)]
    out["burst_cv_full_pct_12_spines_min_median_max"] = np.percentile(
        spines, [0, 50, 100]).round(2).tolist()  # fmt: skip
    if level != "ideal":
        for z in FIELDS[design][3]:  # the fit's spread of steps, direction by direction
            s = np.linalg.norm(np.asarray(load_fast_model(preset, z)["step_vectors_um"]), axis=1)
            out[f"fit_zd{z:g}"] = {
                "step_um_p5": round(float(np.percentile(s, 5)), 3),
                "spines_with_a_direction_under_2um_pct": round(
                    100 * float(np.mean(s.min(1) < 2)), 2
                ),
                "direction_median_um": np.median(s, axis=0).round(2).tolist(),
            }
        fit = load_fast_model(preset, 0.0)
        s = np.linalg.norm(np.asarray(fit["step_vectors_um"]), axis=1)  # [M, D]
        axes = s[:, 0::2] + s[:, 1::2]
        ratio = np.min(axes, axis=1) / np.max(axes, axis=1)
        asym = np.abs(s[:, 0::2] - s[:, 1::2]) / (0.5 * (s[:, 0::2] + s[:, 1::2]))
        out |= {"axis_ratio_p5_p50_p95": np.percentile(ratio, [5, 50, 95]).round(3).tolist(),
                "direction_asymmetry_median_pct": 100 * float(np.median(asym))}  # fmt: skip
        out["step_drift_per_day_pct_mujoco_fast"] = [
            round(100 * step_drift(preset, backend, n), 1)
            for backend, n in (("mujoco", 24), ("fast", 400))]  # fmt: skip
    return out


SIDE_KEYS = ("frame_within_at_60s_pct", "converged_by_60s_pct", "within_at_60s_pct",
             "within_final_measured_pct", "lost_pct")  # fmt: skip


def side_by_side(args, golf_values: dict) -> int:
    """The same fields' central spines positioned on MuJoCo and on the fast model (the same
    allocation, failure population, metrology and golf; the patch's own field time box)."""
    out = {}
    for level in args.levels:
        for design in args.designs:
            for z in _zeniths(design, args.zeniths):
                rows = {b: [field_run(design, s, level, z, args.field_cap_factor, golf_values,
                                      args.exposure_s, b, args.mujoco_spines)
                            for s in args.seeds] for b in ("mujoco", "fast")}  # fmt: skip
                agg = {b: {k: float(np.mean([r[k] for r in rows[b]])) for k in SIDE_KEYS}
                       for b in rows}  # fmt: skip
                out[f"{level} {design} zd {z:g} central {args.mujoco_spines}"] = agg
                print(f"{level:8} {design:12} zd {z:>4g}, {args.mujoco_spines} central spines, "
                      "MuJoCo / fast: " + ", ".join(
                          f"{k} {agg['mujoco'][k]:.4g} / {agg['fast'][k]:.4g}" for k in SIDE_KEYS),
                      flush=True)  # fmt: skip
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 9)))
    ap.add_argument("--levels", nargs="+", default=["ideal", "hardware"])
    ap.add_argument("--designs", nargs="+", choices=list(FIELDS), default=list(FIELDS))
    ap.add_argument(
        "--field-cap-factor",
        type=float,
        help="golf's field time box (default golf's; a large value: none)",
    )
    ap.add_argument("--golf", nargs="+", default=[], metavar="KEY=VALUE",
                    help="golf settings for a sensitivity study, e.g. golf_moves=2")  # fmt: skip
    ap.add_argument("--exposure-s", type=float,
                    help="the designs' metrology step for a sensitivity study (s)")  # fmt: skip
    ap.add_argument("--zeniths", type=float, nargs="+",
                    help="only these of the designs' zenith distances (deg)")  # fmt: skip
    ap.add_argument("--no-drive-figures", action="store_true",
                    help="skip the single-spine figures (a sensitivity study)")  # fmt: skip
    ap.add_argument("--mujoco-spines", type=int, metavar="N",
                    help="instead: each field's N central spines on MuJoCo and on the fast "
                    "model, side by side (the 60 s shares)")  # fmt: skip
    ap.add_argument("--json-out")
    args = ap.parse_args()
    golf_values = {}
    defaults = {f.name: f.default for f in dataclasses.fields(GolfSettings)}
    for item in args.golf:
        key, _, value = item.partition("=")
        kind = type(defaults.get(key))
        if not value or kind not in (int, float, str):
            ap.error(f"--golf {item}: expected KEY=VALUE with a golf setting as KEY")
        try:
            golf_values[key] = kind(value)
        except ValueError:
            ap.error(f"--golf {item}: {value!r} is not a {kind.__name__}")
    try:
        GolfSettings(**golf_values)
    except ValueError as exc:  # a parameter's range
        ap.error(f"--golf: {exc}")
    if args.exposure_s is not None and not args.exposure_s >= 0:
        ap.error(f"--exposure-s {args.exposure_s:g}: must be at least 0")
    if args.mujoco_spines is not None:
        if args.mujoco_spines < 1:
            ap.error(f"--mujoco-spines {args.mujoco_spines}: must be at least 1")
        sys.exit(side_by_side(args, golf_values))
    out = {}
    for level in args.levels:
        for design in args.designs:
            for z in _zeniths(design, args.zeniths):
                try:
                    rows = [field_run(design, s, level, z, args.field_cap_factor, golf_values,
                                      args.exposure_s) for s in args.seeds]  # fmt: skip
                except InputError as exc:  # no fast model at this level and zenith
                    print(f"{level:8} {design:12} zd {z:>4g}: not run ({exc})", flush=True)
                    continue
                agg = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
                out[f"{level} {design} zd {z:g}"] = agg
                print(f"{level:8} {design:12} zd {z:>4g}: " + ", ".join(
                    f"{k} {v:.4g}" for k, v in agg.items()), flush=True)  # fmt: skip
            if args.no_drive_figures:
                continue
            fig = drive_figures(design, level)
            out[f"{level} {design} drive"] = fig
            print(f"{level:8} {design:12} drive: {json.dumps(fig)}", flush=True)
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(out, fh, indent=1)
    sys.exit(0)


if __name__ == "__main__":
    main()
