#!/usr/bin/env python3
"""How many of the first N pairs of a generated MetaWorld preference file show the task being
done, and whether their labels prefer the segment that does more of it.

    $IPL_PYTHON scripts/mw_label_content.py data/metaworld/drawer-open_10000.npz
    $IPL_PYTHON scripts/mw_label_content.py data/metaworld/button-press_10000.npz

"Progress" is read from the observation, since the files hold no rewards (docs/algorithm.md
§5.5): for drawer-open, how far the handle (obs[5], its y) has come out of the closed position
(y 0.73) at the segment's furthest, where success is within 0.03 of 0.20 out; for button-press,
how far the button (obs[5]) moves within the segment. Per N, one row: the share of label 1,
the segments past each threshold and the pairs with at least one such segment, the pairs whose
two segments' progress differs by more than the task's margin (5 cm drawer, 2 cm button), and
the share of those whose label prefers the segment with more progress. Needs numpy.
"""
import argparse
import os

import numpy as np

CLOSED_Y = 0.73
TASKS = {
    # task: (progress of each segment, thresholds, the difference that decides a pair)
    "drawer-open": (lambda o: CLOSED_Y - o[:, :, 5].min(1), (0.02, 0.17), 0.05),
    "button-press": (lambda o: np.ptp(o[:, :, 5], axis=1), (0.01, 0.05), 0.02),
}

parser = argparse.ArgumentParser()
parser.add_argument("file")
parser.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 4000, 10000])
args = parser.parse_args()
task = next((t for t in TASKS if os.path.basename(args.file).startswith(t)), None)
if task is None:
    raise SystemExit(f"{args.file}: the name must start with one of {sorted(TASKS)}")
progress, thresholds, decided_by = TASKS[task]
data = np.load(args.file)
for key, ndim in (("label", 1), ("obs_1", 3), ("obs_2", 3)):
    if key not in data.files or data[key].ndim != ndim or len(data[key]) != len(data["label"]):
        raise SystemExit(f"{args.file}: `{key}` must be an array of {ndim} dims, one row per pair")
    if ndim == 3 and data[key].shape[2] <= 5:
        raise SystemExit(f"{args.file}: `{key}` must have at least 6 observation dims, not {data[key].shape[2]}")
p1, p2, label = progress(data["obs_1"]), progress(data["obs_2"]), data["label"]
head = ["pairs", "label=1"]
for t in thresholds:
    head += [f"segs>{t}", f"pairs>{t}"]
print(task, "|", " | ".join(head + [f"pairs |dp|>{decided_by}", "label prefers more progress"]))
for n in args.sizes:
    a, b, y = p1[:n], p2[:n], label[:n]
    row = [str(len(y)), f"{y.mean():.3f}"]
    for t in thresholds:
        row += [f"{(np.concatenate([a, b]) > t).mean():.3f}", str(((a > t) | (b > t)).sum())]
    decided = np.abs(a - b) > decided_by
    agree = ((b > a) == (y > 0.5))[decided]
    row += [str(decided.sum()), f"{agree.mean():.3f}" if decided.any() else "-"]
    print(task, "|", " | ".join(row))
