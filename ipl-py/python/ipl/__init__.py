"""ipl: Inverse Preference Learning (Hejna & Sadigh, NeurIPS 2023) from Python.

The learners, sampler, readers and checkpoints are the Rust library's (the same configs and
safetensors files as the ``ipl`` command); every call that computes releases the GIL.

>>> import ipl
>>> learner = ipl.Learner.from_toml("configs/builtin/ipl_iql.toml")  # doctest: +SKIP
"""

from __future__ import annotations

from . import data, envs, errors
from ._ipl import Learner, Sampler, __version__, train
from .errors import (
    BackendError,
    CheckpointError,
    ConfigError,
    DataError,
    DivergedError,
    Error,
    FileError,
    MissingFileError,
    SimulatorError,
    UnsupportedError,
)

__all__ = [
    "Learner",
    "Sampler",
    "train",
    "data",
    "envs",
    "errors",
    "__version__",
    *errors.__all__,
]
