#!/usr/bin/env python3
"""Success rate of each MetaWorldCollector episode kind (an episode succeeds if any step does).

    $IPL_PYTHON scripts/mw_kind_success.py [--episodes 100] [--seed 0] [TASK ...]

Prints one JSON line per (task, kind, epsilon) with the rate, mean length and wall time.
Kinds: the four of docs/algorithm.md §5.5 at epsilon 1.0, the reference's "within_env" wrong goal for
comparison, and the noise-free expert (epsilon 0).
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ipl-envs", "python"))
import ipl_sim  # noqa: E402

TASKS = ["button-press", "drawer-open", "sweep-into", "plate-slide", "assembly"]
RUNS = [("expert", 1.0), ("wrong_goal", 1.0), ("cross_env", 1.0), ("random", 1.0),
        ("within_env", 1.0), ("expert", 0.0), ("wrong_goal", 0.0), ("within_env", 0.0)]

parser = argparse.ArgumentParser()
parser.add_argument("tasks", nargs="*", default=TASKS)
parser.add_argument("--episodes", type=int, default=100)
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
for task in args.tasks:
    for kind, eps in RUNS:
        collector = ipl_sim.MetaWorldCollector(task, seed=args.seed, epsilon=eps)
        start, wins, steps = time.time(), 0, 0
        for _ in range(args.episodes):
            ep = collector.episode(kind)
            wins += bool(ep["success"].any())
            steps += len(ep["action"])
        print(json.dumps({"task": task, "kind": kind, "epsilon": eps,
                          "success": wins / args.episodes, "episodes": args.episodes,
                          "mean_len": steps / args.episodes,
                          "seconds": round(time.time() - start, 1)}), flush=True)
