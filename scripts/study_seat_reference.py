"""The compliant seat against its independent reference, with the pad carried by the
carriage's prescribed velocity jumps (today's model) and with the pad keeping its own velocity
(the proposed mend): MuJoCo's step per cycle beside ``coulomb.compliant_reference_steps_um``'s,
at each time step and drive amplitude (docs/model.md, "The compliant seat against an
independent model").

    python scripts/study_seat_reference.py [--spine aesop] [--amplitudes 0.07 0.1]
        [--timesteps 1e-5 5e-6 2.5e-6] [--cycles 10]

One spine at its realism level's mechanism with no scatter and the driver's scale at 1 (the
seat travels the amplitudes given), as ``test_mujoco_seat_against_its_independent_...``.
"""

from __future__ import annotations

import argparse
import sys

from echidna_sim.design import load_spine_preset
from echidna_sim.physics.field import PAD_VELOCITY
from echidna_sim.physics.stepsize import measure_step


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
    return 0


if __name__ == "__main__":
    sys.exit(main())
