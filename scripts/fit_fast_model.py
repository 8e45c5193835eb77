"""Refit the fast move model of a spine preset from MuJoCo runs and store it as data.

    python scripts/fit_fast_model.py --spine aesop [--zenith-deg 0] [--spines 127] [--seed 7]
        [--realism hardware]

Writes (or updates the fit at that zenith and for those preset values in)
``models/echidna_spine/fast/<preset>.json``; ``--axes 3`` fits the preset with a three-axis drive
as a variant beside the two-axis one.  The
fit measures every spine's step vectors at home and at two offsets on a MuJoCo field with the
preset's non-idealities (``echidna_sim.physics.fast_model.fit_from_mujoco``).  The seed used
here must differ from the seeds of the held-out MuJoCo runs the tests compare against.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import numpy as np

from echidna_sim.design import load_spine_preset
from echidna_sim.hardware.realism import LEVELS
from echidna_sim.physics.fast_model import FORMAT, fast_model_path, fit_from_mujoco, same_fit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spine", default="aesop")
    ap.add_argument("--zenith-deg", type=float, default=0.0)
    ap.add_argument("--spines", type=int, default=127, help="spines measured at home")
    ap.add_argument("--gradient-spines", type=int, default=19, help="of which moved off home")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--axes", type=int, choices=(2, 3), help="fit the preset with this drive")
    ap.add_argument("--realism", choices=LEVELS, help="realism level (default: the design's)")
    ap.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes of a rough fit (the same fit for any number)",
    )
    args = ap.parse_args()
    preset = load_spine_preset(args.spine)
    if args.realism is not None:
        preset = preset.replace("realism", level=args.realism)
    if args.axes is not None:
        preset = preset.replace("drive", axes=args.axes)
    fit = fit_from_mujoco(
        preset,
        args.spines,
        args.seed,
        args.zenith_deg,
        n_gradient=args.gradient_spines,
        workers=args.workers,
    )
    path = fast_model_path(preset.name)
    data = json.loads(path.read_text()) if path.is_file() else {"format": FORMAT, "fits": []}
    # the new fit replaces any the loader would take for it (a preset differing only in what
    # a fit does not depend on, such as the drift's rate, is the same physics)
    data["fits"] = [f for f in data["fits"] if not same_fit(f, fit)] + [fit]
    data["fits"].sort(
        key=lambda f: (
            f["zenith_deg"],
            f["preset"]["drive"]["axes"],
            f["preset"].get("realism", {}).get("level", "ideal"),
        )
    )
    data["refit_command"] = "python scripts/fit_fast_model.py --spine NAME --zenith-deg Z"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=1)
        fh.write("\n")
    os.chmod(tmp, 0o644)  # mkstemp makes it private
    os.replace(tmp, path)
    head = (f"{path}: fit at zenith {fit['zenith_deg']:g} deg from {fit['n_spines']} spines in "
            f"{fit['wall_s']:.0f} s; nominal step {fit['nominal_step_um']:.3f} um, ")  # fmt: skip
    if fit.get("model") == "rough":
        steps = np.linalg.norm(np.asarray(fit["step_vectors_um"]), axis=1)
        print(
            head + f"realism {preset.realism.level}: threshold "
            f"{fit['threshold_fraction']:.3f} of full drive, step median "
            f"{np.median(steps):.3f} um (5-95%: {np.percentile(steps, 5):.3f}-"
            f"{np.percentile(steps, 95):.3f}), burst jitter {fit['burst_jitter_um']:.3f} um per "
            f"cycle, contact events {fit['contact_events']}"
        )
        return
    print(
        head
        + f"log-gain sd {[round(float(v), 4) for v in np.sqrt(np.diag(fit['log_gain_cov']))]}, "
        f"angle sd {[round(v, 4) for v in fit['angle_sigma_rad']]} rad, "
        f"jitter {fit['jitter_um']:.2e} um, contact events {fit['contact_events']}"
    )


if __name__ == "__main__":
    main()
