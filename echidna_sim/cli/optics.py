"""The optics subcommands of ``echidna-sim``: ``losses`` (a whole allocation) and ``optics`` (a
table of tilts)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from allocator import InputError
from allocator.params import add_options, options_from
from echidna_sim.cli._common import add_command, check_out_dir

__all__ = ["add_losses_parser", "run_losses_command", "add_optics_parser", "run_optics_command"]


_LOSSES = ("optics", "focus", "noise")


def add_losses_parser(sub) -> None:
    from echidna_sim.optics.losses import LossesConfig

    s = add_command(
        sub,
        "losses",
        help="tilt, FRD and defocus losses of an allocation",
        description="Give every allocated fibre its tilt, FRD and defocus throughput, S/N and "
        "survey-speed loss.",
        examples=[
            "# the allocation and the positioning that the examples of `echidna-sim allocate` "
            "and `echidna-sim position` write",
            "echidna-sim losses --allocation demo-alloc --positioning demo-position "
            "--optics desi --out demo-losses",
            "echidna-sim losses --allocation demo-alloc --focus home --noise source "
            "--out demo-losses-home",
        ],
    )
    s.add_argument(
        "--allocation", required=True, help="an allocation folder (echidna-sim allocate)"
    )
    s.add_argument(
        "--positioning",
        help="a positioning folder of one of its passes: its final tips replace the requested ones",
    )
    add_options(s, LossesConfig, _LOSSES)
    s.add_argument(
        "--out", required=True, help="output folder (new, empty, or an earlier losses run's)"
    )
    s.set_defaults(func=run_losses_command)


def run_losses_command(args) -> int:
    from echidna_sim.optics.losses import LossesConfig, format_losses, run_losses, write_losses

    cfg = LossesConfig(
        allocation=args.allocation,
        positioning=args.positioning,
        **options_from(LossesConfig, args, _LOSSES),
    )
    out = check_out_dir(args.out, marker="losses.json")
    result = run_losses(cfg)
    write_losses(result, out)
    print(format_losses(result["report"]))
    return 0


def add_optics_parser(sub) -> None:
    s = add_command(
        sub,
        "optics",
        help="FRD and defocus throughput for a list of tilts",
        description="Print the FRD and defocus throughput, S/N and survey-speed loss of a list "
        "of spine tilts.",
        examples=[
            "echidna-sim optics --optics desi --tilt-deg 0,0.5,1,1.5",
            "echidna-sim optics --optics 4most --tilt-deg 0,1 --frd-sigma-deg 0.5 --json",
        ],
    )
    s.add_argument(
        "--optics",
        required=True,
        help="optics preset (desi, 4most), a design's name or a TOML file",
    )
    s.add_argument("--tilt-deg", required=True, help="comma-separated spine tilts, degrees")
    from echidna_sim.optics.losses import LossesConfig
    from echidna_sim.optics.preset import OpticsPreset

    overrides = ("frd_sigma_deg", "obstruction")
    add_options(s, OpticsPreset, overrides, defaults=dict.fromkeys(overrides))  # None: the preset's
    add_options(s, LossesConfig, ["focus"])  # for a field of n(t) = 4t(1-t^2) tilts
    s.add_argument("--json", action="store_true", help="print JSON instead of text")
    s.set_defaults(func=run_optics_command)


def _tilts(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError("--tilt-deg must be a comma-separated list of numbers") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise InputError("--tilt-deg must be a comma-separated list of finite numbers")
    if any(v < 0 for v in values):
        raise InputError("--tilt-deg: tilts must not be negative")
    return np.radians(values)


def run_optics_command(args) -> int:
    from echidna_sim.design import load_optics_preset
    from echidna_sim.optics.model import optics_table
    from echidna_sim.optics.preset import OpticsPreset

    preset = load_optics_preset(args.optics)
    theta = _tilts(args.tilt_deg)
    names = [n for n in ("frd_sigma_deg", "obstruction") if getattr(args, n) is not None]
    changes = options_from(OpticsPreset, args, names)
    if changes:
        preset = dataclasses.replace(preset, **changes)
    d = optics_table(preset, theta, args.focus)
    if args.json:
        print(json.dumps(d, indent=2, allow_nan=False))
        return 0
    o = d["optics"]
    print(
        f"optics {o['name']}: f/{o['focal_ratio']:g} beam, obstruction {o['obstruction']:g}, "
        f"f/{o['collimator_focal_ratio']:g} collimator, FRD sigma {o['frd_sigma_deg']:g} deg; "
        f'{o["core_diameter_um"]:g} um core, seeing {o["fwhm_arcsec"]:g}" (Moffat beta '
        f"{o['moffat_beta']:g}); spine {o['length_mm']:g} mm, reach {d['max_tilt_deg']:.3f} deg"
    )
    print(
        f"focus '{d['focus_mode']}': {d['focus_um']:.1f} um below the untilted surface "
        f"(field n(t) = 4t(1-t^2)); untilted FRD throughput {d['frd_throughput_untilted']:.5f}, "
        f"in-focus aperture throughput {d['aperture_throughput_in_focus']:.5f}"
    )
    print(
        f"{'tilt deg':>9}{'t':>7}{'FRD T':>10}{'defocus um':>12}{'defocus T':>11}"
        f"{'relative T':>12}{'S/N loss %':>12}{'speed loss %':>14}   ({d['noise_regime']})"
    )
    for r in d["tilts"]:
        print(
            f"{r['tilt_deg']:>9.3f}{r['tilt_fraction']:>7.3f}{r['frd_throughput']:>10.5f}"
            f"{r['defocus_um']:>12.1f}{r['defocus_throughput']:>11.5f}"
            f"{r['relative_throughput']:>12.5f}{100 * r['sn_loss']:>12.3f}"
            f"{100 * r['speed_loss']:>14.3f}"
        )
    return 0
