//! Online preference-based RL (docs/algorithm.md §4): collect environment steps into a replay
//! buffer, ask the scripted teacher about segment pairs every `feedback_every` steps until the
//! query budget is spent (uniform queries first, then ensemble disagreement), and make
//! `updates_per_step` gradient updates per step on a replay batch and a preference batch.
//!
//! The loop is generic over the agent: anything that learns from [`Batch`]es ([`OfflineRL`])
//! and can score candidate queries ([`QueryScorer`]). IPL-SAC ([`ipl_algos::methods::ipl_sac`])
//! scores with its critic ensemble's implicit rewards, PEBBLE ([`ipl_algos::methods::pebble`])
//! with its reward ensemble (which also trains after each round).
//!
//! - [`replay`]: the replay buffer.
//! - [`query`]: query scoring and feedback rounds.

pub mod query;
pub mod replay;

pub use ipl_algos::methods::{ipl_sac, pebble, IplSac, Pebble};
pub use ipl_algos::OnlineConfig;
pub use query::{disagreement, FeedbackRound, Query, QueryMode, QueryScorer};
pub use replay::ReplayBuffer;

use ipl_core::nn::Rng;
use ipl_core::{evaluate_lockstep, Batch, Env, EvalStats, IplError, Metrics, OfflineRL, Result};
use ipl_data::{Sampler, SamplerConfig};
use query::{feedback_round, preference_dataset};
use rand::{Rng as _, SeedableRng};

/// What the loop reports to its `progress` callback after every environment step.
#[derive(Debug, Clone, Copy)]
pub struct OnlineProgress<'a> {
    /// Environment steps collected.
    pub step: u64,
    /// Labels used so far.
    pub queries_used: usize,
    /// The update's metrics, when an update was made this step.
    pub metrics: Option<&'a Metrics>,
    /// The round, when one ran this step.
    pub round: Option<&'a FeedbackRound>,
    /// The evaluation, when one ran this step.
    pub eval: Option<&'a EvalStats>,
}

/// Everything an online run produced.
#[derive(Debug, Clone)]
pub struct OnlineRun {
    /// Environment steps collected.
    pub env_steps: u64,
    /// Gradient updates made.
    pub updates: u64,
    /// Labels asked in total (never more than the budget).
    pub queries_used: usize,
    /// The feedback rounds, in order.
    pub rounds: Vec<FeedbackRound>,
    /// Every labelled query, in the order asked.
    pub queries: Vec<Query>,
    /// Intermediate evaluations `(step, stats)` (`eval_every`).
    pub evals: Vec<(u64, EvalStats)>,
    /// The deterministic evaluation at the end.
    pub final_eval: EvalStats,
    /// Ground-truth returns of the finished training episodes.
    pub train_returns: Vec<f64>,
    /// The replay buffer at the end.
    pub replay: ReplayBuffer,
    /// The last update's metrics.
    pub last_metrics: Metrics,
}

/// RNG streams of the loop (one seed, independent streams).
const ENV_STREAM: u64 = 10;
const QUERY_STREAM: u64 = 11;
const REPLAY_STREAM: u64 = 12;

fn stream(seed: u64, id: u64) -> Rng {
    let mut r = Rng::seed_from_u64(seed);
    r.set_stream(id);
    r
}

/// Runs online preference learning of `agent` on copies of `env` (one for training, one for
/// evaluation), deterministically from `seed` (the agent's own seed fixes its networks).
///
/// Per environment step: a feedback round first when one is due (steps `random_steps + k ·
/// feedback_every` while labels are left); then an action (uniform random for the first
/// `random_steps` steps, else sampled from the policy; clamped to the action space and stored
/// as executed); then, from step `random_steps` on, `updates_per_step` updates, each on a
/// replay batch and a preference batch.
/// Training episodes are reset with seeds drawn from the run's RNG; evaluations are
/// deterministic and reset episode `i` with `cfg.eval_seed + i`.
///
/// Errors: an invalid config, an env whose widths differ from the agent's or whose episodes
/// are shorter than a segment, and anything the agent or the env reports.
pub fn run_online<A, E>(
    agent: &mut A,
    env: &E,
    cfg: &OnlineConfig,
    seed: u64,
    mut progress: impl FnMut(&OnlineProgress<'_>),
) -> Result<OnlineRun>
where
    A: OfflineRL + QueryScorer + ?Sized,
    E: Env + Clone,
{
    cfg.validate()?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    if obs_dim != agent.obs_dim() || act_dim != agent.act_dim() {
        return Err(IplError::shape(
            "online env vs agent",
            format!("obs/act widths {}/{}", agent.obs_dim(), agent.act_dim()),
            (obs_dim, act_dim),
        ));
    }
    if env.max_episode_steps() < cfg.segment_len {
        return Err(IplError::config(
            "online.segment_len",
            format!(
                "must not exceed the episode length {}, got {}",
                env.max_episode_steps(),
                cfg.segment_len
            ),
        ));
    }
    let mut train_env = env.clone();
    let mut eval_envs = vec![env.clone(); cfg.eval_episodes];
    let space = train_env.action_space().clone();
    let (mut env_rng, mut query_rng, mut replay_rng) = (
        stream(seed, ENV_STREAM),
        stream(seed, QUERY_STREAM),
        stream(seed, REPLAY_STREAM),
    );
    let mut replay = ReplayBuffer::new(obs_dim, act_dim);
    let mut queries: Vec<Query> = Vec::new();
    let mut rounds: Vec<FeedbackRound> = Vec::new();
    let mut evals = Vec::new();
    let mut train_returns = Vec::new();
    let mut sampler: Option<Sampler> = None;
    let mut last_metrics = Metrics::new();
    let mut updates = 0u64;

    let mut episode = 0u64;
    let mut episode_return = 0f64;
    let mut episode_len = 0usize;
    let mut obs = train_env.reset(env_rng.gen())?;
    for step in 0..cfg.total_steps {
        // 1. A feedback round when one is due and labels are left.
        let mut round_done = None;
        let used = queries.len();
        if step >= cfg.random_steps
            && (step - cfg.random_steps).is_multiple_of(cfg.feedback_every)
            && used < cfg.max_feedback
        {
            let round = feedback_round(
                agent,
                &replay,
                cfg,
                rounds.len(),
                step,
                &mut query_rng,
                &mut queries,
            )?;
            let data = preference_dataset(&replay, &queries, cfg.segment_len)?;
            let mut round = round;
            round.metrics = agent.feedback_added(&data)?;
            let sampler_cfg = SamplerConfig {
                pref_batch: cfg.pref_batch,
                replay_batch: cfg.replay_batch,
                subsample: cfg.subsample,
                discount: cfg.discount,
            };
            let sampler_seed =
                seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(rounds.len() as u64 + 1));
            sampler = Some(Sampler::new(Some(data), None, sampler_cfg, sampler_seed)?);
            rounds.push(round);
            round_done = rounds.last();
        }

        // 2. One environment step.
        let action = if step < cfg.random_steps {
            space.sample(&mut env_rng)
        } else {
            agent.act(&obs, false)?
        };
        let mut action = action;
        space.clamp(&mut action);
        let st = train_env.step(&action)?;
        let discount = if st.terminated { 0.0 } else { cfg.discount };
        replay.push(&obs, &action, st.reward as f32, &st.obs, discount, episode);
        episode_return += st.reward;
        episode_len += 1;
        if st.terminated || st.truncated || episode_len >= train_env.max_episode_steps() {
            train_returns.push(episode_return);
            episode += 1;
            (episode_return, episode_len) = (0.0, 0);
            obs = train_env.reset(env_rng.gen())?;
        } else {
            obs = st.obs;
        }

        // 3. `updates_per_step` updates, each on a fresh (replay batch, preference batch).
        let mut updated = false;
        if step >= cfg.random_steps {
            for _ in 0..cfg.updates_per_step {
                let preference = sampler.as_mut().and_then(|s| s.next_batch().preference);
                let batch = Batch {
                    replay: Some(replay.sample(&mut replay_rng, cfg.replay_batch)?),
                    preference,
                    rankings: None,
                };
                last_metrics = agent.update(&batch)?;
                updates += 1;
            }
            updated = true;
        }

        // 4. Intermediate evaluation.
        let mut eval_done = None;
        if let Some(every) = cfg.eval_every {
            if (step + 1) % every == 0 && step + 1 < cfg.total_steps {
                let stats = evaluate_policy(agent, &mut eval_envs, cfg)?;
                evals.push((step + 1, stats));
                eval_done = evals.last().map(|(_, s)| s);
            }
        }
        progress(&OnlineProgress {
            step: step + 1,
            queries_used: queries.len(),
            metrics: updated.then_some(&last_metrics),
            round: round_done,
            eval: eval_done,
        });
    }
    let final_eval = evaluate_policy(agent, &mut eval_envs, cfg)?;
    Ok(OnlineRun {
        env_steps: cfg.total_steps,
        updates,
        queries_used: queries.len(),
        rounds,
        queries,
        evals,
        final_eval,
        train_returns,
        replay,
        last_metrics,
    })
}

/// The deterministic evaluation, every episode's copy stepped in lockstep (one batched actor
/// forward per time step).
fn evaluate_policy<A: OfflineRL + ?Sized, E: Env>(
    agent: &mut A,
    envs: &mut [E],
    cfg: &OnlineConfig,
) -> Result<EvalStats> {
    evaluate_lockstep(
        envs,
        &mut |o: &[f32]| agent.act(o, true),
        cfg.eval_episodes,
        cfg.eval_seed,
    )
}
