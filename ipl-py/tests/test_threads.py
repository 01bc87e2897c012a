"""Every call that computes releases the GIL: a timer thread keeps ticking while one runs."""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np

import ipl
from conftest import BUILTIN


def ticks_during(call: Callable[[], object]) -> tuple[int, float]:
    """How often a 1 ms timer thread ran while `call` ran, and how long `call` took."""
    count = [0]
    running = threading.Event()
    done = threading.Event()

    def tick() -> None:
        running.set()
        while not done.is_set():
            count[0] += 1
            time.sleep(0.001)

    t = threading.Thread(target=tick)
    t.start()
    running.wait()
    start_count, start = count[0], time.perf_counter()
    call()
    elapsed = time.perf_counter() - start
    during = count[0] - start_count
    done.set()
    t.join()
    return during, elapsed


def test_update_act_and_train_release_the_gil() -> None:
    learner = ipl.Learner.from_toml(BUILTIN, seed=1, overrides=["sampler.replay_batch=20000"])
    sampler = ipl.Sampler.from_config(BUILTIN, seed=1, overrides=["sampler.replay_batch=20000"])
    batch = sampler.next()
    obs = np.zeros((200_000, learner.obs_dim), np.float32)
    for name, call in [
        ("update", lambda: learner.update(batch)),
        ("act", lambda: learner.act(obs)),
        ("train", lambda: learner.train(sampler, 3)),
    ]:
        during, elapsed = ticks_during(call)
        # one tick per ~1 ms while the call runs; a call holding the GIL leaves at most one
        assert elapsed > 0.02, f"{name} too short to tell ({elapsed:.3f} s)"
        assert during >= 5, f"{name}: timer ran {during} times in {elapsed:.3f} s"
