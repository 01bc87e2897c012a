//! Online preference-based RL (IPL-REFERENCE §4): collect environment steps into a replay
//! buffer, ask a scripted teacher about segment pairs every `feedback_every` steps until the
//! query budget is spent (uniform queries first, then ensemble disagreement), and make one
//! gradient update per step on a replay batch and a preference batch.
//!
//! The loop is generic over the agent: anything that learns from [`Batch`]es ([`OfflineRL`])
//! and can score candidate queries ([`QueryScorer`]). [`IplSac`] scores with its critic
//! ensemble's implicit rewards, [`Pebble`] with its reward ensemble (which also trains after
//! each round).

use crate::config::{IplConfig, OnlineConfig, RewardEnsembleConfig, SacConfig, TdConfig};
use crate::ipl::InversePreference;
use crate::reward::{OracleReward, RewardEnsemble};
use crate::sac::Sac;
use crate::td::TwoPhase;
use ipl_core::nn::Rng;
use ipl_core::{
    Batch, BradleyTerry, IplError, Metrics, OfflineRL, PreferenceBatch, PreferenceModel,
    Regularizer, Result, Transitions, ValueUpdate, L2,
};
use ipl_data::{PreferenceDataset, Sampler, SamplerConfig};
use ipl_envs::{evaluate, Env, EvalStats};
use ndarray::{Array1, Array2, Array3};
use rand::{Rng as _, SeedableRng};

/// IPL with the SAC backend (online IPL-SAC, IPL-REFERENCE §4.2).
pub type IplSac = InversePreference<Sac, BradleyTerry, L2>;
/// PEBBLE: SAC on the mean reward of a reward ensemble (IPL-REFERENCE §4.3).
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

/// What the online loop needs from an agent besides learning: scoring candidate queries, and
/// (optionally) reacting to new labels.
pub trait QueryScorer {
    /// Each ensemble member's logit of `P(segment 2 preferred)` for the pairs of `pairs`
    /// (labels are ignored): `(E, logits)` with `logits` row-major `[E, B]`.
    fn query_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)>;

    /// Called after every feedback round with the whole preference buffer. The default does
    /// nothing; PEBBLE trains its reward ensemble here.
    fn feedback_added(&mut self, feedback: &PreferenceDataset) -> Result<Metrics> {
        let _ = feedback;
        Ok(Metrics::new())
    }
}

impl<V: ValueUpdate + Clone, P: PreferenceModel, R: Regularizer> QueryScorer
    for InversePreference<V, P, R>
{
    /// The critic ensemble's implicit-reward logits ([`InversePreference::preference_logits`]).
    fn query_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        self.preference_logits(pairs)
    }
}

impl<V: ValueUpdate + Clone> QueryScorer for TwoPhase<V, RewardEnsemble> {
    /// The reward ensemble's logits ([`RewardEnsemble::pair_logits`]).
    fn query_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        self.reward_source().pair_logits(pairs)
    }

    /// Trains the reward ensemble on the whole buffer ([`RewardEnsemble::fit`]).
    fn feedback_added(&mut self, feedback: &PreferenceDataset) -> Result<Metrics> {
        self.reward_source_mut().fit(feedback)
    }
}

impl<V: ValueUpdate + Clone> QueryScorer for TwoPhase<V, OracleReward> {
    /// An oracle learner reads the true reward and has no use for labels: one member with
    /// logit 0 everywhere, so a disagreement round keeps the first candidates (uniform).
    fn query_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        Ok((1, vec![0.0; pairs.pairs()]))
    }
}

/// The disagreement score of every query: the (population) standard deviation over the `E`
/// members of `sigmoid(logit)`, for `logits` row-major `[E, B]` (IPL-REFERENCE §4.1).
pub fn disagreement(members: usize, logits: &[f32]) -> Vec<f32> {
    if members == 0 {
        return Vec::new();
    }
    let b = logits.len() / members;
    (0..b)
        .map(|q| {
            let p: Vec<f64> = (0..members)
                .map(|m| 1.0 / (1.0 + (-(logits[m * b + q] as f64)).exp()))
                .collect();
            let mean = p.iter().sum::<f64>() / members as f64;
            let var = p.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / members as f64;
            var.sqrt() as f32
        })
        .collect()
}

/// The transitions collected so far, in the order they happened (episodes are contiguous).
#[derive(Debug, Clone, Default)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    next_obs: Vec<f32>,
    reward: Vec<f32>,
    discount: Vec<f32>,
    episode: Vec<u64>,
}

impl ReplayBuffer {
    /// An empty buffer for the given widths.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            ..Self::default()
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Ground-truth rewards `[N]` (only the teacher reads them).
    pub fn rewards(&self) -> &[f32] {
        &self.reward
    }

    /// Episode index of every transition `[N]`.
    pub fn episodes(&self) -> &[u64] {
        &self.episode
    }

    /// Observations `[N, obs_dim]`, row-major.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Actions `[N, act_dim]`, row-major: the executed ones (policy samples clamped to the
    /// action space).
    pub fn actions(&self) -> &[f32] {
        &self.action
    }

    fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next: &[f32],
        discount: f32,
        episode: u64,
    ) {
        self.obs.extend_from_slice(obs);
        self.action.extend_from_slice(action);
        self.next_obs.extend_from_slice(next);
        self.reward.push(reward);
        self.discount.push(discount);
        self.episode.push(episode);
    }

    /// Every start `i` of a window of `len` consecutive transitions inside one episode.
    pub fn segment_starts(&self, len: usize) -> Vec<usize> {
        if len == 0 || self.len() < len {
            return Vec::new();
        }
        (0..=self.len() - len)
            .filter(|&i| self.episode[i] == self.episode[i + len - 1])
            .collect()
    }

    /// The undiscounted ground-truth return `Σ_{t<len} r_{start+t}` of a segment.
    pub fn segment_return(&self, start: usize, len: usize) -> f64 {
        self.reward[start..start + len]
            .iter()
            .map(|r| f64::from(*r))
            .sum()
    }

    /// Observations and actions of the segment `[start, start + len)`.
    fn segment(&self, start: usize, len: usize) -> (&[f32], &[f32]) {
        (
            &self.obs[start * self.obs_dim..(start + len) * self.obs_dim],
            &self.action[start * self.act_dim..(start + len) * self.act_dim],
        )
    }

    /// `batch` transitions drawn uniformly with replacement.
    fn sample(&self, rng: &mut Rng, batch: usize) -> Result<Transitions> {
        let idx: Vec<usize> = (0..batch).map(|_| rng.gen_range(0..self.len())).collect();
        let gather = |src: &[f32], d: usize| -> Result<Array2<f32>> {
            let mut v = Vec::with_capacity(batch * d);
            for &i in &idx {
                v.extend_from_slice(&src[i * d..(i + 1) * d]);
            }
            Array2::from_shape_vec((batch, d), v)
                .map_err(|e| IplError::shape("replay batch", format!("[{batch}, {d}]"), e))
        };
        Ok(Transitions {
            obs: gather(&self.obs, self.obs_dim)?,
            action: gather(&self.action, self.act_dim)?,
            next_obs: gather(&self.next_obs, self.obs_dim)?,
            discount: idx.iter().map(|&i| self.discount[i]).collect(),
            reward: Some(idx.iter().map(|&i| self.reward[i]).collect()),
        })
    }

    /// The segment pairs `(start_1, start_2)` as a preference batch with `labels`.
    fn pairs(
        &self,
        pairs: &[(usize, usize)],
        len: usize,
        labels: Vec<f32>,
        discount: f32,
    ) -> Result<PreferenceBatch> {
        let (o1, a1, o2, a2) = self.pair_arrays(pairs, len)?;
        Ok(PreferenceBatch {
            obs_1: o1,
            action_1: a1,
            obs_2: o2,
            action_2: a2,
            label: Array1::from(labels),
            discount,
        })
    }

    #[allow(clippy::type_complexity)]
    fn pair_arrays(
        &self,
        pairs: &[(usize, usize)],
        len: usize,
    ) -> Result<(Array3<f32>, Array3<f32>, Array3<f32>, Array3<f32>)> {
        let b = pairs.len();
        let (mut o1, mut a1, mut o2, mut a2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &(s1, s2) in pairs {
            let (o, a) = self.segment(s1, len);
            o1.extend_from_slice(o);
            a1.extend_from_slice(a);
            let (o, a) = self.segment(s2, len);
            o2.extend_from_slice(o);
            a2.extend_from_slice(a);
        }
        let arr = |v: Vec<f32>, d: usize| {
            Array3::from_shape_vec((b, len, d), v)
                .map_err(|e| IplError::shape("query segments", format!("[{b}, {len}, {d}]"), e))
        };
        Ok((
            arr(o1, self.obs_dim)?,
            arr(a1, self.act_dim)?,
            arr(o2, self.obs_dim)?,
            arr(a2, self.act_dim)?,
        ))
    }
}

/// How a round chose its queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryMode {
    /// Uniform pairs of segments from the replay buffer.
    Uniform,
    /// The most disputed of `candidate_multiplier × queries` uniform candidates.
    Disagreement,
}

/// One feedback round.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedbackRound {
    /// Environment steps collected when the round ran.
    pub step: u64,
    /// How the queries were chosen.
    pub mode: QueryMode,
    /// Queries asked (labels added).
    pub queries: usize,
    /// Candidate pairs drawn (= `queries` in a uniform round).
    pub candidates: usize,
    /// Disagreement rounds: the lowest score among the chosen queries.
    pub min_selected_score: Option<f32>,
    /// Disagreement rounds: the highest score among the candidates not chosen.
    pub max_rejected_score: Option<f32>,
    /// What the agent reported on the new labels (PEBBLE: its reward training).
    pub metrics: Metrics,
}

/// One labelled query: two segments of the replay buffer and the teacher's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// Replay index of the first segment's first transition.
    pub start_1: usize,
    /// Replay index of the second segment's first transition.
    pub start_2: usize,
    /// Undiscounted ground-truth return of segment 1.
    pub return_1: f64,
    /// Undiscounted ground-truth return of segment 2.
    pub return_2: f64,
    /// The teacher's label `1[R1 < R2]` (ties → 0).
    pub label: f32,
    /// Index of the round that asked it.
    pub round: usize,
}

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
    let mut eval_env = env.clone();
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
            && (step - cfg.random_steps) % cfg.feedback_every == 0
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
                let stats = evaluate_policy(agent, &mut eval_env, cfg)?;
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
    let final_eval = evaluate_policy(agent, &mut eval_env, cfg)?;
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

fn evaluate_policy<A: OfflineRL + ?Sized, E: Env>(
    agent: &mut A,
    env: &mut E,
    cfg: &OnlineConfig,
) -> Result<EvalStats> {
    evaluate(
        env,
        &mut |o: &[f32]| agent.act(o, true),
        cfg.eval_episodes,
        cfg.eval_seed,
    )
}

/// Chooses, labels and records one round's queries.
fn feedback_round<A: QueryScorer + ?Sized>(
    agent: &mut A,
    replay: &ReplayBuffer,
    cfg: &OnlineConfig,
    index: usize,
    step: u64,
    rng: &mut Rng,
    queries: &mut Vec<Query>,
) -> Result<FeedbackRound> {
    let len = cfg.segment_len;
    let k = cfg.queries_per_round.min(cfg.max_feedback - queries.len());
    let mut starts = replay.segment_starts(len);
    if let Some(window) = cfg.query_window {
        let oldest = replay.len().saturating_sub(window);
        starts.retain(|&s| s >= oldest);
    }
    if starts.is_empty() {
        let (field, place) = match cfg.query_window {
            Some(w) => ("online.query_window", format!("the newest {w} transitions")),
            None => ("online.random_steps", "the replay buffer".to_string()),
        };
        return Err(IplError::config(
            field,
            format!(
                "no whole segment of {len} steps (inside one episode) in {place} at step {step}"
            ),
        ));
    }
    let mode = if index < cfg.uniform_rounds {
        QueryMode::Uniform
    } else {
        QueryMode::Disagreement
    };
    let n_cand = match mode {
        QueryMode::Uniform => k,
        QueryMode::Disagreement => k * cfg.candidate_multiplier,
    };
    let candidates: Vec<(usize, usize)> = (0..n_cand)
        .map(|_| {
            let a = starts[rng.gen_range(0..starts.len())];
            let b = starts[rng.gen_range(0..starts.len())];
            (a, b)
        })
        .collect();
    let (chosen, min_sel, max_rej) = match mode {
        QueryMode::Uniform => (candidates, None, None),
        QueryMode::Disagreement => {
            let batch = replay.pairs(&candidates, len, vec![0.5; n_cand], cfg.discount)?;
            let (members, logits) = agent.query_logits(&batch)?;
            let scores = disagreement(members, &logits);
            if scores.len() != n_cand {
                return Err(IplError::shape(
                    "query scores",
                    format!("[{n_cand}]"),
                    scores.len(),
                ));
            }
            let mut order: Vec<usize> = (0..n_cand).collect();
            // highest disagreement first; ties keep candidate order (deterministic)
            order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
            let chosen = order[..k].iter().map(|&i| candidates[i]).collect();
            let min_sel = order[..k]
                .iter()
                .map(|&i| scores[i])
                .fold(f32::INFINITY, f32::min);
            let max_rej = order[k..]
                .iter()
                .map(|&i| scores[i])
                .fold(f32::NEG_INFINITY, f32::max);
            (chosen, Some(min_sel), (n_cand > k).then_some(max_rej))
        }
    };
    for (s1, s2) in chosen {
        let (r1, r2) = (
            replay.segment_return(s1, len),
            replay.segment_return(s2, len),
        );
        queries.push(Query {
            start_1: s1,
            start_2: s2,
            return_1: r1,
            return_2: r2,
            label: if r1 < r2 { 1.0 } else { 0.0 },
            round: index,
        });
    }
    Ok(FeedbackRound {
        step,
        mode,
        queries: k,
        candidates: n_cand,
        min_selected_score: min_sel,
        max_rejected_score: max_rej,
        metrics: Metrics::new(),
    })
}

/// The preference buffer: every labelled query as a [`PreferenceDataset`].
fn preference_dataset(
    replay: &ReplayBuffer,
    queries: &[Query],
    len: usize,
) -> Result<PreferenceDataset> {
    let pairs: Vec<(usize, usize)> = queries.iter().map(|q| (q.start_1, q.start_2)).collect();
    let (o1, a1, o2, a2) = replay.pair_arrays(&pairs, len)?;
    let label = queries.iter().map(|q| q.label).collect();
    PreferenceDataset::new(o1, a1, o2, a2, label)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disagreement_is_the_std_of_member_probabilities() {
        // two members, three queries: agree, disagree, mildly disagree
        let logits = [0.0, 10.0, 1.0, 0.0, -10.0, -1.0];
        let s = disagreement(2, &logits);
        assert!(s[0].abs() < 1e-7);
        assert!((s[1] - 0.5).abs() < 1e-3);
        let p = 1.0 / (1.0 + (-1.0f64).exp());
        assert!((s[2] as f64 - (p - 0.5)).abs() < 1e-6);
    }

    #[test]
    fn segment_starts_stay_inside_episodes() {
        let mut r = ReplayBuffer::new(1, 1);
        for (t, ep) in [0u64, 0, 0, 1, 1, 1, 1].iter().enumerate() {
            r.push(&[t as f32], &[0.0], t as f32, &[t as f32 + 1.0], 0.9, *ep);
        }
        assert_eq!(r.segment_starts(3), vec![0, 3, 4]);
        assert_eq!(r.segment_return(3, 3), 3.0 + 4.0 + 5.0);
        assert!(r.segment_starts(5).is_empty());
    }
}
