#!/usr/bin/env python3
"""Synthetic replay files and human-label pickles, with the joins Python computes, for the
ipl-data tests (`ipl-data/tests/pt_join.rs`).

Writes into OUT_DIR:
  d4rl.hdf5                      D4RL layout (h5py), with next_observations and infos/*
  pt/indices_num40_q{L}          PT pickles (protocol 4): numpy int32 arrays of 60 starts,
  pt/indices_2_num40_q{L}        and label_human, a list of 40 ints in {-1, 0, 1}
  pt/label_human
  uni/{indices_1,indices_2,human_label}_domain_mujoco_env_synthetic-v2_num_30_len_{L}_<id>.pkl
                                 Uni-RLHF pickles: numpy int64 arrays (default protocol)
  expected_pt_train.npz          the PT join (all queries), preference npz keys
  expected_pt_eval.npz           the PT join with num_query = 4 (the last 4 queries)
  expected_uni.npz               the Uni-RLHF join (all queries)
  robomimic.hdf5                 robomimic layout, 12 demos (demo_0 … demo_11)
  expected_robomimic.npz         its episode view (transition npz keys)
  expected_robomimic_order.txt   list(f["data"].keys()) as h5py gives it

The joins follow d4rl.qlearning_dataset (terminate_on_end=False) and PT's
load_queries_with_indices (JaxPref/reward_transform.py) line for line: loop over range(N - 1),
skip rows with timeouts[i], next_observations[k] = observations[i + 1], actions clipped to
+-0.999, query_range = arange(len(labels) - num_query, len(labels)), segment = rows
[start, start + L), label -1 -> 0.5, 0 -> 0, 1 -> 1.

Usage: make_pt_fixture.py OUT_DIR [--segment-len L]   (needs numpy and h5py)
"""
import argparse
import os
import pickle

import h5py
import numpy as np

OBS_DIM, ACT_DIM, ROWS = 3, 2, 400


def d4rl_arrays():
    i = np.arange(ROWS, dtype=np.float32)[:, None]
    k = np.arange(OBS_DIM, dtype=np.float32)[None, :]
    obs = (i * 4 + k * 0.25).astype(np.float32)
    j = np.arange(ACT_DIM)[None, :]
    act = ((((np.arange(ROWS)[:, None] * 7 + j * 3) % 25) - 12) / 10).astype(np.float32)
    rew = ((np.arange(ROWS) % 13) * 0.5).astype(np.float32)
    terminals = np.zeros(ROWS, dtype=bool)
    timeouts = np.zeros(ROWS, dtype=bool)
    terminals[[123, 271]] = True
    timeouts[[49, 99, 173, 223, 321, 371]] = True
    # rows 372..399: a trailing episode with no end
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    ends = np.flatnonzero(terminals | timeouts)
    nxt[ends] = obs[ends] + 1000.0  # the true final observation differs from the next row
    nxt[-1] = obs[-1] + 1000.0
    return obs, act, rew, terminals, timeouts, nxt


def qlearning_dataset(d):
    """d4rl.qlearning_dataset with terminate_on_end=False and timeouts present."""
    n = d["rewards"].shape[0]
    obs_, next_obs_, action_, reward_, done_ = [], [], [], [], []
    for i in range(n - 1):
        if d["timeouts"][i]:
            continue
        obs_.append(d["observations"][i].astype(np.float32))
        next_obs_.append(d["observations"][i + 1].astype(np.float32))
        action_.append(d["actions"][i].astype(np.float32))
        reward_.append(d["rewards"][i].astype(np.float32))
        done_.append(bool(d["terminals"][i]))
    return {
        "observations": np.array(obs_),
        "actions": np.array(action_),
        "next_observations": np.array(next_obs_),
        "rewards": np.array(reward_),
        "terminals": np.array(done_),
    }


def load_queries(dataset, num_query, len_query, saved_indices, saved_labels):
    """PT's load_queries_with_indices, the parts that make the npz IPL ships."""
    obs_dim = dataset["observations"].shape[-1]
    act_dim = dataset["actions"].shape[-1]
    o1 = np.zeros((num_query, len_query, obs_dim))
    o2 = np.zeros((num_query, len_query, obs_dim))
    a1 = np.zeros((num_query, len_query, act_dim))
    a2 = np.zeros((num_query, len_query, act_dim))
    query_range = np.arange(len(saved_labels) - num_query, len(saved_labels))
    for query_count, i in enumerate(query_range):
        for temp_count in range(2):
            start_idx = saved_indices[temp_count][i]
            end_idx = start_idx + len_query
            obs_seq = dataset["observations"][start_idx:end_idx]
            act_seq = dataset["actions"][start_idx:end_idx]
            if temp_count == 0:
                o1[query_count], a1[query_count] = obs_seq, act_seq
            else:
                o2[query_count], a2[query_count] = obs_seq, act_seq
    human = np.zeros((len(saved_labels), 2))
    human[np.array(saved_labels) == 0, 0] = 1.0
    human[np.array(saved_labels) == 1, 1] = 1.0
    human[np.array(saved_labels) == -1] = 0.5
    human = human[query_range]
    return o1, a1, o2, a2, human[:, 1]


def save_pref_npz(path, parts):
    o1, a1, o2, a2, y = (np.asarray(p, dtype=np.float32) for p in parts)
    np.savez_compressed(path, obs_1=o1, action_1=a1, obs_2=o2, action_2=a2, label=y)


def write_robomimic(path, rng):
    keys = ["object", "robot0_joint_pos", "robot0_eef_pos"]
    widths = {"object": 4, "robot0_joint_pos": 2, "robot0_eef_pos": 3}
    obs_l, next_l, act_l, rew_l, disc_l = [], [], [], [], []
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        f.create_group("mask").create_dataset("train", data=np.array([b"demo_0"]))
        lengths = {}
        for d in range(12):
            t = 3 + (d * 5) % 7
            lengths[d] = t
            g = data.create_group(f"demo_{d}")
            og, ng = g.create_group("obs"), g.create_group("next_obs")
            full = {}
            for key in keys:
                base = rng.integers(-50, 50, size=(t + 1, widths[key])).astype(np.float64) / 4
                full[key] = base
                og.create_dataset(key, data=base[:t])
                ng.create_dataset(key, data=base[1:])
            og.create_dataset("unused_image", data=np.zeros((t, 2, 2), dtype=np.uint8))
            act = (rng.integers(-12, 13, size=(t, 2)) / 10).astype(np.float64)
            rew = np.zeros(t)
            rew[-1] = 1.0
            dones = np.zeros(t, dtype=np.int64)
            if d == 5:
                dones[1] = 1  # a done before the end: discount 0 there too
            g.create_dataset("actions", data=act)
            g.create_dataset("rewards", data=rew)
            g.create_dataset("dones", data=dones)
        order = list(f["data"].keys())
        for name in order:
            g = f["data"][name]
            t = g["actions"].shape[0]
            obs = np.concatenate([g["obs"][k][()] for k in keys], axis=1)
            last = np.concatenate([g["next_obs"][k][-1:] for k in keys], axis=1)
            obs_full = np.concatenate([obs, last], axis=0)
            done = g["dones"][()].astype(bool)
            done[-1] = True
            obs_l.append(obs_full[:-1])
            next_l.append(obs_full[1:])
            act_l.append(np.clip(g["actions"][()], -(1 - 1e-5), 1 - 1e-5))
            rew_l.append(g["rewards"][()])
            disc_l.append(0.99 * (1 - done))
    expected = {
        "obs": np.concatenate(obs_l),
        "action": np.concatenate(act_l),
        "next_obs": np.concatenate(next_l),
        "reward": np.concatenate(rew_l),
        "discount": np.concatenate(disc_l),
    }
    return order, {k: v.astype(np.float32) for k, v in expected.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir")
    ap.add_argument("--segment-len", type=int, default=8)
    args = ap.parse_args()
    out, seg = args.out_dir, args.segment_len
    os.makedirs(os.path.join(out, "pt"), exist_ok=True)
    os.makedirs(os.path.join(out, "uni"), exist_ok=True)
    rng = np.random.default_rng(0)

    obs, act, rew, terminals, timeouts, nxt = d4rl_arrays()
    with h5py.File(os.path.join(out, "d4rl.hdf5"), "w") as f:
        f.create_dataset("observations", data=obs)
        f.create_dataset("actions", data=act)
        f.create_dataset("rewards", data=rew)
        f.create_dataset("terminals", data=terminals)
        f.create_dataset("timeouts", data=timeouts)
        f.create_dataset("next_observations", data=nxt)
        f.create_dataset("infos/qpos", data=np.zeros((ROWS, 2), dtype=np.float32))
        f.create_group("metadata").attrs["algorithm"] = "synthetic"
    raw = dict(observations=obs, actions=act, rewards=rew, terminals=terminals, timeouts=timeouts)
    ds = qlearning_dataset(raw)
    ds["actions"] = np.clip(ds["actions"], -0.999, 0.999)
    n_q = ds["observations"].shape[0]

    # PT: 60 starts per file, 40 labels (like hopper-medium-expert: 500 starts, 100 labels).
    idx1 = rng.integers(0, n_q - seg + 1, size=60).astype(np.int32)
    idx2 = rng.integers(0, n_q - seg + 1, size=60).astype(np.int32)
    idx1[0], idx2[1] = n_q - seg, 0  # the extreme valid starts
    labels = [int(v) for v in rng.choice([-1, 0, 1], size=40)]
    tail = f"40_q{seg}"
    for name, obj in [
        (f"indices_num{tail}", idx1),
        (f"indices_2_num{tail}", idx2),
        ("label_human", labels),
    ]:
        with open(os.path.join(out, "pt", name), "wb") as fp:
            pickle.dump(obj, fp, protocol=4)
    save_pref_npz(
        os.path.join(out, "expected_pt_train.npz"),
        load_queries(ds, len(labels), seg, [idx1, idx2], labels),
    )
    save_pref_npz(
        os.path.join(out, "expected_pt_eval.npz"),
        load_queries(ds, 4, seg, [idx1, idx2], labels),
    )

    # Uni-RLHF: int64 arrays of equal length, default pickle protocol.
    u1 = rng.integers(0, n_q - seg + 1, size=30).astype(np.int64)
    u2 = rng.integers(0, n_q - seg + 1, size=30).astype(np.int64)
    ul = rng.choice([-1, 0, 1], size=30).astype(np.int64)
    suffix = f"_domain_mujoco_env_synthetic-v2_num_30_len_{seg}_0123456789abcdef"
    for prefix, obj in [("indices_1", u1), ("indices_2", u2), ("human_label", ul)]:
        with open(os.path.join(out, "uni", prefix + suffix + ".pkl"), "wb") as fp:
            pickle.dump(obj, fp)
    save_pref_npz(
        os.path.join(out, "expected_uni.npz"),
        load_queries(ds, len(ul), seg, [u1, u2], ul),
    )

    order, expected = write_robomimic(os.path.join(out, "robomimic.hdf5"), rng)
    np.savez_compressed(os.path.join(out, "expected_robomimic.npz"), **expected)
    with open(os.path.join(out, "expected_robomimic_order.txt"), "w") as fp:
        fp.write("\n".join(order) + "\n")
    print(f"wrote fixtures to {out} (qlearning view: {n_q} rows, segment length {seg})")


if __name__ == "__main__":
    main()
