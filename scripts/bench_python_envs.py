#!/usr/bin/env python3
"""Pure-Python env steps/s, to set next to the Rust benches (pyo3 and native MuJoCo).

    $IPL_PYTHON scripts/bench_python_envs.py [--steps 20000] [--repeats 3] [--seed 0]
                                             [--only hopper|metaworld]
        [--only hopper|metaworld]

Uniform random actions from a seeded Generator, resetting whenever an episode ends (the reset
time is included). One JSON line per env, {"env": ..., "steps_per_s": ...} (median of the
repeats), for gymnasium Hopper-v5 and Meta-World drawer-open-v3, each raw and through ipl_sim.
`--only hopper` needs just gymnasium[mujoco] (e.g. the mujoco-3.17.0 venv), `--only metaworld`
just metaworld. Run it with nothing else busy on the machine; it uses one core.
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ipl-envs", "python"))
import ipl_sim  # noqa: E402


def raw_gym(seed):
    import gymnasium

    env = gymnasium.make("Hopper-v5")
    env.reset(seed=seed)

    def step(action):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    return step, 3


def raw_metaworld(seed):
    env = ipl_sim._mw_env("drawer-open", False, seed)
    env.reset()

    def step(action):
        if env.step(action)[3]:
            env.reset()

    return step, 4


def wrapped(task):
    task.reset()

    def step(action):
        _, _, terminated, truncated, _ = task.step(action)
        if terminated or truncated:
            task.reset()

    return step, task.act_dim


BENCHES = {
    "Hopper-v5 (gymnasium, raw)": raw_gym,
    "Hopper-v5 (ipl_sim.GymTask)": lambda seed: wrapped(ipl_sim.GymTask("Hopper-v5", seed)),
    "drawer-open-v3 (metaworld, raw)": raw_metaworld,
    "drawer-open-v3 (ipl_sim.MetaWorldTask)":
        lambda seed: wrapped(ipl_sim.MetaWorldTask("drawer-open", False, seed)),
}

parser = argparse.ArgumentParser()
parser.add_argument("--steps", type=int, default=20000)
parser.add_argument("--repeats", type=int, default=3)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--only", choices=("hopper", "metaworld"),
                    help="one family (a venv may hold only one of them: MuJoCo 3.17 vs 3.3)")
args = parser.parse_args()
prefix = {"hopper": "Hopper", "metaworld": "drawer-open", None: ""}[args.only]
for name, make in BENCHES.items():
    if not name.startswith(prefix):
        continue
    rates = []
    for _ in range(args.repeats):
        step, act_dim = make(args.seed)
        actions = np.random.default_rng(args.seed).uniform(-1, 1, (args.steps, act_dim))
        start = time.perf_counter()
        for action in actions:
            step(action)
        rates.append(args.steps / (time.perf_counter() - start))
    print(json.dumps({"env": name, "steps_per_s": round(statistics.median(rates), 1),
                      "steps": args.steps, "repeats": args.repeats}), flush=True)
