//! [`Locomotion`]: Hopper, Walker2d and HalfCheetah as in Gymnasium 1.4.0's v5 environments.
//!
//! Each step below names the Gymnasium code it reproduces: `mujoco_env.py` (`MujocoEnv`) and
//! `hopper_v5.py`, `walker2d_v5.py`, `half_cheetah_v5.py`.

use crate::env::{check_action, check_vector, BoxSpace, Env, Step};
use ipl_core::{IplError, Result};
use mujoco_rs::mujoco_c::mjMAXVAL;
use mujoco_rs::wrappers::mj_data::{MjData, MjtWarning};
use mujoco_rs::wrappers::mj_model::MjModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

const HOPPER_XML: &str = include_str!("../../assets/mujoco/hopper.xml");
const WALKER2D_XML: &str = include_str!("../../assets/mujoco/walker2d_v5.xml");
const HALF_CHEETAH_XML: &str = include_str!("../../assets/mujoco/half_cheetah.xml");

/// Hopper and Walker2d clip every `qvel` entry of the observation to `[-OBS_VELOCITY_CLIP,
/// OBS_VELOCITY_CLIP]` (`np.clip(qvel, -10, 10)` in Gymnasium). HalfCheetah does not clip.
pub const OBS_VELOCITY_CLIP: f64 = 10.0;

/// MuJoCo's instability warnings. `mj_step` raises one when `qpos`, `qvel` or `qacc` holds a
/// NaN or a value above `mjMAXVAL` (1e10), and then resets the data to `qpos0`.
const INSTABILITY_WARNINGS: [(MjtWarning, &str); 3] = [
    (MjtWarning::mjWARN_BADQPOS, "qpos"),
    (MjtWarning::mjWARN_BADQVEL, "qvel"),
    (MjtWarning::mjWARN_BADQACC, "qacc"),
];

/// The three locomotion tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocomotionTask {
    /// `Hopper-v5`: one-legged hopper, 3 actuators.
    Hopper,
    /// `Walker2d-v5`: two-legged planar walker, 6 actuators.
    Walker2d,
    /// `HalfCheetah-v5`: planar cheetah, 6 actuators, never terminates.
    HalfCheetah,
}

/// The v5 defaults Hopper and Walker2d share (hopper_v5.py and walker2d_v5.py set the same
/// values), with the task's own healthy ranges: both end an episode on falling over.
fn upright_defaults(healthy: HealthyRanges) -> LocomotionConfig {
    LocomotionConfig {
        frame_skip: 4,
        max_episode_steps: 1000,
        forward_reward_weight: 1.0,
        ctrl_cost_weight: 1e-3,
        healthy_reward: 1.0,
        terminate_when_unhealthy: true,
        healthy: Some(healthy),
        reset_noise_scale: 5e-3,
        exclude_current_positions_from_observation: true,
    }
}

impl LocomotionTask {
    /// Every task, in a fixed order.
    pub const ALL: [LocomotionTask; 3] = [Self::Hopper, Self::Walker2d, Self::HalfCheetah];

    /// D4RL's lower-case name (`hopper`, `walker2d`, `halfcheetah`). [`Env::name`] returns it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hopper => "hopper",
            Self::Walker2d => "walker2d",
            Self::HalfCheetah => "halfcheetah",
        }
    }

    /// The Gymnasium id this task reproduces, e.g. `Hopper-v5`.
    pub fn gym_id(self) -> &'static str {
        match self {
            Self::Hopper => "Hopper-v5",
            Self::Walker2d => "Walker2d-v5",
            Self::HalfCheetah => "HalfCheetah-v5",
        }
    }

    /// The MJCF model, the Gymnasium 1.4.0 asset that `gym_id()` loads by default.
    pub fn xml(self) -> &'static str {
        match self {
            Self::Hopper => HOPPER_XML,
            Self::Walker2d => WALKER2D_XML,
            Self::HalfCheetah => HALF_CHEETAH_XML,
        }
    }

    /// Gymnasium's v5 constructor defaults for this task.
    pub fn default_config(self) -> LocomotionConfig {
        match self {
            // hopper_v5.py: HopperEnv.__init__
            Self::Hopper => upright_defaults(HealthyRanges {
                state: Some([-100.0, 100.0]),
                z: [0.7, f64::INFINITY],
                angle: [-0.2, 0.2],
            }),
            // walker2d_v5.py: Walker2dEnv.__init__
            Self::Walker2d => upright_defaults(HealthyRanges {
                state: None,
                z: [0.8, 2.0],
                angle: [-1.0, 1.0],
            }),
            // half_cheetah_v5.py: HalfCheetahEnv.__init__ (no healthy terms at all)
            Self::HalfCheetah => LocomotionConfig {
                frame_skip: 5,
                max_episode_steps: 1000,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.1,
                healthy_reward: 0.0,
                terminate_when_unhealthy: false,
                healthy: None,
                reset_noise_scale: 0.1,
                exclude_current_positions_from_observation: true,
            },
        }
    }

    /// Whether the observation clips `qvel` to `±OBS_VELOCITY_CLIP` (Hopper, Walker2d).
    fn clips_obs_velocity(self) -> bool {
        !matches!(self, Self::HalfCheetah)
    }

    /// Whether the reset noise on `qvel` is Gaussian (HalfCheetah) rather than uniform.
    fn gaussian_qvel_noise(self) -> bool {
        matches!(self, Self::HalfCheetah)
    }
}

/// The "healthy" region of Hopper and Walker2d. Every bound is an **open** interval
/// `[low, high]`, tested as `low < x < high` like Gymnasium does, so a NaN is never healthy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthyRanges {
    /// Bound for every entry of `concat(qpos, qvel)[2..]` (Gymnasium's `state_vector()[2:]`).
    /// Hopper only (`healthy_state_range`); `None` skips the check.
    pub state: Option<[f64; 2]>,
    /// Bound on the torso height `qpos[1]` (`healthy_z_range`).
    pub z: [f64; 2],
    /// Bound on the torso pitch `qpos[2]` (`healthy_angle_range`).
    pub angle: [f64; 2],
}

impl HealthyRanges {
    /// Whether the state `(qpos, qvel)` is healthy (Gymnasium's `is_healthy`).
    ///
    /// # Panics
    /// If `qpos` has fewer than 3 entries.
    pub fn contains(&self, qpos: &[f64], qvel: &[f64]) -> bool {
        let inside = |[low, high]: [f64; 2], x: f64| low < x && x < high;
        let state_ok = self
            .state
            .is_none_or(|range| qpos.iter().chain(qvel).skip(2).all(|&x| inside(range, x)));
        state_ok && inside(self.z, qpos[1]) && inside(self.angle, qpos[2])
    }
}

/// Parameters of [`Locomotion`]. [`LocomotionTask::default_config`] gives Gymnasium's v5
/// defaults, and only those reproduce `gymnasium.make(task.gym_id())`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocomotionConfig {
    /// MuJoCo steps per environment step (Gymnasium's `frame_skip`).
    pub frame_skip: usize,
    /// Time limit in steps (Gymnasium's `TimeLimit` wrapper, `max_episode_steps`).
    pub max_episode_steps: usize,
    /// Weight of the forward velocity in the reward.
    pub forward_reward_weight: f64,
    /// Weight of `Σ action²` in the control cost.
    pub ctrl_cost_weight: f64,
    /// Reward added on every step that ends in a healthy state. With `healthy = None` every state
    /// is healthy.
    pub healthy_reward: f64,
    /// End the episode (`terminated`) on the first unhealthy state.
    pub terminate_when_unhealthy: bool,
    /// The healthy region; `None` (HalfCheetah) means every state is healthy.
    pub healthy: Option<HealthyRanges>,
    /// Scale `s` of the reset noise: `U(-s, s)` on `qpos`; `U(-s, s)` (Hopper, Walker2d) or
    /// `s·N(0, 1)` (HalfCheetah) on `qvel`.
    pub reset_noise_scale: f64,
    /// Leave the root's x position `qpos[0]` out of the observation.
    pub exclude_current_positions_from_observation: bool,
}

/// NumPy's `Generator.uniform(low, high)`: `low + (high - low) * random()` with `random()` in
/// `[0, 1)`. Unlike `gen_range`, it does not panic when `low == high` (a noise scale of 0).
fn uniform(rng: &mut impl Rng, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.gen::<f64>()
}

fn finite(field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(IplError::config(
            format!("locomotion.{field}"),
            format!("must be finite, got {value}"),
        ))
    }
}

fn range(field: &str, [low, high]: [f64; 2]) -> Result<()> {
    // Infinite bounds are allowed (Hopper's z range is (0.7, inf)); NaN and low > high are not.
    if low <= high {
        Ok(())
    } else {
        Err(IplError::config(
            format!("locomotion.healthy.{field}"),
            format!("must be [low, high] with low <= high and no NaN, got [{low}, {high}]"),
        ))
    }
}

impl LocomotionConfig {
    /// Checks every field; called by [`Locomotion::with_config`].
    pub fn validate(&self) -> Result<()> {
        if self.frame_skip == 0 {
            return Err(IplError::config("locomotion.frame_skip", "must be >= 1"));
        }
        if self.max_episode_steps == 0 {
            return Err(IplError::config(
                "locomotion.max_episode_steps",
                "must be >= 1",
            ));
        }
        finite("forward_reward_weight", self.forward_reward_weight)?;
        finite("ctrl_cost_weight", self.ctrl_cost_weight)?;
        finite("healthy_reward", self.healthy_reward)?;
        if !(self.reset_noise_scale.is_finite() && self.reset_noise_scale >= 0.0) {
            return Err(IplError::config(
                "locomotion.reset_noise_scale",
                format!("must be finite and >= 0, got {}", self.reset_noise_scale),
            ));
        }
        if let Some(h) = &self.healthy {
            if let Some(state) = h.state {
                range("state", state)?;
            }
            range("z", h.z)?;
            range("angle", h.angle)?;
        }
        Ok(())
    }
}

/// The terms of the last step's reward, named as in Gymnasium's `info` dict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocomotionInfo {
    /// `qpos[0]` after the step (`x_position`).
    pub x_position: f64,
    /// `qpos[1] − init_qpos[1]` (`z_distance_from_origin`; Gymnasium reports it for Hopper and
    /// Walker2d only).
    pub z_distance_from_origin: f64,
    /// `(x_after − x_before) / dt` (`x_velocity`).
    pub x_velocity: f64,
    /// `forward_reward_weight · x_velocity` (`reward_forward`).
    pub forward_reward: f64,
    /// `ctrl_cost_weight · Σ action²`, in `f32` and then widened, ≥ 0 for a non-negative weight.
    /// Gymnasium reports the negated value as `reward_ctrl`.
    pub ctrl_cost: f64,
    /// `healthy_reward` if the state after the step is healthy, else 0 (`reward_survive`).
    pub healthy_reward: f64,
    /// Whether the state after the step is healthy.
    pub is_healthy: bool,
}

/// A MuJoCo locomotion environment (Hopper, Walker2d or HalfCheetah). The
/// [module docs](crate::mujoco) give the dynamics, reward and termination rules.
///
/// The state is kept in f64, MuJoCo's own precision. Only the observations returned through
/// [`Env`] are narrowed to `f32`.
#[derive(Debug, Clone)]
pub struct Locomotion {
    task: LocomotionTask,
    config: LocomotionConfig,
    /// The data owns its model, so the environment is self-contained (and `Send`).
    data: MjData<Box<MjModel>>,
    space: BoxSpace,
    nq: usize,
    nv: usize,
    nu: usize,
    /// `timestep · frame_skip` (Gymnasium's `dt`).
    dt: f64,
    /// `qpos` and `qvel` of freshly made data: `qpos0` and zeros (Gymnasium's `init_qpos`,
    /// `init_qvel`).
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    /// Steps since the last reset.
    t: usize,
    /// The episode ended (terminated, truncated, or the simulation went unstable).
    done: bool,
    last_info: Option<LocomotionInfo>,
}

impl Locomotion {
    /// Builds `task` with Gymnasium's v5 defaults, already reset with seed 0.
    pub fn new(task: LocomotionTask) -> Result<Self> {
        Self::with_config(task, task.default_config())
    }

    /// Validates `config`, compiles the task's embedded model and builds the environment,
    /// already reset with seed 0.
    ///
    /// Fails with [`IplError::InvalidConfig`] for a bad config, and with
    /// [`IplError::Simulator`] if MuJoCo cannot compile the model or allocate its data.
    ///
    /// # Panics
    /// mujoco-rs panics if the MuJoCo library loaded at run time is not version 3.17.0.
    pub fn with_config(task: LocomotionTask, config: LocomotionConfig) -> Result<Self> {
        config.validate()?;
        let sim_err = |reason: String| IplError::Simulator {
            env: task.gym_id().to_string(),
            reason,
        };
        let model = MjModel::from_xml_string(task.xml())
            .map_err(|e| sim_err(format!("MuJoCo could not compile the embedded model: {e}")))?;
        let data = MjData::try_new(Box::new(model))
            .map_err(|e| sim_err(format!("MuJoCo could not allocate mjData: {e}")))?;
        let model = data.model();
        let (nq, nv, nu) = (
            model.nq() as usize,
            model.nv() as usize,
            model.nu() as usize,
        );
        // Python: `self.model.opt.timestep * self.frame_skip`, the same f64 product.
        let dt = model.opt().timestep * config.frame_skip as f64;
        // MujocoEnv._set_action_space: actuator_ctrlrange as float32.
        let (low, high): (Vec<f32>, Vec<f32>) = model
            .actuator_ctrlrange()
            .iter()
            .map(|&[l, h]| (l as f32, h as f32))
            .unzip();
        let space = BoxSpace::new(low, high)?;
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        let mut env = Self {
            task,
            config,
            data,
            space,
            nq,
            nv,
            nu,
            dt,
            init_qpos,
            init_qvel,
            t: 0,
            done: false,
            last_info: None,
        };
        env.reset(0)?;
        Ok(env)
    }

    /// The task.
    pub fn task(&self) -> LocomotionTask {
        self.task
    }

    /// The configuration.
    pub fn config(&self) -> &LocomotionConfig {
        &self.config
    }

    /// Current generalised positions (`nq` entries).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Current generalised velocities (`nv` entries).
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// `qpos` before the reset noise: the model's `qpos0` (Gymnasium's `init_qpos`).
    pub fn init_qpos(&self) -> &[f64] {
        &self.init_qpos
    }

    /// `qvel` before the reset noise: zeros (Gymnasium's `init_qvel`).
    pub fn init_qvel(&self) -> &[f64] {
        &self.init_qvel
    }

    /// Seconds of simulated time per environment step: `timestep · frame_skip`.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// MuJoCo's integration step (`model.opt.timestep`).
    pub fn timestep(&self) -> f64 {
        self.data.model().opt().timestep
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.t
    }

    /// The reward terms of the last successful step; `None` right after a reset.
    pub fn last_info(&self) -> Option<&LocomotionInfo> {
        self.last_info.as_ref()
    }

    /// Whether the current state is healthy (always `true` for HalfCheetah).
    pub fn is_healthy(&self) -> bool {
        self.config
            .healthy
            .as_ref()
            .is_none_or(|h| h.contains(self.data.qpos(), self.data.qvel()))
    }

    /// The observation in full f64 precision (Gymnasium's `_get_obs`).
    pub fn observation_f64(&self) -> Vec<f64> {
        let skip = usize::from(self.config.exclude_current_positions_from_observation);
        let qvel = self.data.qvel();
        let mut obs = Vec::with_capacity(self.nq - skip + self.nv);
        obs.extend_from_slice(&self.data.qpos()[skip..]);
        if self.task.clips_obs_velocity() {
            // np.clip keeps NaN as NaN; so does f64::clamp.
            obs.extend(
                qvel.iter()
                    .map(|v| v.clamp(-OBS_VELOCITY_CLIP, OBS_VELOCITY_CLIP)),
            );
        } else {
            obs.extend_from_slice(qvel);
        }
        obs
    }

    fn observation(&self) -> Vec<f32> {
        self.observation_f64().iter().map(|&x| x as f32).collect()
    }

    /// Draws an initial `(qpos, qvel)` from Gymnasium's reset distribution (`reset_model`):
    /// `init_qpos + U(-s, s)`, then `init_qvel + U(-s, s)` (Hopper, Walker2d) or
    /// `init_qvel + s·N(0, 1)` (HalfCheetah), with `s = reset_noise_scale`. `qpos` is drawn
    /// first, then `qvel`. [`Env::reset`] uses it with a `ChaCha8Rng` seeded from the seed.
    pub fn sample_initial_state(&self, rng: &mut impl Rng) -> (Vec<f64>, Vec<f64>) {
        let s = self.config.reset_noise_scale;
        let qpos = self
            .init_qpos
            .iter()
            .map(|&q| q + uniform(rng, -s, s))
            .collect();
        let qvel = if self.task.gaussian_qvel_noise() {
            self.init_qvel
                .iter()
                .map(|&v| v + s * rng.sample::<f64, _>(StandardNormal))
                .collect()
        } else {
            self.init_qvel
                .iter()
                .map(|&v| v + uniform(rng, -s, s))
                .collect()
        };
        (qpos, qvel)
    }

    /// Sets `qpos` and `qvel`, runs `mj_forward` and returns the new observation, like
    /// Gymnasium's `set_state(qpos, qvel)` followed by `_get_obs()`.
    ///
    /// The episode's step counter and done flag stay as they are: Gymnasium's `TimeLimit` does
    /// not see `set_state` either. To start a fresh episode from a given state, call
    /// [`Env::reset`] first, which also clears MuJoCo's solver warm start the way Gymnasium's
    /// reset does. `act` needs no clearing because these models have no activation states.
    ///
    /// Fails with [`IplError::Shape`] if the lengths are not `nq` and `nv`, and with
    /// [`IplError::InvalidValue`] on a non-finite entry. The state is unchanged on error.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f32>> {
        let id = self.task.gym_id();
        for (name, values, len) in [("qpos", qpos, self.nq), ("qvel", qvel, self.nv)] {
            check_vector(&format!("{id} {name}"), values, len)?;
        }
        self.write_state(qpos, qvel);
        Ok(self.observation())
    }

    /// `data.qpos[:] = qpos; data.qvel[:] = qvel; mj_forward` (lengths already checked).
    fn write_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// Zeroes MuJoCo's instability warning counters before an `mj_step`.
    fn clear_instability_warnings(&mut self) {
        let warnings = self.data.warning_mut();
        for (kind, _) in INSTABILITY_WARNINGS {
            warnings[kind as usize].number = 0;
        }
    }

    /// The error for an unstable simulation. MuJoCo reports it through its warning counters
    /// (after resetting the data), or it shows up as a bad `qpos`/`qvel` left by the last
    /// integration.
    fn instability(&self) -> Option<IplError> {
        let id = self.task.gym_id();
        let step = self.t + 1;
        let warnings = self.data.warning();
        for (kind, array) in INSTABILITY_WARNINGS {
            let stat = &warnings[kind as usize];
            if stat.number > 0 {
                return Some(IplError::Simulator {
                    env: id.to_string(),
                    reason: format!(
                        "unstable simulation: MuJoCo found NaN or |x| > {mjMAXVAL:e} in \
                         {array}[{}] ({kind:?}) during environment step {step} and reset its \
                         state; call reset",
                        stat.lastinfo
                    ),
                });
            }
        }
        for (array, values) in [("qpos", self.data.qpos()), ("qvel", self.data.qvel())] {
            if let Some(index) = values
                .iter()
                .position(|x| !x.is_finite() || x.abs() > mjMAXVAL)
            {
                return Some(IplError::Simulator {
                    env: id.to_string(),
                    reason: format!(
                        "unstable simulation: {array}[{index}] = {} after environment step \
                         {step}; call reset",
                        values[index]
                    ),
                });
            }
        }
        None
    }
}

impl Env for Locomotion {
    fn name(&self) -> &str {
        self.task.name()
    }

    fn obs_dim(&self) -> usize {
        self.nq - usize::from(self.config.exclude_current_positions_from_observation) + self.nv
    }

    fn act_dim(&self) -> usize {
        self.nu
    }

    fn action_space(&self) -> &BoxSpace {
        &self.space
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    /// `mj_resetData`, then the reset noise from [`Locomotion::sample_initial_state`] with a
    /// `ChaCha8Rng` seeded from `seed`, then `mj_forward`. Never fails.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (qpos, qvel) = self.sample_initial_state(&mut rng);
        self.data.reset();
        self.write_state(&qpos, &qvel);
        self.t = 0;
        self.done = false;
        self.last_info = None;
        Ok(self.observation())
    }

    /// One environment step (Gymnasium's `step`), `frame_skip` MuJoCo steps long.
    ///
    /// The action is not clipped, as in Gymnasium: MuJoCo clamps the controls to
    /// `ctrlrange = [-1, 1]`, and the control cost uses the raw action.
    ///
    /// Errors:
    /// * [`IplError::Shape`] for an action of the wrong length and [`IplError::InvalidValue`]
    ///   for a non-finite entry (the checks every env in this crate makes);
    /// * [`IplError::InvalidValue`] for a step after the episode ended (terminated or
    ///   truncated) without a reset;
    /// * [`IplError::Simulator`] if the simulation went unstable (NaN or |x| > 1e10 in
    ///   `qpos`, `qvel` or `qacc`). The episode then counts as ended, and MuJoCo has already
    ///   reset the state.
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        let id = self.task.gym_id();
        check_action(id, action, self.nu)?;
        if self.done {
            return Err(IplError::InvalidValue {
                what: format!("{id} step"),
                index: self.t,
                reason: "the episode has ended (terminated, truncated or unstable); \
                         call reset first"
                    .to_string(),
            });
        }
        let x_before = self.data.qpos()[0];
        // MujocoEnv._step_mujoco_simulation: data.ctrl[:] = action; mj_step(nstep=frame_skip).
        for (ctrl, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *ctrl = f64::from(a);
        }
        for _ in 0..self.config.frame_skip {
            self.clear_instability_warnings();
            self.data.step();
            if let Some(err) = self.instability() {
                self.done = true;
                self.last_info = None;
                return Err(err);
            }
        }
        // Gymnasium also calls mj_rnePostConstraint here. It only fills cacc, cfrc_int and
        // cfrc_ext, which none of these tasks reads and which do not feed back into mj_step.
        let x_after = self.data.qpos()[0];
        let x_velocity = (x_after - x_before) / self.dt;
        let forward_reward = self.config.forward_reward_weight * x_velocity;
        // Gymnasium: `ctrl_cost_weight * np.sum(np.square(action))` with a float32 action. Under
        // NumPy 2 the Python float weight is cast to float32, so the product is float32, and
        // np.sum over fewer than 8 entries adds them one after the other.
        let sum_sq = action.iter().fold(0.0f32, |acc, &a| acc + a * a);
        let ctrl_cost = f64::from(self.config.ctrl_cost_weight as f32 * sum_sq);
        let is_healthy = self.is_healthy();
        let healthy_reward = if is_healthy {
            self.config.healthy_reward
        } else {
            0.0
        };
        let reward = (forward_reward + healthy_reward) - ctrl_cost;
        let terminated = !is_healthy && self.config.terminate_when_unhealthy;
        self.t += 1;
        let truncated = self.t >= self.config.max_episode_steps;
        self.done = terminated || truncated;
        let qpos = self.data.qpos();
        self.last_info = Some(LocomotionInfo {
            x_position: x_after,
            z_distance_from_origin: qpos[1] - self.init_qpos[1],
            x_velocity,
            forward_reward,
            ctrl_cost,
            healthy_reward,
            is_healthy,
        });
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
            success: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Once;

    /// Stops MuJoCo from writing `MUJOCO_LOG.TXT` into the crate directory (HalfCheetah's
    /// compiler warning, the instability test). It still prints to the console.
    /// `set_log_config` must not race with any other MuJoCo call, so every test calls this
    /// before it touches MuJoCo. `Once` blocks the other callers until the first one is done.
    fn quiet_mujoco() {
        static QUIET: Once = Once::new();
        QUIET.call_once(|| {
            use mujoco_rs::wrappers::mj_logging::{log_config, set_log_config};
            // SAFETY: see above; no other test has used MuJoCo before this returns.
            unsafe { set_log_config(log_config().with_logto_file(false)) };
        });
    }

    fn env(task: LocomotionTask) -> Locomotion {
        quiet_mujoco();
        Locomotion::new(task).unwrap()
    }

    fn with(task: LocomotionTask, edit: impl FnOnce(&mut LocomotionConfig)) -> Locomotion {
        quiet_mujoco();
        let mut cfg = task.default_config();
        edit(&mut cfg);
        Locomotion::with_config(task, cfg).unwrap()
    }

    /// Puts the env into `init + (dq, dv)` right after a reset.
    fn start_at(env: &mut Locomotion, dq: &[(usize, f64)], dv: &[(usize, f64)]) -> Vec<f32> {
        env.reset(0).unwrap();
        let mut qpos = env.init_qpos().to_vec();
        let mut qvel = env.init_qvel().to_vec();
        for &(i, d) in dq {
            qpos[i] += d;
        }
        for &(i, d) in dv {
            qvel[i] += d;
        }
        env.set_state(&qpos, &qvel).unwrap()
    }

    #[test]
    fn dimensions_spaces_and_timing_match_gymnasium() {
        // (task, nq, nv, obs, act, timestep, dt)
        let expected = [
            (LocomotionTask::Hopper, 6, 6, 11, 3, 0.002, 0.008),
            (LocomotionTask::Walker2d, 9, 9, 17, 6, 0.002, 0.008),
            (LocomotionTask::HalfCheetah, 9, 9, 17, 6, 0.01, 0.05),
        ];
        for (task, nq, nv, obs_dim, act_dim, timestep, dt) in expected {
            let mut e = env(task);
            assert_eq!((e.qpos().len(), e.qvel().len()), (nq, nv), "{task:?}");
            assert_eq!(e.obs_dim(), obs_dim, "{task:?}");
            assert_eq!(e.act_dim(), act_dim, "{task:?}");
            assert_eq!(e.reset(1).unwrap().len(), obs_dim, "{task:?}");
            assert_eq!(
                e.action_space(),
                &BoxSpace::symmetric_unit(act_dim),
                "{task:?}"
            );
            assert_eq!(e.max_episode_steps(), 1000);
            assert_eq!(e.timestep(), timestep, "{task:?}");
            assert!((e.dt() - dt).abs() < 1e-15, "{task:?}");
            assert_eq!(e.name(), task.name());
            assert_eq!(e.init_qvel(), vec![0.0; nv].as_slice());
            let z0 = if task == LocomotionTask::HalfCheetah {
                0.0
            } else {
                1.25
            };
            assert_eq!(e.init_qpos()[1], z0, "{task:?}");
        }
        let e = with(LocomotionTask::Hopper, |c| {
            c.exclude_current_positions_from_observation = false
        });
        assert_eq!(e.obs_dim(), 12);
        assert_eq!(e.observation_f64()[..6], *e.qpos());
    }

    #[test]
    fn bad_configs_are_rejected() {
        quiet_mujoco();
        let task = LocomotionTask::Hopper;
        let edits: [fn(&mut LocomotionConfig); 5] = [
            |c| c.frame_skip = 0,
            |c| c.max_episode_steps = 0,
            |c| c.ctrl_cost_weight = f64::NAN,
            |c| c.reset_noise_scale = -1.0,
            |c| c.healthy.as_mut().unwrap().z = [1.0, 0.5],
        ];
        for edit in edits {
            let mut cfg = task.default_config();
            edit(&mut cfg);
            assert!(matches!(
                Locomotion::with_config(task, cfg),
                Err(IplError::InvalidConfig { .. })
            ));
        }
    }

    #[test]
    fn reset_is_a_pure_function_of_the_seed_and_stays_in_the_noise_box() {
        for task in LocomotionTask::ALL {
            let mut a = env(task);
            let mut b = env(task);
            assert_eq!(a.reset(7).unwrap(), b.reset(7).unwrap());
            assert_ne!(a.reset(7).unwrap(), a.reset(8).unwrap());
            let s = task.default_config().reset_noise_scale;
            for seed in 0..50 {
                a.reset(seed).unwrap();
                let dq = a.qpos().iter().zip(a.init_qpos()).map(|(q, q0)| q - q0);
                assert!(dq.clone().all(|d| d.abs() <= s), "{task:?} qpos noise");
                assert!(dq.clone().any(|d| d != 0.0));
                if task == LocomotionTask::HalfCheetah {
                    // s·N(0, 1): unbounded, but |z| > 6 has probability ~2e-9 per entry.
                    assert!(a.qvel().iter().all(|v| v.abs() < 6.0 * s));
                } else {
                    assert!(a.qvel().iter().all(|v| v.abs() <= s), "{task:?} qvel noise");
                }
            }
            // No noise: exactly the initial state.
            let mut quiet = with(task, |c| c.reset_noise_scale = 0.0);
            quiet.reset(3).unwrap();
            assert_eq!(quiet.qpos(), quiet.init_qpos());
            assert_eq!(quiet.qvel(), quiet.init_qvel());
        }
    }

    #[test]
    fn same_seed_and_actions_give_the_same_trajectory() {
        for task in LocomotionTask::ALL {
            let mut a = env(task);
            let mut b = env(task);
            a.reset(11).unwrap();
            b.reset(11).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            for _ in 0..50 {
                let act = a.action_space().sample(&mut rng);
                let (sa, sb) = (a.step(&act).unwrap(), b.step(&act).unwrap());
                assert_eq!(sa, sb, "{task:?}");
                assert_eq!(a.qpos(), b.qpos());
                assert_eq!(a.qvel(), b.qvel());
                if sa.terminated {
                    break;
                }
            }
        }
    }

    /// Golden values from Gymnasium 1.4.0 + mujoco 3.17.0 (Python). Recipe: `env.reset(seed=0)`,
    /// `set_state(init_qpos + DQ[:nq], init_qvel + DV[:nv])`, then the five `ACTS` rows (first
    /// `nu` entries, as float32). The same libmujoco build gives bit-identical values; the
    /// tolerance leaves room for a different build of 3.17.0.
    #[test]
    fn matches_gymnasium_golden_values() {
        const DQ: [f64; 9] = [0.01, -0.02, 0.03, -0.04, 0.05, -0.06, 0.07, -0.08, 0.09];
        const DV: [f64; 9] = [-0.1, 0.2, -0.3, 0.4, -0.5, 0.6, -0.7, 0.8, -0.9];
        const ACTS: [[f32; 6]; 5] = [
            [0.3, -0.7, 0.5, -0.2, 0.9, -1.0],
            [1.0, 0.25, -0.5, 0.75, -0.125, 0.6],
            [-0.9, 0.1, 0.8, -0.6, 0.2, 0.4],
            [0.05, -0.35, 1.0, 0.45, -0.8, -0.15],
            [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0],
        ];
        const HOPPER_REWARDS: [f64; 5] = [
            0.8787395903421825,
            0.8978155058297577,
            0.9246341897284638,
            0.9014329454751153,
            0.8787644265242565,
        ];
        const HOPPER_FINAL_OBS: [f64; 11] = [
            1.2298381387376351,
            0.029879219429402703,
            0.002142490008676829,
            0.0018464088192782688,
            0.005056370851495588,
            -0.13856629236405874,
            -0.2077358505473271,
            -1.0518915031116967,
            -0.44227670821249415,
            -0.7390156895428307,
            1.7316207422084602,
        ];
        const WALKER2D_REWARDS: [f64; 5] = [
            0.9251845828373167,
            0.9900765155688355,
            0.6196802796255285,
            0.2369310958274432,
            0.16541270240117933,
        ];
        const WALKER2D_FINAL_OBS: [f64; 17] = [
            1.2259141007201684,
            -0.051287798105660885,
            -0.019693223338044696,
            -0.13916491793289873,
            0.3895233839885051,
            -0.02718877286564625,
            -0.05636268707246603,
            -0.008150818331480417,
            -0.8361586699197562,
            -0.5602600125377027,
            -2.6990394738023435,
            -3.0600563520171935,
            2.4821760333081966,
            10.0,
            5.807268780768339,
            -10.0,
            10.0,
        ];
        const HALF_CHEETAH_REWARDS: [f64; 5] = [
            -0.2621812890971276,
            0.41595453415120465,
            -0.9686987361326832,
            -0.5840334533723549,
            -0.6703793144757644,
        ];
        const HALF_CHEETAH_FINAL_OBS: [f64; 17] = [
            -0.13905758681418254,
            0.0773017525894969,
            -0.34869951931682974,
            0.3858860258779456,
            -0.1895336122312562,
            0.516597896797812,
            -0.7042059675054837,
            0.30360653582042524,
            -0.17147090740835075,
            -0.9162935655199718,
            0.8658675862630085,
            -4.975311152130684,
            7.4485830197063025,
            -20.380453192641966,
            7.371775880197881,
            -3.7026281110198216,
            0.8706898062372669,
        ];
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let cases: [(LocomotionTask, &[f64], &[f64]); 3] = [
            (LocomotionTask::Hopper, &HOPPER_REWARDS, &HOPPER_FINAL_OBS),
            (
                LocomotionTask::Walker2d,
                &WALKER2D_REWARDS,
                &WALKER2D_FINAL_OBS,
            ),
            (
                LocomotionTask::HalfCheetah,
                &HALF_CHEETAH_REWARDS,
                &HALF_CHEETAH_FINAL_OBS,
            ),
        ];
        for (task, rewards, final_obs) in cases {
            let mut e = env(task);
            let (nq, nv, nu) = (e.qpos().len(), e.qvel().len(), e.act_dim());
            let dq: Vec<_> = DQ[..nq].iter().copied().enumerate().collect();
            let dv: Vec<_> = DV[..nv].iter().copied().enumerate().collect();
            start_at(&mut e, &dq, &dv);
            for (t, (row, &want)) in ACTS.iter().zip(rewards).enumerate() {
                let step = e.step(&row[..nu]).unwrap();
                assert!(
                    close(step.reward, want),
                    "{task:?} step {t}: {} vs {want}",
                    step.reward
                );
                assert!(!step.terminated && !step.truncated);
            }
            for (i, (&got, &want)) in e.observation_f64().iter().zip(final_obs).enumerate() {
                assert!(close(got, want), "{task:?} obs[{i}]: {got} vs {want}");
            }
        }
    }

    #[test]
    fn reward_decomposes_into_forward_healthy_and_f32_control_cost() {
        for task in LocomotionTask::ALL {
            let mut e = env(task);
            e.reset(2).unwrap();
            // Out of range on purpose: the control cost uses the raw action.
            let action = vec![1.5f32; e.act_dim()];
            let x_before = e.qpos()[0];
            let step = e.step(&action).unwrap();
            let info = *e.last_info().unwrap();
            let cfg = task.default_config();
            assert_eq!(info.x_position, e.qpos()[0]);
            assert_eq!(info.x_velocity, (e.qpos()[0] - x_before) / e.dt());
            assert_eq!(
                info.forward_reward,
                cfg.forward_reward_weight * info.x_velocity
            );
            let sum_sq = action.iter().fold(0.0f32, |acc, &a| acc + a * a);
            assert_eq!(
                info.ctrl_cost,
                f64::from(cfg.ctrl_cost_weight as f32 * sum_sq)
            );
            assert_eq!(
                info.healthy_reward,
                if info.is_healthy {
                    cfg.healthy_reward
                } else {
                    0.0
                }
            );
            assert_eq!(
                step.reward,
                (info.forward_reward + info.healthy_reward) - info.ctrl_cost
            );
            assert!(!step.success);
        }
    }

    #[test]
    fn hopper_and_walker_terminate_when_unhealthy() {
        // (task, qpos index, offset from init, why)
        let cases = [
            (LocomotionTask::Hopper, 1, -0.75, "z = 0.5 <= 0.7"),
            (LocomotionTask::Hopper, 2, 0.5, "angle = 0.5 >= 0.2"),
            (LocomotionTask::Walker2d, 1, -0.75, "z = 0.5 <= 0.8"),
            (LocomotionTask::Walker2d, 1, 1.25, "z = 2.5 >= 2.0"),
            (LocomotionTask::Walker2d, 2, -1.5, "angle = -1.5 <= -1"),
        ];
        for (task, i, d, why) in cases {
            let mut e = env(task);
            start_at(&mut e, &[(i, d)], &[]);
            assert!(!e.is_healthy(), "{task:?}: {why}");
            let step = e.step(&vec![0.0f32; e.act_dim()]).unwrap();
            assert!(step.terminated && !step.truncated, "{task:?}: {why}");
            let info = *e.last_info().unwrap();
            assert!(!info.is_healthy && info.healthy_reward == 0.0);
            assert_eq!(step.reward, info.forward_reward - info.ctrl_cost);
            // The episode is over until the next reset.
            assert!(e.step(&vec![0.0f32; e.act_dim()]).is_err());
            e.reset(0).unwrap();
            assert!(
                !e.step(&vec![0.0f32; e.act_dim()]).unwrap().terminated,
                "{task:?}"
            );
        }
        // Hopper's state range covers qvel: a tight range makes any motion unhealthy.
        let mut e = with(LocomotionTask::Hopper, |c| {
            c.healthy.as_mut().unwrap().state = Some([-1e-3, 1e-3])
        });
        start_at(&mut e, &[], &[(5, 0.5)]);
        assert!(e.step(&[0.0; 3]).unwrap().terminated);
        // Without terminate_when_unhealthy the episode runs on, without the healthy reward.
        // (Pitch 0.5 stays put for a few steps, whereas a low torso bounces back above 0.7.)
        let mut e = with(LocomotionTask::Hopper, |c| {
            c.terminate_when_unhealthy = false
        });
        start_at(&mut e, &[(2, 0.5)], &[]);
        for _ in 0..3 {
            let step = e.step(&[0.0; 3]).unwrap();
            assert!(!step.terminated);
            assert_eq!(e.last_info().unwrap().healthy_reward, 0.0);
        }
    }

    #[test]
    fn half_cheetah_never_terminates() {
        let mut e = env(LocomotionTask::HalfCheetah);
        start_at(&mut e, &[(1, -0.5), (2, 3.0)], &[]);
        assert!(e.is_healthy());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..100 {
            let step = e.step(&e.action_space().sample(&mut rng)).unwrap();
            assert!(!step.terminated && !step.truncated);
            assert_eq!(e.last_info().unwrap().healthy_reward, 0.0);
        }
    }

    #[test]
    fn time_limit_truncates_and_stepping_past_it_errors() {
        let mut e = with(LocomotionTask::HalfCheetah, |c| c.max_episode_steps = 3);
        e.reset(0).unwrap();
        let flags: Vec<_> = (0..3)
            .map(|_| e.step(&[0.0; 6]).unwrap())
            .map(|s| (s.terminated, s.truncated))
            .collect();
        assert_eq!(flags, [(false, false), (false, false), (false, true)]);
        assert_eq!(e.elapsed_steps(), 3);
        assert!(e.step(&[0.0; 6]).is_err());
        e.reset(1).unwrap();
        assert_eq!(e.elapsed_steps(), 0);
        assert!(e.step(&[0.0; 6]).is_ok());
    }

    #[test]
    fn bad_actions_and_states_are_errors_not_panics() {
        let mut e = env(LocomotionTask::Hopper);
        assert!(matches!(e.step(&[0.0; 2]), Err(IplError::Shape { .. })));
        assert!(matches!(
            e.step(&[0.0, f32::NAN, 0.0]),
            Err(IplError::InvalidValue { index: 1, .. })
        ));
        let (qpos, qvel) = (e.qpos().to_vec(), e.qvel().to_vec());
        assert!(matches!(
            e.set_state(&qpos[..5], &qvel),
            Err(IplError::Shape { .. })
        ));
        let mut nan = qvel.clone();
        nan[4] = f64::NAN;
        assert!(matches!(
            e.set_state(&qpos, &nan),
            Err(IplError::InvalidValue { index: 4, .. })
        ));
        // The failed calls left the state alone.
        assert_eq!((e.qpos(), e.qvel()), (qpos.as_slice(), qvel.as_slice()));
        // set_state then reads back exactly, and returns the observation.
        let mut q = qpos.clone();
        q[3] = -0.3;
        let obs = e.set_state(&q, &qvel).unwrap();
        assert_eq!(e.qpos(), q.as_slice());
        assert_eq!(obs.len(), 11);
        assert_eq!(obs[2], -0.3f32);
    }

    #[test]
    fn unstable_simulation_is_an_error() {
        for task in LocomotionTask::ALL {
            let mut e = env(task);
            // Finite, so set_state accepts it, but above mjMAXVAL: mj_step flags BADQVEL.
            start_at(&mut e, &[], &[(0, 1e11)]);
            let err = e.step(&vec![0.0f32; e.act_dim()]).unwrap_err();
            assert!(matches!(err, IplError::Simulator { .. }), "{task:?}: {err}");
            assert!(e.step(&vec![0.0f32; e.act_dim()]).is_err(), "needs a reset");
            e.reset(0).unwrap();
            assert!(e.step(&vec![0.0f32; e.act_dim()]).is_ok());
        }
    }

    #[test]
    fn velocities_are_clipped_in_the_observation_for_hopper_and_walker_only() {
        for task in LocomotionTask::ALL {
            let mut e = env(task);
            let obs = start_at(&mut e, &[], &[(1, 25.0), (2, -25.0)]);
            let nq_obs = e.qpos().len() - 1;
            let (v1, v2) = (obs[nq_obs + 1], obs[nq_obs + 2]);
            if task == LocomotionTask::HalfCheetah {
                assert_eq!((v1, v2), (25.0, -25.0));
            } else {
                assert_eq!((v1, v2), (10.0, -10.0), "{task:?}");
            }
            // The healthy check sees the raw qvel: Hopper's state range is (-100, 100).
            assert_eq!(e.qvel()[1], 25.0);
        }
    }

    #[test]
    fn clone_continues_identically() {
        let mut a = env(LocomotionTask::Walker2d);
        a.reset(4).unwrap();
        a.step(&[0.5; 6]).unwrap();
        let mut b = a.clone();
        for _ in 0..10 {
            assert_eq!(a.step(&[-0.3; 6]).unwrap(), b.step(&[-0.3; 6]).unwrap());
        }
    }
}
