//! The three methods of the paper's Table 1, each built from plain config data.

use crate::config::{IplConfig, IqlConfig, RewardModelConfig, TdConfig};
use crate::ipl::InversePreference;
use crate::iql::Iql;
use crate::reward::{MarkovianReward, OracleReward};
use crate::td::TwoPhase;
use ipl_core::{BradleyTerry, Result, L2};

/// IPL with the IQL backend, Bradley-Terry preferences and the L2 regulariser.
pub type IplIql = InversePreference<Iql, BradleyTerry, L2>;
/// MR: a Markovian reward network, IQL on its rewards.
pub type MrIql = TwoPhase<Iql, MarkovianReward>;
/// IQL on the dataset's reward.
pub type OracleIql = TwoPhase<Iql, OracleReward>;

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
        |c, o, rng| Iql::new(iql, o, &c.network.hidden, c.network.lr, rng),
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
        |c, o, rng| Iql::new(iql, o, &c.network.hidden, c.network.lr, rng),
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
        |c, o, rng| Iql::new(iql, o, &c.network.hidden, c.network.lr, rng),
        |_| Ok(OracleReward),
    )
}
