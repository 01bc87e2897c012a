"""IPL-IQL on the Preference Transformer hopper-medium-expert human labels, trained from
numpy and evaluated in your own Gymnasium loop.

    pip install ./ipl-py "gymnasium[mujoco]"
    python examples/python/hopper_labels.py PATH/num100_human_train.npz [--steps 50000]

The labels file is the IPL authors' `datasets/preference_transformer/hopper-medium-expert-v2/
num100_human_train.npz` (README: Data). D_o = D_p: the learner sees the 100 labelled segment
pairs only, as in docs/RESULTS.md §1 (the `ipl_iql_labels_only` preset). Every `eval_every`
updates it plays `--episodes` episodes of `Hopper-v5` with `learner.act` and prints the D4RL
score.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import List

import numpy as np

import ipl

PRESET = Path(__file__).resolve().parents[2] / "configs" / "d4rl" / "hopper-medium-expert-v2" / "ipl_iql_labels_only.toml"


def evaluate(learner: ipl.Learner, episodes: int, seed: int) -> List[float]:
    """D4RL scores of deterministic episodes of Hopper-v5 (1000 steps at most)."""
    import gymnasium as gym

    env = gym.make("Hopper-v5")
    scores = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        ret, done = 0.0, False
        while not done:
            action = learner.act(np.asarray(obs, dtype=np.float32))
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = bool(terminated or truncated)
        scores.append(ipl.envs.d4rl_score("hopper", ret))
    env.close()
    return scores


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("labels", type=Path, help="num100_human_train.npz")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-every", type=int, default=5_000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    # The user's own arrays (float64 in the file; converted once).
    with np.load(args.labels) as f:
        prefs = {k: f[k] for k in ["obs_1", "action_1", "obs_2", "action_2", "label"]}
    _, _, obs_dim = prefs["obs_1"].shape
    act_dim = prefs["action_1"].shape[2]
    learner = ipl.Learner.from_toml(PRESET, obs_dim=obs_dim, act_dim=act_dim, seed=args.seed)
    sampler = ipl.Sampler(prefs, pref_batch=8, subsample=64, discount=0.99, seed=args.seed)
    print(f"{learner}: {len(prefs['label'])} labelled pairs")
    for step in range(args.steps):
        metrics = learner.update(sampler.next())
        if step % args.eval_every == 0 or step == args.steps - 1:
            scores = evaluate(learner, args.episodes, seed=1000)
            print(
                f"step {step:6d}  preference_loss {metrics['preference_loss']:.3f}  "
                f"D4RL score {np.mean(scores):6.1f} ± {np.std(scores):5.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
