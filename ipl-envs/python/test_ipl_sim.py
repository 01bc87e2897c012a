"""Smoke test of ipl_sim.py: `$IPL_PYTHON ipl-envs/python/test_ipl_sim.py` (about 30 s).

Plain asserts, no pytest. Needs the venv from scripts/setup-python.sh.
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import ipl_sim  # noqa: E402


def check_step(task, action):
    obs, reward, terminated, truncated, success = task.step(action)
    assert obs.dtype == np.float64 and obs.shape == (task.obs_dim,)
    assert all(isinstance(v, bool) for v in (terminated, truncated, success))
    assert isinstance(reward, float)
    return obs


def test_gym_hopper():
    task = ipl_sim.GymTask("Hopper-v5", seed=0)
    assert (task.obs_dim, task.act_dim, task.max_episode_steps) == (11, 3, 1000)
    assert task.act_low == [-1.0] * 3 and task.act_high == [1.0] * 3
    first = task.reset()
    assert np.array_equal(first, ipl_sim.GymTask("Hopper-v5", seed=0).reset())
    assert np.array_equal(task.reset(seed=7), ipl_sim.GymTask("Hopper-v5", seed=0).reset(seed=7))
    check_step(task, np.zeros(3))
    qpos = np.linspace(0.0, 0.1, 6) + np.array([0, 1.25, 0, 0, 0, 0])
    obs = task.set_state(qpos, np.zeros(6))
    assert np.allclose(obs[:5], qpos[1:]) and np.allclose(obs[5:], 0.0)


def test_metaworld_task():
    task = ipl_sim.MetaWorldTask("drawer-open", goal_observable=False, seed=0)
    assert (task.obs_dim, task.act_dim, task.max_episode_steps) == (39, 4, 500)
    a, b = task.reset(), task.reset()
    assert not np.array_equal(a, b), "each reset draws a new drawer position"
    assert np.all(a[-3:] == 0.0), "goal hidden"
    assert np.array_equal(a, ipl_sim.MetaWorldTask("drawer-open", False, 0).reset())
    assert np.array_equal(task.reset(seed=0), a), "reset(seed) restarts the sequence"
    for t in range(500):
        _, _, _, truncated, _ = task.step(np.zeros(4))
        assert truncated == (t == 499)
    observable = ipl_sim.MetaWorldTask("drawer-open", goal_observable=True, seed=0)
    assert np.any(observable.reset()[-3:] != 0.0)


def test_expert_policy():
    task = ipl_sim.MetaWorldTask("button-press", goal_observable=True, seed=0)
    policy, obs, success = ipl_sim.expert_policy("button-press"), task.reset(), False
    for _ in range(500):
        obs, _, _, _, success = task.step(policy.get_action(obs))
        if success:
            break
    assert success


def test_collector():
    kinds = ("expert", "wrong_goal", "cross_env", "random")
    runs = []
    for _ in range(2):
        collector = ipl_sim.MetaWorldCollector("drawer-open", seed=3, epsilon=1.0)
        runs.append([collector.episode(k) for k in kinds])
    for ep, again in zip(*runs):
        assert ep.keys() == again.keys()
        for key in ep:
            assert np.array_equal(ep[key], again[key]), f"{key} not deterministic"
    other = ipl_sim.MetaWorldCollector("drawer-open", seed=4).episode("expert")
    assert not np.array_equal(other["obs"][0], runs[0][0]["obs"][0])
    for ep in runs[0]:
        n = len(ep["action"])
        assert ep["obs"].shape == (n + 1, 39) and ep["obs"].dtype == np.float32
        assert ep["action"].shape == (n, 4) and ep["action"].dtype == np.float32
        assert np.abs(ep["action"]).max() <= 1 - 1e-5 + 1e-7
        assert ep["reward"].dtype == ep["discount"].dtype == np.float32
        assert ep["done"].dtype == ep["success"].dtype == bool
        assert ep["done"][-1] and not ep["done"][:-1].any()
        assert n == 500 or ep["success"].sum() == 25
        assert ep["discount"][-1] == (1.0 if n == 500 else 0.0)
        assert np.all(ep["discount"][:-1] == 1.0)
    # the expert's twin starts where the data env starts (same rand_vec), goal aside
    c = ipl_sim.MetaWorldCollector("plate-slide", seed=0)
    c.env.reset()
    _, _, twin_obs = c._actor("expert")
    data_obs = c.env._get_obs()
    assert np.allclose(twin_obs[:36], data_obs[:36]) and np.all(data_obs[36:] == 0)


def test_robosuite():
    for name, dim in (("Lift", 49), ("PickPlaceCan", 53)):
        task = ipl_sim.RobosuiteTask(name, horizon=20, seed=0)
        assert (task.obs_dim, task.act_dim, task.max_episode_steps) == (dim, 7, 20)
        first = task.reset()
        assert first.shape == (dim,)
        assert np.array_equal(first, ipl_sim.RobosuiteTask(name, horizon=20, seed=0).reset())
        for t in range(20):
            _, reward, terminated, truncated, success = task.step(np.zeros(7))
            if terminated:
                break
        assert truncated and not success and reward == 0.0


if __name__ == "__main__":
    tests = [v for k, v in sorted(globals().items()) if k.startswith("test_")]
    for test in tests:
        test()
        print(f"ok {test.__name__}", flush=True)
    print(f"{len(tests)} passed, 0 failed")
