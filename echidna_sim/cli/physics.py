"""The physics subcommands of ``echidna-sim``: ``stepsize`` and ``position``."""

from __future__ import annotations

import json
import math

from allocator import InputError
from allocator.params import add_options, options_from
from echidna_sim.cli._common import add_command, check_out_dir

__all__ = ["add_stepsize_parser", "run_stepsize", "add_position_parser", "run_position_command"]


def _number(name: str, value, positive: bool = True, allow_zero: bool = False) -> float:
    ok = value is not None and math.isfinite(value)
    ok = ok and (value > 0 or (allow_zero and value == 0) or not positive)
    if not ok:
        kind = "a non-negative" if allow_zero else "a positive"
        raise InputError(f"--{name} must be {kind} number, got {value}")
    return float(value)


_OVERRIDES = {  # section of the spine preset -> the parameters stepsize may override
    "contact": ("friction", "preload_n", "timestep_s"),
    "drive": ("amplitude_um", "ramp_ms", "return_ms", "rate_hz"),
    "nonideal": ("zenith_deg",),
    "realism": ("level",),
}


def _override_classes():
    from echidna_sim.hardware.realism import RealismParams
    from echidna_sim.physics.spine_model import ContactParams, DriveParams, NonIdealParams

    return {"contact": ContactParams, "drive": DriveParams, "nonideal": NonIdealParams,
            "realism": RealismParams}  # fmt: skip


def add_stepsize_parser(sub) -> None:
    s = add_command(
        sub,
        "stepsize",
        help="measure one spine's stick-slip step in MuJoCo",
        description="Drive one spine with the stick-slip sawtooth in MuJoCo and print its step "
        "per cycle.",
        examples=[
            "echidna-sim stepsize --spine aesop",
            "echidna-sim stepsize --spine fmos --axis y --reverse --cycles 10 --json",
        ],
    )
    s.add_argument("--spine", required=True, help="spine preset (aesop, fmos), design or TOML file")
    for section, cls in _override_classes().items():
        names = _OVERRIDES[section]
        add_options(s, cls, names, defaults=dict.fromkeys(names))  # None: the spine's own
    s.add_argument("--axis", choices=("x", "y"), default="x", help="driven axis (default x)")
    s.add_argument("--reverse", action="store_true", help="play the waveform backwards")
    s.add_argument("--cycles", type=int, default=20, help="sawtooth cycles (default 20)")
    s.add_argument("--json", action="store_true", help="print JSON instead of text")
    s.set_defaults(func=run_stepsize)


def stepsize_preset(args):
    """The spine preset with the command line's overrides applied (validated)."""
    from echidna_sim.design import load_spine_preset

    preset = load_spine_preset(args.spine)
    given = {}
    for section, cls in _override_classes().items():
        names = [n for n in _OVERRIDES[section] if getattr(args, n) is not None]
        given[section] = options_from(cls, args, names)
    drive = given["drive"]
    if ("ramp_ms" in drive or "return_ms" in drive) and "rate_hz" not in drive:
        ramp = drive.get("ramp_ms", preset.drive.ramp_ms)
        ret = drive.get("return_ms", preset.drive.return_ms)
        if (ramp + ret) * 1e-3 * preset.drive.rate_hz > 1:
            drive["rate_hz"] = 1e3 / (ramp + ret)  # no dwell when the waveform outgrows it
    if drive.get("return_ms", preset.drive.return_ms) > drive.get("ramp_ms", preset.drive.ramp_ms):
        raise InputError(
            f"--return-ms ({drive.get('return_ms', preset.drive.return_ms)}) is slower than the "
            f"ramp ({drive.get('ramp_ms', preset.drive.ramp_ms)} ms); a sawtooth cannot return "
            "more slowly than it ramps"
        )
    for section, values in given.items():
        if values:
            preset = preset.replace(section, **values)
    return preset


def run_stepsize(args) -> int:
    from echidna_sim.physics.stepsize import measure_step

    if not 2 <= args.cycles <= 100000:
        raise InputError(f"--cycles must be from 2 to 100000, got {args.cycles}")
    preset = stepsize_preset(args)
    r = measure_step(preset, axis=args.axis, reverse=args.reverse, cycles=args.cycles)
    if args.json:
        print(json.dumps(r.to_dict(), indent=2))
        return 0
    d = r.to_dict()
    rel = d["relative_difference_to_reference"]
    speed = r.step_um * r.rate_hz * 1e-3
    lines = [
        f"spine {r.preset}: axis {r.axis} {'reversed' if r.reverse else 'forward'} waveform, "
        f"{r.cycles} cycles",
        f"  friction {r.friction:g}, preload {r.preload_n:g} N, amplitude {r.amplitude_um:g} um, "
        f"ramp {r.ramp_ms:g} ms, return {r.return_ms:g} ms, {r.rate_hz:g} Hz, "
        f"time step {r.timestep_s:g} s",
        f"  step per cycle  {r.step_um:+.4f} um at the tip ({r.step_urad:+.3f} urad), "
        f"scatter {r.scatter_um:.4f} um; first cycle {r.first_step_um:+.4f} um",
        f"  rigid Coulomb   {r.reference_step_um:+.4f} um"
        + (
            f" (MuJoCo differs by {100 * rel:.3f}%)"
            if rel is not None and abs(r.reference_step_um) > 1e-3
            else f" (MuJoCo differs by {abs(r.step_um - r.reference_step_um):.5f} um)"
        ),
        f"  tip speed       {speed:+.3f} mm/s; real-time factor {d['real_time_factor']:.2f}",
    ]
    if preset.realism.applied().seat == "mindlin":
        from echidna_sim.physics.stepsize import commissioned_drive_scale, threshold_fraction

        lines[3] = lines[3].replace("rigid Coulomb  ", "Coulomb+Mindlin")
        t = threshold_fraction(preset)
        where = (f"below {t:.2f} of full amplitude" if t < 1.0
                 else "at every amplitude up to full: this drive does not step")  # fmt: skip
        lines.append(f"  realism         {preset.realism.level}: the seat's Mindlin compliance "
                     f"stops the drive {where}")  # fmt: skip
        scale = preset.realism.applied().full_drive_scale
        lines.append(f"  full drive      {scale:g} x the design amplitude as commissioned "
                     f"(commissioning to the design step gives "
                     f"{commissioned_drive_scale(preset):.3f})")  # fmt: skip
    if r.events:
        lines.append("  MEASUREMENT INVALID: the spine was halted by a contact fault")
        for e in r.events:
            lines.append(
                f"  CONTACT FAULT   {e['kind']} at t = {e['t_s']:.5f} s ({e['phase']}): normal "
                f"force {e['normal_n']:.3g} N for a {e['preload_n']:.3g} N preload"
            )
    else:
        lines.append("  contact         closed, normal force within band, every phase")
    print("\n".join(lines))
    return 0


_POSITION = ("pass_number", "seed", "backend", "spine_preset", "ideal", "zenith_deg", "realism")
_GOLF = ("scheme", "tolerance_um", "error_fraction", "golf_moves", "max_iterations",
         "metrology_noise_um", "dropout", "metrology_s", "record_every")  # fmt: skip


def add_position_parser(sub) -> None:
    from echidna_sim.physics.golf import GolfSettings
    from echidna_sim.physics.position import PositionConfig

    p = add_command(
        sub,
        "position",
        help="configure one pass physically by golf positioning",
        description="Position one pass of an allocation by golf, in MuJoCo or the fast move "
        "model; write the tips and moves.",
        examples=[
            "# pass 1 of the example of `echidna-sim allocate`: 19 central spines in MuJoCo",
            "echidna-sim position --allocation demo-alloc --pass 1 --spines 19 --seed 1 "
            "--no-progress --out demo-position",
            "# every spine of pass 1, by the fast move model",
            "echidna-sim position --allocation demo-alloc --pass 1 --backend fast "
            "--out demo-position-fast",
        ],
    )
    p.add_argument("--allocation", required=True, help="folder written by 'echidna-sim allocate'")
    group = p.add_mutually_exclusive_group()
    add_options(group, PositionConfig, ["spines"])
    group.add_argument(
        "--region",
        type=float,
        nargs=3,
        metavar=("X", "Y", "R"),
        help="only the spines whose homes lie within R mm of (X, Y), focal-plane mm (with "
        "neither this nor --spines: every spine of the pass)",
    )
    add_options(p, PositionConfig, _POSITION, required=("pass_number",))
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME:I[,J..]",
        help="inject a fault (stuck, dead_axis, weak) at selected-spine positions I, J",
    )
    add_options(p, GolfSettings, _GOLF)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--out", required=True, help="output folder (new, empty, or an earlier positioning's)"
    )
    p.set_defaults(func=run_position_command)


def parse_faults(items: list[str]) -> dict[str, list[int]]:
    from echidna_sim.physics.nonideal import FAULTS

    out: dict[str, list[int]] = {}
    for item in items:
        name, sep, rest = item.partition(":")
        if not sep or name not in FAULTS:
            raise InputError(f"--fault {item!r}: expected NAME:I[,J..] with NAME in {FAULTS}")
        try:
            idx = [int(v) for v in rest.split(",") if v.strip()]
        except ValueError:
            raise InputError(f"--fault {item!r}: spine positions must be integers") from None
        if not idx:
            raise InputError(f"--fault {item!r}: give at least one spine position")
        out.setdefault(name, []).extend(idx)
    return out


def run_position_command(args) -> int:
    from echidna_sim.physics.golf import GolfSettings
    from echidna_sim.physics.position import PositionConfig, run_position, write_position

    golf = GolfSettings(**options_from(GolfSettings, args, _GOLF))
    cfg = PositionConfig(
        allocation=args.allocation,
        **options_from(PositionConfig, args, _POSITION + ("spines",)),
        region=tuple(args.region) if args.region else None,
        golf=golf,
        faults=parse_faults(args.fault),
    )
    out = check_out_dir(args.out, marker="positioning.json")
    run = run_position(cfg, progress=not args.no_progress)
    write_position(run, out)
    print(format_position(run))
    return 0


def format_position(run) -> str:
    from echidna_sim.physics.position import positioning_dict

    d = positioning_dict(run)
    t = d["totals"]
    fe, mf = t["final_error_um"], t["move_error_fraction"]
    cfg = run.config
    lines = [
        f"pass {cfg.pass_number}: {t['spines']} spines ({t['allocated']} allocated, "
        f"{t['parked']} parked, {t['disabled']} disabled), backend {cfg.backend}, "
        f"scheme {cfg.golf.scheme}, spine {run.preset.name}",
    ]
    if t["allocated"]:
        lines += [
            f"within {cfg.golf.tolerance_um:g} um: {t['within_tolerance']} of {t['allocated']} "
            f"({t['within_tolerance_pct']:.1f}%); final error median {fe['median']:.1f} um, "
            f"p95 {fe['p95']:.1f} um, max {fe['max']:.1f} um",
            f"iterations: median {t['iterations_median']:g}, max {t['iterations_max']}; "
            f"instrument time to configure {t['instrument_seconds']:.1f} s "
            f"(AESOP: 10 um in under 60 s)",
        ]
    if mf.get("n"):
        lines.append(
            f"move error / move length: median {mf['median']:.3f}, p95 {mf['p95']:.3f}, max "
            f"{mf['max']:.3f}; above e = {cfg.golf.error_fraction:g}: "
            f"{t['moves_above_error_fraction']} of {mf['n']} moves "
            f"({t['moves_above_error_fraction_pct']:.1f}%"
            + (
                f"; of moves over {t['long_move_min_um']:.0f} um, "
                f"{t['long_moves_above_error_fraction_pct']:.1f}%)"
                if t["long_moves_above_error_fraction_pct"] is not None
                else ")"
            )
        )
    lines.append(
        f"wall {t['wall_seconds']:.1f} s, simulated {t['simulated_seconds']:.2f} s, "
        f"real-time factor {t['real_time_factor']:.3g}"
    )
    faulty = [s for s in d["spines"] if s["faults"]]
    for s in faulty[:20]:
        lines.append(f"  spine {s['spine']}: {', '.join(s['faults'])}")
    if len(faulty) > 20:
        lines.append(f"  ... and {len(faulty) - 20} more spines with faults")
    lines += [f"warning: {w}" for w in d["warnings"]]
    return "\n".join(lines)


_CHECK = ("move_error_fraction", "path_slack_um", "resolution_um")


def add_check_parser(sub) -> None:
    from echidna_sim.collide.check import CheckConfig

    c = add_command(
        sub,
        "check",
        help="check a positioning run for collisions (FCL) vs envelopes",
        description="Check a positioning for collisions (FCL) and judge every pair by the "
        "allocator's envelopes.",
        examples=[
            "echidna-sim check --positioning demo-position --allocation demo-alloc "
            "--out demo-check",
        ],
        note="Exit code 1 means a collision was found.",
    )
    c.add_argument("--positioning", required=True, help="folder written by 'echidna-sim position'")
    c.add_argument("--allocation", required=True, help="the allocation folder it positioned")
    add_options(c, CheckConfig, _CHECK)
    c.add_argument("--out", required=True, help="output folder (new, empty, or an earlier check's)")
    c.set_defaults(func=run_check_command)


def run_check_command(args) -> int:
    from echidna_sim.collide.check import CheckConfig, check_dict, run_check, write_check

    cfg = CheckConfig(
        positioning=args.positioning,
        allocation=args.allocation,
        **options_from(CheckConfig, args, _CHECK),
    )
    out = check_out_dir(args.out, marker="check.json")
    run = run_check(cfg)
    write_check(run, out)
    d = check_dict(run)
    c, n, m = d["confusion"], d["counts"], d["min_clearance_mm"]["all_pairs"]
    print(
        f"pass {d['parameters']['pass']}: {n['spines']} spines, {n['neighbour_pairs']} neighbour "
        f"pairs x {n['samples']} samples ({n['pair_moves']} pair-moves); {n['collisions']} "
        f"collisions"
    )
    print(
        f"physics vs envelopes (e = {run.error_fraction:g}): collided though allowed (missed) "
        f"{c['collided_allowed_missed']}, collided and forbidden {c['collided_forbidden']}, "
        f"safe but forbidden {c['safe_forbidden_conservative']}, safe and allowed "
        f"{c['safe_allowed']}"
    )
    if m.get("n"):
        print(
            f"minimum clearance: {m['min']:.3f} mm (1st percentile {m['p1']:.3f}, median "
            f"{m['median']:.3f}); {n['undecided_intervals']} intervals went to FCL "
            f"({n['fcl_distance_calls']} distance calls), {run.seconds['collision_check']:.2f} s"
        )
    return 1 if n["collisions"] else 0
