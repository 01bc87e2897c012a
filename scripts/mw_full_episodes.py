#!/usr/bin/env python3
"""A variant of the MetaWorld data-scaling dataset whose episodes all run their 500 steps.

    $IPL_PYTHON scripts/mw_full_episodes.py drawer-open data/metaworld_full/drawer-open_10000.npz

docs/algorithm.md §5.5 ends an episode at its 25th successful step, as the authors' script does.
The paper describes 400 episodes of 500 steps, "200,000 time-steps of data"; with the early end
the expert episodes here last 122 (button-press) and 200 (drawer-open) steps, so states at the
goal are rare. This script collects the same four kinds (100 episodes each, epsilon 1.0, seed 0)
with no early end, draws 2 x 10 000 windows of 25 steps uniformly from them (never across an
episode end) and labels each pair 1[R1 < R2] on discounted returns (gamma 0.99), in the
project's preference format. It is a diagnostic for docs/RESULTS.md, not a preset's dataset: its
windows are drawn with numpy, not with the generator's stream. Prints per kind the success rate,
the mean length and the mean number of successful steps. Needs metaworld (scripts/setup-python.sh).
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ipl-envs", "python"))
import ipl_sim  # noqa: E402

SEGMENT, GAMMA, PAIRS = 25, 0.99, 10000

parser = argparse.ArgumentParser()
parser.add_argument("task")
parser.add_argument("out")
parser.add_argument("--episodes", type=int, default=100, help="per kind")
args = parser.parse_args()

# no early end: every episode runs to MetaWorld's 500 steps
collector = ipl_sim.MetaWorldCollector(args.task, seed=0, epsilon=1.0, end_after_successes=None)
episodes, start = [], time.time()
for kind in ("expert", "wrong_goal", "cross_env", "random"):
    batch = [collector.episode(kind) for _ in range(args.episodes)]
    print(f"{kind}: success {np.mean([e['success'].any() for e in batch]):.2f}, "
          f"length {np.mean([len(e['action']) for e in batch]):.0f}, "
          f"successful steps {np.mean([e['success'].sum() for e in batch]):.1f} ({time.time() - start:.0f} s)",
          flush=True)
    episodes += batch

windows = [(i, t) for i, e in enumerate(episodes) for t in range(len(e["action"]) - SEGMENT + 1)]
picks = np.random.default_rng(0x5EED).integers(len(windows), size=2 * PAIRS)
weights = GAMMA ** np.arange(SEGMENT)
obs, action, ret = [], [], []
for k in picks:
    i, t = windows[k]
    e = episodes[i]
    # obs[0] is the reset observation, so obs[t] is the state action[t] was taken in
    obs.append(e["obs"][t:t + SEGMENT])
    action.append(e["action"][t:t + SEGMENT])
    ret.append(float((e["reward"][t:t + SEGMENT] * weights).sum()))
obs, action, ret = np.stack(obs).astype(np.float32), np.stack(action).astype(np.float32), np.array(ret)
os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
np.savez(args.out, obs_1=obs[:PAIRS], obs_2=obs[PAIRS:], action_1=action[:PAIRS],
         action_2=action[PAIRS:], label=(ret[:PAIRS] < ret[PAIRS:]).astype(np.float32))
print(f"wrote {args.out}: {sum(len(e['action']) for e in episodes)} transitions, {PAIRS} pairs")
