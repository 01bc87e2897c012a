//! Every method as plain config data: a learner (IPL, MR, oracle) × a backend (IQL, XQL, AWAC,
//! SAC), built into a boxed agent by [`MethodConfig::build`].

use crate::awac::Awac;
use crate::config::{
    AwacConfig, IplConfig, IqlConfig, RewardEnsembleConfig, RewardModelConfig, SacConfig, TdConfig,
    XqlConfig,
};
use crate::ipl::InversePreference;
use crate::reward::{MarkovianReward, OracleReward, RewardEnsemble};
use crate::sac::Sac;
use crate::td::TwoPhase;
use crate::value_net::{Iql, Xql};
use ipl_core::nn::Rng;
use ipl_core::{BradleyTerry, OfflineRL, PlackettLuce, Result, ValueUpdate, L2};
use serde::{Deserialize, Serialize};

/// IPL with the IQL backend, Bradley-Terry preferences and the L2 regulariser.
pub type IplIql = InversePreference<Iql, BradleyTerry, L2>;
/// MR: a Markovian reward network, IQL on its rewards.
pub type MrIql = TwoPhase<Iql, MarkovianReward>;
/// IQL on the dataset's reward.
pub type OracleIql = TwoPhase<Iql, OracleReward>;

/// An off-policy backend chosen by `name = "…"` in a config's `[method.backend]` table: it
/// supplies `V_targ` and extracts the policy. Every implementation registered with
/// `#[typetag::serde(name = "…")]`, in this crate (`iql`, `xql`, `awac`, `sac`) or in any crate
/// linked into the program, is selectable by that name; the rest of the table is the
/// implementing type's fields.
///
/// ```
/// use ipl_algos::{BackendSpec, LearnerConfig};
/// use ipl_core::{OfflineRL, Result};
/// # use ipl_algos::config::IqlConfig;
/// # use ipl_algos::Iql;
///
/// /// IQL with a fixed expectile, as a plugin would register it.
/// #[derive(Debug, serde::Serialize, serde::Deserialize)]
/// struct HalfIql {
///     beta: f32,
/// }
///
/// #[typetag::serde(name = "half_iql")]
/// impl BackendSpec for HalfIql {
///     fn build(
///         &self,
///         learner: &LearnerConfig,
///         obs_dim: usize,
///         act_dim: usize,
///         seed: u64,
///     ) -> Result<Box<dyn OfflineRL + Send>> {
///         let iql = IqlConfig { expectile: 0.5, beta: self.beta, ..IqlConfig::default() };
///         learner.build_with(obs_dim, act_dim, seed, |hidden, lr, rng| {
///             Iql::iql(iql, obs_dim, hidden, lr, rng)
///         })
///     }
/// }
///
/// let spec: Box<dyn BackendSpec> = serde_json::from_str(r#"{"name": "half_iql", "beta": 3}"#)?;
/// assert_eq!(spec.label(), "HALF_IQL");
/// # Ok::<(), serde_json::Error>(())
/// ```
#[typetag::serde(tag = "name")]
pub trait BackendSpec: std::fmt::Debug + Send + Sync {
    /// The backend's part of a method label (`IQL` in `IPL-IQL`); by default the registered name
    /// in upper case.
    fn label(&self) -> String {
        self.typetag_name().to_uppercase()
    }

    /// Validates the backend's parameters and builds `learner` with it, usually through
    /// [`LearnerConfig::build_with`].
    fn build(
        &self,
        learner: &LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>>;
}

/// The config as plain data, for comparing and copying any registered backend.
fn as_value(spec: &dyn BackendSpec) -> serde_json::Value {
    serde_json::to_value(spec).expect("a registered backend config serialises")
}

#[typetag::serde(name = "iql")]
impl BackendSpec for IqlConfig {
    fn build(
        &self,
        learner: &LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>> {
        learner.build_with(obs_dim, act_dim, seed, |hidden, lr, rng| {
            Iql::iql(self.clone(), obs_dim, hidden, lr, rng)
        })
    }
}

#[typetag::serde(name = "xql")]
impl BackendSpec for XqlConfig {
    fn build(
        &self,
        learner: &LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>> {
        learner.build_with(obs_dim, act_dim, seed, |hidden, lr, rng| {
            Xql::xql(self.clone(), obs_dim, hidden, lr, rng)
        })
    }
}

#[typetag::serde(name = "awac")]
impl BackendSpec for AwacConfig {
    fn build(
        &self,
        learner: &LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>> {
        learner.build_with(obs_dim, act_dim, seed, |_, _, _| Awac::new(self.clone()))
    }
}

/// SAC (no value network; soft value at a policy sample, learned temperature). Offline it is
/// the same backend the online loop uses.
#[typetag::serde(name = "sac")]
impl BackendSpec for SacConfig {
    fn build(
        &self,
        learner: &LearnerConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>> {
        learner.build_with(obs_dim, act_dim, seed, |_, lr, _| {
            Sac::new(self.clone(), act_dim, lr)
        })
    }
}

/// How IPL's implicit rewards explain the labels (docs/algorithm.md §2.4, §2.8).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PreferenceChoice {
    /// Bradley-Terry over segment sums ([`BradleyTerry`]).
    #[default]
    BradleyTerry,
    /// Plackett-Luce ([`PlackettLuce`]); on pairs it equals Bradley-Terry, and it also learns
    /// from K-way rankings (`InversePreference::update_rankings`).
    PlackettLuce,
}

/// How the critic is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "lowercase", deny_unknown_fields)]
pub enum LearnerConfig {
    /// Inverse preference learning: no reward network, no TD term.
    Ipl {
        /// The learner's hyper-parameters.
        #[serde(default)]
        ipl: IplConfig,
        /// The L2 regulariser's D_o weight.
        #[serde(default)]
        chi2_replay_weight: Option<f32>,
        /// The preference model (`bradley_terry`, the default, or `plackett_luce`).
        #[serde(default)]
        preference: PreferenceChoice,
    },
    /// MR: a Markovian reward network trained on the preferences, TD on its reward.
    Mr {
        /// The TD learner's hyper-parameters.
        #[serde(default)]
        td: TdConfig,
        /// The reward network.
        #[serde(default)]
        reward: RewardModelConfig,
    },
    /// TD on the dataset's reward.
    Oracle {
        /// The TD learner's hyper-parameters.
        #[serde(default)]
        td: TdConfig,
    },
}

/// One method: a learner and a backend.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    /// The learner.
    pub learner: LearnerConfig,
    /// The backend, by registered name ([`BackendSpec`]).
    pub backend: Box<dyn BackendSpec>,
}

impl Clone for MethodConfig {
    /// The backend is copied through its own serde representation (every registered type has
    /// one), so any plugin backend is copyable without a method of its own.
    fn clone(&self) -> Self {
        Self {
            learner: self.learner.clone(),
            backend: serde_json::from_value(as_value(self.backend.as_ref()))
                .expect("a registered backend config deserialises from what it serialised"),
        }
    }
}

impl PartialEq for MethodConfig {
    /// Equal learners, and backends of the same registered type with the same fields.
    fn eq(&self, other: &Self) -> bool {
        self.learner == other.learner
            && as_value(self.backend.as_ref()) == as_value(other.backend.as_ref())
    }
}

impl MethodConfig {
    /// A readable name such as `IPL-IQL`, `MR-XQL`, `Oracle AWAC` (`IPL-IQL (Plackett-Luce)`
    /// with that preference model), by which reports group runs.
    pub fn label(&self) -> String {
        let b = self.backend.label();
        match self.learner {
            LearnerConfig::Ipl {
                preference: PreferenceChoice::PlackettLuce,
                ..
            } => format!("IPL-{b} (Plackett-Luce)"),
            LearnerConfig::Ipl { .. } => format!("IPL-{b}"),
            LearnerConfig::Mr { .. } => format!("MR-{b}"),
            LearnerConfig::Oracle { .. } => format!("Oracle {b}"),
        }
    }

    /// Validates and builds the agent for `obs_dim`/`act_dim` from `seed`.
    pub fn build(
        &self,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
    ) -> Result<Box<dyn OfflineRL + Send>> {
        self.backend.build(&self.learner, obs_dim, act_dim, seed)
    }
}

impl LearnerConfig {
    /// Builds this learner around the backend `make` returns; `make` receives the hidden
    /// widths, the learning rate and the learner's RNG (draw any network from it, so the run
    /// stays a pure function of `seed`). This is what a [`BackendSpec`] calls.
    pub fn build_with<V>(
        &self,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        make: impl FnOnce(&[usize], f64, &mut Rng) -> Result<V>,
    ) -> Result<Box<dyn OfflineRL + Send>>
    where
        V: ValueUpdate + Clone + Send + 'static,
    {
        Ok(match self {
            LearnerConfig::Ipl {
                ipl,
                chi2_replay_weight,
                preference,
            } => {
                let chi2 = L2 {
                    replay_weight: *chi2_replay_weight,
                };
                let make = |c: &IplConfig, _: usize, rng: &mut Rng| {
                    make(&c.network.hidden, c.network.lr, rng)
                };
                match preference {
                    PreferenceChoice::BradleyTerry => Box::new(InversePreference::new(
                        ipl.clone(),
                        obs_dim,
                        act_dim,
                        seed,
                        make,
                        BradleyTerry,
                        chi2,
                    )?),
                    PreferenceChoice::PlackettLuce => Box::new(InversePreference::new(
                        ipl.clone(),
                        obs_dim,
                        act_dim,
                        seed,
                        make,
                        PlackettLuce,
                        chi2,
                    )?),
                }
            }
            LearnerConfig::Mr { td, reward } => Box::new(TwoPhase::new(
                td.clone(),
                obs_dim,
                act_dim,
                seed,
                |c, _, rng| make(&c.network.hidden, c.network.lr, rng),
                |rng| MarkovianReward::new(reward.clone(), obs_dim, act_dim, rng),
            )?),
            LearnerConfig::Oracle { td } => Box::new(TwoPhase::new(
                td.clone(),
                obs_dim,
                act_dim,
                seed,
                |c, _, rng| make(&c.network.hidden, c.network.lr, rng),
                |_| Ok(OracleReward),
            )?),
        })
    }
}

/// IPL-IQL; `chi2_replay_weight` is the L2 regulariser's D_o weight.
pub fn ipl_iql(
    cfg: IplConfig,
    iql: IqlConfig,
    chi2_replay_weight: Option<f32>,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Result<IplIql> {
    InversePreference::new(
        cfg,
        obs_dim,
        act_dim,
        seed,
        |c, o, rng| Iql::iql(iql, o, &c.network.hidden, c.network.lr, rng),
        BradleyTerry,
        L2 {
            replay_weight: chi2_replay_weight,
        },
    )
}

/// MR-IQL: reward network of `reward` widths, IQL on its live reward.
pub fn mr_iql(
    cfg: TdConfig,
    iql: IqlConfig,
    reward: RewardModelConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Result<MrIql> {
    TwoPhase::new(
        cfg,
        obs_dim,
        act_dim,
        seed,
        |c, o, rng| Iql::iql(iql, o, &c.network.hidden, c.network.lr, rng),
        |rng| MarkovianReward::new(reward, obs_dim, act_dim, rng),
    )
}

/// Oracle IQL on the dataset reward.
pub fn oracle_iql(
    cfg: TdConfig,
    iql: IqlConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Result<OracleIql> {
    TwoPhase::new(
        cfg,
        obs_dim,
        act_dim,
        seed,
        |c, o, rng| Iql::iql(iql, o, &c.network.hidden, c.network.lr, rng),
        |_| Ok(OracleReward),
    )
}

/// IPL with the SAC backend (online IPL-SAC, docs/algorithm.md §4).
pub type IplSac = InversePreference<Sac, BradleyTerry, L2>;
/// PEBBLE: SAC on the mean reward of a reward ensemble (docs/algorithm.md §4).
pub type Pebble = TwoPhase<Sac, RewardEnsemble>;

/// Builds IPL-SAC; `chi2_replay_weight` is the L2 regulariser's D_o weight.
pub fn ipl_sac(
    cfg: IplConfig,
    sac: SacConfig,
    chi2_replay_weight: Option<f32>,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Result<IplSac> {
    InversePreference::new(
        cfg,
        obs_dim,
        act_dim,
        seed,
        |c, _, _| Sac::new(sac, act_dim, c.network.lr),
        BradleyTerry,
        L2 {
            replay_weight: chi2_replay_weight,
        },
    )
}

/// Builds PEBBLE: SAC with TD on the mean of a reward ensemble.
pub fn pebble(
    cfg: TdConfig,
    sac: SacConfig,
    reward: RewardEnsembleConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
) -> Result<Pebble> {
    TwoPhase::new(
        cfg,
        obs_dim,
        act_dim,
        seed,
        |c, _, _| Sac::new(sac, act_dim, c.network.lr),
        |rng| RewardEnsemble::new(reward, obs_dim, act_dim, rng),
    )
}
