"""Several seeds from Python threads on several cores: K learners (IPL-IQL, D4RL hopper
shape), each in its own thread with its own sampler, against one learner in one thread.
Every `Learner.train` releases the GIL, so the threads run at once.

    python benches/python/threads.py [--threads 2] [--updates 300] [--rounds 3]

Prints the total updates per second of K threads, of one thread, and their ratio (run it on
an otherwise idle machine: the ratio is bounded by the free cores).
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time

import numpy as np

import ipl
from overhead import ACT, OBS, PRESET, WINDOW, data


def learners(k: int) -> list[tuple[ipl.Learner, ipl.Sampler]]:
    prefs, replay = data(np.random.default_rng(0))
    return [
        (
            ipl.Learner.from_toml(PRESET, obs_dim=OBS, act_dim=ACT, seed=s),
            ipl.Sampler(prefs, replay, pref_batch=8, replay_batch=256, subsample=WINDOW, seed=s),
        )
        for s in range(k)
    ]


def throughput(pairs: list[tuple[ipl.Learner, ipl.Sampler]], updates: int) -> float:
    """Total updates per second of every learner training `updates` in its own thread."""
    threads = [threading.Thread(target=l.train, args=(s, updates)) for l, s in pairs]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return len(pairs) * updates / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    one, many = learners(1), learners(args.threads)
    throughput(one, 20), throughput(many, 20)  # warm-up
    t1, tk = [], []
    for r in range(args.rounds):
        t1.append(throughput(one, args.updates))
        tk.append(throughput(many, args.updates))
        print(f"round {r}: 1 thread {t1[-1]:.1f} updates/s, {args.threads} threads {tk[-1]:.1f} updates/s")
    a, b = statistics.median(t1), statistics.median(tk)
    print(f"median: 1 thread {a:.1f} updates/s, {args.threads} threads {b:.1f} updates/s: {b / a:.2f}x")


if __name__ == "__main__":
    main()
