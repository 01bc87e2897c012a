#!/usr/bin/env python3
"""Load time and peak memory of the D4RL episode view: ipl-data's reader vs h5py + numpy doing
the same load, on a generated 2M-transition D4RL-shaped file (obs 17, act 6), in one run.

    scripts/bench_d4rl_load.py [--rows 2000000] [--dir /tmp] [--repeats 3] [--no-build]

Generates (once) two files under --dir, never in the repository: one with next_observations
(as the D4RL v2 MuJoCo files have) and one without. For each, runs in fresh processes
  * `cargo bench -p ipl-data --features hdf5 --bench d4rl_load -- FILE` (release build), and
  * this script's `--h5py FILE` mode: h5py reads the arrays and numpy builds the same
    transitions (split at terminals/timeouts, s' = next row or next_observations at episode
    ends, actions clipped to +-(1 - 1e-5), discount 0.99 (1 - terminal), finiteness checked),
and reports the median load time and the peak resident memory (VmHWM) above the process's
baseline, as ratios to each other and to the raw array bytes in the file. Exits 1 when
ipl-data's peak exceeds 2.2x the raw array bytes (the target is "about twice").
Needs numpy and h5py.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

OBS, ACT = 17, 6
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def status_bytes(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    return 0


def generate(path, rows, with_next):
    import h5py

    if os.path.exists(path):
        return
    rng = np.random.default_rng(0)
    tmp = path + ".part"
    with h5py.File(tmp, "w") as f:
        obs = rng.standard_normal((rows, OBS), dtype=np.float32)
        f.create_dataset("observations", data=obs)
        if with_next:
            nxt = np.empty_like(obs)
            nxt[:-1] = obs[1:]
            nxt[-1] = obs[-1]
            f.create_dataset("next_observations", data=nxt)
            del nxt
        del obs
        f.create_dataset("actions", data=rng.uniform(-1, 1, (rows, ACT)).astype(np.float32))
        f.create_dataset("rewards", data=rng.standard_normal(rows, dtype=np.float32))
        timeouts = np.zeros(rows, dtype=bool)
        timeouts[999::1000] = True  # 1000-step episodes
        terminals = rng.random(rows) < 1e-3
        terminals &= ~timeouts
        timeouts[-1] = False
        terminals[-1] = False  # a trailing unfinished episode, as in real files
        f.create_dataset("terminals", data=terminals)
        f.create_dataset("timeouts", data=timeouts)
    os.replace(tmp, path)


def raw_bytes(path):
    import h5py

    with h5py.File(path, "r") as f:
        return sum(f[k].size * f[k].dtype.itemsize for k in f.keys())


def h5py_load(path, repeats):
    """The numpy equivalent of ipl_data::read_d4rl_episodes, in this (fresh) process."""
    import h5py

    baseline = status_bytes("VmRSS")
    lim = 1 - 1e-5
    times, rows = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        with h5py.File(path, "r") as f:
            obs = f["observations"][()]
            act = f["actions"][()]
            rew = f["rewards"][()]
            term = f["terminals"][()].astype(bool)
            tout = f["timeouts"][()].astype(bool)
            nxt_file = f["next_observations"][()] if "next_observations" in f else None
        ends = np.flatnonzero(term | tout)
        n = int(ends[-1]) + 1
        obs = obs[:n]
        for a in (obs, act, rew):
            if not np.isfinite(a).all():
                raise ValueError("non-finite")
        nxt = np.empty_like(obs)
        nxt[:-1] = obs[1:]
        nxt[ends] = nxt_file[ends] if nxt_file is not None else obs[ends]
        act = np.clip(act[:n], -lim, lim)
        rew = rew[:n].copy()
        discount = np.full(n, 0.99, dtype=np.float32)
        discount[ends[term[ends]]] = 0.0
        times.append(time.perf_counter() - t0)
        rows = n
        del obs, act, rew, nxt, nxt_file, discount, term, tout, ends
    times.sort()
    print(json.dumps({
        "loader": "h5py+numpy", "rows": rows, "median_s": times[len(times) // 2],
        "min_s": times[0], "baseline_rss": baseline, "peak_rss": status_bytes("VmHWM"),
    }))


def run_json(cmd, env=None):
    out = subprocess.run(cmd, cwd=REPO, env=env, check=True, capture_output=True, text=True)
    for line in reversed(out.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"no JSON from {cmd}:\n{out.stdout}\n{out.stderr}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=2_000_000)
    ap.add_argument("--dir", default=os.environ.get("TMPDIR", "/tmp"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-build", action="store_true", help="reuse the built bench binary")
    ap.add_argument("--h5py", metavar="FILE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.h5py:
        h5py_load(args.h5py, args.repeats)
        return 0

    bench = ["cargo", "bench", "-p", "ipl-data", "--features", "hdf5", "--bench", "d4rl_load", "--"]
    if not args.no_build:
        subprocess.run(bench[:-1] + ["--no-run"], cwd=REPO, check=True)
    status = 0
    print(f"{'file':<34} {'loader':<12} {'rows':>9} {'load s':>8} {'peak MB':>9} "
          f"{'peak/raw':>9}")
    summary = []
    for with_next in (True, False):
        name = f"ipl-bench-d4rl-{args.rows}{'-next' if with_next else ''}.hdf5"
        path = os.path.join(args.dir, name)
        generate(path, args.rows, with_next)
        raw = raw_bytes(path)
        ours = run_json(bench + [path, str(args.repeats)])
        theirs = run_json([sys.executable, os.path.abspath(__file__), "--h5py", path,
                           "--repeats", str(args.repeats)])
        assert ours["rows"] == theirs["rows"], (ours, theirs)
        for r in (ours, theirs):
            r["peak"] = r["peak_rss"] - r["baseline_rss"]
            print(f"{name:<34} {r['loader']:<12} {r['rows']:>9} {r['median_s']:>8.3f} "
                  f"{r['peak'] / 1e6:>9.1f} {r['peak'] / raw:>9.2f}")
        t_ratio = ours["median_s"] / theirs["median_s"]
        m_ratio = ours["peak"] / theirs["peak"]
        summary.append((name, raw, t_ratio, m_ratio, ours["peak"] / raw))
        if ours["peak"] > 2.2 * raw:
            status = 1
    print()
    for name, raw, t_ratio, m_ratio, own in summary:
        print(f"{name}: raw arrays {raw / 1e6:.1f} MB; ipl-data / h5py+numpy: load time "
              f"{t_ratio:.2f}x, peak memory {m_ratio:.2f}x; ipl-data peak = {own:.2f}x raw")
    if status:
        print("FAIL: ipl-data's peak exceeds 2.2x the raw array bytes")
    return status


if __name__ == "__main__":
    sys.exit(main())
