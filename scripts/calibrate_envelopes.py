"""Envelope calibration study: the paper's error fractions and a finer grid, both schemes,
the fitted spread and twice it, two- and three-axis drives.

    python scripts/calibrate_envelopes.py [--geometry desi-echidna] [--field-deg 0.6]
        [--passes 3] [--out calibration-out]

Runs ``echidna-sim calibrate`` (``echidna_sim.collide.calibrate``) and prints its table: for
every e, the yield of an allocation with those envelopes, and over the passes of one permissive
allocation (e = 0.05) positioned with the fast model, the collisions the envelopes of e missed,
the collisions they forbade, and the safe pairs they forbade (conservatism); then the smallest
safe e with its 95% bound on the miss rate.  ``calibration.png`` is the trade-off plot.
"""

from __future__ import annotations

import argparse
import sys

from echidna_sim.cli import main as cli


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--geometry", default="desi-echidna")
    ap.add_argument("--catalog", default="poisson")
    ap.add_argument("--field-deg", type=float, default=0.6)
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--axes", default="2,3")
    ap.add_argument("--spread-scales", default="1,2")
    ap.add_argument("--out", default="calibration-out")
    args = ap.parse_args(argv)
    return cli(
        ["calibrate", "--geometry", args.geometry, "--catalog", args.catalog,
         "--field-deg", str(args.field_deg), "--passes", str(args.passes),
         "--seed", str(args.seed), "--error-fractions", "0.05,0.11,0.18,0.25,0.34,0.43",
         "--schemes", "golf,naive", "--spread-scales", args.spread_scales, "--axes", args.axes,
         "--out", args.out]
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
