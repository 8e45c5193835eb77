"""The instrument designs shipped with echidna-sim: one TOML file per instrument.

This folder holds data only; it is installed as the package ``allocator.designs`` (the lowest
package that reads the files: the allocator takes ``[lattice]`` and ``[allocator]``, and
``echidna_sim.design`` the spine, drive and optics sections).
"""
