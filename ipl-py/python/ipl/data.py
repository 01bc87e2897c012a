"""Data for ipl learners: the seeded sampler of ``ipl train`` and the file readers, each
returning a dict of float32 numpy arrays."""

from __future__ import annotations

from ._ipl import Sampler, read_d4rl, read_preferences, read_robomimic, read_transitions

__all__ = ["Sampler", "read_preferences", "read_transitions", "read_d4rl", "read_robomimic"]
