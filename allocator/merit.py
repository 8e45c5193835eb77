"""The merit (weight) of an allocation, as in paper section 4 (and section 6 for tilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import check_fields, param

__all__ = ["MeritModel", "TILT_READINGS", "TILT_WEIGHTS"]

# 'none': no tilt term; 'quadratic': (1 - t^2), the paper's DESI choice; 'half-quadratic':
# (1 - t^2 / 2), our reading of the paper's weaker 4MOST weighting '(1 - t^2)/2'.
TILT_WEIGHTS = ("none", "quadratic", "half-quadratic")
# How the tilt term acts (paper section 6 does not say). 'dwell': it lowers the merit a chosen
# candidate holds, so tilted allocations are de-assigned more often, while a parked fibre still
# takes its best target by the rest of the merit (ties at random); a fibre then dwells on a target
# in proportion to (1 - t^2), which gives the paper's n(t) = 4 t (1 - t^2) for uniform targets.
# 'greedy': the term also ranks the targets a parked fibre picks from, so it always takes the
# least tilted one (rms tilt 0.49 instead of the paper's 0.577; scripts/reproduce_tilt.py).
TILT_READINGS = ("dwell", "greedy")


@dataclass(frozen=True)
class MeritModel:
    """weight = PRIORITY * pass_factor**pass * reobs_factor**(NUMOBS - n_obs) * tilt term.

    ``pass`` counts from 1 and ``n_obs`` is the number of observations the target would have with
    this allocation, so a completed set of observations weighs more than partial ones.
    """

    pass_factor: float = param(0.9, "merit factor per later pass", gt=0, le=1)
    reobs_factor: float = param(0.75, "merit factor per missing observation", gt=0, le=1)
    tilt_weight: str = param("none", "tilt term of the merit (paper section 6)",
                             choices=TILT_WEIGHTS)  # fmt: skip
    tilt_reading: str = param("dwell", "how the tilt term acts: on the merit a fibre holds only "
                              "(dwell), or also on the choice of target (greedy)",
                              choices=TILT_READINGS)  # fmt: skip
    first_pass: int = param(1, "the survey pass that the problem's first pass is "
                            "(re-allocations)", ge=1)  # fmt: skip

    def __post_init__(self):
        check_fields(self)

    def static_weight(self, priority, pass_index0, tilt):
        """The part of the weight fixed by the candidate (pass is 0-based here)."""
        p = np.asarray(pass_index0) + float(self.first_pass)
        w = np.asarray(priority, float) * self.pass_factor**p
        return w * self.tilt_factor(tilt)

    def pick_weight(self, priority, pass_index0, tilt):
        """The static weight that ranks a parked fibre's choices (no tilt term when 'dwell')."""
        if self.tilt_reading == "greedy":
            return self.static_weight(priority, pass_index0, tilt)
        return self.static_weight(priority, pass_index0, np.zeros_like(np.asarray(tilt, float)))

    def tilt_factor(self, tilt):
        """The tilt term of the weight: 1, (1 - t^2) or (1 - t^2 / 2)."""
        t2 = np.asarray(tilt, float) ** 2
        w = np.ones_like(t2)
        if self.tilt_weight == "quadratic":
            w = w * (1.0 - t2)
        elif self.tilt_weight == "half-quadratic":
            w = w * (1.0 - 0.5 * t2)
        return w

    def reobs_table(self, max_numobs: int) -> np.ndarray:
        """reobs_factor**k for k = 0..max_numobs."""
        return self.reobs_factor ** np.arange(max_numobs + 1, dtype=float)

    def to_dict(self) -> dict:
        return {
            "pass_factor": self.pass_factor,
            "reobs_factor": self.reobs_factor,
            "tilt_weight": self.tilt_weight,
            "tilt_reading": self.tilt_reading,
            "first_pass": self.first_pass,
        }
