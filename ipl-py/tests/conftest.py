"""Shared fixtures: the repository's presets and the `ipl` program the CLI tests compare with."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path
from typing import Dict, List

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILTIN = ROOT / "configs" / "builtin" / "ipl_iql.toml"
# Short runs: 200 updates, checkpoints every 50, no evaluation (it would not change the
# learner, only the time).
SHORT = ["train.steps=200", "train.eval_every=50", 'eval.env="none"']


def ipl_program() -> Path | None:
    """The `ipl` program: $IPL_BIN, else the workspace's debug or release build."""
    env = os.environ.get("IPL_BIN")
    if env:
        return Path(env)
    for profile in ("debug", "release"):
        p = ROOT / "target" / profile / "ipl"
        if p.exists():
            return p
    found = shutil.which("ipl")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def ipl_bin() -> Path:
    p = ipl_program()
    if p is None or not p.exists():
        if os.environ.get("IPL_REQUIRE_CLI"):
            pytest.fail(f"IPL_REQUIRE_CLI is set but the ipl program is missing ({p})")
        pytest.skip("no ipl program: `cargo build --bin ipl` or set IPL_BIN")
    return p


def run_cli(ipl_bin: Path, *args: str) -> None:
    """`ipl <args>`, failing the test with its output when it fails."""
    r = subprocess.run([str(ipl_bin), *args], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, f"ipl {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"


def cli_train(ipl_bin: Path, out: Path, seed: int, extra: List[str] = []) -> None:
    sets = [a for s in SHORT for a in ("--set", s)]
    run_cli(ipl_bin, "train", str(BUILTIN), "--quiet", "--seed", str(seed), "--out", str(out), *sets, *extra)


def tensors(path: Path) -> Dict[str, bytes]:
    """The tensors of a safetensors file by name, as raw bytes (metadata left out): read
    with the format's own layout (8-byte header length, JSON header, data), not with ipl."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    data = raw[8 + n :]
    return {
        k: data[v["data_offsets"][0] : v["data_offsets"][1]]
        for k, v in header.items()
        if k != "__metadata__"
    }
