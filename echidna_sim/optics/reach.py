"""The reach a tilting spine may have: one rule, for the spine model, the optics and the losses.

The optics model (``optics.model``: the tip on a sphere of radius L, the beam's tilt and the
defocus drop computed to second order) and the spine model's small-tilt geometry hold for a
patrol radius under 20% of the spine's length (11.5 deg of tilt); beyond it a design is refused
with one line naming the file or design.

A tilting spine reaches every point of its patrol disc, its home too: an inner reach
(``reach_inner_mm``, the annulus of a theta-phi robot) is refused for it by the allocator's
``Positioner``, and the allocation reader checks that no allocated target lies inside one.
"""

from __future__ import annotations

from allocator import InputError

__all__ = ["MAX_PATROL_FRACTION", "check_reach"]

MAX_PATROL_FRACTION = 0.2  # patrol radius / spine length


SPINE_NAMES = ("spine_length_mm", "patrol_radius_mm")


def check_reach(length_mm: float, patrol_mm: float, where: str, names=SPINE_NAMES) -> None:
    """One-line ``InputError`` naming ``where`` and the keys ``names`` when the patrol radius is
    not under ``MAX_PATROL_FRACTION`` of the spine length."""
    if patrol_mm >= MAX_PATROL_FRACTION * length_mm:
        raise InputError(
            f"{where}: {names[1]} must be under {MAX_PATROL_FRACTION:.0%} of {names[0]}"
        )
