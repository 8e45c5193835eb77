"""Optics losses of tilting: presets, the FRD and aperture quadratures with their Monte Carlo
check, the optics model (geometry, focus, noise regimes), tilt statistics and the ``losses``
stage."""
