"""An exported actor, run by code that knows nothing of ipl, gives ipl's actions."""

from __future__ import annotations

import importlib.util
import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

import ipl
from conftest import BUILTIN, ROOT


def read_plain(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """A safetensors file's float32 tensors and metadata, read with the format's layout."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    data = raw[8 + n :]
    out = {}
    for k, v in header.items():
        assert v["dtype"] == "F32"
        a, b = v["data_offsets"]
        out[k] = np.frombuffer(data[a:b], np.float32).reshape(v["shape"])
    return out, meta


def test_the_exported_actor_in_numpy(tmp_path: Path) -> None:
    learner = ipl.Learner.from_toml(BUILTIN, seed=3)
    learner.train(ipl.Sampler.from_config(BUILTIN, seed=3), 50)
    learner.export_actor(tmp_path / "actor.safetensors")
    weights, meta = read_plain(tmp_path / "actor.safetensors")
    assert (meta["hidden_activation"], meta["output_activation"]) == ("relu", "tanh")
    n = int(meta["layers"])
    assert sorted(weights) == sorted(f"layers.{k}.{p}" for k in range(n) for p in ("weight", "bias"))
    obs = np.random.default_rng(1).normal(size=(100, learner.obs_dim)).astype(np.float32)
    x = obs
    for k in range(n):
        x = x @ weights[f"layers.{k}.weight"].T + weights[f"layers.{k}.bias"]
        x = np.maximum(x, 0) if k < n - 1 else np.tanh(x)
    assert np.abs(x - learner.act(obs)).max() <= 1e-5


@pytest.mark.skipif(importlib.util.find_spec("torch") is None, reason="PyTorch is not installed")
def test_the_pytorch_example(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "examples" / "python"))
    import export_actor

    assert export_actor.main(["--steps", "20", "--out", str(tmp_path / "actor.safetensors")]) <= 1e-5
