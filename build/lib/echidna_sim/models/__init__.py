"""The models shipped with echidna-sim: the spine's MJCF (``echidna_spine/``), the fitted fast
move models (``echidna_spine/fast/``) and the run configurations (``run/``).

This folder holds data only; it is installed as the package ``echidna_sim.models`` and found
through ``importlib.resources`` (``echidna_sim.data``).
"""
