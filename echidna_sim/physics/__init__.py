"""Spine physics: the MuJoCo spine model and its stick-slip drive, many spines in one model, the
rigid-Coulomb reference, step measurement and online calibration, golf positioning with
metrology, the fast move model fitted to MuJoCo, and the ``position`` stage."""
