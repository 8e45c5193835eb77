"""The compliant seat against its independent reference, with the pad keeping its own velocity
(the model) and with the pad carried by the carriage's prescribed velocity jumps (the modelling
error it had): MuJoCo's step per cycle beside ``coulomb.compliant_reference_steps_um``'s, at
each time step and drive amplitude (docs/model.md, "The compliant seat against an independent
model").

    python scripts/study_seat_reference.py [--spine aesop] [--amplitudes 0.07 0.1]
        [--timesteps 1e-5 5e-6 2.5e-6] [--cycles 10]

Then, at each time step, the drive as commissioned (``stepsize.commissioned_drive_scale``), its
threshold and its response: what the choice of the rough levels' time step rests on.

One spine at its realism level's mechanism with no scatter and the driver's scale at 1 (the
seat travels the amplitudes given), as ``test_mujoco_seat_against_its_independent_...``.
"""

from __future__ import annotations

import argparse
import sys

from echidna_sim.design import load_spine_preset
from echidna_sim.physics.field import PAD_VELOCITY
from echidna_sim.physics.stepsize import (
    commissioned_drive_scale,
    drive_response,
    measure_step,
    threshold_fraction,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spine", default="aesop")
    ap.add_argument("--amplitudes", type=float, nargs="+", default=[0.07, 0.1])
    ap.add_argument("--timesteps", type=float, nargs="+", default=[1e-5, 5e-6, 2.5e-6])
    ap.add_argument("--cycles", type=int, default=10)
    args = ap.parse_args()
    base = load_spine_preset(args.spine).replace(
        "realism", level="hardware", friction_map_sigma=0.0, friction_cycle_sigma=0.0,
        amplitude_jitter_sigma=0.0, full_drive_scale=1.0,
    )  # fmt: skip
    print("pad          time step  amplitude  MuJoCo um  reference um  difference")
    for mode in PAD_VELOCITY:
        for dt in args.timesteps:
            preset = base.replace("contact", timestep_s=dt)
            for amp in args.amplitudes:
                m = measure_step(preset.replace("drive", amplitude_um=amp), cycles=args.cycles,
                                 pad_velocity=mode)  # fmt: skip
                rel = (m.step_um - m.reference_step_um) / m.reference_step_um
                print(f"{mode:11} {dt:10.2e} {amp:10.3f} {m.step_um:10.3f} "
                      f"{m.reference_step_um:13.3f} {100 * rel:+10.1f}%", flush=True)  # fmt: skip
    print(
        "\nthe drive as commissioned at each time step (the design's spine, its values at "
        "hardware, no scatter)"
    )
    print("time step  full_drive_scale  threshold  step um at 0.5 / 0.7 / 0.9 / 1.0 of full drive")
    design = load_spine_preset(args.spine).replace("realism", level="hardware")
    for dt in args.timesteps:
        preset = design.replace("contact", timestep_s=dt)
        scale = commissioned_drive_scale(preset)
        preset = preset.replace("realism", full_drive_scale=scale)
        steps = " / ".join(f"{s:.2f}" for s in drive_response(preset, [0.5, 0.7, 0.9, 1.0]))
        print(f"{dt:9.2e} {scale:17.3f} {threshold_fraction(preset):10.3f}  {steps}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
