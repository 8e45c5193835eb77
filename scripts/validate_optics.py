"""Validate the optics quadratures against Monte Carlo rays (they must agree within 0.5%).

    python scripts/validate_optics.py [--rays 4000000] [--seed 1]

For each optics preset, FRD throughput at tilts across the spine's reach (with the preset's
intrinsic FRD, and without it or the obstruction) and aperture throughput at defocus across the
reach's drop (centred and 10 um off centre): quadrature, Monte Carlo, their relative difference and
its significance in standard errors.  Ends with the worst relative difference.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from echidna_sim.design import load_optics_preset, optics_preset_names
from echidna_sim.optics.mc import mc_aperture_throughput, mc_frd_throughput
from echidna_sim.optics.model import OpticsModel


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=4_000_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    worst = 0.0
    for name in optics_preset_names():
        p = load_optics_preset(name)
        m = OpticsModel(p)
        print(
            f"{name}: f/{p.focal_ratio:g}, obstruction {p.obstruction:g}, f/"
            f"{p.collimator_focal_ratio:g}, sigma {p.frd_sigma_deg:g} deg, {args.rays} rays"
        )
        print(f"  {'quantity':<34}{'quadrature':>12}{'Monte Carlo':>13}{'rel diff':>11}{'z':>7}")
        cases = []
        for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
            th = frac * p.max_tilt_rad
            for sigma, eps, label in (
                (p.frd_sigma_rad, p.obstruction, "FRD"),
                (0.0, 0.0, "FRD, no kernel/obstruction"),
            ):
                q = float(m.frd(th, sigma_rad=sigma, obstruction=eps))
                mc, err = mc_frd_throughput(
                    th, p.focal_ratio, eps, p.collimator_focal_ratio, sigma, args.rays, rng
                )
                cases.append((f"{label} {math.degrees(th):.2f} deg", q, mc, err))
        top = float(m.drop_um(p.max_tilt_rad))
        for frac in (0.0, 0.33, 0.67, 1.0):
            for off in (0.0, 10.0):
                d = frac * top
                q = float(m.aperture(d, off))
                mc, err = mc_aperture_throughput(
                    d,
                    focal_ratio=p.focal_ratio,
                    obstruction=p.obstruction,
                    core_diameter_um=p.core_diameter_um,
                    seeing_fwhm_um=p.seeing_fwhm_um,
                    moffat_beta=p.moffat_beta,
                    offset_um=off,
                    n_rays=args.rays,
                    rng=rng,
                )
                cases.append((f"aperture {d:.0f} um defocus, {off:g} um off", q, mc, err))
        for label, q, mc, err in cases:
            rel = (q - mc) / mc
            z = (q - mc) / err if err > 0 else 0.0
            worst = max(worst, abs(rel))
            print(f"  {label:<34}{q:>12.5f}{mc:>13.5f}{100 * rel:>10.3f}%{z:>7.1f}")
    print(f"worst relative difference: {100 * worst:.3f}% (requirement: 0.5%)")
    return 0 if worst < 0.005 else 1


if __name__ == "__main__":
    sys.exit(main())
