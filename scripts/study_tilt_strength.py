"""Yield against the light lost to tilt, over the strength of the allocator's tilt term.

    python scripts/study_tilt_strength.py                     # DESI Echidna 3 deg, 5 passes
    python scripts/study_tilt_strength.py --field-deg 0.5 --passes 3 --plot tilt_strength.png

One Poisson field allocated with no tilt term (``--tilt-weight none``), the paper's (1 - t^2)
(``quadratic``), and the survey-speed factor of the design's optics (``speed``) at each tilt
strength L of ``--strengths``.  Each row: the yield, the rms tilt, the mean S/N and survey-speed
losses of the allocated tilts (``echidna_sim.optics.allocation_light``: the design's optics,
focus and noise regime, no positioning), the yield x (1 - speed loss) and the allocation's wall
time.  ``--plot`` draws the yield against the speed loss.  The full field takes minutes a point.
"""

from __future__ import annotations

import argparse
import sys
import time

from allocator import AllocationConfig, MeritModel, run_allocation
from allocator.errors import InputError
from echidna_sim.optics.allocation_light import allocation_light
from echidna_sim.optics.speed import design_speed_table

DEFAULT_STRENGTHS = (0.0, 0.25, 0.5, 0.75, 1.0)


def merit_models(geometry: str, strengths) -> list[tuple[str, float | None, MeritModel]]:
    """(weight, strength L, merit) of every run: none, quadratic, then speed at each L.

    Parameters
    ----------
    geometry : str
        The design (name or TOML file) whose optics give the speed table.
    strengths : sequence of float
        The tilt strengths L of the ``speed`` weight.
    """
    table = design_speed_table(geometry, "study_tilt_strength")
    models = [("none", None, MeritModel()), ("quadratic", 1.0, MeritModel(tilt_weight="quadratic"))]
    for strength in strengths:
        merit = MeritModel(tilt_weight="speed", tilt_strength=strength, speed_table=table)
        models.append(("speed", strength, merit))
    return models


def study_row(config: AllocationConfig, weight: str, strength: float | None) -> dict:
    """Allocate ``config`` and return its row: yield and light (``allocation_light``), wall s.

    Parameters
    ----------
    config : AllocationConfig
        The allocation, its merit included.
    weight : str
        The tilt weight's name, for the row.
    strength : float or None
        The tilt strength L, for the row (None: no tilt term).
    """
    t0 = time.perf_counter()
    run = run_allocation(config)
    wall_s = time.perf_counter() - t0
    light = allocation_light(run)
    if light is None:
        raise InputError(f"design {config.geometry!r} has no optics: no light to study")
    return {
        "weight": weight,
        "strength": strength,
        "yield_pct": light["target_yield_pct"],
        "tilt_rms": light["tilt_rms"],
        "sn_loss_pct": light["mean_sn_loss_pct"],
        "speed_loss_pct": light["mean_speed_loss_pct"],
        "yield_times_speed_pct": light["yield_times_speed_pct"],
        "wall_s": wall_s,
    }


HEADER = (
    f"{'weight':<10}{'L':>6}{'yield %':>9}{'rms tilt':>10}{'S/N loss %':>12}"
    f"{'speed loss %':>14}{'yield x (1 - speed loss) %':>28}{'wall s':>9}"
)


def format_row(row: dict) -> str:
    """One printed row of ``study_row``'s dict."""
    strength = "-" if row["strength"] is None else f"{row['strength']:g}"
    return (
        f"{row['weight']:<10}{strength:>6}{row['yield_pct']:>9.2f}{row['tilt_rms']:>10.3f}"
        f"{row['sn_loss_pct']:>12.2f}{row['speed_loss_pct']:>14.2f}"
        f"{row['yield_times_speed_pct']:>28.2f}{row['wall_s']:>9.1f}"
    )


def plot_rows(rows: list[dict], path: str, title: str) -> None:
    """Yield % against speed loss %: the speed weight's curve over L, the quadratic and no-tilt
    points marked, every point labelled.

    Parameters
    ----------
    rows : list of dict
        ``study_row``'s rows.
    path : str
        The figure's file (PNG, PDF, ...: matplotlib's format by suffix).
    title : str
        The figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    speed = [r for r in rows if r["weight"] == "speed"]
    ax.plot([r["speed_loss_pct"] for r in speed], [r["yield_pct"] for r in speed], "o-",
            color="C0", label="speed factor, L = tilt strength")  # fmt: skip
    for r in speed:
        ax.annotate(f"L={r['strength']:g}", (r["speed_loss_pct"], r["yield_pct"]),
                    textcoords="offset points", xytext=(5, 5), fontsize=8)  # fmt: skip
    for weight, marker, colour, text in (("quadratic", "s", "C1", "(1 - t^2)"),
                                         ("none", "^", "C2", "no tilt term")):  # fmt: skip
        for r in (r for r in rows if r["weight"] == weight):
            ax.plot(r["speed_loss_pct"], r["yield_pct"], marker, color=colour, ms=8, label=text)
            ax.annotate(text, (r["speed_loss_pct"], r["yield_pct"]), textcoords="offset points",
                        xytext=(5, -12), fontsize=8)  # fmt: skip
    ax.set_xlabel("mean survey-speed loss (%)")
    ax.set_ylabel("target yield (%)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _strengths(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError("comma-separated numbers") from None
    if not values or any(not 0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError("numbers in [0, 1], comma-separated")
    return values


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--geometry", default="desi-echidna", help="design (default desi-echidna)")
    ap.add_argument("--field-deg", type=float, default=3.0, help="field side, deg (default 3)")
    ap.add_argument("--passes", type=int, default=5, help="passes (default 5)")
    ap.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    ap.add_argument(
        "--strengths",
        type=_strengths,
        default=DEFAULT_STRENGTHS,
        help="comma-separated tilt strengths L of the speed weight (default 0,0.25,0.5,0.75,1)",
    )
    ap.add_argument("--plot", help="write the yield against the speed loss to this figure")
    args = ap.parse_args(argv)
    title = f"{args.geometry} {args.field_deg:g} deg x {args.passes} passes, seed {args.seed}"
    print(f"{title}: Poisson targets")
    print(HEADER)
    rows = []
    for weight, strength, merit in merit_models(args.geometry, args.strengths):
        config = AllocationConfig(geometry=args.geometry, catalog="poisson",
                                  field_deg=args.field_deg, passes=args.passes, seed=args.seed,
                                  merit=merit)  # fmt: skip
        rows.append(study_row(config, weight, strength))
        print(format_row(rows[-1]), flush=True)
    if args.plot:
        plot_rows(rows, args.plot, title)
        print(f"figure written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
