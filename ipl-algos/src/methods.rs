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
use ipl_core::{BradleyTerry, OfflineRL, Result, ValueUpdate, L2};
use serde::{Deserialize, Serialize};

/// IPL with the IQL backend, Bradley-Terry preferences and the L2 regulariser.
pub type IplIql = InversePreference<Iql, BradleyTerry, L2>;
/// MR: a Markovian reward network, IQL on its rewards.
pub type MrIql = TwoPhase<Iql, MarkovianReward>;
/// IQL on the dataset's reward.
pub type OracleIql = TwoPhase<Iql, OracleReward>;

/// Which off-policy algorithm supplies `V_targ` and extracts the policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "lowercase", deny_unknown_fields)]
pub enum BackendConfig {
    /// Implicit Q-learning (expectile value network).
    Iql(IqlConfig),
    /// Extreme Q-learning (Gumbel value network).
    Xql(XqlConfig),
    /// AWAC (no value network).
    Awac(AwacConfig),
    /// SAC (no value network; soft value at a policy sample, learned temperature). Offline it is
    /// the same backend the online loop uses.
    Sac(SacConfig),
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    /// The learner.
    pub learner: LearnerConfig,
    /// The backend.
    pub backend: BackendConfig,
}

impl MethodConfig {
    /// A readable name such as `IPL-IQL`, `MR-XQL`, `Oracle AWAC`.
    pub fn label(&self) -> String {
        let b = match self.backend {
            BackendConfig::Iql(_) => "IQL",
            BackendConfig::Xql(_) => "XQL",
            BackendConfig::Awac(_) => "AWAC",
            BackendConfig::Sac(_) => "SAC",
        };
        match self.learner {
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
        match &self.backend {
            BackendConfig::Iql(c) => {
                self.with_backend(obs_dim, act_dim, seed, |hidden, lr, rng| {
                    Iql::iql(c.clone(), obs_dim, hidden, lr, rng)
                })
            }
            BackendConfig::Xql(c) => {
                self.with_backend(obs_dim, act_dim, seed, |hidden, lr, rng| {
                    Xql::xql(c.clone(), obs_dim, hidden, lr, rng)
                })
            }
            BackendConfig::Awac(c) => {
                self.with_backend(obs_dim, act_dim, seed, |_, _, _| Awac::new(c.clone()))
            }
            BackendConfig::Sac(c) => self.with_backend(obs_dim, act_dim, seed, |_, lr, _| {
                Sac::new(c.clone(), act_dim, lr)
            }),
        }
    }

    fn with_backend<V>(
        &self,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        make: impl FnOnce(&[usize], f64, &mut Rng) -> Result<V>,
    ) -> Result<Box<dyn OfflineRL + Send>>
    where
        V: ValueUpdate + Clone + Send + 'static,
    {
        Ok(match &self.learner {
            LearnerConfig::Ipl {
                ipl,
                chi2_replay_weight,
            } => Box::new(InversePreference::new(
                ipl.clone(),
                obs_dim,
                act_dim,
                seed,
                |c, _, rng| make(&c.network.hidden, c.network.lr, rng),
                BradleyTerry,
                L2 {
                    replay_weight: *chi2_replay_weight,
                },
            )?),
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
