#!/usr/bin/env python3
"""Writes the hand-made seeds of the fuzz corpora (fuzz/corpus/<target>/seed-*): for each
reader a few valid files and the malformed kinds the tests refuse (huge declared shapes,
NaN, wrong ranks, zero widths, truncation). The HDF5 seeds come from the malformed-file
corpus test (ipl-data/tests/malformed_corpus.rs, IPL_FUZZ_SEEDS) and the checkpoint seed
from tests/fuzz_corpus.rs; see fuzz/README.md. Needs numpy."""
import io, pathlib, pickle, shutil, sys, zipfile
import numpy as np

root = pathlib.Path(__file__).resolve().parent
corpus = root / "corpus"


def put(target, name, data):
    d = corpus / target
    d.mkdir(parents=True, exist_ok=True)
    (d / f"seed-{name}").write_bytes(data)


def npz(arrays, compress=False):
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **arrays)
    return buf.getvalue()


def npy_declaring(shape, data):
    head = "{'descr': '<f8', 'fortran_order': False, 'shape': %s, }" % shape
    head += " " * ((64 - (10 + len(head) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head.encode() + b"\0" * data


def zipped(members):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


rng = np.random.default_rng(0)
f32 = lambda *s: rng.standard_normal(s).astype(np.float32)
prefs = dict(obs_1=f32(3, 4, 2), action_1=f32(3, 4, 1), obs_2=f32(3, 4, 2),
             action_2=f32(3, 4, 1), label=np.array([0, 1, 0.5], np.float32))
put("npz", "preferences", npz(prefs))
put("npz", "preferences-compressed", npz(prefs, compress=True))
put("npz", "preferences-f64", npz({k: v.astype(np.float64) for k, v in prefs.items()}))
put("npz", "preferences-nan", npz({**prefs, "obs_1": np.full((3, 4, 2), np.nan, np.float32)}))
put("npz", "preferences-zero-width", npz({**prefs, "obs_1": f32(3, 4, 0), "obs_2": f32(3, 4, 0)}))
put("npz", "preferences-rank", npz({**prefs, "label": f32(3, 2)}))
put("npz", "declares-huge", zipped({"obs_1.npy": npy_declaring("(1000000000, 100, 11)", 1024)}))
put("npz", "truncated", npz(prefs)[:300])
trans = dict(obs=f32(5, 2), action=f32(5, 1), next_obs=f32(5, 2), reward=f32(5),
             discount=np.array([0.99, 0.99, 0, 0.99, 0.99], np.float32))
put("npz", "transitions", npz(trans))
put("npz", "transitions-discount", npz({**trans, "discount": np.full(5, 2.0, np.float32)}))
rank = dict(obs=f32(2, 3, 4, 2), action=f32(2, 3, 4, 1), order=np.array([[0, 1, 2], [2, 0, 1]]))
put("npz", "rankings", npz(rank))
put("npz", "rankings-order", npz({**rank, "order": np.array([[0, 0, 2], [5, 0, 1]])}))

put("pickle", "ints", pickle.dumps(list(range(10)), protocol=4))
put("pickle", "ints-proto2", pickle.dumps([1, -2, 300, 70000], protocol=2))
put("pickle", "numpy", pickle.dumps(np.arange(6, dtype=np.int64), protocol=4))
put("pickle", "floats", pickle.dumps([0.0, 1.0, 0.5], protocol=4))
put("pickle", "memo", pickle.dumps([[1, 2]] * 3, protocol=4))
put("pickle", "truncated", pickle.dumps(list(range(100)), protocol=4)[:40])

configs = root.parent / "configs"
for path in sorted(configs.rglob("*.toml")):
    if "sweeps" in path.parts:
        continue
    rel = path.relative_to(configs).with_suffix("")
    if rel.parts[0] in ("builtin", "d4rl") or rel.name in ("ipl_sac_button-press",):
        put("run_config", "-".join(rel.parts), path.read_bytes())
put("run_config", "typo", (configs / "builtin/ipl_iql.toml").read_bytes().replace(b"lambda", b"lamda"))
print("wrote", sum(1 for _ in corpus.rglob("seed-*")), "seeds under", corpus, file=sys.stderr)

# Valid HDF5 files of each layout (the malformed ones come from the corpus test).
import h5py


def h5(target, name, fill):
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        fill(f)
    put(target, name, buf.getvalue())


def d4rl(f):
    n = 12
    f["observations"], f["actions"] = f32(n, 3), f32(n, 2)
    f["rewards"], f["next_observations"] = f32(n), f32(n, 3)
    f["terminals"] = np.eye(1, n, 5, dtype=bool)[0]
    f["timeouts"] = np.eye(1, n, n - 1, dtype=bool)[0]


def robomimic(f):
    for e in range(2):
        d = f.create_group(f"data/demo_{e}")
        for g in ("obs", "next_obs"):
            d[f"{g}/object"], d[f"{g}/robot0_eef_pos"] = f32(4, 2), f32(4, 3)
            d[f"{g}/robot0_eef_quat"], d[f"{g}/robot0_gripper_qpos"] = f32(4, 4), f32(4, 2)
        d["actions"], d["rewards"] = f32(4, 7), f32(4)
        d["dones"] = np.array([0, 0, 0, 1], np.int64)
        d.attrs["num_samples"] = 4
    f["mask/train"] = np.array([b"demo_0", b"demo_1"])


def minari(f):
    for e in range(2):
        g = f.create_group(f"episode_{e}")
        g["observations"], g["actions"], g["rewards"] = f32(4, 2), f32(3, 1), f32(3)
        g["terminations"] = np.array([0, 0, e], bool)
        g["truncations"] = np.array([0, 0, 1 - e], bool)
    f.attrs["total_steps"] = 6


h5("d4rl", "valid", d4rl)
h5("robomimic", "valid", robomimic)
h5("minari", "valid", minari)
print("with HDF5:", sum(1 for _ in corpus.rglob("seed-*")), "seeds", file=sys.stderr)
