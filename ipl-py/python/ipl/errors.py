"""The exceptions ipl raises. Every one derives from :class:`Error` and from the built-in
exception a Python user would catch for it (``ValueError`` for bad configs and data,
``OSError`` for files), so ``except ValueError`` keeps working around ipl calls."""

from __future__ import annotations


class Error(Exception):
    """Base class of every ipl exception."""


class ConfigError(Error, ValueError):
    """A config that does not parse or validate: an unknown key (with the nearest valid one),
    a value out of range, an unknown registered name."""


class DataError(Error, ValueError):
    """Arrays of the wrong dtype, rank or shape, non-finite values, labels outside [0, 1], or a
    data file whose contents do not fit (the message names the file and the field)."""


class FileError(Error, OSError):
    """A file that cannot be read or written."""


class MissingFileError(FileError, FileNotFoundError):
    """A file that does not exist (the message names it and the config key that points at
    it)."""


class CheckpointError(Error, OSError):
    """A checkpoint that does not belong to this learner, or is damaged."""


class DivergedError(Error, FloatingPointError):
    """An update produced a non-finite metric (the learner's state is that of the update
    before)."""


class UnsupportedError(Error, NotImplementedError):
    """What this learner cannot do (e.g. scoring pairs without a preference model)."""


class SimulatorError(Error, RuntimeError):
    """A simulator failed, or is not built into this wheel."""


class BackendError(Error, RuntimeError):
    """The tensor backend failed."""


__all__ = [
    "Error",
    "ConfigError",
    "DataError",
    "FileError",
    "MissingFileError",
    "CheckpointError",
    "DivergedError",
    "UnsupportedError",
    "SimulatorError",
    "BackendError",
]
