"""Python simulators behind ipl-envs' `gym`, `metaworld` and `robosuite` features.

The Rust side loads this file with pyo3 and calls the classes below; every observation it gets
back is a float64 numpy vector and every `step` returns
`(obs, reward: float, terminated: bool, truncated: bool, success: bool)`.

    GymTask(env_id, seed)                    gymnasium.make(env_id), Box spaces
    MetaWorldTask(task, goal_observable, seed) one Meta-World v3 task, new goal at each reset
    RobosuiteTask(env_name, horizon, seed)   robosuite Lift / PickPlaceCan, Panda, sparse reward
    expert_policy(task)                      the scripted Sawyer<Task>V3Policy
    MetaWorldCollector(task, seed, epsilon)  docs/algorithm.md §5.5 step 1, one episode per call

Heavy packages are imported inside the classes, so that using gym does not import robosuite.
Versions (scripts/setup-python.sh): metaworld 3.1.1, robosuite 1.5.2, gymnasium 1.4.0,
mujoco 3.3.0, numpy 1.26.4.
"""

import warnings

import numpy as np

# Actions are clipped to +-(1 - 1e-5) after the noise, as the reference's datasets are.
ACTION_EPS = 1e-5
# docs/algorithm.md §5.5: an episode ends after its 25th step with info["success"] (the authors'
# script); MetaWorldCollector's `end_after_successes=None` runs every episode to its 500 steps.
SUCCESS_STEPS_TO_END = 25


def _f64(x):
    return np.asarray(x, dtype=np.float64).ravel()


def _attrs(obj, obs_dim, low, high, max_steps):
    obj.obs_dim = int(obs_dim)
    obj.act_dim = int(np.size(low))
    obj.act_low = [float(v) for v in np.ravel(low)]
    obj.act_high = [float(v) for v in np.ravel(high)]
    obj.max_episode_steps = int(max_steps)


# ----------------------------------------------------------------------------------- gymnasium
class GymTask:
    """`gymnasium.make(env_id)` (with its registered TimeLimit) for Box observation/action spaces.

    `reset(seed)` passes `seed` to gymnasium's reset; with `seed=None` the first reset uses the
    constructor's seed and later ones continue gymnasium's RNG stream, so a run is reproducible.
    """

    def __init__(self, env_id, seed=0):
        import gymnasium

        self.env = gymnasium.make(env_id)
        obs_space, act_space = self.env.observation_space, self.env.action_space
        spec = self.env.spec
        _attrs(self, np.prod(obs_space.shape), act_space.low, act_space.high,
               spec.max_episode_steps if spec and spec.max_episode_steps else 0)
        self._first_seed = int(seed)
        self.env.action_space.seed(int(seed))

    def reset(self, seed=None):
        if seed is None and self._first_seed is not None:
            seed = self._first_seed
        self._first_seed = None
        obs, _ = self.env.reset(seed=None if seed is None else int(seed))
        return _f64(obs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(_f64(action))
        success = info.get("success", info.get("is_success", False))
        return _f64(obs), float(reward), bool(terminated), bool(truncated), bool(success)

    def set_state(self, qpos, qvel):
        """MuJoCo envs only: set the physics state and return the observation it gives."""
        env = self.env.unwrapped
        env.set_state(_f64(qpos), _f64(qvel))
        return _f64(env._get_obs())


# ----------------------------------------------------------------------------------- Meta-World
def _mw_name(task):
    return task if task.endswith("-v3") else task + "-v3"


def _mw_env(task, goal_observable, seed):
    """A Meta-World v3 env as the reference's `SawyerEnv` (goal hidden unless asked), seeded
    once with `seed`. Reset it with `_reset_new` (a new object/goal position each time, the
    reference's `_freeze_rand_vec = False`) or `_reset_at` (a given position).
    (`metaworld.MT1` instead freezes one of 50 pre-drawn positions per `set_task`.)"""
    from metaworld.env_dict import (
        ALL_V3_ENVIRONMENTS_GOAL_HIDDEN,
        ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE,
    )

    name = _mw_name(task)
    if goal_observable:
        return ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[name + "-goal-observable"](seed=int(seed))
    return ALL_V3_ENVIRONMENTS_GOAL_HIDDEN[name + "-goal-hidden"](seed=int(seed))


class _Rejected(Exception):
    pass


def _reset_at(env, rand_vec):
    """Reset `env` with its object/goal vector fixed to `rand_vec`, or return None when the env
    rejects it: some v3 envs redraw in a loop until a constraint holds (sweep-into: puck at
    least 0.15 from the goal), which with a fixed vector would never end."""
    calls = [0]

    def fixed():
        calls[0] += 1  # reset() runs reset_model twice: 2 calls when accepted
        if calls[0] > 4:
            raise _Rejected
        return rand_vec.copy()

    env._get_state_rand_vec = fixed
    try:
        obs = env.reset()[0]
    except _Rejected:
        return None
    finally:
        del env._get_state_rand_vec
    env._last_rand_vec = rand_vec.copy()
    return obs


def _reset_new(env):
    """Reset `env` at a new object/goal vector drawn from `env.np_random`, redrawing while the
    env rejects it. Why not metaworld 3.1.1's own `_freeze_rand_vec = False`: it draws from the
    *global* numpy RNG (unless `seeded_rand_vec`), and it draws twice per reset (reset() runs
    reset_model twice), so that e.g. drawer-open's first observation shows the drawer at the
    first draw while the drawer stands at the second."""
    space = env._random_reset_space
    while True:
        obs = _reset_at(env, env.np_random.uniform(space.low, space.high, space.low.size))
        if obs is not None:
            return obs


class MetaWorldTask:
    """One Meta-World v3 task ("drawer-open" → drawer-open-v3), max_path_length 500.

    The goal is hidden (its 3 observation entries are 0) unless `goal_observable`. The env is
    seeded once with `seed` (the reference always uses 0, so the sequence of goals is fixed);
    `reset(seed)` with a seed re-seeds that sequence first, `reset()` draws the next goal.
    `step` must not be called after `truncated` (step 500) without a reset.
    """

    def __init__(self, task, goal_observable=False, seed=0):
        self.env = _mw_env(task, goal_observable, seed)
        space = self.env.action_space
        _attrs(self, self.env.observation_space.shape[0], space.low, space.high,
               self.env.max_path_length)

    def reset(self, seed=None):
        if seed is not None:
            self.env.seed(int(seed))
        return _f64(_reset_new(self.env))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(_f64(action))
        return _f64(obs), float(reward), bool(terminated), bool(truncated), bool(info["success"])


def expert_policy(task):
    """The scripted `Sawyer<Task>V3Policy`; `.get_action(obs)` wants a goal-observable obs."""
    from metaworld.policies import ENV_POLICY_MAP

    # The scripted policies warn on every large gain; the env clips to [-1, 1] anyway.
    warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high")
    return ENV_POLICY_MAP[_mw_name(task)]()


# Wrong-goal design: the index in each paper task's rand_vec of the x coordinate of what the
# expert aims at (button-press: button box; drawer-open: drawer; sweep-into: puck;
# plate-slide and assembly: goal/peg). The expert pushes/pulls along y, so a target moved along
# y is still reached on the way (or overshot), while one moved sideways by >= 0.1 never is.
_WRONG_GOAL_X = {"button-press": 0, "drawer-open": 0, "sweep-into": 0, "plate-slide": 3,
                 "assembly": 3}
_WRONG_GOAL_SHIFT = (0.1, 0.2)


class MetaWorldCollector:
    """docs/algorithm.md §5.5 step 1, one episode per `episode(kind)` call.

    The data env is goal-hidden (seeded with `seed`, a new goal at each reset). Episode kinds:
      * "expert": the scripted policy acts on a goal-observable twin with the data env's
        rand_vec, action = policy(obs_twin) + epsilon * N(0, I).
      * "wrong_goal": as "expert", but the twin's target is moved sideways: its x coordinate
        (see `_WRONG_GOAL_X`) is shifted by U(0.1, 0.2) towards and past the table centre
        (x − sign(x)·U, sign(0) = +1), everything else as in the data env. The reference's
        "within-env" kind (the twin draws an independent rand_vec; kind "within_env" here) often
        puts the twin's target within a few cm of the true one, or further along the push
        direction, so the task is still solved: with epsilon 1, 100 episodes, seed 0,
        within_env succeeds in 46/59/18/48/2 % (button-press/drawer-open/sweep-into/
        plate-slide/assembly; noise-free 49/64/12/48/17 %), wrong_goal in 0/0/0/4/0 %
        (noise-free 0 % everywhere; scripts/mw_kind_success.py). For other tasks "wrong_goal"
        falls back to "within_env".
      * "cross_env": the scripted policy of a uniformly chosen *other* v3 task acts in its own
        goal-observable env (new goal each episode); the same noisy action drives the data env.
      * "random": uniform actions in [-1, 1]^4.
    Actions are clipped to ±(1 − 1e-5) after the noise. An episode ends at the
    `end_after_successes`-th step with success (25, the authors' script; None: never), at step 500
    (the twin's limit too) or when the env says done; done marks that last step, and discount = 1
    at the time limit, else 1 − done.

    All randomness (noise, random actions, shifts, the other task and its goals) comes from one
    numpy Generator seeded with `seed`, and the data env's goals from its own seeded stream: the
    same seed and the same sequence of `episode` calls give identical arrays.
    """

    KINDS = ("expert", "wrong_goal", "cross_env", "random", "within_env")

    def __init__(self, task, seed=0, epsilon=1.0, end_after_successes=SUCCESS_STEPS_TO_END):
        from metaworld.policies import ENV_POLICY_MAP

        self.task = _mw_name(task)
        self.epsilon = float(epsilon)
        self.end_after_successes = end_after_successes
        self.env = _mw_env(task, False, seed)
        self.twin = _mw_env(task, True, seed + 1)
        self.policy = expert_policy(task)
        self.max_episode_steps = self.env.max_path_length
        self._rng = np.random.default_rng(seed)
        self._others = sorted(n for n in ENV_POLICY_MAP if n != self.task)
        self._other_envs = {}  # built on first use: each costs ~0.2 s

    def _actor(self, kind):
        """The env the expert sees and its policy for this episode, both reset."""
        rand_vec = self.env._last_rand_vec.copy()
        short = self.task[: -len("-v3")]
        if kind == "expert":
            return self.twin, self.policy, _reset_at(self.twin, rand_vec)
        if kind == "wrong_goal" and short in _WRONG_GOAL_X:
            i = _WRONG_GOAL_X[short]
            side = 1.0 if rand_vec[i] <= 0 else -1.0
            for _ in range(1000):  # sweep-into rejects pucks within 0.15 of its goal
                shifted = rand_vec.copy()
                shifted[i] += side * self._rng.uniform(*_WRONG_GOAL_SHIFT)
                obs = _reset_at(self.twin, shifted)
                if obs is not None:
                    return self.twin, self.policy, obs
            raise RuntimeError(f"{self.task}: no wrong goal accepted")
        if kind in ("wrong_goal", "within_env"):
            self.twin.seed(int(self._rng.integers(2**31)))
            return self.twin, self.policy, _reset_new(self.twin)
        if kind == "cross_env":
            name = self._others[self._rng.integers(len(self._others))]
            if name not in self._other_envs:
                self._other_envs[name] = (_mw_env(name, True, 0), expert_policy(name))
            env, policy = self._other_envs[name]
            env.seed(int(self._rng.integers(2**31)))
            return env, policy, _reset_new(env)
        if kind == "random":
            return None, None, None
        raise ValueError(f"unknown episode kind {kind!r}; expected one of {self.KINDS}")

    def episode(self, kind):
        obs = _reset_new(self.env)
        actor, policy, actor_obs = self._actor(kind)
        out = {k: [] for k in ("obs", "action", "reward", "done", "discount", "success")}
        out["obs"].append(obs)
        n_success = 0
        for _ in range(self.max_episode_steps):
            if policy is None:
                action = self._rng.uniform(-1.0, 1.0, 4)
            else:
                action = policy.get_action(actor_obs) + self.epsilon * self._rng.standard_normal(4)
            action = np.clip(action, -1.0 + ACTION_EPS, 1.0 - ACTION_EPS)
            obs, reward, terminated, truncated, info = self.env.step(action)
            if actor is not None:
                actor_obs = actor.step(action)[0]
            success = bool(info["success"])
            n_success += success
            ended = self.end_after_successes is not None and n_success >= self.end_after_successes
            done = terminated or truncated or ended
            for key, value in (("obs", obs), ("action", action), ("reward", reward),
                               ("done", done), ("discount", 1.0 if truncated else 1.0 - done),
                               ("success", success)):
                out[key].append(value)
            if done:
                break
        types = {"obs": np.float32, "action": np.float32, "reward": np.float32, "done": bool,
                 "discount": np.float32, "success": bool}
        return {k: np.asarray(v, dtype=types[k]) for k, v in out.items()}


# ------------------------------------------------------------------------------------ robosuite
# Observation layout of the reference (robomimic datasets, robosuite 1.2): the object part, then
# these robot keys. robosuite 1.5 changed the object part, so it is rebuilt from its pieces:
#   Lift: [cube_pos, cube_quat, eef_pos − cube_pos]; 1.5's gripper_to_cube_pos is cube − eef.
#   PickPlaceCan: [Can_pos, Can_quat, Can pose in the gripper frame (pos, quat xyzw)]. 1.5's
#   object-state puts the relative pose first, and computes it before Can_pos/Can_quat are
#   refreshed: it is all zeros right after a reset and lags the can by one step afterwards, so
#   it is recomputed here from the fresh poses, as robosuite 1.2 did.
_ROBOT_KEYS = ("robot0_joint_pos", "robot0_joint_pos_cos", "robot0_joint_pos_sin",
               "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos",
               "robot0_gripper_qvel")


def _robosuite_object(env_name, o):
    if env_name == "Lift":
        return [o["cube_pos"], o["cube_quat"], o["robot0_eef_pos"] - o["cube_pos"]]
    if env_name == "PickPlaceCan":
        from robosuite.utils import transform_utils as T

        world_in_gripper = T.pose_inv(T.pose2mat((o["robot0_eef_pos"], o["robot0_eef_quat"])))
        can = T.pose2mat((o["Can_pos"], o["Can_quat"]))
        rel_pos, rel_quat = T.mat2pose(T.pose_in_A_to_pose_in_B(can, world_in_gripper))
        return [o["Can_pos"], o["Can_quat"], rel_pos, rel_quat]
    return [o["object-state"]]


class RobosuiteTask:
    """robosuite `env_name` ("Lift" or "PickPlaceCan") with a Panda, as robomimic evaluates it:
    sparse reward, control_freq 20, object observations, no renderer or cameras,
    hard_reset=False, robosuite 1.5's default controller (BASIC: OSC_POSE arm + gripper, 7-d).

    Observation: the reference's 9-part concatenation (49-d Lift, 53-d Can; see above).
    An episode ends at success (`terminated`, success = `env._check_success()`) or at `horizon`
    (`truncated`). `seed` seeds robosuite's own Generator (`seed=` argument), which draws the
    object placement and the initial joint noise; `reset(seed)` re-seeds that Generator in place
    (the placement sampler holds a reference to it) before resetting.
    """

    def __init__(self, env_name, horizon=500, seed=0):
        import robosuite

        self.env_name = env_name
        self.env = robosuite.make(
            env_name, robots="Panda", has_renderer=False, has_offscreen_renderer=False,
            use_camera_obs=False, use_object_obs=True, reward_shaping=False, control_freq=20,
            horizon=int(horizon), hard_reset=False, renderer="mujoco", seed=int(seed))
        low, high = self.env.action_spec
        obs = self._obs(self.env._get_observations(force_update=True))
        _attrs(self, obs.size, low, high, horizon)

    def _obs(self, o):
        parts = _robosuite_object(self.env_name, o) + [o[k] for k in _ROBOT_KEYS]
        return np.concatenate([_f64(p) for p in parts])

    def reset(self, seed=None):
        if seed is not None:
            self.env.rng.bit_generator.state = np.random.default_rng(int(seed)).bit_generator.state
        return self._obs(self.env.reset())

    def step(self, action):
        o, reward, done, _ = self.env.step(_f64(action))
        success = bool(self.env._check_success())
        return self._obs(o), float(reward), success, bool(done) and not success, success
