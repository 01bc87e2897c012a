"""Checks the 49-column layout of the Preference Transformer robomimic lift/ph label files
against the data itself and against ipl_sim.RobosuiteTask("Lift").

Run from the repository root (about 15 s, most of it building the robosuite env):

    .sim/venv/bin/python ipl-envs/python/test_lift_layout.py

The label files are read from $IPL_LIFT_DATA, by default $IPL_SHARED_DATA/preference_transformer/Lift
($IPL_SHARED_DATA defaults to ../shared/data beside the repository root, as for the Rust tests); without them the data tests are skipped (the reason is printed).
Without robosuite the simulator tests are skipped.

Layout (docs/algorithm.md §5.3: robomimic `object`, then 8 robot0 keys), as found in the data:

    0:3    cube_pos                 world frame, z ≈ 0.82 at rest on the 0.8 m table
    3:7    cube_quat                xyzw, unit norm, x, y ≈ 0 (the cube only yaws)
    7:10   eef_pos − cube_pos       robosuite 1.2's gripper_to_cube_pos (1.5's is cube − eef)
    10:17  joint_pos                7 Panda joints, rad
    17:24  cos(joint_pos)
    24:31  sin(joint_pos)
    31:38  joint_vel                rad/s (≈ 20 Hz finite difference of joint_pos)
    38:41  eef_pos
    41:45  eef_quat                 xyzw, unit norm, x ≈ 1 (gripper pointing down)
    45:47  gripper_qpos             finger 1 in [0, 0.04], finger 2 ≈ −finger 1
    47:49  gripper_qvel             (≈ 20 Hz finite difference of gripper_qpos)
"""

import os
import sys
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
SHARED_DATA = os.environ.get("IPL_SHARED_DATA", os.path.join(REPO, "..", "shared", "data"))
DATA_DIR = os.environ.get(
    "IPL_LIFT_DATA", os.path.join(SHARED_DATA, "preference_transformer", "Lift"))
FILES = {f"{kind}_{split}": os.path.join(DATA_DIR, f"num100_q50_{kind}_{split}.npz")
         for kind in ("human", "script") for split in ("train", "eval")}
MISSING = [p for p in FILES.values() if not os.path.isfile(p)]
DATA_SKIP = f"Lift label files not found: {', '.join(MISSING)} (set IPL_LIFT_DATA)" if MISSING else ""

try:
    import robosuite  # noqa: F401  (prints warnings; harmless)

    SIM_SKIP = ""
except Exception as exc:  # pragma: no cover - depends on the machine
    SIM_SKIP = f"robosuite not importable: {exc!r}"

if DATA_SKIP:
    print(f"SKIP data tests: {DATA_SKIP}", file=sys.stderr)
if SIM_SKIP:
    print(f"SKIP simulator tests: {SIM_SKIP}", file=sys.stderr)

# (name, first column, width), in column order.
LAYOUT = (
    ("cube_pos", 0, 3),
    ("cube_quat", 3, 4),
    ("eef_minus_cube", 7, 3),
    ("joint_pos", 10, 7),
    ("joint_pos_cos", 17, 7),
    ("joint_pos_sin", 24, 7),
    ("joint_vel", 31, 7),
    ("eef_pos", 38, 3),
    ("eef_quat", 41, 4),
    ("gripper_qpos", 45, 2),
    ("gripper_qvel", 47, 2),
)
COLS = {name: slice(start, start + width) for name, start, width in LAYOUT}
# robosuite keys behind each group (eef_minus_cube is computed)
RAW_KEYS = {"cube_pos": "cube_pos", "cube_quat": "cube_quat", "joint_pos": "robot0_joint_pos",
            "joint_pos_cos": "robot0_joint_pos_cos", "joint_pos_sin": "robot0_joint_pos_sin",
            "joint_vel": "robot0_joint_vel", "eef_pos": "robot0_eef_pos",
            "eef_quat": "robot0_eef_quat", "gripper_qpos": "robot0_gripper_qpos",
            "gripper_qvel": "robot0_gripper_qvel"}

CONTROL_HZ = 20.0  # robomimic / ipl_sim control_freq
TABLE_Z = 0.8  # robosuite Lift table_offset[2]
LIFT_MARGIN = 0.04  # Lift success: cube z > table + 0.04
EXACT = 1e-9  # identities the data satisfies to float64 round-off (observed max 2.2e-16)


def _corr(a, b):
    a, b = np.ravel(a), np.ravel(b)
    if a.std() == 0 or b.std() == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def layout_problems(obs, actions=None):
    """Everything wrong with reading `obs` (S, T, 49) consecutive steps with LAYOUT; [] if none.

    `actions` (S, T, 7), when given, adds the action-response checks."""
    g = {name: obs[..., sl] for name, sl in COLS.items()}
    bad = []

    def need(ok, what):
        if not ok:
            bad.append(what)

    # exact identities
    for name in ("cube_quat", "eef_quat"):
        need(np.abs(np.linalg.norm(g[name], axis=-1) - 1).max() < EXACT, f"{name} not unit")
    need(np.abs(np.cos(g["joint_pos"]) - g["joint_pos_cos"]).max() < EXACT, "cos != cos(joint_pos)")
    need(np.abs(np.sin(g["joint_pos"]) - g["joint_pos_sin"]).max() < EXACT, "sin != sin(joint_pos)")
    need(np.abs(g["eef_pos"] - g["cube_pos"] - g["eef_minus_cube"]).max() < EXACT,
         "eef_minus_cube != eef_pos - cube_pos")
    # ranges of the Lift scene
    cz = g["cube_pos"][..., 2]
    need(cz.min() > TABLE_Z and cz.max() < TABLE_Z + 0.1, "cube z not just above the table")
    need(np.abs(g["cube_pos"][..., :2]).max() < 0.1, "cube xy not near the table centre")
    need(g["eef_pos"][..., 2].min() > TABLE_Z and g["eef_pos"][..., 2].max() < 1.3, "eef z")
    need(np.abs(g["cube_quat"][..., :2]).max() < 0.2, "cube quat x/y not ~0 (cube upright)")
    need(np.abs(g["eef_quat"][..., 0]).min() > 0.9, "eef quat x not ~1 (gripper pointing down)")
    q = g["gripper_qpos"]
    need(q[..., 0].min() >= -1e-3 and q[..., 0].max() < 0.045, "finger 1 qpos not in [0, 0.04]")
    need(q[..., 1].max() <= 1e-3 and q[..., 1].min() > -0.045, "finger 2 qpos not in [-0.04, 0]")
    need(np.abs(q[..., 0] + q[..., 1]).max() < 0.01, "fingers not symmetric")
    need(np.abs(g["joint_pos"][..., 3]).min() > 1.0, "Panda joint 4 not bent (about -2.2 rad)")
    # velocities: each column best matches the finite difference of its own position column
    for pos, vel in (("joint_pos", "joint_vel"), ("gripper_qpos", "gripper_qvel")):
        dq = np.diff(g[pos], axis=1) * CONTROL_HZ
        v = 0.5 * (g[vel][:, 1:] + g[vel][:, :-1])
        for j in range(dq.shape[-1]):
            c = [_corr(dq[..., j], v[..., k]) for k in range(v.shape[-1])]
            need(c[j] > 0.9 and int(np.argmax(c)) == j,
                 f"{vel}[{j}] not the rate of {pos}[{j}] (corr {np.round(c, 2).tolist()})")
        slope = (dq * v).sum() / max((v * v).sum(), 1e-30)
        need(0.7 < slope < 1.3, f"{vel} not in units of {pos} per second (slope {slope:.2f})")
    if actions is not None:
        # OSC_POSE delta control: the eef, not the cube, follows action[:3]
        de = np.diff(g["eef_pos"], axis=1)
        for j in range(3):
            need(_corr(de[..., j], actions[:, :-1, j]) > 0.6, f"eef_pos[{j}] does not follow action")
        # gripper action +1 closes: finger 1 qpos goes down
        dg = np.diff(g["gripper_qpos"][..., 0], axis=1)
        need(_corr(dg, actions[:, :-1, 6]) < -0.4, "finger 1 qpos does not follow gripper action")
    return bad


def swapped(obs, a, b):
    """`obs` as it would read if groups a and b had been written in each other's place."""
    names = [n for n, _, _ in LAYOUT]
    i, j = names.index(a), names.index(b)
    names[i], names[j] = names[j], names[i]
    return np.concatenate([obs[..., COLS[n]] for n in names], axis=-1)


def all_swaps():
    names = [n for n, _, _ in LAYOUT]
    return [(a, b) for k, a in enumerate(names) for b in names[k + 1:]]


def load(name):
    with np.load(FILES[name]) as f:
        return {k: f[k] for k in f.files}


def demo_fragments(obs):
    """Rebuild the demo pieces the segments were cut from: (S, T) row ids, and per segment how
    many stored rows of its demo follow its last row (0: no later row is in the file)."""
    S, T, _ = obs.shape
    ids, seg = {}, np.zeros((S, T), dtype=int)
    for s in range(S):
        for t in range(T):
            seg[s, t] = ids.setdefault(obs[s, t].tobytes(), len(ids))
    nxt = {}
    for s in range(S):
        for t in range(T - 1):
            assert nxt.setdefault(seg[s, t], seg[s, t + 1]) == seg[s, t + 1], "row with 2 successors"
    after = np.zeros(S, dtype=int)
    for s in range(S):
        r = seg[s, -1]
        while r in nxt:
            r, after[s] = nxt[r], after[s] + 1
    return seg, after


def pair_labels(r1, r2):
    """Scripted-label rule for robosuite (docs/algorithm.md §5.4): 1[R1 < R2], ties 0.5."""
    return np.where(r1 < r2, 1.0, np.where(r1 > r2, 0.0, 0.5))


@unittest.skipIf(DATA_SKIP, DATA_SKIP)
class FileLayout(unittest.TestCase):
    """What the label files alone say about their columns."""

    @classmethod
    def setUpClass(cls):
        cls.d = {k: load(k) for k in FILES}
        tr = cls.d["script_train"]
        cls.obs = np.concatenate([tr["obs_1"], tr["obs_2"]])  # (200, 50, 49)
        cls.act = np.concatenate([tr["action_1"], tr["action_2"]])

    def test_files(self):
        for k, d in self.d.items():
            n = 100 if k.endswith("train") else 10
            self.assertEqual(set(d), {"obs_1", "obs_2", "action_1", "action_2", "label"})
            for s in ("1", "2"):
                self.assertEqual(d[f"obs_{s}"].shape, (n, 50, 49))
                self.assertEqual(d[f"action_{s}"].shape, (n, 50, 7))
            self.assertTrue(all(v.dtype == np.float64 for v in d.values()))
            self.assertTrue(np.isin(d["label"], (0.0, 0.5, 1.0)).all())
            self.assertLessEqual(max(np.abs(d["action_1"]).max(), np.abs(d["action_2"]).max()),
                                 0.999)
        for kind in ("human", "script"):
            for key in self.d[f"{kind}_eval"]:  # eval = last 10 of train
                self.assertTrue(np.array_equal(self.d[f"{kind}_eval"][key],
                                               self.d[f"{kind}_train"][key][-10:]))
        for key in ("obs_1", "obs_2", "action_1", "action_2"):  # same segments, other labels
            self.assertTrue(np.array_equal(self.d["human_train"][key], self.d["script_train"][key]))
        counts = {k: [int((self.d[k]["label"] == v).sum()) for v in (0.0, 0.5, 1.0)]
                  for k in ("human_train", "script_train")}
        self.assertEqual(counts, {"human_train": [35, 55, 10], "script_train": [23, 59, 18]})

    def test_documented_layout_holds(self):
        self.assertEqual(sum(w for _, _, w in LAYOUT), 49)
        self.assertEqual(layout_problems(self.obs, self.act), [])

    def test_identities_pin_the_columns(self):
        """Searches over all columns: the identities hold at the documented places only."""
        f = self.obs.reshape(-1, 49)
        unit4 = [j for j in range(46)
                 if np.abs(np.linalg.norm(f[:, j:j + 4], axis=1) - 1).max() < EXACT]
        self.assertEqual(unit4, [3, 41])
        for fn, first in ((np.cos, 17), (np.sin, 24)):
            pairs = [(i, j) for i in range(49) for j in range(49)
                     if i != j and np.abs(fn(f[:, i]) - f[:, j]).max() < EXACT]
            self.assertEqual(pairs, [(10 + k, first + k) for k in range(7)], fn.__name__)
        # col[7:10] = col[a:a+3] - col[b:b+3] only for a = 38 (eef), b = 0 (cube)
        diffs = [(a, b) for a in range(47) for b in range(47) if a != b
                 and np.abs(f[:, a:a + 3] - f[:, b:b + 3] - f[:, 7:10]).max() < EXACT]
        self.assertEqual(diffs, [(38, 0)])

    def test_scene_values(self):
        g = {n: self.obs[..., sl] for n, sl in COLS.items()}
        cz = g["cube_pos"][..., 2]
        # demo starts (joint_vel exactly 0): cube spawned ~1 cm above the table; it then rests
        # at table + half its size (0.020..0.022)
        start = np.all(g["joint_vel"] == 0, axis=-1)
        self.assertGreater(start.sum(), 20)
        self.assertTrue((cz[start] > 0.829).all() and (cz[start] < 0.833).all())
        self.assertTrue(((cz[:, 0] > 0.815) & (cz[:, 0] < 0.833)).all())
        self.assertTrue(np.all(g["gripper_qpos"][start] == g["gripper_qpos"][start][:1]))
        self.assertAlmostEqual(float(g["gripper_qpos"][start][0, 0]), 0.0208, places=4)

    def test_checks_reject_swapped_groups(self):
        """Negative control: the checks above fail for every swap of two column groups."""
        for a, b in all_swaps():
            self.assertNotEqual(layout_problems(swapped(self.obs, a, b), self.act), [], (a, b))


@unittest.skipIf(DATA_SKIP, DATA_SKIP)
class ScriptedLabels(unittest.TestCase):
    """Do the scripted labels follow robosuite Lift's sparse reward (z_cube > table + 0.04)?"""

    @classmethod
    def setUpClass(cls):
        tr = load("script_train")
        cls.label = tr["label"]
        cls.obs = np.concatenate([tr["obs_1"], tr["obs_2"]])
        cls.z = cls.obs[..., COLS["cube_pos"]][..., 2]
        cls.success_z = TABLE_Z + LIFT_MARGIN
        _, cls.after = demo_fragments(cls.obs)
        # returns the labels imply for segments of non-tie pairs (sparse returns are 0 or 1 here)
        cls.implied = np.full(200, np.nan)
        for i, y in enumerate(cls.label):
            if y != 0.5:
                cls.implied[i], cls.implied[100 + i] = (1.0, 0.0) if y == 0.0 else (0.0, 1.0)

    def agreement(self, returns):
        return float((pair_labels(returns[:100], returns[100:]) == self.label).mean())

    def test_reward_on_stored_states_gives_only_ties(self):
        # No stored state is a success state: r(s_t) = 0 everywhere, so every pair ties and
        # only the 59 tie labels agree.
        self.assertLess(self.z.max(), self.success_z)
        r = (self.z > self.success_z).sum(axis=1).astype(float)
        self.assertEqual(self.agreement(r), float((self.label == 0.5).mean()))
        self.assertEqual(self.agreement(r), 0.59)

    def test_reward_of_next_state_explains_labels(self):
        # robomimic stores r_t = reward(s_{t+1}) and ends a ph demo at its first success; the
        # successor of a segment's last row is in the file unless `after` is 0.
        higher = self.implied == 1.0
        self.assertEqual(int(higher.sum()), 41)
        self.assertTrue((self.after[higher] == 0).all(), "a winner's next state is stored")
        dz = self.z[:, -1] - self.z[:, -2]
        self.assertTrue((dz[higher] > 0.004).all() and (self.z[higher, -1] > 0.83).all(),
                        "every winner ends with the cube rising above 0.83")
        # unknown z_{t+1} of the last row: extrapolated (constant velocity / acceleration);
        # rows followed by a stored row have r = 0 (their successor is below the threshold)
        lin = self.z[:, -1] + dz
        quad = lin + dz - (self.z[:, -2] - self.z[:, -3])
        r_lin = ((self.after == 0) & (lin > self.success_z)).astype(float)
        r_quad = ((self.after == 0) & (quad > self.success_z)).astype(float)
        a_lin, a_quad = self.agreement(r_lin), self.agreement(r_quad)
        a_end = self.agreement((self.after == 0).astype(float))
        print(f"\n  scripted-label agreement (ties included, 100 pairs): stored-state sparse "
              f"0.59, next-state sparse with linear extrapolation {a_lin:.2f}, quadratic "
              f"{a_quad:.2f}; 'ends at its fragment end' alone {a_end:.2f}", file=sys.stderr)
        self.assertGreaterEqual(a_quad, 0.98)
        self.assertGreaterEqual(a_lin, 0.9)

    def test_dense_reaching_reward_does_not_explain_labels(self):
        # robosuite's staged reward starts with 1 - tanh(10 |eef - cube|): dense, never ties
        dist = np.linalg.norm(self.obs[..., COLS["eef_minus_cube"]], axis=-1)
        a = self.agreement((1 - np.tanh(10 * dist)).sum(axis=1))
        self.assertLess(a, 0.41 + 1e-12)  # at most the non-tie pairs can agree


@unittest.skipIf(SIM_SKIP, SIM_SKIP)
class ShimLayout(unittest.TestCase):
    """ipl_sim.RobosuiteTask("Lift") writes the same layout."""

    SEEDS = tuple(range(8))
    STEPS = 30

    @classmethod
    def setUpClass(cls):
        sys.path.insert(0, HERE)
        import ipl_sim

        cls.task = ipl_sim.RobosuiteTask("Lift", horizon=cls.STEPS + 10, seed=0)
        cls.resets, cls.raw, traj, acts = [], [], [], []
        for seed in cls.SEEDS:
            cls.resets.append(cls.task.reset(seed=seed))
            cls.raw.append(dict(cls.task.env._get_observations(force_update=True)))
            rng = np.random.default_rng(seed)
            obs, act = [cls.resets[-1]], []
            for k in range(cls.STEPS):
                # random translations, no rotation (it moves the eef site as well), gripper
                # open / closed for steps 10..19 / open
                a = np.r_[0.5 * rng.uniform(-1, 1, 3), np.zeros(3), 1.0 if 10 <= k < 20 else -1.0]
                act.append(a)
                obs.append(cls.task.step(a)[0])
            act.append(np.zeros(7))
            traj.append(obs)
            acts.append(act)
        cls.resets = np.array(cls.resets)
        cls.traj, cls.acts = np.array(traj), np.array(acts)  # (8, 31, 49), (8, 31, 7)

    def test_columns_are_the_named_keys(self):
        self.assertEqual(self.task.obs_dim, 49)
        self.assertEqual(float(self.task.env.table_offset[2]), TABLE_Z)
        for obs, raw in zip(self.resets, self.raw):
            for name, sl in COLS.items():
                want = (raw["robot0_eef_pos"] - raw["cube_pos"] if name == "eef_minus_cube"
                        else raw[RAW_KEYS[name]])
                np.testing.assert_array_equal(obs[sl], np.ravel(want), err_msg=name)
            # robosuite 1.5's own object-state has the opposite sign of the data's
            np.testing.assert_allclose(raw["object-state"][7:10], -obs[7:10], atol=1e-12)

    def test_shim_trajectories_pass_the_data_checks(self):
        self.assertEqual(layout_problems(self.traj, self.acts), [])

    def test_checks_reject_swapped_groups(self):
        for a, b in all_swaps():
            self.assertNotEqual(layout_problems(swapped(self.traj, a, b), self.acts), [], (a, b))

    @unittest.skipIf(DATA_SKIP, DATA_SKIP)
    def test_reset_matches_the_data_demo_starts(self):
        """Column by column, the shim's reset states look like the data's demo first states."""
        tr = load("script_train")
        f = np.concatenate([tr["obs_1"], tr["obs_2"]]).reshape(-1, 49)
        start = np.unique(f[np.all(f[:, COLS["joint_vel"]] == 0, axis=1)], axis=0)
        sd = np.maximum(start.std(axis=0), self.resets.std(axis=0))
        gap = np.abs(start.mean(axis=0) - self.resets.mean(axis=0))
        names = [n for n, s, w in LAYOUT for _ in range(w)]
        off = [(j, names[j], round(float(gap[j]), 4)) for j in range(49)
               if gap[j] > 0.005 + 2 * sd[j]]
        self.assertEqual(off, [])
        # and a wrong order would not pass this comparison
        for a, b in all_swaps():
            g = np.abs(start.mean(axis=0) - swapped(self.resets, a, b).mean(axis=0))
            sd_ab = np.maximum(start.std(axis=0), swapped(self.resets, a, b).std(axis=0))
            self.assertTrue((g > 0.005 + 2 * sd_ab).any(), (a, b))


if __name__ == "__main__":
    unittest.main(verbosity=2)
