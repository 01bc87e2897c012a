#!/usr/bin/env python3
"""What a disagreement round of an online IPL-SAC run scores, recomputed from its checkpoint.

    $IPL_PYTHON scripts/online_disagreement.py runs/metaworld_online_short/ipl_sac_drawer-open/seed=2/last.safetensors

The checkpoint must be one taken while the run runs (its `last.safetensors` until it ends): the
one written at the end holds no replay buffer.

Draws uniform candidate pairs of whole segments from the checkpoint's replay buffer, as a round
does (docs/algorithm.md §4.3), and scores them as `OfflineRL::preference_logits` does for IPL
with SAC and `use_soft_target = false` (§3.4): each critic's implicit rewards
`r_e = Q_e(s, a) − γ·V(s')` on the segment's `len − 1` transitions, with
`V(s') = mean_e Q̄_e(s', a')`, `a' = tanh(μ + σ·ε)` and target clipping at `1/(λ(1 − γ))`; the
logit `Σ r_e(σ²) − Σ r_e(σ¹)`; the score, the population std over critics of `sigmoid(logit)`.
It prints how large the logits are, how many candidates the critics split on, how many score at
the ceiling (`√2/3` for three members), and how often the ensemble mean agrees with the teacher
(undiscounted segment returns) on split and unsplit candidates. Its random draws are its own
(numpy, seeded), not the run's. The defaults are the online MetaWorld preset's; needs numpy.
"""
import argparse
import json
import struct

import numpy as np


def load(path):
    raw = open(path, "rb").read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for key, v in header.items():
        if key == "__metadata__":
            continue
        s, e = v["data_offsets"]
        t = np.frombuffer(raw[8 + n + s : 8 + n + e], dtype=np.float32)
        out[key] = t.reshape(v["shape"]).astype(np.float64)
    return out


def mlp(w, prefix, x):
    """`prefix.{0,2,…}` weights `[E, in, out]` and odd biases `[E, 1, out]`, ReLU between."""
    layers = len([k for k in w if k.startswith(prefix + ".")]) // 2
    for i in range(layers):
        x = x @ w[f"{prefix}.{2 * i}"] + w[f"{prefix}.{2 * i + 1}"]
        if i < layers - 1:
            x = np.maximum(x, 0)
    return x


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--candidates", type=int, default=1000, help="pairs drawn (a round: 10 × 100)")
    ap.add_argument("--keep", type=int, default=100, help="queries a round keeps")
    ap.add_argument("--segment-len", type=int, default=25)
    ap.add_argument("--discount", type=float, default=0.99)
    ap.add_argument("--lam", type=float, default=0.5, help="λ of the target clipping")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    w = load(a.checkpoint)
    if "online.replay.obs" not in w:
        raise SystemExit(
            f"{a.checkpoint}: no replay buffer (online.replay.*): only the checkpoints an online"
            " run takes while it runs hold one, not the one written when it ends"
        )
    rng = np.random.default_rng(a.seed)
    obs, act, ep, rew = (w["online.replay." + k] for k in ("obs", "action", "episode", "reward"))
    L, g, E = a.segment_len, a.discount, w["critic.0"].shape[0]
    act_dim = act.shape[1]
    lim = 1.0 / (a.lam * (1.0 - g))

    def critics(prefix, s, u):
        sa = np.concatenate([s, u], 1)
        return mlp(w, prefix, np.broadcast_to(sa, (E,) + sa.shape))[..., 0]

    def policy_sample(s):
        out = mlp(w, "actor.net", s[None])[0]
        mu, ell = out[:, :act_dim], out[:, act_dim:]
        sigma = np.exp(-5 + 3.5 * (np.tanh(ell) + 1))
        return np.tanh(mu + sigma * rng.standard_normal(mu.shape))

    def true_returns(starts):
        return rew[starts[:, None] + np.arange(L)[None]].sum(1)

    def implicit_returns(starts):
        idx = starts[:, None] + np.arange(L)[None]
        s, u = obs[idx[:, :-1]].reshape(-1, obs.shape[1]), act[idx[:, :-1]].reshape(-1, act_dim)
        s2 = obs[idx[:, 1:]].reshape(-1, obs.shape[1])
        v = np.clip(critics("critic_target", s2, policy_sample(s2)).mean(0), -lim, lim)
        r = critics("critic", s, u) - g * v[None]
        return r.reshape(E, len(starts), L - 1).sum(-1), r

    # starts of segments inside one episode, as `ReplayBuffer::segment_starts`
    whole = np.flatnonzero(ep[: len(ep) - L + 1] == ep[L - 1 :])
    pairs = rng.choice(whole, size=(a.candidates, 2))
    ret1, r = implicit_returns(pairs[:, 0])
    ret2, _ = implicit_returns(pairs[:, 1])
    logit = ret2 - ret1
    p = 1 / (1 + np.exp(-logit))
    score = p.std(0)
    # the largest population std of E values in [0, 1]: ⌊E/2⌋ of them at 0, the rest at 1
    ceiling = np.sqrt((E // 2) * (E - E // 2)) / E
    truth = true_returns(pairs[:, 1]) - true_returns(pairs[:, 0])
    split = (np.sign(logit) != np.sign(logit[0])).any(0)
    order = np.argsort(-score, kind="stable")
    agree = np.sign(logit.mean(0)) == np.sign(truth)
    decided = truth != 0
    print(f"replay rows {len(ep)}, critics {E}, candidates {a.candidates}")
    print(f"implicit reward per transition: rms {np.sqrt((r ** 2).mean()):.2f}")
    print("member |logit| 5/50/95th percentile:", np.percentile(np.abs(logit), [5, 50, 95]).round(1))
    print(f"member probabilities within 1e-3 of 0 or 1: {((p < 1e-3) | (p > 1 - 1e-3)).mean():.3f}")
    print(f"candidates the critics split on (sign): {split.sum()}")
    print(f"candidates scoring within 1e-3 of the ceiling {ceiling:.4f}: {(score > ceiling - 1e-3).sum()}")
    if a.candidates > a.keep:
        print(f"score of the {a.keep}th and the next: {score[order[a.keep - 1]]:.5f} {score[order[a.keep]]:.5f}")
    for name, m in (("all", decided), ("split", decided & split), ("unsplit", decided & ~split)):
        print(f"ensemble mean agrees with the teacher, {name}: {agree[m].mean():.3f} of {m.sum()}")


if __name__ == "__main__":
    main()
