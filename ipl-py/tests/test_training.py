"""A learner from a shipped preset trains from Python, and Python and `ipl train` are one
implementation: the same seed gives the same bytes, and a checkpoint continues in the other."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ipl
from conftest import BUILTIN, ROOT, SHORT, cli_train, run_cli, tensors


def held_out(seed: int, batches: int = 6) -> dict[str, np.ndarray]:
    """Pairs of the generated data, drawn by a sampler the learner does not train with."""
    s = ipl.Sampler.from_config(BUILTIN, seed=seed, overrides=["sampler.pref_batch=32"])
    parts = [s.next() for _ in range(batches)]
    keys = ["obs_1", "action_1", "obs_2", "action_2", "label"]
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def test_preference_accuracy_rises_over_200_updates() -> None:
    learner = ipl.Learner.from_toml(BUILTIN, seed=2)
    sampler = ipl.Sampler.from_config(BUILTIN, seed=2)
    pairs = held_out(seed=2)
    before = learner.label_accuracy(pairs)
    losses = [learner.update(sampler.next())["preference_loss"] for _ in range(200)]
    after = learner.label_accuracy(pairs)
    assert before is not None and after is not None
    assert after >= before + 0.15, (before, after)
    assert np.mean(losses[-20:]) < np.mean(losses[:20])
    assert learner.steps == 200
    assert learner.preference_logits(pairs).shape == (2, len(pairs["label"]))


def python_run(seed: int, updates: int, learner: ipl.Learner | None = None, sampler: ipl.Sampler | None = None) -> tuple[ipl.Learner, ipl.Sampler]:
    learner = learner or ipl.Learner.from_toml(BUILTIN, seed=seed, overrides=SHORT)
    sampler = sampler or ipl.Sampler.from_config(BUILTIN, seed=seed, overrides=SHORT)
    while learner.steps < updates:
        learner.update(sampler.next())
    return learner, sampler


def test_python_and_cli_give_the_same_checkpoint(ipl_bin: Path, tmp_path: Path) -> None:
    cli_train(ipl_bin, tmp_path / "cli", seed=3)
    learner, sampler = python_run(seed=3, updates=200)
    learner.save(tmp_path / "py.safetensors", sampler)
    cli, py = tensors(tmp_path / "cli" / "last.safetensors"), tensors(tmp_path / "py.safetensors")
    assert sorted(cli) == sorted(py)
    assert [k for k in cli if cli[k] != py[k]] == []
    # another seed gives other bytes: the comparison can fail
    other, _ = python_run(seed=4, updates=200)
    other.save(tmp_path / "other.safetensors")
    assert tensors(tmp_path / "other.safetensors")["critic.0"] != cli["critic.0"]


def test_a_python_checkpoint_resumes_in_the_cli(ipl_bin: Path, tmp_path: Path) -> None:
    cli_train(ipl_bin, tmp_path / "straight", seed=5)
    learner, sampler = python_run(seed=5, updates=100)
    run = tmp_path / "from_python"
    run.mkdir()
    (run / "config.toml").write_text(learner.config_toml)
    learner.save(run / "last.safetensors", sampler)
    run_cli(ipl_bin, "train", str(run / "config.toml"), "--quiet", "--out", str(run), "--resume")
    assert tensors(run / "last.safetensors") == tensors(tmp_path / "straight" / "last.safetensors")


def test_a_cli_checkpoint_resumes_in_python(ipl_bin: Path, tmp_path: Path) -> None:
    cli_train(ipl_bin, tmp_path / "straight", seed=6)
    cli_train(ipl_bin, tmp_path / "stopped", seed=6, extra=["--stop-after", "100"])
    ckpt = tmp_path / "stopped" / "last.safetensors"
    learner = ipl.Learner.load(ckpt)
    assert 100 <= learner.steps < 200
    sampler = ipl.Sampler.from_config(tmp_path / "stopped" / "config.toml")
    sampler.restore(ckpt)
    python_run(seed=6, updates=200, learner=learner, sampler=sampler)
    learner.save(tmp_path / "resumed.safetensors")
    assert tensors(tmp_path / "resumed.safetensors") == tensors(tmp_path / "straight" / "last.safetensors")


def test_save_and_load_give_the_same_actions(tmp_path: Path) -> None:
    learner, _ = python_run(seed=7, updates=20)
    learner.save(tmp_path / "a.safetensors")
    back = ipl.Learner.load(tmp_path / "a.safetensors")
    obs = np.random.default_rng(0).normal(size=(50, learner.obs_dim)).astype(np.float32)
    assert np.array_equal(learner.act(obs), back.act(obs))
    assert (back.steps, back.parameter_count, back.label) == (20, learner.parameter_count, "IPL-IQL")
    assert learner.act(obs[0]).shape == (learner.act_dim,)


def test_the_rust_loop_matches_the_python_loop() -> None:
    a, _ = python_run(seed=8, updates=30)
    b = ipl.Learner.from_toml(BUILTIN, seed=8, overrides=SHORT)
    b.train(ipl.Sampler.from_config(BUILTIN, seed=8, overrides=SHORT), 30)
    obs = np.linspace(-1, 1, 5 * a.obs_dim, dtype=np.float32).reshape(5, a.obs_dim)
    assert np.array_equal(a.act(obs), b.act(obs))
    assert a.metrics == b.metrics and "preference_loss" in a.metrics


def test_registered_names_from_a_dict() -> None:
    cfg = {
        "method": {
            "learner": {"name": "ipl", "preference": {"name": "plackett_luce"}},
            "backend": {"name": "xql"},
        },
        "data": {"source": "builtin"},
        "sampler": {"pref_batch": 8, "replay_batch": 64, "discount": 0.99},
    }
    learner = ipl.Learner.from_config(cfg, seed=1)
    assert learner.label.startswith("IPL-XQL")
    learner.train(ipl.Sampler.from_config(cfg, seed=1), 3)
    assert learner.steps == 3


def test_d4rl_score_uses_the_reference_returns() -> None:
    assert abs(ipl.envs.d4rl_score("hopper", -20.272305)) < 1e-9
    assert abs(ipl.envs.d4rl_score("hopper-medium-expert-v2", 3234.3) - 100.0) < 1e-9


def test_a_sampler_over_numpy_arrays_is_the_cli_sampler_over_the_file(tmp_path: Path) -> None:
    pairs = held_out(seed=9)  # 192 pairs of 16 steps
    # float64 on disk, as the Preference Transformer files are; actions beyond the ±(1 − 1e-5) clip
    f64 = {k: v.astype(np.float64) * (1.5 if k.startswith("action") else 1.0) for k, v in pairs.items()}
    file = tmp_path / "prefs.npz"
    np.savez(file, **f64)
    preset = ROOT / "configs" / "d4rl" / "hopper-medium-expert-v2" / "ipl_iql_labels_only.toml"
    cli = ipl.Sampler.from_config(preset, seed=4, overrides=[f'data.preferences="{file}"', "sampler.subsample=8"])
    with np.load(file) as f:
        mine = ipl.Sampler(dict(f), pref_batch=8, subsample=8, discount=0.99, seed=4)
    for _ in range(30):
        a, b = cli.next(), mine.next()
        assert sorted(a) == sorted(b)
        for k in a:
            assert np.array_equal(a[k], b[k]), k
    assert np.abs(b["action_1"]).max() == np.float32(1 - 1e-5)  # clipped as the file reader clips


def linear_pairs(n: int, seed: int) -> dict[str, np.ndarray]:
    """Pairs of 10-step segments (obs 4, act 2) labelled by the returns of one linear reward of
    [s, a]: what B-REX's reward can express (the built-in task's labels are not linear in
    [s, a]: a logistic regression on the segment sums is at chance on them)."""
    rng = np.random.default_rng(seed)
    seg = lambda d: rng.uniform(-1, 1, (n, 10, d)).astype(np.float32)  # noqa: E731
    o1, a1, o2, a2 = seg(4), seg(2), seg(4), seg(2)
    w = np.array([0.5, -1.0, 0.25, 0.8, 0.3, -0.6], dtype=np.float32)
    ret = lambda o, a: (np.concatenate([o, a], -1) @ w).sum(1)  # noqa: E731
    label = (ret(o2, a2) > ret(o1, a1)).astype(np.float32)
    return {"obs_1": o1, "action_1": a1, "obs_2": o2, "action_2": a2, "label": label}


def test_brex_samples_its_posterior_on_the_pairs_train_hands_it() -> None:
    cfg = {
        "method": {
            "learner": {"name": "mr", "reward": {"name": "brex", "chain": 40000, "burn_in": 4000}},
            "backend": {"name": "iql"},
        },
        "data": {"source": "builtin"},
        "sampler": {"pref_batch": 8, "replay_batch": 0, "discount": 0.99},
    }
    learner = ipl.Learner.from_config(cfg, obs_dim=4, act_dim=2, seed=1)
    assert learner.label == "B-REX-IQL"
    pairs = linear_pairs(200, seed=2)
    assert np.all(learner.preference_logits(pairs) == 0.0), "w = 0 before the fit"
    learner.train(ipl.Sampler(linear_pairs(300, seed=1), pref_batch=8), 2)
    accuracy = learner.label_accuracy(pairs)
    assert accuracy is not None and accuracy > 0.9, accuracy
    assert 0.0 < learner.metrics["brex_acceptance"] < 1.0
    # handing pairs over again samples the chain anew, from where its stream is
    again = learner.feedback_added(linear_pairs(300, seed=3))
    assert 0.0 < again["brex_acceptance"] < 1.0


def test_replay_windows_reach_python_and_go_back_into_an_update() -> None:
    # one trajectory of 12 steps whose observation row r is [r, r, r, r]
    t = 12
    obs = np.repeat(np.arange(t + 1, dtype=np.float32)[:, None], 4, axis=1)
    replay = {
        "obs": obs[:-1],
        "next_obs": obs[1:],
        "action": np.full((t, 2), 0.5, dtype=np.float32),
        "done": np.zeros(t, dtype=np.float32),
    }
    sampler = ipl.Sampler(linear_pairs(40, seed=1), replay, replay_batch=32, replay_window=5, seed=2)
    batch = sampler.next()
    rows = batch["obs"][:, 0].astype(int)
    assert np.array_equal(batch["window_valid"], np.minimum(rows + 1, 5))
    assert np.array_equal(batch["window_obs"][:, -1], batch["obs"])
    assert np.all(batch["window_obs"][rows == 0, :4] == 0.0)
    cfg = {
        "method": {
            "learner": {"name": "mr", "reward": {"name": "nmr", "embed": [8], "hidden": 4, "head": [4]}},
            "backend": {"name": "iql"},
        },
        "data": {"source": "builtin"},
        "sampler": {"pref_batch": 8, "replay_batch": 32, "discount": 0.99},
    }
    learner = ipl.Learner.from_config(cfg, obs_dim=4, act_dim=2, seed=1)
    learner.update(batch)
    # a window whose padding is not zero is refused, naming it
    bad = dict(batch)
    bad["window_obs"] = batch["window_obs"] + 1.0
    with pytest.raises(ipl.DataError, match="window padding"):
        learner.update(bad)
