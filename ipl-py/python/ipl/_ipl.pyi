"""Type stubs of the Rust extension ``ipl._ipl`` (re-exported by ``ipl``, ``ipl.data`` and
``ipl.envs``).

Batches and data sets are dicts of numpy arrays in the Preference Transformer layout:

* segment pairs: ``obs_1``, ``obs_2`` ``[B, S, obs_dim]``; ``action_1``, ``action_2``
  ``[B, S, act_dim]``; ``label`` ``[B]`` = P(segment 2 preferred), 0.5 for a tie; optional
  ``segment_discount`` (a float, default the config's ``sampler.discount``);
* replay transitions: ``obs``, ``next_obs`` ``[N, obs_dim]``; ``action`` ``[N, act_dim]``;
  ``done`` ``[N]`` (or ``discount`` ``[N]`` = γ·(1 − done)); optional ``reward`` ``[N]``;
  optional windows for sequence reward models (a sampler with ``replay_window`` gives them):
  ``window_obs`` ``[N, W, obs_dim]``, ``window_action`` ``[N, W, act_dim]`` (the ``W`` steps
  ending at each transition, left-padded with zeros) and ``window_valid`` ``[N]`` (how many of
  them are the trajectory's, 1..W).

float32 arrays are read in place; float64, integer and boolean arrays are converted once;
anything else raises :class:`ipl.DataError` naming the key and the shape expected.
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Mapping, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

Array = npt.NDArray[Any]
"""Any numpy array (float32 preferred)."""

Batch = Mapping[str, Union[Array, float]]
"""A batch dict (module docstring)."""

ConfigSource = Union[str, "os.PathLike[str]"]
"""A path to a TOML run config, or TOML text."""

class Learner:
    """A learner (IPL, MR, oracle or PEBBLE × IQL, XQL, AWAC, SAC or a plugin backend) built
    from a run config exactly as ``ipl train`` builds it."""

    @staticmethod
    def from_toml(
        config: ConfigSource,
        *,
        obs_dim: Optional[int] = None,
        act_dim: Optional[int] = None,
        seed: Optional[int] = None,
        overrides: List[str] = ...,
    ) -> Learner:
        """The learner of the run config ``config`` (a path or TOML text; ``overrides`` are
        ``ipl train --set`` strings such as ``"method.backend.expectile=0.8"``), for
        observation and action widths ``obs_dim``/``act_dim`` (default: the config's data's)
        and ``seed`` (default: ``train.seed``). Raises ConfigError (unknown key, with the
        nearest valid one; invalid value), MissingFileError."""

    @staticmethod
    def from_config(
        config: Mapping[str, Any],
        *,
        obs_dim: Optional[int] = None,
        act_dim: Optional[int] = None,
        seed: Optional[int] = None,
        overrides: List[str] = ...,
    ) -> Learner:
        """:meth:`from_toml` for a config given as nested dicts of the TOML tables
        (``{"method": {"learner": {...}, "backend": {"name": "xql"}}, ...}``)."""

    @staticmethod
    def load(
        path: Union[str, "os.PathLike[str]"],
        config: Optional[ConfigSource] = None,
        overrides: List[str] = ...,
    ) -> Learner:
        """The learner of a checkpoint written by :meth:`save` or by ``ipl train`` (whose
        run directory's ``config.toml`` gives the config); ``config`` replaces the config
        found. Raises MissingFileError, CheckpointError (another learner's file, damaged)."""

    def update(self, batch: Batch) -> Dict[str, float]:
        """One gradient update on ``batch``; returns its metrics (the names of
        ``metrics.csv``). Raises DataError (dtype, shape, NaN), DivergedError (a non-finite
        metric). Releases the GIL."""

    def train(self, sampler: Sampler, steps: int) -> Dict[str, float]:
        """``steps`` updates on ``sampler``'s batches in one Rust loop (``ipl train``'s,
        without evaluation or logs); a fresh learner first receives every pair of the sampler
        (``feedback_added``). Returns the last update's metrics. Releases the GIL."""

    def feedback_added(self, pairs: Batch) -> Dict[str, float]:
        """Hands the learner a set of labelled pairs at once; B-REX samples its reward's
        posterior on them, learners that train on the updates' batches do nothing. ``train``
        calls it on a fresh learner with every pair of its sampler; call it yourself before
        the first ``update`` when you drive the updates. Releases the GIL."""

    def preference_logits(self, pairs: Batch) -> npt.NDArray[np.float32]:
        """Logits of P(segment 2 ≻ segment 1), ``[E, B]``: one row per critic (IPL) or
        reward-model member (MR). Labels are ignored. Raises UnsupportedError for a learner
        without a preference model (oracle). Releases the GIL."""

    def label_accuracy(self, pairs: Batch) -> Optional[float]:
        """The label accuracy of :meth:`preference_logits`, as ``ipl train`` computes it: the
        fraction of (member, decided pair) entries, label ≠ 0.5, whose logit has the label's
        sign; ``None`` when every pair is a tie."""

    def act(self, obs: Array, deterministic: bool = True) -> npt.NDArray[np.float32]:
        """Actions for ``obs`` ``[N, obs_dim]`` → ``[N, act_dim]`` (or ``[obs_dim]`` →
        ``[act_dim]``): the policy's mean when ``deterministic``, else a sample from the
        learner's seeded RNG. Raises DataError for an empty batch or a wrong width. Releases
        the GIL."""

    @property
    def metrics(self) -> Dict[str, float]:
        """The metrics of the last update (empty before the first)."""

    @property
    def steps(self) -> int:
        """Updates made so far."""

    @property
    def parameter_count(self) -> int:
        """Trainable scalar parameters, targets excluded (what ``ipl report`` prints)."""

    @property
    def obs_dim(self) -> int:
        """Observation width."""

    @property
    def act_dim(self) -> int:
        """Action width."""

    @property
    def label(self) -> str:
        """The method's label: ``IPL-IQL``, ``MR-XQL``, ``Oracle AWAC``, …"""

    @property
    def seed(self) -> int:
        """The seed the learner was built from."""

    @property
    def config_toml(self) -> str:
        """The resolved run config as TOML (a run directory's ``config.toml``)."""

    def save(
        self, path: Union[str, "os.PathLike[str]"], sampler: Optional[Sampler] = None
    ) -> None:
        """Writes networks, optimiser states, counters and the RNG to a safetensors
        checkpoint, atomically; with ``sampler``, its position too, so that ``ipl train
        --resume`` on a run directory holding this file as ``last.safetensors`` (and
        :attr:`config_toml` as ``config.toml``) continues bit for bit."""

    def export_actor(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Writes the actor alone to a plain safetensors file for use without ipl:
        ``layers.{k}.weight`` ``[out, in]`` and ``layers.{k}.bias`` ``[out]`` (PyTorch
        ``nn.Linear``'s layout), ReLU between layers and tanh after the last. Raises
        UnsupportedError for the squashed (SAC) actor."""

class Sampler:
    """The seeded sampler of ``ipl train``: feedback batches drawn in epochs with one random
    window of ``subsample`` steps per batch, replay batches drawn with replacement; the two
    streams are independent, so the same data, settings and seed give the same batches as
    the CLI."""

    def __init__(
        self,
        prefs: Optional[Batch],
        replay: Optional[Batch] = None,
        *,
        pref_batch: int = 8,
        replay_batch: int = 256,
        subsample: Optional[int] = None,
        discount: float = 0.99,
        seed: int = 0,
        replay_window: Optional[int] = None,
    ) -> None:
        """A sampler over segment pairs ``prefs`` and/or replay transitions ``replay``
        (module docstring); actions of ``prefs`` are clipped to ±(1 − 1e-5) as the file reader
        does. With ``replay_window`` each replay transition comes with the window of that many
        steps of its trajectory ending at it (``sampler.replay_window``). Raises DataError,
        ConfigError (naming ``sampler.*``)."""

    @staticmethod
    def from_config(
        config: Union[ConfigSource, Mapping[str, Any]],
        *,
        seed: Optional[int] = None,
        overrides: List[str] = ...,
    ) -> Sampler:
        """The sampler ``ipl train`` builds for ``config`` (its ``[data]`` and
        ``[sampler]`` tables) and ``seed`` (default: ``train.seed``)."""

    def next(self) -> Dict[str, Any]:
        """The next batch, as :meth:`Learner.update` takes it."""

    def restore(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Moves the streams to where the checkpoint ``path`` (of ``ipl train``, or of
        :meth:`Learner.save` with a sampler) left them."""

def train(
    config: Union[ConfigSource, Mapping[str, Any]],
    out: Union[str, "os.PathLike[str]"],
    *,
    seed: Optional[int] = None,
    overrides: List[str] = ...,
    resume: bool = False,
    stop_after: Optional[int] = None,
    checkpoint_every: Optional[int] = None,
) -> Dict[str, Any]:
    """``ipl train`` as a call: runs (or, with ``resume``, continues) ``config`` into the run
    directory ``out`` (metrics.csv, eval.csv, TensorBoard, ``last``/``best`` checkpoints, and
    ``last`` every ``checkpoint_every`` updates too, as ``--checkpoint-every``);
    returns ``updates``, ``finished``, ``best_score``, ``last_score``. Releases the GIL."""

def d4rl_score(task: str, ret: float) -> float:
    """D4RL's normalised score of the undiscounted return ``ret``: 100·(ret − random) /
    (expert − random) with D4RL's reference returns of ``task`` (``hopper``, ``walker2d``,
    ``halfcheetah``; a data set name such as ``hopper-medium-expert-v2`` works too)."""

def read_preferences(path: Union[str, "os.PathLike[str]"]) -> Dict[str, npt.NDArray[np.float32]]:
    """A preference ``.npz`` (the Preference Transformer layout, float32 or float64) as
    float32 arrays, checked and with actions clipped to ±(1 − 1e-5) as ``ipl train`` reads it.
    Raises MissingFileError, DataError naming the file and the array."""

def read_transitions(path: Union[str, "os.PathLike[str]"]) -> Dict[str, npt.NDArray[np.float32]]:
    """A transition ``.npz`` (``obs``, ``action``, ``next_obs``, ``reward``, ``discount``; as
    ``ipl data convert`` writes it) as float32 arrays."""

def read_d4rl(path: Union[str, "os.PathLike[str]"]) -> Dict[str, Array]:
    """D4RL's ``qlearning_dataset`` view of an HDF5 file (``observations``, ``actions``,
    ``next_observations``, ``rewards``, ``terminals``). Needs a wheel built with the
    ``hdf5`` feature; raises UnsupportedError otherwise."""

def read_robomimic(path: Union[str, "os.PathLike[str]"]) -> Dict[str, Array]:
    """robomimic low-dimensional demos as one ``qlearning`` view (observation keys in the
    order of the Preference Transformer labels). Needs the ``hdf5`` feature."""
