"""The survey-speed factor of a fibre against its tilt: the table of the allocator's tilt weight
``speed`` (``allocator.merit.MeritModel.speed_table``).

The factor of a fibre at tilt fraction t is 1 - its survey-speed loss as ``optics_table`` gives
it: the design's optics, the focus fixed for a field of tilts n(t) = 4t(1 - t^2) (the optics'
focus mode), the optics' noise regime (sky-limited in every shipped design).  The focus does not
depend on the allocation the table weights, so the weight is fixed before the allocation is made.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from allocator.errors import InputError
from echidna_sim.design import load_design, optics_of
from echidna_sim.optics.losses import tilt_geometry
from echidna_sim.optics.model import OpticsModel, optics_table
from echidna_sim.optics.preset import OpticsPreset

__all__ = ["SPEED_TABLE_NODES", "speed_factor_table", "design_speed_table", "with_speed_table"]

SPEED_TABLE_NODES = 41  # tilt fractions 0, 0.025, ..., 1


def speed_factor_table(
    preset: OpticsPreset, nodes: int = SPEED_TABLE_NODES
) -> tuple[tuple[float, float], ...]:
    """The survey-speed factor of a fibre against its tilt.

    Parameters
    ----------
    preset : OpticsPreset
        The optics, with the spine length and patrol radius the tilt fraction refers to.
    nodes : int
        Number of tilt fractions, evenly spaced from 0 to 1 (at least 2).

    Returns
    -------
    tuple of (float, float)
        (tilt fraction, 1 - survey-speed loss) at each node, the loss as ``optics_table`` gives
        it: focus fixed for a field n(t) = 4t(1 - t^2) in the preset's focus mode, the preset's
        noise regime.
    """
    if nodes < 2:
        raise InputError(f"a speed table needs at least 2 nodes, got {nodes}")
    tilt = np.linspace(0.0, 1.0, nodes)
    rows = optics_table(preset, OpticsModel(preset).tilt_rad(tilt))["tilts"]
    # min(): an untilted fibre in focus has factor 1 up to rounding
    return tuple(
        (float(t), min(1.0, 1.0 - row["speed_loss"])) for t, row in zip(tilt, rows, strict=True)
    )


def design_speed_table(
    geometry: str, what: str = "tilt_weight 'speed'", nodes: int = SPEED_TABLE_NODES
) -> tuple[tuple[float, float], ...]:
    """``speed_factor_table`` of a design's optics, with its positioner's spine length and patrol
    radius.

    Parameters
    ----------
    geometry : str
        The design's name or TOML file (an allocation's ``geometry``).
    what : str
        How the caller names the request, for the one-line ``InputError`` raised when the design
        has no optics (``--tilt-weight speed``, a TOML key).
    nodes : int
        Number of tilt fractions from 0 to 1.

    Returns
    -------
    tuple of (float, float)
        (tilt fraction, survey-speed factor) nodes.
    """
    design = load_design(geometry)
    optics, _ = optics_of(design)  # a positioner file of before designs: desi's, as in losses
    if optics is None:
        raise InputError(
            f"{what}: design {design.name!r} has no [optics], so no survey-speed factor"
        )
    length_mm, patrol_mm = tilt_geometry(design.positioner.to_dict(), f"design {design.name!r}")
    preset = dataclasses.replace(optics, length_mm=length_mm, patrol_radius_mm=patrol_mm)
    return speed_factor_table(preset, nodes)


def with_speed_table(merit: dict, geometry: str, what: str = "tilt_weight 'speed'") -> dict:
    """``MeritModel`` keyword arguments ``merit`` with the design's speed table added when the
    tilt weight is ``speed`` and no table is given (else ``merit`` unchanged).

    Parameters
    ----------
    merit : dict
        Keyword arguments of ``allocator.MeritModel``.
    geometry : str
        The allocation's design (name or TOML file).
    what : str
        How the caller names the tilt weight, for the error of a design without optics.
    """
    if merit.get("tilt_weight") != "speed" or merit.get("speed_table") is not None:
        return merit
    return merit | {"speed_table": design_speed_table(geometry, what)}
