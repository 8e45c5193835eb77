"""The merit (weight) of an allocation, as in paper section 4 (and section 6 for tilt)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ParameterError, check_fields, param

__all__ = ["MeritModel", "TILT_READINGS", "TILT_WEIGHTS"]

# 'none': no tilt term; 'quadratic': (1 - t^2), the paper's DESI choice; 'half-quadratic':
# (1 - t^2 / 2), our reading of the paper's weaker 4MOST weighting '(1 - t^2)/2'; 'speed': the
# survey-speed factor s(t) of the optics, from a table of (tilt fraction, factor) that the caller
# hands in (``MeritModel.speed_table``; the allocator knows no optics).
TILT_WEIGHTS = ("none", "quadratic", "half-quadratic", "speed")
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
    this allocation, so a completed set of observations weighs more than partial ones.  The tilt
    term is 1 - L (1 - s(t)), s(t) the chosen weight's factor and L = ``tilt_strength``: L = 1 is
    the full term, L = 0 none.  ``speed_table`` holds the nodes (tilt fraction from 0 to 1,
    survey-speed factor in (0, 1]) of ``tilt_weight = "speed"``, interpolated linearly.
    """

    pass_factor: float = param(0.9, "merit factor per later pass", gt=0, le=1)
    reobs_factor: float = param(0.75, "merit factor per missing observation", gt=0, le=1)
    tilt_weight: str = param("none", "tilt term of the merit (paper section 6; speed: the "
                             "design optics' survey-speed factor)",
                             choices=TILT_WEIGHTS)  # fmt: skip
    tilt_reading: str = param("dwell", "how the tilt term acts: on the merit a fibre holds only "
                              "(dwell), or also on the choice of target (greedy)",
                              choices=TILT_READINGS)  # fmt: skip
    first_pass: int = param(1, "the survey pass that the problem's first pass is "
                            "(re-allocations)", ge=1)  # fmt: skip
    tilt_strength: float = param(1.0, "strength L of the tilt term, 1 - L (1 - s(t)): 0 weighs "
                                 "yield only, 1 the full term", ge=0, le=1)  # fmt: skip
    # (tilt fraction, survey-speed factor) nodes of tilt_weight 'speed'; not a parameter: the
    # caller computes it from the design's optics
    speed_table: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self):
        check_fields(self)
        if self.speed_table is not None:
            object.__setattr__(self, "speed_table", _checked_speed_table(self.speed_table))
        if self.tilt_weight == "speed" and self.speed_table is None:
            raise ParameterError("tilt_weight", text="{name} 'speed' needs a speed_table "
                                 "of (tilt fraction, survey-speed factor)")  # fmt: skip
        if self.tilt_weight != "speed" and self.speed_table is not None:
            raise ParameterError("speed_table", text="{name} is used only with tilt_weight "
                                 f"'speed', not {self.tilt_weight!r}")  # fmt: skip

    def _base_weight(self, priority, pass_index0):
        """PRIORITY * pass_factor**pass (pass is 0-based here)."""
        p = np.asarray(pass_index0) + float(self.first_pass)
        return np.asarray(priority, float) * self.pass_factor**p

    def static_weight(self, priority, pass_index0, tilt):
        """The part of the weight fixed by the candidate (pass is 0-based here)."""
        return self._base_weight(priority, pass_index0) * self.tilt_factor(tilt)

    def pick_weight(self, priority, pass_index0, tilt):
        """The static weight that ranks a parked fibre's choices (no tilt term when 'dwell')."""
        if self.tilt_reading == "greedy":
            return self.static_weight(priority, pass_index0, tilt)
        base = self._base_weight(priority, pass_index0)
        return base * np.ones_like(np.asarray(tilt, float))

    def tilt_factor(self, tilt):
        """The tilt term of the weight, 1 - L (1 - s(t)) with s(t) = 1, (1 - t^2),
        (1 - t^2 / 2) or the speed table's factor; exactly s(t) when L = 1."""
        w = self._full_tilt_factor(tilt)
        if self.tilt_strength != 1.0:
            w = 1.0 - self.tilt_strength * (1.0 - w)
        return w

    def _full_tilt_factor(self, tilt):
        """s(t): the tilt term at full strength."""
        t = np.asarray(tilt, float)
        if self.tilt_weight == "speed":
            nodes = np.asarray(self.speed_table, float)
            return np.interp(t, nodes[:, 0], nodes[:, 1])
        t2 = t**2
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
        table = None if self.speed_table is None else [list(p) for p in self.speed_table]
        return {
            "pass_factor": self.pass_factor,
            "reobs_factor": self.reobs_factor,
            "tilt_weight": self.tilt_weight,
            "tilt_reading": self.tilt_reading,
            "first_pass": self.first_pass,
            "tilt_strength": self.tilt_strength,
            "speed_table": table,
        }


def _checked_speed_table(table) -> tuple[tuple[float, float], ...]:
    """``table`` as a tuple of (tilt fraction, factor) float pairs: at least two nodes, tilts
    strictly increasing from 0 to 1, factors finite in (0, 1]; else a ``ParameterError``."""
    try:
        nodes = np.asarray(table, float)
    except (TypeError, ValueError):
        raise ParameterError("speed_table", "must be pairs of numbers") from None
    if nodes.ndim != 2 or nodes.shape[1] != 2 or nodes.shape[0] < 2:
        raise ParameterError("speed_table", f"must be two or more (tilt, factor) pairs, got "
                             f"shape {nodes.shape}")  # fmt: skip
    tilt, factor = nodes[:, 0], nodes[:, 1]
    if not np.all(np.isfinite(nodes)):
        raise ParameterError("speed_table", "must hold finite numbers")
    if tilt[0] != 0.0 or tilt[-1] != 1.0 or np.any(np.diff(tilt) <= 0):
        raise ParameterError("speed_table", "tilts must rise strictly from 0 to 1")
    if np.any(factor <= 0.0) or np.any(factor > 1.0):
        raise ParameterError("speed_table", "factors must lie in (0, 1]")
    return tuple((float(t), float(f)) for t, f in nodes)
