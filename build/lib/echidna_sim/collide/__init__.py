"""Collision checking: the real spine shapes (FCL), the capsule kernel, the check of positioned
trajectories against the allocator's envelopes, and the calibration of those envelopes."""
