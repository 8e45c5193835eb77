"""The merit (weight) of an allocation, as in paper section 4 (and section 6 for tilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["MeritModel", "TILT_WEIGHTS"]

# 'none': no tilt term; 'quadratic': (1 - t^2), the paper's DESI choice; 'half-quadratic':
# (1 - t^2 / 2), our reading of the paper's weaker 4MOST weighting '(1 - t^2)/2'.
TILT_WEIGHTS = ("none", "quadratic", "half-quadratic")


@dataclass(frozen=True)
class MeritModel:
    """weight = PRIORITY * pass_factor**pass * reobs_factor**(NUMOBS - n_obs) * tilt term.

    ``pass`` counts from 1 and ``n_obs`` is the number of observations the target would have with
    this allocation, so a completed set of observations weighs more than partial ones.
    """

    pass_factor: float = 0.9
    reobs_factor: float = 0.75
    tilt_weight: str = "none"

    def __post_init__(self):
        if not 0 < self.pass_factor <= 1 or not 0 < self.reobs_factor <= 1:
            raise InputError("pass_factor and reobs_factor must lie in (0, 1]")
        if self.tilt_weight not in TILT_WEIGHTS:
            raise InputError(f"tilt weight must be one of {TILT_WEIGHTS}")

    def static_weight(self, priority, pass_index0, tilt):
        """The part of the weight fixed by the candidate (pass is 0-based here)."""
        w = np.asarray(priority, float) * self.pass_factor ** (np.asarray(pass_index0) + 1.0)
        t2 = np.asarray(tilt, float) ** 2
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
        }
