//! Online preference-based RL (docs/algorithm.md §4): collect environment steps into a replay
//! buffer, ask the scripted teacher about segment pairs every `feedback_every` steps until the
//! query budget is spent (uniform queries first, then ensemble disagreement), and make
//! `updates_per_step` gradient updates per step on a replay batch and a preference batch.
//!
//! The loop is generic over the agent: anything that learns from [`Batch`]es ([`OfflineRL`]).
//! Candidate queries are scored by [`OfflineRL::preference_logits`]: IPL-SAC
//! ([`ipl_algos::methods::ipl_sac`]) with its critic ensemble's implicit rewards, PEBBLE
//! ([`ipl_algos::methods::pebble`]) with its reward ensemble, which also trains after each round
//! ([`OfflineRL::feedback_added`]); an agent without a preference model (SAC on the true
//! reward) gets uniform queries.
//!
//! [`OnlineLoop`] is the loop's state, one environment step at a time, and checkpointable at
//! episode boundaries ([`OnlineLoop::save`]); [`run_online`] runs it start to finish, and `ipl
//! train` runs it from a config (`[data] source = "online"`) with logs, checkpoints and
//! `--resume`.
//!
//! - [`replay`]: the replay buffer.
//! - [`query`]: query scoring and feedback rounds.

pub mod config;
pub mod query;
pub mod replay;

pub use config::{OnlineConfig, OnlineSchedule};
pub use ipl_algos::methods::{ipl_sac, pebble, IplSac, Pebble};
pub use query::{disagreement, FeedbackRound, Query, QueryMode};
pub use replay::ReplayBuffer;

use ipl_core::nn::{CheckpointReader, CheckpointWriter, Rng};
use ipl_core::{
    evaluate_lockstep, Batch, BoxSpace, Env, EvalStats, IplError, Metrics, OfflineRL, Result,
};
use ipl_data::{PreferenceDataset, Sampler, SamplerState};
use query::{feedback_round, into_dataset, preference_buffer};
use rand::{Rng as _, SeedableRng};
use serde::{Deserialize, Serialize};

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

/// What one environment step of [`OnlineLoop::step`] did.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    /// The feedback round, when one ran before the step.
    pub round: Option<FeedbackRound>,
    /// The metrics of each update made after the step (`updates_per_step` of them once
    /// `random_steps` are collected, else none).
    pub updates: Vec<Metrics>,
}

/// The loop's state besides the agent, the replay buffer and the environment, as a checkpoint
/// records it (JSON in the metadata; RNGs as ChaCha word positions).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Progress {
    step: u64,
    updates: u64,
    episode: u64,
    queries: Vec<Query>,
    rounds: Vec<FeedbackRound>,
    train_returns: Vec<f64>,
    rngs: [String; 3],
    sampler: Option<SamplerState>,
}

/// The metadata key of [`Progress`] in a checkpoint.
const PROGRESS_KEY: &str = "online.progress";

/// Online preference learning one environment step at a time, deterministic from `seed` (the
/// agent's own seed fixes its networks; see [`run_online`] for what a step does).
///
/// Between training episodes ([`OnlineLoop::at_episode_boundary`]) the whole state fits a
/// checkpoint: the replay buffer, the labelled queries, the rounds, the counters and the RNG
/// positions ([`OnlineLoop::save`]). A loop rebuilt from the same config, env and seed and
/// [`OnlineLoop::restore`]d continues exactly as the original would have, because the next
/// episode is reset with a seed drawn from the restored RNG; mid-episode the environment's own
/// state is not saved, so a checkpoint must wait for the boundary.
pub struct OnlineLoop<E: Env> {
    cfg: OnlineConfig,
    seed: u64,
    env: E,
    space: BoxSpace,
    env_rng: Rng,
    query_rng: Rng,
    replay_rng: Rng,
    replay: ReplayBuffer,
    queries: Vec<Query>,
    rounds: Vec<FeedbackRound>,
    sampler: Option<Sampler>,
    step: u64,
    updates: u64,
    episode: u64,
    episode_return: f64,
    episode_len: usize,
    train_returns: Vec<f64>,
    /// The current observation; `None` between episodes (the next step resets the env).
    obs: Option<Vec<f32>>,
}

impl<E: Env> OnlineLoop<E> {
    /// Validates `cfg` against the env and the agent's widths `(obs_dim, act_dim)`.
    ///
    /// Errors: an invalid config, an env whose widths differ from the agent's or whose
    /// episodes are shorter than a segment.
    pub fn new(env: E, agent_dims: (usize, usize), cfg: &OnlineConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
        if (obs_dim, act_dim) != agent_dims {
            return Err(IplError::shape(
                "online env vs agent",
                format!("obs/act widths {}/{}", agent_dims.0, agent_dims.1),
                (obs_dim, act_dim),
            ));
        }
        if env.max_episode_steps() < cfg.schedule.segment_len {
            return Err(IplError::config(
                "online.segment_len",
                format!(
                    "must not exceed the episode length {}, got {}",
                    env.max_episode_steps(),
                    cfg.schedule.segment_len
                ),
            ));
        }
        Ok(Self {
            cfg: cfg.clone(),
            seed,
            space: env.action_space().clone(),
            env,
            env_rng: stream(seed, ENV_STREAM),
            query_rng: stream(seed, QUERY_STREAM),
            replay_rng: stream(seed, REPLAY_STREAM),
            replay: ReplayBuffer::new(obs_dim, act_dim),
            queries: Vec::new(),
            rounds: Vec::new(),
            sampler: None,
            step: 0,
            updates: 0,
            episode: 0,
            episode_return: 0.0,
            episode_len: 0,
            train_returns: Vec::new(),
            obs: None,
        })
    }

    /// Environment steps collected.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Whether every step of the config has been made.
    pub fn finished(&self) -> bool {
        self.step >= self.cfg.total_steps
    }

    /// Gradient updates made.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Labels asked so far.
    pub fn queries(&self) -> &[Query] {
        &self.queries
    }

    /// Feedback rounds run so far.
    pub fn rounds(&self) -> &[FeedbackRound] {
        &self.rounds
    }

    /// Between training episodes: the state is whole in a checkpoint.
    pub fn at_episode_boundary(&self) -> bool {
        self.obs.is_none()
    }

    /// One environment step: the next episode's reset when the last one ended; a feedback round
    /// when one is due (steps `random_steps + k · feedback_every` while labels are left); an
    /// action (uniform random for the first `random_steps` steps, else a policy sample; clamped
    /// to the action space and stored as executed); then, from step `random_steps` on,
    /// `updates_per_step` updates, each on a replay batch and a preference batch.
    pub fn step<A: OfflineRL + ?Sized>(&mut self, agent: &mut A) -> Result<StepReport> {
        let cfg = &self.cfg;
        let step = self.step;
        let mut report = StepReport::default();
        let obs = match self.obs.take() {
            Some(o) => o,
            None => self.env.reset(self.env_rng.gen())?,
        };
        if step >= cfg.schedule.random_steps
            && (step - cfg.schedule.random_steps).is_multiple_of(cfg.schedule.feedback_every)
            && self.queries.len() < cfg.schedule.max_feedback
        {
            let mut round = feedback_round(
                agent,
                &self.replay,
                cfg,
                self.rounds.len(),
                step,
                &mut self.query_rng,
                &mut self.queries,
            )?;
            let buffer = preference_buffer(
                &self.replay,
                &self.queries,
                cfg.schedule.segment_len,
                cfg.sampler.discount,
            )?;
            round.metrics = agent.feedback_added(&buffer)?;
            self.rounds.push(round.clone());
            self.sampler = Some(self.sampler_over(into_dataset(buffer)?)?);
            report.round = Some(round);
        }

        let mut action = if step < cfg.schedule.random_steps {
            self.space.sample(&mut self.env_rng)
        } else {
            agent.act(&obs, false)?
        };
        self.space.clamp(&mut action);
        let st = self.env.step(&action)?;
        let discount = if st.terminated {
            0.0
        } else {
            cfg.sampler.discount
        };
        let (reward, episode) = (st.reward as f32, self.episode);
        self.replay
            .push(&obs, &action, reward, &st.obs, discount, episode);
        self.episode_return += st.reward;
        self.episode_len += 1;
        if st.terminated || st.truncated || self.episode_len >= self.env.max_episode_steps() {
            self.train_returns.push(self.episode_return);
            self.episode += 1;
            (self.episode_return, self.episode_len) = (0.0, 0);
        } else {
            self.obs = Some(st.obs);
        }

        if step >= cfg.schedule.random_steps {
            for _ in 0..cfg.schedule.updates_per_step {
                let preference = self
                    .sampler
                    .as_mut()
                    .and_then(|s| s.next_batch().preference);
                let batch = Batch {
                    replay: Some(
                        self.replay
                            .sample(&mut self.replay_rng, cfg.sampler.replay_batch)?,
                    ),
                    preference,
                    rankings: None,
                };
                report.updates.push(agent.update(&batch)?);
                self.updates += 1;
            }
        }
        self.step += 1;
        Ok(report)
    }

    /// The preference sampler over the buffer after round `self.rounds.len()`: its own seed per
    /// round, so a restored loop rebuilds the same one.
    fn sampler_over(&self, data: PreferenceDataset) -> Result<Sampler> {
        let seed = self.seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(self.rounds.len() as u64));
        Sampler::new(Some(data), None, self.cfg.sampler.clone(), seed)
    }

    /// Adds the loop's state to a checkpoint (the agent saves its own).
    ///
    /// Errors: [`IplError::InvalidConfig`] (field `online.checkpoint`) in the middle of an
    /// episode ([`OnlineLoop::at_episode_boundary`]).
    pub fn save(&self, w: &mut CheckpointWriter) -> Result<()> {
        if !self.at_episode_boundary() {
            return Err(IplError::config(
                "online.checkpoint",
                format!(
                    "a checkpoint is taken between episodes; step {} is inside one",
                    self.step
                ),
            ));
        }
        self.replay.save(w);
        let progress = Progress {
            step: self.step,
            updates: self.updates,
            episode: self.episode,
            queries: self.queries.clone(),
            rounds: self.rounds.clone(),
            train_returns: self.train_returns.clone(),
            rngs: [&self.env_rng, &self.query_rng, &self.replay_rng]
                .map(|r| r.get_word_pos().to_string()),
            sampler: self.sampler.as_ref().map(Sampler::state),
        };
        let json = serde_json::to_string(&progress)
            .map_err(|e| IplError::config("online.checkpoint", e.to_string()))?;
        w.meta(PROGRESS_KEY, json);
        Ok(())
    }

    /// Moves a fresh loop (same config, env and seed) to the state [`OnlineLoop::save`] wrote.
    pub fn restore(&mut self, r: &CheckpointReader) -> Result<()> {
        let bad = |why: String| IplError::config("online.checkpoint", why);
        let p: Progress = serde_json::from_str(r.meta(PROGRESS_KEY)?)
            .map_err(|e| bad(format!("unreadable {PROGRESS_KEY}: {e}")))?;
        let replay = ReplayBuffer::load(r, self.replay.obs_dim(), self.replay.act_dim())?;
        if replay.len() as u64 != p.step {
            return Err(bad(format!(
                "{} replay transitions for {} steps",
                replay.len(),
                p.step
            )));
        }
        // every labelled query names two segments of this buffer, each inside one episode
        let len = self.cfg.schedule.segment_len;
        let starts: std::collections::HashSet<usize> =
            replay.segment_starts(len).into_iter().collect();
        for (i, q) in p.queries.iter().enumerate() {
            for start in [q.start_1, q.start_2] {
                if !starts.contains(&start) {
                    return Err(bad(format!(
                        "query {i} names a segment of {len} steps at replay index {start}, which \
                         is not inside one episode of the {} stored transitions",
                        replay.len()
                    )));
                }
            }
            if !(0.0..=1.0).contains(&q.label) || q.round >= p.rounds.len() {
                return Err(bad(format!(
                    "query {i} has label {} (expected in [0, 1]) and round {} ({} rounds)",
                    q.label,
                    q.round,
                    p.rounds.len()
                )));
            }
        }
        let mut rngs = [
            stream(self.seed, ENV_STREAM),
            stream(self.seed, QUERY_STREAM),
            stream(self.seed, REPLAY_STREAM),
        ];
        for (rng, pos) in rngs.iter_mut().zip(&p.rngs) {
            let pos = pos
                .parse::<u128>()
                .map_err(|_| bad(format!("malformed RNG position {pos:?}")))?;
            rng.set_word_pos(pos);
        }
        self.replay = replay;
        self.queries = p.queries;
        self.rounds = p.rounds;
        let sampler = match &p.sampler {
            Some(state) => {
                // the round's sampler, rebuilt over the same buffer with the same seed
                let (len, discount) = (self.cfg.schedule.segment_len, self.cfg.sampler.discount);
                let buffer = preference_buffer(&self.replay, &self.queries, len, discount)?;
                let mut sampler = self.sampler_over(into_dataset(buffer)?)?;
                sampler.restore(state)?;
                Some(sampler)
            }
            None => None,
        };
        self.sampler = sampler;
        [self.env_rng, self.query_rng, self.replay_rng] = rngs;
        (self.step, self.updates, self.episode) = (p.step, p.updates, p.episode);
        // between episodes nothing of one is under way
        (self.episode_return, self.episode_len) = (0.0, 0);
        self.train_returns = p.train_returns;
        self.obs = None;
        Ok(())
    }

    /// Everything the loop produced, with `final_eval` and the evaluations made along the way.
    fn into_run(
        self,
        evals: Vec<(u64, EvalStats)>,
        final_eval: EvalStats,
        last: Metrics,
    ) -> OnlineRun {
        OnlineRun {
            env_steps: self.step,
            updates: self.updates,
            queries_used: self.queries.len(),
            rounds: self.rounds,
            queries: self.queries,
            evals,
            final_eval,
            train_returns: self.train_returns,
            replay: self.replay,
            last_metrics: last,
        }
    }
}

/// Runs online preference learning of `agent` on copies of `env` (one for training, one per
/// evaluation episode), deterministically from `seed` ([`OnlineLoop`]), evaluating every
/// `eval_every` steps and at the end (deterministic, episode `i` reset with
/// `cfg.eval_seed + i`). Training episodes are reset with seeds drawn from the run's RNG.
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
    A: OfflineRL + ?Sized,
    E: Env + Clone,
{
    let mut run = OnlineLoop::new(env.clone(), (agent.obs_dim(), agent.act_dim()), cfg, seed)?;
    let mut eval_envs = vec![env.clone(); cfg.eval_episodes];
    let (mut evals, mut last_metrics) = (Vec::new(), Metrics::new());
    while !run.finished() {
        let report = run.step(agent)?;
        let step = run.steps();
        if let Some(m) = report.updates.last() {
            last_metrics = m.clone();
        }
        let mut eval_done = None;
        if let Some(every) = cfg.eval_every {
            if step % every == 0 && step < cfg.total_steps {
                let stats = evaluate_policy(agent, &mut eval_envs, cfg)?;
                evals.push((step, stats));
                eval_done = evals.last().map(|(_, s)| s);
            }
        }
        progress(&OnlineProgress {
            step,
            queries_used: run.queries().len(),
            metrics: report.updates.last(),
            round: report.round.as_ref(),
            eval: eval_done,
        });
    }
    let final_eval = evaluate_policy(agent, &mut eval_envs, cfg)?;
    Ok(run.into_run(evals, final_eval, last_metrics))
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
