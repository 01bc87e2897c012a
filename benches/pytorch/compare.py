"""ipl against the PyTorch side, interleaved, one thread each (docs/performance.md).

  python3 benches/pytorch/compare.py [--rounds 4] [--seconds 20] [--workloads a,b] [--check]

Runs `target/release/examples/bench_update` and `ipl_torch.py time` in turn for every workload,
alternating which goes first in each round, so both sides see the machine in the same state;
prints the table of updates per second (min / median / max over rounds) and the ratio of the
medians. `--check` first verifies that both sides compute the same losses on the same weights
and batch (1e-4 relative). Build first: `cargo build --release --example bench_update`; the
PyTorch venv comes from `benches/pytorch/setup.sh`.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from datetime import date

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
IPL = os.path.join(ROOT, "target", "release", "examples", "bench_update")
VENV_PY = os.path.join(os.environ.get("IPL_BENCH_VENV", os.path.join(ROOT, ".bench-venv")),
                       "bin", "python")
TORCH = os.path.join(HERE, "ipl_torch.py")
ONE_THREAD = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
ABOUT = {
    "hopper-labels": "IPL-IQL, D4RL hopper, D_o = D_p: 8 pairs × 2 × 63 = 1008, [256,256]",
    "hopper-replay": "the same + 256 replay transitions (1264)",
    "metaworld": "IPL-IQL, MetaWorld: obs 39, act 4, [256]×3, 16 pairs × 2 × 15 = 480",
    "mr-hopper": "MR-IQL, hopper (reward net on 1024 steps + IQL on 1008)",
}


def run(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=ONE_THREAD).stdout
    return json.loads(out.strip().splitlines()[-1])


def side(name, workload, seconds):
    if name == "ipl":
        return run([IPL, workload, str(seconds)])
    return run([VENV_PY, TORCH, "time", workload, str(seconds)])


def check(workloads):
    ok = True
    for w in workloads:
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([IPL, w, "--dump", d], check=True, capture_output=True)
            r = subprocess.run([VENV_PY, TORCH, "check", w, d], capture_output=True, text=True,
                               env=ONE_THREAD)
            print(r.stdout, end="")
            ok &= r.returncode == 0
    return ok


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            return next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--workloads", default=",".join(ABOUT))
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args()
    workloads = a.workloads.split(",")
    for path in (IPL, VENV_PY):
        if not os.path.exists(path):
            sys.exit(f"{path} is missing: see the header of {__file__}")
    if a.check and not check(workloads):
        sys.exit("the two sides compute different losses; timings would compare different work")
    rows = []
    for w in workloads:
        rates = {"ipl": [], "pytorch": []}
        gflop = None
        for r in range(a.rounds):
            order = ("ipl", "pytorch") if r % 2 == 0 else ("pytorch", "ipl")
            for s in order:
                res = side(s, w, a.seconds)
                rates[s].append(res["updates_per_s"])
                gflop = res.get("gflop_per_update", gflop)
            print(f"  {w} round {r + 1}: ipl {rates['ipl'][-1]:.2f}, "
                  f"pytorch {rates['pytorch'][-1]:.2f} upd/s", file=sys.stderr)
        rows.append((w, gflop, rates))
    print(f"\n{cpu_model()}, {os.cpu_count()} cores, one thread per side, {a.rounds} interleaved "
          f"rounds of {a.seconds:g} s, {date.today()}\n")
    print("| shape (transitions per update) | GFLOP per update | ipl upd/s (min / median / max) "
          "| PyTorch upd/s | ipl / PyTorch (medians) |")
    print("|---|---|---|---|---|")
    for w, gflop, rates in rows:
        fmt = lambda v: f"{min(v):.1f} / {statistics.median(v):.1f} / {max(v):.1f}"
        ratio = statistics.median(rates["ipl"]) / statistics.median(rates["pytorch"])
        print(f"| {ABOUT.get(w, w)} | {gflop:.2f} | {fmt(rates['ipl'])} | "
              f"{fmt(rates['pytorch'])} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
