"""What driving ipl from Python costs: the IPL-IQL update loop at the D4RL hopper shape
(pairs of 100 steps cut to 64, 8 pairs and 256 replay transitions per update, obs 11, act 3),
once as one Rust loop (`Learner.train` over an `ipl.Sampler`) and once from Python with a numpy
batch built in Python every step (`Learner.update`), interleaved so that machine noise hits both.

    python benches/python/overhead.py [--rounds 7] [--updates 200]

Prints updates per second of each loop per round, the medians, and the Python loop's loss in %.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Dict

import numpy as np
import numpy.typing as npt

import ipl

ROOT = Path(__file__).resolve().parents[2]
PRESET = ROOT / "configs" / "d4rl" / "hopper-medium-expert-v2" / "ipl_iql.toml"
OBS, ACT, PAIRS, SEG, WINDOW, REPLAY = 11, 3, 100, 100, 64, 100_000
F32 = npt.NDArray[np.float32]


def data(rng: np.random.Generator) -> tuple[Dict[str, F32], Dict[str, F32]]:
    """Random data of the D4RL hopper shape (values do not change the work of an update)."""

    def f(*shape: int) -> F32:
        return rng.standard_normal(shape, dtype=np.float32)

    prefs = {
        "obs_1": f(PAIRS, SEG, OBS),
        "action_1": np.tanh(f(PAIRS, SEG, ACT)),
        "obs_2": f(PAIRS, SEG, OBS),
        "action_2": np.tanh(f(PAIRS, SEG, ACT)),
        "label": rng.choice(np.array([0.0, 0.5, 1.0], np.float32), PAIRS),
    }
    replay = {
        "obs": f(REPLAY, OBS),
        "action": np.tanh(f(REPLAY, ACT)),
        "next_obs": f(REPLAY, OBS),
        "done": (rng.random(REPLAY) < 0.001).astype(np.float32),
    }
    return prefs, replay


def python_batch(rng: np.random.Generator, prefs: Dict[str, F32], replay: Dict[str, F32]) -> Dict[str, F32]:
    """One batch built in Python: 8 pairs cut to one random 64-step window, 256 transitions."""
    pairs = rng.choice(PAIRS, 8, replace=False)
    start = int(rng.integers(0, SEG - WINDOW + 1))
    batch = {k: np.ascontiguousarray(v[pairs, start : start + WINDOW]) for k, v in prefs.items() if k != "label"}
    batch["label"] = prefs["label"][pairs]
    rows = rng.integers(0, REPLAY, 256)
    batch.update({k: v[rows] for k, v in replay.items()})
    return batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--updates", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    prefs, replay = data(rng)
    rust_l = ipl.Learner.from_toml(PRESET, obs_dim=OBS, act_dim=ACT, seed=1)
    py_l = ipl.Learner.from_toml(PRESET, obs_dim=OBS, act_dim=ACT, seed=1)
    sampler = ipl.Sampler(prefs, replay, pref_batch=8, replay_batch=256, subsample=WINDOW, seed=1)
    rust_l.train(sampler, 20)  # warm-up: first-touch allocations, caches
    for _ in range(20):
        py_l.update(python_batch(rng, prefs, replay))
    rust, py = [], []
    def rust_loop() -> None:
        t = time.perf_counter()
        rust_l.train(sampler, args.updates)
        rust.append(args.updates / (time.perf_counter() - t))

    def python_loop() -> None:
        t = time.perf_counter()
        for _ in range(args.updates):
            py_l.update(python_batch(rng, prefs, replay))
        py.append(args.updates / (time.perf_counter() - t))

    for r in range(args.rounds):
        # alternate which loop goes first, so neither always runs on a warmer machine
        for loop in (rust_loop, python_loop) if r % 2 == 0 else (python_loop, rust_loop):
            loop()
        print(f"round {r}: Rust loop {rust[-1]:7.1f} updates/s, Python loop {py[-1]:7.1f} updates/s")
    mr, mp = statistics.median(rust), statistics.median(py)
    print(f"median: Rust loop {mr:.1f} updates/s, Python-driven loop {mp:.1f} updates/s: "
          f"the Python loop loses {100 * (1 - mp / mr):.1f} % of updates per second")


if __name__ == "__main__":
    main()
