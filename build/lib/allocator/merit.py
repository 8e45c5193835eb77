"""The merit (weight) of an allocation, as in paper section 4 (and section 6 for tilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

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

    pass_factor: float = 0.9
    reobs_factor: float = 0.75
    tilt_weight: str = "none"
    tilt_reading: str = "dwell"
    first_pass: int = 1  # the survey pass that the problem's first pass is (re-allocations)

    def __post_init__(self):
        if not 0 < self.pass_factor <= 1 or not 0 < self.reobs_factor <= 1:
            raise InputError("pass_factor and reobs_factor must lie in (0, 1]")
        if self.tilt_weight not in TILT_WEIGHTS:
            raise InputError(f"tilt weight must be one of {TILT_WEIGHTS}")
        if self.tilt_reading not in TILT_READINGS:
            raise InputError(f"tilt reading must be one of {TILT_READINGS}")
        if isinstance(self.first_pass, bool) or not isinstance(self.first_pass, int):
            raise InputError("first_pass must be an integer")
        if self.first_pass < 1:
            raise InputError("first_pass must be at least 1")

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
