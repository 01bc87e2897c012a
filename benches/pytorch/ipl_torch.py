"""The PyTorch side of the benchmark comparison (docs/performance.md).

The same updates as ipl at the same shapes, written from docs/algorithm.md: IPL-IQL (§2, §3.1)
and MR-IQL (§4.1), with ensemble critics as one batched matmul (`torch.baddbmm`), PyTorch's Adam
and one thread, as a careful PyTorch user would write them.

  python ipl_torch.py time <workload> <seconds>   # one JSON line, like bench_update
  python ipl_torch.py check <workload> <dir>      # losses of the first update vs ipl's dump

`check` loads ipl's initial weights and batch (`bench_update -- <workload> --dump <dir>`), runs
one update and compares every loss to ipl's to 1e-4 relative and every parameter after the
update to the same update in f64, to 1e-5 (a thirtieth of Adam's first step; see `check` for
gradients below Adam's ε); it exits 1 on a mismatch.
"""

import json
import math
import sys
import time

import torch
from safetensors.torch import load_file

torch.set_num_threads(1)

# The workloads of src/bench.rs: widths and batch shapes of the shipped presets.
WORKLOADS = {
    "hopper-labels": dict(kind="ipl", obs=11, act=3, hidden=[256, 256], pairs=8, seg=64,
                          replay=0, lam=0.5, clip=True, expectile=0.7, beta=3.0),
    "hopper-replay": dict(kind="ipl", obs=11, act=3, hidden=[256, 256], pairs=8, seg=64,
                          replay=256, lam=0.5, clip=True, expectile=0.7, beta=3.0),
    "metaworld": dict(kind="ipl", obs=39, act=4, hidden=[256, 256, 256], pairs=16, seg=16,
                      replay=0, lam=0.5, clip=False, expectile=0.7, beta=4.0),
    "mr-hopper": dict(kind="mr", obs=11, act=3, hidden=[256, 256], pairs=8, seg=64, replay=0,
                      expectile=0.7, beta=3.0, reward_steps=20000, cosine_steps=1000000),
}
GAMMA, LR, RHO, CLIP_SCORE, WEIGHT_REPLAY = 0.99, 3e-4, 0.005, 100.0, 0.5


class Ensemble(torch.nn.Module):
    """E MLPs as one: weights [E, in, out], biases [E, 1, out], ReLU between, `out` at the end."""

    def __init__(self, members, dims, out=None):
        super().__init__()
        self.w = torch.nn.ParameterList(
            torch.nn.Parameter(torch.empty(members, i, o)) for i, o in zip(dims, dims[1:]))
        self.b = torch.nn.ParameterList(
            torch.nn.Parameter(torch.zeros(members, 1, o)) for o in dims[1:])
        for w in self.w:
            for e in range(members):
                torch.nn.init.orthogonal_(w.data[e].T)
        self.out = out

    def forward(self, x):  # x: [E, B, in]
        for layer, (w, b) in enumerate(zip(self.w, self.b)):
            x = torch.baddbmm(b, x, w)
            if layer + 1 < len(self.w):
                x = torch.relu(x)
        return self.out(x) if self.out else x

    def load(self, tensors, prefix):
        with torch.no_grad():
            for i, p in enumerate(self.params()):
                p.copy_(tensors[f"{prefix}.{i}"])

    def params(self):
        return [p for pair in zip(self.w, self.b) for p in pair]


class Actor(torch.nn.Module):
    """N(tanh(MLP(s)), diag σ²) with a state-independent log σ clamped to [−5, 2]."""

    def __init__(self, obs, hidden, act):
        super().__init__()
        self.mean = Ensemble(1, [obs] + hidden + [act], torch.tanh)
        self.log_std = torch.nn.Parameter(torch.zeros(act))

    def log_prob(self, obs, action):
        mu = self.mean(obs.unsqueeze(0))[0]
        log_std = self.log_std.clamp(-5.0, 2.0)
        z = (action - mu) / log_std.exp()
        return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    def load(self, tensors):
        self.mean.load(tensors, "actor.mean")
        with torch.no_grad():
            self.log_std.copy_(tensors["actor.log_std"].reshape(-1))


def adam(params):
    return torch.optim.Adam(params, lr=LR)


def masked_average(x, n_pref, replay):
    """M_w of docs/algorithm.md §0.2 with w = 0.5: D_p and D_o count equally when both exist."""
    if replay == 0:
        return x.mean()
    return (1 - WEIGHT_REPLAY) * x[..., :n_pref].mean() + WEIGHT_REPLAY * x[..., n_pref:].mean()


class Learner:
    def __init__(self, cfg, tensors=None):
        self.cfg = c = cfg
        dims = [c["obs"] + c["act"]] + c["hidden"] + [1]
        self.critic = Ensemble(2, dims)
        self.target = Ensemble(2, dims)
        self.value = Ensemble(1, [c["obs"]] + c["hidden"] + [1])
        self.actor = Actor(c["obs"], c["hidden"], c["act"])
        self.reward = Ensemble(1, dims) if c["kind"] == "mr" else None
        if tensors is not None:
            self.critic.load(tensors, "critic")
            self.target.load(tensors, "critic_target")
            self.value.load(tensors, "backend.value")
            self.actor.load(tensors)
            if self.reward:
                self.reward.load(tensors, "reward")
        else:
            self.target.load_state_dict(self.critic.state_dict())
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.critic_opt = adam(self.critic.parameters())
        self.value_opt = adam(self.value.parameters())
        self.actor_opt = adam(self.actor.parameters())
        if self.reward:
            self.reward_opt = adam(self.reward.parameters())
            self.actor_sched = torch.optim.lr_scheduler.CosineAnnealingLR(
                self.actor_opt, T_max=c["cosine_steps"])
        self.steps = 0

    def update(self, b):
        return self.ipl(b) if self.cfg["kind"] == "ipl" else self.mr(b)

    def step(self, opt, loss):
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def expectile_step(self, obs, q_hat, n_pref, replay):
        v = self.value(obs.unsqueeze(0))[0, :, 0]
        u = q_hat - v
        tau = self.cfg["expectile"]
        loss = masked_average(torch.where(u < 0, 1 - tau, tau) * u * u, n_pref, replay)
        self.step(self.value_opt, loss)
        return loss.item(), v.detach()

    def actor_step(self, obs, action, weights, n_pref, replay, plain_mean):
        logp = self.actor.log_prob(obs, action)
        loss = (-(weights * logp)).mean() if plain_mean else masked_average(
            -(weights * logp), n_pref, replay)
        self.step(self.actor_opt, loss)
        return loss.item()

    def polyak(self):
        with torch.no_grad():
            torch._foreach_lerp_(self.target.params(), self.critic.params(), RHO)

    def ipl(self, b):
        c, obs, action, next_obs, disc, sa, n_pref = self.cfg, *flatten(b)
        with torch.no_grad():
            q_hat = self.target(sa.expand(2, -1, -1))[..., 0].min(0).values
        value_loss, _ = self.expectile_step(obs, q_hat, n_pref, c["replay"])
        with torch.no_grad():
            v_next = self.value(next_obs.unsqueeze(0))[0, :, 0]
            if c["clip"]:
                lim = 1.0 / (c["lam"] * (1.0 - disc))
                v_next = torch.maximum(torch.minimum(v_next, lim), -lim)
        q = self.critic(sa.expand(2, -1, -1))[..., 0]
        r = q - disc * v_next
        p, s = c["pairs"], c["seg"] - 1
        r1 = r[:, : p * s].reshape(2, p, s).sum(-1)
        r2 = r[:, p * s: 2 * p * s].reshape(2, p, s).sum(-1)
        label = b["preference.label"].expand(2, -1)
        q_loss = torch.nn.functional.binary_cross_entropy_with_logits(r2 - r1, label)
        chi2 = c["lam"] * masked_average((r * r).mean(0), n_pref, c["replay"])
        self.step(self.critic_opt, q_loss + chi2)
        with torch.no_grad():
            adv = q_hat - self.value(obs.unsqueeze(0))[0, :, 0]
            w = torch.exp(c["beta"] * adv).clamp(max=CLIP_SCORE)
        actor_loss = self.actor_step(obs, action, w, n_pref, c["replay"], plain_mean=False)
        self.polyak()
        self.steps += 1
        return dict(value_loss=value_loss, q_loss=q_loss.item(), chi2_loss=chi2.item(),
                    actor_loss=actor_loss)

    def mr(self, b):
        c = self.cfg
        reward_loss = None
        if self.steps < c["reward_steps"]:
            def segment_return(o, a):
                x = torch.cat([o, a], -1).reshape(1, -1, c["obs"] + c["act"])
                return self.reward(x)[0, :, 0].reshape(c["pairs"], c["seg"]).sum(-1)
            logits = (segment_return(b["preference.obs_2"], b["preference.action_2"])
                      - segment_return(b["preference.obs_1"], b["preference.action_1"]))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, b["preference.label"])
            self.step(self.reward_opt, loss)
            reward_loss = loss.item()
        obs, action, next_obs, disc, sa, n_pref = flatten(b)
        with torch.no_grad():
            reward = self.reward(sa)[0, :, 0]
            q_hat = self.target(sa.expand(2, -1, -1))[..., 0].min(0).values
        value_loss, v_before = self.expectile_step(obs, q_hat, n_pref, c["replay"])
        w = torch.exp(c["beta"] * (q_hat - v_before)).clamp(max=CLIP_SCORE)
        actor_loss = self.actor_step(obs, action, w, n_pref, c["replay"], plain_mean=True)
        self.actor_sched.step()
        with torch.no_grad():
            y = reward + disc * self.value(next_obs.unsqueeze(0))[0, :, 0]
        q = self.critic(sa.expand(2, -1, -1))[..., 0]
        q_loss = ((q - y) ** 2).mean()
        self.step(self.critic_opt, q_loss)
        self.polyak()
        self.steps += 1
        out = dict(value_loss=value_loss, q_loss=q_loss.item(), actor_loss=actor_loss)
        if reward_loss is not None:
            out["reward_loss"] = reward_loss
        return out


def flatten(b):
    """Segment 1 of every pair, segment 2 of every pair, then D_o (docs/algorithm.md §2.1)."""
    parts = []
    for k in ("1", "2"):
        o, a = b[f"preference.obs_{k}"], b[f"preference.action_{k}"]
        parts.append((o[:, :-1].flatten(0, 1), a[:, :-1].flatten(0, 1), o[:, 1:].flatten(0, 1)))
    n_pref = 2 * parts[0][0].shape[0]
    disc = [torch.full((n_pref,), float(b["preference.discount"]))]
    if "replay.obs" in b:
        parts.append((b["replay.obs"], b["replay.action"], b["replay.next_obs"]))
        disc.append(b["replay.discount"])
    obs, action, next_obs = (torch.cat([p[i] for p in parts]) for i in range(3))
    disc = torch.cat(disc)
    return obs, action, next_obs, disc, torch.cat([obs, action], -1).unsqueeze(0), n_pref


def random_batch(c, gen):
    def r(*shape):
        return torch.rand(*shape, generator=gen) * 2 - 1
    b = {f"preference.{k}_{i}": r(c["pairs"], c["seg"], c[d])
         for i in ("1", "2") for k, d in (("obs", "obs"), ("action", "act"))}
    b["preference.label"] = torch.tensor([[0.0, 0.5, 1.0][i % 3] for i in range(c["pairs"])])
    b["preference.discount"] = torch.tensor(GAMMA)
    if c["replay"]:
        b["replay.obs"], b["replay.action"] = r(c["replay"], c["obs"]), r(c["replay"], c["act"])
        b["replay.next_obs"] = r(c["replay"], c["obs"])
        b["replay.discount"] = torch.full((c["replay"],), GAMMA)
    return b


def time_workload(name, seconds):
    c = WORKLOADS[name]
    gen = torch.Generator().manual_seed(2)
    learner = Learner(c)
    batches = [random_batch(c, gen) for _ in range(16)]
    for b in batches:
        learner.update(b)  # warm-up
    start, n = time.perf_counter(), 0
    while n == 0 or time.perf_counter() - start < seconds:
        learner.update(batches[n % len(batches)])
        n += 1
    s = time.perf_counter() - start
    print(json.dumps(dict(side="pytorch", workload=name, updates=n, seconds=round(s, 3),
                          updates_per_s=round(n / s, 3), torch=torch.__version__)))


EPS = 1e-8  # Adam's ε


def nets_of(learner):
    return [("critic", learner.critic), ("backend.value", learner.value),
            ("actor.mean", learner.actor.mean)] + ([("reward", learner.reward)]
                                                   if learner.reward else [])


def one_update(name, folder, dtype):
    torch.set_default_dtype(dtype)
    init = {k: v.to(dtype) for k, v in load_file(f"{folder}/init.safetensors").items()}
    batch = {k: v.to(dtype) if v.is_floating_point() else v
             for k, v in load_file(f"{folder}/batch.safetensors").items()}
    learner = Learner(WORKLOADS[name], init)
    losses = learner.update(batch)
    torch.set_default_dtype(torch.float32)
    return learner, losses, init


def check(name, folder):
    learner, ours, _ = one_update(name, folder, torch.float32)
    with open(f"{folder}/metrics.json") as f:
        theirs = json.load(f)
    worst = 0.0
    for key, value in ours.items():
        rel = abs(value - theirs[key]) / max(abs(theirs[key]), 1e-12)
        worst = max(worst, rel)
        print(f"{name:>14} {key:>12}: pytorch {value:.7g}  ipl {theirs[key]:.7g}  rel {rel:.1e}")
    # Adam's first step moves a parameter by Δ = lr·g/(|g| + ε): about ±lr = 3e-4 wherever
    # |g| ≫ ε, so a gradient of the wrong sign, or a zero one that came out as f32 noise, shows
    # as a difference of order lr. The reference is the same update in f64. Where the exact
    # gradient is below ε the step amplifies rounding (dΔ/dg = lr·ε/(|g| + ε)², over 10⁴), and
    # two f32 implementations differ there by more than 1e-5 (docs/performance.md); such an
    # entry is compared through the gradient its step implies, g = ε·Δ/(lr − |Δ|), to ε/2.
    exact, _, init = one_update(name, folder, torch.float64)
    grads = {id(p): st["exp_avg"] / 0.1  # m after one step is (1 − β₁)·g
             for opt in (exact.critic_opt, exact.value_opt, exact.actor_opt,
                         getattr(exact, "reward_opt", None)) if opt
             for p, st in opt.state.items()}
    after = load_file(f"{folder}/after.safetensors")
    moved = {"pytorch": 0.0, "ipl": 0.0}
    bad = 0
    for (prefix, net), (_, net64) in zip(nets_of(learner), nets_of(exact)):
        for i, (p, p64) in enumerate(zip(net.params(), net64.params())):
            key = f"{prefix}.{i}"
            ipl, truth = after[key].double(), p64.detach()
            diff = (ipl - truth).abs()
            for side, d in (("pytorch", (p.detach().double() - truth).abs()), ("ipl", diff)):
                moved[side] = max(moved[side], d.max().item())
            g = grads[id(p64)].reshape(truth.shape)
            step = init[key].reshape(truth.shape) - ipl
            implied = EPS * step / (LR - step.abs()).clamp_min(1e-30)
            ok = (diff <= 1e-5) | ((g.abs() < EPS) & ((implied - g).abs() <= EPS / 2))
            bad += (~ok).sum().item()
    print(f"{name:>14} parameters after one update, max |x − f64|: pytorch {moved['pytorch']:.1e}"
          f"  ipl {moved['ipl']:.1e}; ipl entries off: {bad}")
    if worst > 1e-4 or bad:
        print(f"{name}: losses differ by {worst:.1e} relative (limit 1e-4) or {bad} parameters "
              f"differ from the f64 update by more than 1e-5")
        sys.exit(1)


if __name__ == "__main__":
    mode, name, arg = sys.argv[1:4]
    if name not in WORKLOADS:
        sys.exit(f"no workload {name}; the PyTorch side has {', '.join(WORKLOADS)}")
    time_workload(name, float(arg)) if mode == "time" else check(name, arg)
