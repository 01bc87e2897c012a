"""Deploy a trained actor without ipl: export it to a plain safetensors file and run it in a
20-line PyTorch module.

    pip install ./ipl-py torch safetensors
    python examples/python/export_actor.py [--steps 500] [--out actor.safetensors]

Trains IPL-IQL on the built-in task (or give `--checkpoint` of any run with the tanh-mean
actor), exports the actor, loads it into `Actor` below and checks that it gives ipl's
deterministic actions, to 1e-5, on 100 observations.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import List

import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn

import ipl

ROOT = Path(__file__).resolve().parents[2]


class Actor(nn.Module):  # type: ignore[misc,unused-ignore]  # Any where torch is not installed
    """The exported policy: Linear layers, ReLU between them, tanh after the last."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        state = load_file(str(path))
        n = len(state) // 2
        shapes = [state[f"layers.{k}.weight"].shape for k in range(n)]
        self.layers = nn.ModuleList(nn.Linear(s[1], s[0]) for s in shapes)
        self.load_state_dict(state)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        for layer in self.layers[:-1]:
            x = torch.relu(layer(x))
        return torch.tanh(self.layers[-1](x))


def main(argv: List[str] | None = None) -> float:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, help="a learner checkpoint (default: train one)")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--out", type=Path, default=Path("actor.safetensors"))
    args = ap.parse_args(argv)
    if args.checkpoint:
        learner = ipl.Learner.load(args.checkpoint)
    else:
        config = ROOT / "configs" / "builtin" / "ipl_iql.toml"
        learner = ipl.Learner.from_toml(config, seed=1)
        learner.train(ipl.Sampler.from_config(config, seed=1), args.steps)
    learner.export_actor(args.out)

    actor = Actor(args.out)
    obs = np.random.default_rng(0).normal(size=(100, learner.obs_dim)).astype(np.float32)
    with torch.no_grad():
        torch_actions = actor(torch.from_numpy(obs)).numpy()
    gap = float(np.abs(torch_actions - learner.act(obs)).max())
    print(f"{args.out}: {len(actor.layers)} layers; largest difference from ipl's actions on 100 observations: {gap:.2e}")
    assert gap <= 1e-5, gap
    return gap


if __name__ == "__main__":
    main()
