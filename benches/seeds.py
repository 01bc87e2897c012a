"""Machine throughput for K seeds at once (docs/performance.md): K processes against one
process with K threads (`ipl train --seeds`), and PyTorch's K processes when its venv exists.

  python3 benches/seeds.py [--workload hopper-replay] [--ks 1,2,5] [--rounds 3] [--seconds 10]

Every process or thread trains its own agent on one thread; the rate is the sum over the K
agents of their updates per second. The arrangements run in turn in each round, their order
rotating from round to round, so each sees the machine in the same state. Build first:
`cargo build --release --example bench_update`; PyTorch's venv comes from
`benches/pytorch/setup.sh`.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from datetime import date

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
IPL = os.path.join(ROOT, "target", "release", "examples", "bench_update")
VENV_PY = os.path.join(os.environ.get("IPL_BENCH_VENV", os.path.join(ROOT, ".bench-venv")),
                       "bin", "python")
TORCH = os.path.join(HERE, "pytorch", "ipl_torch.py")
ONE_THREAD = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def rate_of(procs):
    """Waits for the processes and sums the rates their last JSON lines report."""
    total = 0.0
    for p in procs:
        out, err = p.communicate()
        if p.returncode != 0:
            sys.exit(f"{' '.join(p.args)} failed ({p.returncode}):\n{err}")
        total += json.loads(out.strip().splitlines()[-1])["updates_per_s"]
    return total


def start(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ONE_THREAD)


def arrangement(name, workload, k, seconds):
    secs = str(seconds)
    if name == "ipl, K threads":
        return rate_of([start([IPL, workload, secs, "--agents", str(k)])])
    if name == "ipl, K processes":
        return rate_of([start([IPL, workload, secs]) for _ in range(k)])
    return rate_of([start([VENV_PY, TORCH, "time", workload, secs]) for _ in range(k)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workload", default="hopper-replay")
    ap.add_argument("--ks", default="1,2,5")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    if not os.path.exists(IPL):
        sys.exit(f"{IPL} is missing: cargo build --release --example bench_update")
    names = ["ipl, K threads", "ipl, K processes"]
    if os.path.exists(VENV_PY):
        names.append("PyTorch, K processes")
    else:
        print(f"{VENV_PY} is missing: PyTorch's side is left out", file=sys.stderr)
    ks = [int(k) for k in a.ks.split(",")]
    rates = {(n, k): [] for n in names for k in ks}
    for r in range(a.rounds):
        for k in ks:
            for i in range(len(names)):
                n = names[(i + r) % len(names)]
                rates[(n, k)].append(arrangement(n, a.workload, k, a.seconds))
                print(f"  round {r + 1}, K = {k}: {n} {rates[(n, k)][-1]:.1f} upd/s",
                      file=sys.stderr)
    print(f"\n{a.workload}, {os.cpu_count()} cores, {a.rounds} rounds of {a.seconds:g} s, "
          f"{date.today()}; summed updates per second (min / median / max)\n")
    print("| K | " + " | ".join(names) + " |")
    print("|---:|" + "---|" * len(names))
    for k in ks:
        cells = []
        for n in names:
            v = rates[(n, k)]
            cells.append(f"{min(v):.1f} / {statistics.median(v):.1f} / {max(v):.1f}")
        print(f"| {k} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
