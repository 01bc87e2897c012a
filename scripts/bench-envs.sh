#!/usr/bin/env bash
# Env steps/s of the simulator adapters next to the same loop in pure Python, in one run:
# native MuJoCo Hopper-v5 vs Gymnasium Hopper-v5 through pyo3 vs pure Python (all on MuJoCo
# 3.17.0), and MetaWorld drawer-open-v3 through pyo3 vs pure Python (MuJoCo 3.3.0).
#
#   scripts/setup-python.sh && scripts/bench-envs.sh
#
# Single-threaded loops; run it with the machine otherwise idle. Prints a Markdown table.
set -euo pipefail
cd "$(dirname "$0")/.."
source "${IPL_SIM_DIR:-.sim}/env.sh"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

# One MuJoCo per process: native + Gymnasium on 3.17.0 in one binary, MetaWorld (3.3.0) in another.
cargo bench -q -p ipl-envs --features mujoco,gym --bench env_steps > "$out/rust317.jsonl"
cargo bench -q -p ipl-envs --features metaworld --bench env_steps > "$out/rust33.jsonl"
"$IPL_MJ317_VENV/bin/python" scripts/bench_python_envs.py --only hopper > "$out/py317.jsonl"
"$IPL_PYTHON" scripts/bench_python_envs.py --only metaworld > "$out/py33.jsonl"

python3 - "$out" <<'PY'
import json, pathlib, sys
rows = [json.loads(l) for f in sorted(pathlib.Path(sys.argv[1]).glob("*.jsonl"))
        for l in f.read_text().splitlines() if l.startswith("{")]
def rate(pred):
    return next(r["steps_per_s"] for r in rows if pred(r))
hop_py = rate(lambda r: r["env"].startswith("Hopper-v5 (gymnasium, raw"))
mw_py = rate(lambda r: r["env"].startswith("drawer-open-v3 (metaworld, raw"))
print("| loop | steps/s | vs pure Python |\n|---|---:|---:|")
for r in rows:
    base = hop_py if r["env"].startswith("Hopper") else mw_py
    name = r["env"] + (f" ({r['via']})" if "via" in r else "")
    print(f"| {name} | {r['steps_per_s']:.0f} | {r['steps_per_s'] / base:.2f}× |")
PY
