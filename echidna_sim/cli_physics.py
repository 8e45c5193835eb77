"""The physics subcommands of ``echidna-sim``: ``stepsize`` and ``position``."""

from __future__ import annotations

import json
import math

from allocator import InputError

__all__ = ["add_stepsize_parser", "run_stepsize"]


def _number(name: str, value, positive: bool = True, allow_zero: bool = False) -> float:
    ok = value is not None and math.isfinite(value)
    ok = ok and (value > 0 or (allow_zero and value == 0) or not positive)
    if not ok:
        kind = "a non-negative" if allow_zero else "a positive"
        raise InputError(f"--{name} must be {kind} number, got {value}")
    return float(value)


def add_stepsize_parser(sub) -> None:
    s = sub.add_parser("stepsize", help="measure one spine's stick-slip step in MuJoCo")
    s.add_argument("--spine", required=True, help="spine preset (aesop, fmos) or TOML file")
    s.add_argument("--friction", type=float, help="ball-seat friction coefficient")
    s.add_argument("--preload", type=float, help="magnet preload, N")
    s.add_argument("--amplitude-um", type=float, help="seat travel per ramp, um")
    s.add_argument("--ramp-ms", type=float, help="slow ramp time, ms")
    s.add_argument("--return-ms", type=float, help="fast return time, ms")
    s.add_argument("--rate-hz", type=float, help="repetition rate, Hz")
    s.add_argument("--timestep-s", type=float, help="MuJoCo time step, s")
    s.add_argument("--zenith-deg", type=float, help="zenith distance of the focal plane, deg")
    s.add_argument("--axis", choices=("x", "y"), default="x", help="driven axis (default x)")
    s.add_argument("--reverse", action="store_true", help="play the waveform backwards")
    s.add_argument("--cycles", type=int, default=20, help="sawtooth cycles (default 20)")
    s.add_argument("--json", action="store_true", help="print JSON instead of text")


def stepsize_preset(args):
    """The spine preset with the command line's overrides applied (validated)."""
    from .spine_model import load_spine_preset

    preset = load_spine_preset(args.spine)
    contact, drive, env = {}, {}, {}
    if args.friction is not None:
        contact["friction"] = _number("friction", args.friction, allow_zero=True)
    if args.preload is not None:
        contact["preload_n"] = _number("preload", args.preload)
    if args.timestep_s is not None:
        contact["timestep_s"] = _number("timestep-s", args.timestep_s)
    for key, name in (("amplitude_um", "amplitude-um"), ("ramp_ms", "ramp-ms"),
                      ("return_ms", "return-ms"), ("rate_hz", "rate-hz")):  # fmt: skip
        value = getattr(args, key)
        if value is not None:
            drive[key] = _number(name, value)
    if args.zenith_deg is not None:
        env["zenith_deg"] = _number("zenith-deg", args.zenith_deg, allow_zero=True)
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
    for section, values in (("contact", contact), ("drive", drive), ("nonideal", env)):
        if values:
            preset = preset.replace(section, **values)
    return preset


def run_stepsize(args) -> int:
    from .stepsize import measure_step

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
