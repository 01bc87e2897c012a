#!/usr/bin/env bash
# The PyTorch side of the benchmark comparison (docs/performance.md) in its own venv,
# .bench-venv/ at the repository root (ignored by git). torch is never a dependency of the library
# or its tests. PyPI's Linux wheel is the CUDA build and will not import without its CUDA
# libraries, so they come too (about 3 GB); only the CPU is used.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="${IPL_BENCH_VENV:-$root/.bench-venv}"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
"$venv/bin/pip" install --quiet "torch==${TORCH_VERSION:-2.15.0}" numpy safetensors
"$venv/bin/python" -c 'import torch; print("torch", torch.__version__, "threads", torch.get_num_threads(), "mkl", torch.backends.mkl.is_available())'
