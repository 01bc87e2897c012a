"""Bad input raises the exception a Python user catches, naming the field; never a panic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ipl
from conftest import BUILTIN, ROOT


@pytest.fixture(scope="module")
def learner() -> ipl.Learner:
    return ipl.Learner.from_toml(BUILTIN, seed=1)


@pytest.fixture()
def batch() -> dict[str, np.ndarray]:
    return dict(ipl.Sampler.from_config(BUILTIN, seed=1).next())


def test_wrong_dtype(learner: ipl.Learner, batch: dict[str, np.ndarray]) -> None:
    batch["obs_1"] = batch["obs_1"].astype(np.complex64)
    with pytest.raises(ipl.DataError, match=r"batch\['obs_1'\].*dtype complex64"):
        learner.update(batch)
    batch["obs_1"] = "not an array"
    with pytest.raises(ValueError, match=r"batch\['obs_1'\]: expected a numpy array"):
        learner.update(batch)


def test_wrong_shape(learner: ipl.Learner, batch: dict[str, np.ndarray]) -> None:
    batch["action_2"] = batch["action_2"][:, :, 0]
    with pytest.raises(ipl.DataError, match=r"batch\['action_2'\]: expected shape \[B, S, act_dim\]"):
        learner.update(batch)
    batch = dict(ipl.Sampler.from_config(BUILTIN, seed=1).next())
    batch["obs"] = batch["obs"][:, :3]
    with pytest.raises(ipl.DataError, match="obs"):
        learner.update(batch)


def test_nan(learner: ipl.Learner, batch: dict[str, np.ndarray]) -> None:
    steps = learner.steps
    batch["obs_2"] = batch["obs_2"].copy()
    batch["obs_2"][1, 2, 3] = np.nan
    with pytest.raises(ipl.DataError, match="obs_2.*finite"):
        learner.update(batch)
    assert learner.steps == steps


def test_unknown_config_key() -> None:
    with pytest.raises(ipl.ConfigError, match="expectil") as e:
        ipl.Learner.from_toml(BUILTIN, overrides=["method.backend.expectil=0.7"])
    assert isinstance(e.value, ValueError)


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ipl.MissingFileError, match="no_such.toml"):
        ipl.Learner.from_toml(tmp_path / "no_such.toml")
    preset = ROOT / "configs" / "d4rl" / "hopper-medium-expert-v2" / "ipl_iql.toml"
    missing = tmp_path / "labels.npz"
    with pytest.raises(FileNotFoundError, match=r"labels.npz \(data.preferences\)"):
        ipl.Learner.from_toml(preset, overrides=[f'data.preferences="{missing}"'])
    with pytest.raises(ipl.MissingFileError):
        ipl.data.read_preferences(missing)
    with pytest.raises(ipl.MissingFileError):
        ipl.Learner.load(missing)


def test_a_damaged_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip archive")
    with pytest.raises(ipl.DataError, match="bad.npz"):
        ipl.data.read_preferences(bad)


def test_act_on_an_empty_batch(learner: ipl.Learner) -> None:
    with pytest.raises(ipl.DataError, match="N ≥ 1"):
        learner.act(np.zeros((0, learner.obs_dim), np.float32))
    with pytest.raises(ipl.DataError, match=r"\[N, 6\]"):
        learner.act(np.zeros((2, learner.obs_dim + 1), np.float32))


def test_a_sampler_refuses_bad_settings(batch: dict[str, np.ndarray]) -> None:
    prefs = {k: batch[k] for k in ["obs_1", "action_1", "obs_2", "action_2", "label"]}
    with pytest.raises(ipl.ConfigError, match="sampler.subsample"):
        ipl.Sampler(prefs, subsample=1)
    prefs["label"] = prefs["label"] * 3
    with pytest.raises(ipl.DataError, match="label"):
        ipl.Sampler(prefs)
