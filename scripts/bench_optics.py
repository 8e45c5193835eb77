"""Benchmark the optics kernels: medians of repeated runs.

    python scripts/bench_optics.py [--allocation DIR]

Prints the FRD quadrature's time per tilt (with and without the intrinsic-FRD kernel), the
aperture quadrature's time per defocus (centred and off centre), the Monte Carlo's rays per second
(the validation's cost), and with --allocation the whole ``losses`` computation in fibres per
second.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from echidna_sim.design import load_optics_preset
from echidna_sim.optics.mc import mc_frd_throughput
from echidna_sim.optics.model import OpticsModel


def median_time(fn, repeats=7):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--allocation", help="an allocation folder for the losses benchmark")
    args = ap.parse_args(argv)
    p = load_optics_preset("desi")
    m = OpticsModel(p)
    th = np.radians(np.linspace(0, 2.38, 32))
    t = median_time(lambda: m.frd(th, sigma_rad=0.0))
    print(f"FRD, no intrinsic FRD (closed-form azimuth): {1e3 * t / th.size:.3f} ms per tilt")
    t = median_time(lambda: m.frd(th))
    print(f"FRD, sigma {p.frd_sigma_deg} deg (by parts): {1e3 * t / th.size:.3f} ms per tilt")
    d = np.linspace(0, 216, 64)
    t = median_time(lambda: m.aperture(d))
    print(f"aperture, centred: {1e3 * t / d.size:.3f} ms per defocus")
    t = median_time(lambda: m.aperture(d, offset_um=10.0))
    print(f"aperture, 10 um off centre: {1e3 * t / d.size:.3f} ms per defocus")
    rng = np.random.default_rng(0)
    n = 1_000_000
    t = median_time(
        lambda: mc_frd_throughput(
            0.024, p.focal_ratio, p.obstruction, p.collimator_focal_ratio, p.frd_sigma_rad, n, rng
        ),
        repeats=3,
    )
    print(f"Monte Carlo FRD rays: {n / t / 1e6:.2f} M rays/s")
    if args.allocation:
        from echidna_sim.optics.losses import LossesConfig, run_losses

        cfg = LossesConfig(allocation=args.allocation)
        res = run_losses(cfg)
        n_f = len(res["table"])
        t = median_time(lambda: run_losses(cfg), repeats=3)
        print(f"losses on {n_f} fibres: {t:.2f} s ({n_f / t:.0f} fibres/s, reading included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
