"""The light an allocation loses to tilt, as allocated: the ``light`` section of ``allocate``'s
``summary.json``.

The losses of ``echidna-sim losses --optics <the design's optics>`` with its defaults (the
optics' focus mode, each pass focused for its own fibres; the optics' noise regime), computed for
the allocated tilts without positioning: every fibre at its target, the tip's drop
L (1 - cos theta) below the untilted focal surface.  A design without optics (a theta-phi design,
a spine design without ``[optics]``) has no light summary.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from allocator import InputError
from echidna_sim.design import load_design, optics_of
from echidna_sim.optics.losses import tilt_geometry
from echidna_sim.optics.model import OpticsModel, sn_factor
from echidna_sim.optics.preset import OpticsPreset

__all__ = ["allocation_optics", "fibre_losses", "light_summary", "allocation_light"]


def allocation_optics(run) -> OpticsPreset | None:
    """The optics of an allocation's design, with its positioner's spine length and patrol
    radius; None when the design has none.

    Parameters
    ----------
    run : allocator.AllocationRun
        The allocation.

    Returns
    -------
    OpticsPreset or None
        The design's optics (``desi``'s for a positioner file of before designs, as ``losses``
        takes them), or None for a design that is not a tilting spine, has no ``[optics]``, or
        tilts beyond what the optics model holds.
    """
    positioner = run.positioner
    if not positioner.is_spine:
        return None
    optics, _ = optics_of(load_design(run.config.geometry))
    if optics is None:
        return None
    where = f"design {positioner.name!r}"
    try:
        length_mm, patrol_mm = tilt_geometry(positioner.to_dict(), where)
    except InputError:  # beyond the optics model (the losses stage skips it the same way)
        return None
    return dataclasses.replace(optics, length_mm=length_mm, patrol_radius_mm=patrol_mm)


def fibre_losses(preset: OpticsPreset, tilt: np.ndarray, pass_number: np.ndarray) -> dict:
    """Per-fibre S/N and survey-speed losses of fibres at their targets, as ``run_losses``
    computes them without a positioning.

    Parameters
    ----------
    preset : OpticsPreset
        The optics, with the spine length, patrol radius, focus mode and noise regime.
    tilt : numpy.ndarray
        Tilt of each fibre, a fraction of the patrol radius in [0, 1].
    pass_number : numpy.ndarray
        The pass of each fibre; every pass is focused for its own fibres.

    Returns
    -------
    dict
        ``tilt_rad``, ``sn_loss``, ``speed_loss`` (arrays, one value per fibre, losses as
        fractions) and ``focus_um_by_pass`` (pass -> focus, um below the untilted surface).
    """
    model = OpticsModel(preset)
    tilt = np.asarray(tilt, float)
    pass_number = np.asarray(pass_number, int)
    theta = model.tilt_rad(np.minimum(tilt, 1.0))
    drop = model.drop_um(theta)
    frd_tab = model.frd_table(max(float(theta.max(initial=0.0)), preset.max_tilt_rad))
    ap_tab = model.aperture_table(max(float(drop.max(initial=0.0)), 1.0))
    focus_by_pass = {
        int(p): model.focus_um(drop[pass_number == p], aperture_table=ap_tab)
        for p in np.unique(pass_number)
    }
    focus = np.array([focus_by_pass[int(p)] for p in pass_number], float)
    eta_frd = frd_tab(theta) / float(model.frd(0.0))
    eta_ap = ap_tab(np.abs(drop - focus)) / float(model.aperture(0.0))
    sn = sn_factor(eta_frd, eta_ap, preset.regime)
    return {
        "tilt_rad": theta,
        "sn_loss": 1.0 - sn,
        "speed_loss": 1.0 - sn * sn,
        "focus_um_by_pass": focus_by_pass,
    }


def _mean(values: np.ndarray, scale: float = 1.0) -> float | None:
    """``scale`` times the mean of ``values``; None for no values."""
    return float(scale * np.mean(values)) if values.size else None


def light_summary(preset: OpticsPreset, tilt, pass_number, target_yield_pct: float) -> dict:
    """The light section of fibres at tilts ``tilt`` in passes ``pass_number``.

    Parameters
    ----------
    preset : OpticsPreset
        The optics (``allocation_optics``).
    tilt : array_like
        Tilt of each allocated fibre, a fraction of the patrol radius.
    pass_number : array_like
        The pass of each allocated fibre.
    target_yield_pct : float
        The allocation's target yield, %.

    Returns
    -------
    dict
        ``fibres``; ``tilt_mean``, ``tilt_rms`` (fractions of the patrol radius),
        ``tilt_deg_mean``, ``tilt_deg_rms``; ``mean_sn_loss_pct``, ``mean_speed_loss_pct``;
        ``target_yield_pct`` and ``yield_times_speed_pct`` = target_yield_pct
        (1 - mean_speed_loss_pct / 100); the optics, focus mode, noise regime and focus by pass
        they were computed with.  Means over no fibres are None.
    """
    tilt = np.asarray(tilt, float)
    losses = fibre_losses(preset, tilt, pass_number)
    theta_deg = np.degrees(losses["tilt_rad"])
    speed_pct = _mean(losses["speed_loss"], 100.0)
    yield_pct = float(target_yield_pct)
    return {
        "fibres": int(tilt.size),
        "tilt_mean": _mean(tilt),
        "tilt_rms": _mean(tilt * tilt) ** 0.5 if tilt.size else None,
        "tilt_deg_mean": _mean(theta_deg),
        "tilt_deg_rms": _mean(theta_deg * theta_deg) ** 0.5 if tilt.size else None,
        "mean_sn_loss_pct": _mean(losses["sn_loss"], 100.0),
        "mean_speed_loss_pct": speed_pct,
        "target_yield_pct": yield_pct,
        "yield_times_speed_pct": None if speed_pct is None else yield_pct * (1 - speed_pct / 100),
        "optics": preset.name,
        "focus_mode": preset.mode,
        "noise_regime": preset.regime,
        "focus_um_by_pass": {str(p): f for p, f in losses["focus_um_by_pass"].items()},
        "tilts": "as allocated: every fibre at its target, no positioning",
    }


def allocation_light(run) -> dict | None:
    """The light an allocation loses to tilt (``light_summary`` of its allocated fibres), for
    ``summary.json``'s ``light``.

    Parameters
    ----------
    run : allocator.AllocationRun
        The allocation.

    Returns
    -------
    dict or None
        ``light_summary`` of the allocated fibres with the design's optics, or None when the
        design has no optics (``allocation_optics``).
    """
    preset = allocation_optics(run)
    if preset is None:
        return None
    chosen = run.chosen
    cands = run.candidates
    tilt = cands.tilt[chosen]
    pass_number = cands.pass_index[chosen].astype(int) + 1
    return light_summary(preset, tilt, pass_number, run.yields["total"]["target_yield_pct"])
