"""Reproduce the paper's tilt results (section 6, Figure 6) beside ours.

    python scripts/reproduce_tilt.py                       # DESI 3 x 3 deg, 4MOST 2.5 x 2.5 deg
    python scripts/reproduce_tilt.py --desi-field-deg 1.5 --no-4most --trials-per-sp 3e4  # quick

DESI Echidna, Poisson targets (as many as fibres x passes), 5 passes, allocated three ways: no
tilt term, the paper's (1 - t^2) weights acting on the merit a fibre holds ('dwell', our kept
reading) and the same weights also ranking a parked fibre's choice ('greedy'); 4MOST Echidna with
the weaker (1 - t^2 / 2) weights, LR and HR.  For each: the yield and its cost, mean / rms /
median tilt, the fit of n(t) = 4t(1 - t^2), the rms defocus, the S/N and survey-speed losses
(``echidna_sim.optics.losses``), and the figures ``tilt_desi.png`` and ``tilt_4most.png`` (tilt
histograms in units of the pitch with the cubic, as the paper's Figure 6).  Writes
``tilt_results.json`` and ``tilt_results.ecsv`` in --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from allocator import AllocationConfig, AnnealSettings, MeritModel, run_allocation
from allocator.outputs import write_allocation
from echidna_sim.design import load_optics_preset
from echidna_sim.optics.losses import LossesConfig, run_losses
from echidna_sim.optics.model import optics_table
from echidna_sim.optics.tilt_stats import CUBIC, cubic_pdf

PAPER = {
    "rms_tilt": 0.577,
    "mean_tilt": 0.533,
    "rms_tilt_deg": 1.38,
    "yield_cost_pct": 0.7,
    "rms_defocus_um": 30.0,
    "rms_defocus_over_max": 0.137,
    "sn_loss_pct": 3.2,
    "speed_loss_pct": 6.5,
    "4most_mean_tilt_deg": 1.4,
}

DESI_RUNS = [
    ("no tilt term", "none", "dwell"),
    ("(1 - t^2), dwell (kept)", "quadratic", "dwell"),
    ("(1 - t^2), greedy", "quadratic", "greedy"),
]


def allocate(geometry, field_deg, passes, seed, weight, reading, trials, folder):
    """Allocate into ``folder``, or reuse it when an earlier run had the same parameters."""
    key = {
        "geometry": geometry,
        "field_deg": field_deg,
        "passes": passes,
        "seed": seed,
        "tilt_weight": weight,
        "tilt_reading": reading,
        "trials_per_sp": trials,
    }
    key_file = folder / "reproduce_key.json"
    if key_file.is_file() and json.loads(key_file.read_text()).get("key") == key:
        return json.loads(key_file.read_text())["allocation"] | {"reused": True}
    cfg = AllocationConfig(
        geometry=geometry,
        catalog="poisson",
        field_deg=field_deg,
        passes=passes,
        seed=seed,
        anneal=AnnealSettings(trials_per_sp=trials, moves="paper"),
        merit=MeritModel(tilt_weight=weight, tilt_reading=reading),
    )
    t0 = time.perf_counter()
    run = run_allocation(cfg)
    write_allocation(run, folder)
    total = run.yields["total"]
    result = {
        "yield_pct": total["target_yield_pct"],
        "observations": total["observations_made"],
        "seconds": time.perf_counter() - t0,
    }
    key_file.write_text(json.dumps({"key": key, "allocation": result}, indent=2) + "\n")
    return result


def losses(folder, optics):
    res = run_losses(LossesConfig(allocation=str(folder), optics=optics))
    return res["table"], res["report"]


def _hist(ax, tilt_pitch, label, color, bins):
    h, e = np.histogram(tilt_pitch, bins=bins, range=(0, 1))
    width = e[1] - e[0]
    ax.stairs(h / (h.sum() * width), e, color=color, label=label)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--desi-field-deg", type=float, default=3.0)
    ap.add_argument("--fourmost-field-deg", type=float, default=2.5)
    ap.add_argument("--no-4most", action="store_true", help="skip the 4MOST runs")
    ap.add_argument("--trials-per-sp", type=float, default=1e5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="out/tilt")
    ap.add_argument(
        "--work",
        default="out/tilt/allocations",
        help="where the allocations are kept; a folder whose parameters match is reused",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = {"paper": PAPER, "parameters": vars(args), "desi": {}, "4most": {}}
    rows = []
    tmp = Path(args.work)
    tmp.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    tt = np.linspace(0, 1, 201)
    ax.plot(tt, cubic_pdf(tt), "k--", lw=1, label="n(t) = 4t(1 - t$^2$)")
    for (label, weight, reading), color in zip(DESI_RUNS, ("0.6", "C0", "C3"), strict=True):
        folder = Path(tmp) / f"desi-{weight}-{reading}"
        print(f"DESI Echidna {args.desi_field_deg} deg, {label} ...", flush=True)
        a = allocate(
            "desi-echidna",
            args.desi_field_deg,
            5,
            args.seed,
            weight,
            reading,
            args.trials_per_sp,
            folder,
        )
        table, rep = losses(folder, "desi")
        o = rep["summary"]["overall"]
        results["desi"][label] = {
            "allocation": a,
            "losses": o,
            "focus_um": rep["focus_um_by_pass"],
        }
        results["desi"][label]["noise_regimes"] = rep["noise_regimes"]
        rows.append(("desi", label, a["yield_pct"], o))
        # DESI Echidna: patrol radius = pitch, so t is also in pitches
        _hist(ax, np.asarray(table["TILT"]), f"{label}: rms {o['tilt_rms']:.3f}", color, 20)
    ax.set_xlabel("tilt (pitches = patrol radius)")
    ax.set_ylabel("n(t)")
    ax.set_title(f"DESI Echidna, Poisson, {args.desi_field_deg:g} deg, 5 passes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tilt_desi.png", dpi=120)
    plt.close(fig)
    if not args.no_4most:
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ax.plot(tt, cubic_pdf(tt), "k--", lw=1, label="n(t) = 4t(1 - t$^2$)")
        folder = Path(tmp) / "4most"
        print(f"4MOST Echidna {args.fourmost_field_deg} deg, (1 - t^2/2) ...", flush=True)
        a = allocate(
            "4most-echidna",
            args.fourmost_field_deg,
            6,
            args.seed,
            "half-quadratic",
            "dwell",
            args.trials_per_sp,
            folder,
        )
        table, rep = losses(folder, "4most")
        results["4most"] = {"allocation": a, "summary": rep["summary"]}
        for name, color in (("LR", "C0"), ("HR", "C3")):
            g = rep["summary"]["spine_type"].get(name)
            if not g or not g.get("fibres"):
                continue
            sel = np.asarray(table["SPINE_TYPE"]).astype(str) == name
            _hist(
                ax,
                np.asarray(table["TILT"])[sel],
                f"{name}: rms {g['tilt_rms']:.3f}, {g['tilt_deg_mean']:.2f} deg mean",
                color,
                20,
            )
            rows.append(("4most", name, a["yield_pct"], g))
        ax.set_xlabel("tilt (pitches = patrol radius)")
        ax.set_ylabel("n(t)")
        ax.set_title(f"4MOST Echidna, Poisson, {args.fourmost_field_deg:g} deg, (1 - t$^2$/2)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "tilt_4most.png", dpi=120)
        plt.close(fig)

    # the optics at the cubic's rms tilt, and its sensitivity to the FRD kernel
    desi = load_optics_preset("desi")
    sens = {}
    for sigma in (0.0, 0.3, 0.6, desi.frd_sigma_deg):
        p = dataclasses.replace(desi, frd_sigma_deg=sigma)
        d = optics_table(p, np.array([math.asin(CUBIC["rms"] * p.patrol_radius_mm / p.length_mm)]))
        sens[f"{sigma:g}"] = d["tilts"][0]
    results["optics_at_cubic_rms_tilt_vs_frd_sigma_deg"] = sens
    max_drop = 1e3 * desi.length_mm * (1 - math.cos(desi.max_tilt_rad))
    results["defocus_derivation"] = {
        "max_drop_um": max_drop,
        "rms_t2_of_cubic": CUBIC["rms_t2"],
        "rms_defocus_cubic_um": CUBIC["rms_t2"] * max_drop,
        "paper_factor": 0.137,
        "paper_factor_times_max_um": 0.137 * max_drop,
    }
    (out / "tilt_results.json").write_text(json.dumps(results, indent=2, allow_nan=False) + "\n")
    from astropy.table import Table

    t = Table(
        rows=[
            (
                s,
                lab,
                y,
                g["fibres"],
                g["tilt_mean"],
                g["tilt_rms"],
                g["tilt_median"],
                g["tilt_deg_rms"],
                g["rms_defocus_um"],
                100 * g["mean_sn_loss"],
                100 * g["mean_speed_loss"],
                g["cubic_fit"].get("chi2_per_dof", np.nan),
                g["cubic_fit"].get("k_fit", np.nan),
            )
            for s, lab, y, g in rows
        ],
        names=(
            "SURVEY",
            "RUN",
            "YIELD_PCT",
            "FIBRES",
            "TILT_MEAN",
            "TILT_RMS",
            "TILT_MEDIAN",
            "TILT_RMS_DEG",
            "RMS_DEFOCUS_UM",
            "SN_LOSS_PCT",
            "SPEED_LOSS_PCT",
            "CUBIC_CHI2_PER_DOF",
            "CUBIC_K_FIT",
        ),
    )
    t.write(out / "tilt_results.ecsv", format="ascii.ecsv", overwrite=True)
    print_report(results)
    return 0


def print_report(r) -> None:
    p = r["paper"]
    d = r["desi"]
    none = d.get("no tilt term")
    kept = d.get("(1 - t^2), dwell (kept)")
    print("\nDESI Echidna, Poisson              paper     ours")
    for label, run in d.items():
        o = run["losses"]
        print(
            f"  {label:<28} yield {run['allocation']['yield_pct']:.2f}%  mean {o['tilt_mean']:.3f}"
            f"  rms {o['tilt_rms']:.3f}  median {o['tilt_median']:.3f}  rms {o['tilt_deg_rms']:.2f}"
            f" deg  k = {o['cubic_fit']['k_fit']:.3f} +- {o['cubic_fit']['k_fit_error']:.3f}"
            f"  chi2/dof {o['cubic_fit']['chi2_per_dof']:.2f}"
        )
    if kept and none:
        o = kept["losses"]
        cost = none["allocation"]["yield_pct"] - kept["allocation"]["yield_pct"]
        dd = r["defocus_derivation"]
        lines = [
            ("rms tilt, (1 - t^2)", p["rms_tilt"], o["tilt_rms"], "{:.3f}"),
            ("mean tilt", p["mean_tilt"], o["tilt_mean"], "{:.3f}"),
            ("rms tilt, deg", p["rms_tilt_deg"], o["tilt_deg_rms"], "{:.3f}"),
            ("yield cost of the weights, %", p["yield_cost_pct"], cost, "{:.2f}"),
            ("rms defocus, um", p["rms_defocus_um"], o["rms_defocus_um"], "{:.1f}"),
            (
                "rms defocus / max drop",
                p["rms_defocus_over_max"],
                o["rms_defocus_um"] / dd["max_drop_um"],
                "{:.3f}",
            ),
            ("  (cubic, analytic)", p["rms_defocus_over_max"], dd["rms_t2_of_cubic"], "{:.3f}"),
            ("S/N loss, % (sky-limited)", p["sn_loss_pct"], 100 * o["mean_sn_loss"], "{:.2f}"),
            ("survey-speed loss, %", p["speed_loss_pct"], 100 * o["mean_speed_loss"], "{:.2f}"),
        ]
        for name, paper, ours, fmt in lines:
            print(f"  {name:<32} {paper:>8}  {fmt.format(ours):>8}")
        regimes = kept["noise_regimes"]
        print(
            "  S/N / speed loss in the other regimes: "
            + ", ".join(
                f"{k} {100 * v['mean_sn_loss']:.2f}/{100 * v['mean_speed_loss']:.2f}%"
                for k, v in regimes.items()
            )
        )
        print(
            f"  one fibre at the rms tilt: S/N loss {100 * o['sn_loss_at_rms_tilt']:.2f}% "
            f"(the paper: the mean loss equals it)"
        )
    if r["4most"]:
        print("4MOST Echidna, Poisson, (1 - t^2/2)")
        for name, g in r["4most"]["summary"]["spine_type"].items():
            print(
                f"  {name}: fibres {g['fibres']}, rms tilt {g['tilt_rms']:.3f}, mean "
                f"{g['tilt_deg_mean']:.2f} deg (paper ~1.4 deg), S/N loss "
                f"{100 * g['mean_sn_loss']:.2f}%"
            )
    print("S/N loss at the cubic's rms tilt vs the intrinsic FRD sigma (DESI optics):")
    for s, row in r["optics_at_cubic_rms_tilt_vs_frd_sigma_deg"].items():
        print(f"  sigma {s} deg: {100 * row['sn_loss']:.2f}% S/N, {100 * row['speed_loss']:.2f}%")


if __name__ == "__main__":
    sys.exit(main())
