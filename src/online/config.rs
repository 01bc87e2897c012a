//! The online loop's configuration: the schedule an online run's `[data.online]` table sets,
//! the sampler's batches (`[sampler]`), and the step and evaluation counts from `[train]`.

use ipl_core::{IplError, Result};
use ipl_data::SamplerConfig;
use serde::{Deserialize, Serialize};

/// When the online loop acts at random, asks for feedback and updates (docs/algorithm.md
/// §4.3): the `[data.online]` table of an online run. Every count is in environment steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineSchedule {
    /// Uniform-random actions for the first `random_steps` steps; no update before them.
    pub random_steps: u64,
    /// A feedback round at steps `random_steps + k·feedback_every` (k = 0, 1, …) while the
    /// budget lasts (the reference's `reward_freq`).
    pub feedback_every: u64,
    /// Queries (segment pairs) per round (the reference's `init_feedback_size`); the last
    /// round is cut to what is left of the budget.
    pub queries_per_round: usize,
    /// The query budget: labels asked in total (the reference's `max_feedback`).
    pub max_feedback: usize,
    /// Observations per queried segment.
    pub segment_len: usize,
    /// The first `uniform_rounds` rounds pick queries uniformly; later ones by disagreement.
    pub uniform_rounds: usize,
    /// A disagreement round scores `candidate_multiplier × queries` uniform candidates and
    /// keeps the most disputed (the reference's `feedback_sample_multiplier`).
    pub candidate_multiplier: usize,
    /// Candidate segments lie within the newest `query_window` transitions, so that queries
    /// compare what the current policy does (PEBBLE's reward model keeps its last 100 episodes
    /// for this); `None`: the whole replay buffer, as the reference's IPL does.
    pub query_window: Option<usize>,
    /// Gradient updates per environment step once `random_steps` are collected (the
    /// update-to-data ratio; the reference makes one).
    pub updates_per_step: usize,
}

impl Default for OnlineSchedule {
    fn default() -> Self {
        Self {
            random_steps: 1_000,
            feedback_every: 1_000,
            queries_per_round: 20,
            max_feedback: 200,
            segment_len: 25,
            uniform_rounds: 1,
            candidate_multiplier: 10,
            query_window: None,
            updates_per_step: 1,
        }
    }
}

/// The whole online loop: its schedule, the batches it samples for each update (the replay
/// batch, the preference batch, the subsample window cut from each queried segment, and γ
/// inside segments and on replay), and how long it runs and is evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineConfig {
    /// Environment steps in total.
    pub total_steps: u64,
    /// Random steps, feedback rounds, the query budget, updates per step.
    pub schedule: OnlineSchedule,
    /// The batches of each update (`subsample`: `None` keeps the whole segment).
    pub sampler: SamplerConfig,
    /// Evaluate every this many steps as well as at the end (`None`: only at the end).
    pub eval_every: Option<u64>,
    /// Deterministic evaluation episodes.
    pub eval_episodes: usize,
    /// Evaluation episode `i` is reset with `eval_seed + i`, whatever the run's seed.
    pub eval_seed: u64,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            total_steps: 20_000,
            schedule: OnlineSchedule::default(),
            sampler: SamplerConfig {
                pref_batch: 16,
                replay_batch: 256,
                subsample: Some(13),
                discount: 0.99,
                replay_window: None,
            },
            eval_every: None,
            eval_episodes: 50,
            eval_seed: 1_000_000,
        }
    }
}

/// `Ok` when `ok`, else a config error naming `field` with `reason`.
fn check(ok: bool, field: &str, reason: impl FnOnce() -> String) -> Result<()> {
    match ok {
        true => Ok(()),
        false => Err(IplError::config(field, reason())),
    }
}

impl OnlineConfig {
    /// Rejects zero counts, `random_steps` shorter than a segment (the first round needs one
    /// whole segment) or not below `total_steps`, a query window shorter than a segment, a
    /// subsample outside `2..=segment_len`, and a discount outside [0, 1].
    pub fn validate(&self) -> Result<()> {
        let (o, s) = (&self.schedule, &self.sampler);
        let positive = |v: u64, field: &str| check(v >= 1, field, || "must be at least 1".into());
        positive(o.feedback_every, "online.feedback_every")?;
        positive(o.queries_per_round as u64, "online.queries_per_round")?;
        positive(o.max_feedback as u64, "online.max_feedback")?;
        positive(o.uniform_rounds as u64, "online.uniform_rounds")?;
        positive(o.candidate_multiplier as u64, "online.candidate_multiplier")?;
        positive(o.updates_per_step as u64, "online.updates_per_step")?;
        positive(s.replay_batch as u64, "sampler.replay_batch")?;
        positive(s.pref_batch as u64, "sampler.pref_batch")?;
        positive(self.eval_episodes as u64, "online.eval_episodes")?;
        check(o.segment_len >= 2, "online.segment_len", || {
            format!("must be at least 2, got {}", o.segment_len)
        })?;
        check(
            o.random_steps >= o.segment_len as u64,
            "online.random_steps",
            || {
                format!(
                    "must be at least segment_len ({}) so the first round has a segment, got {}",
                    o.segment_len, o.random_steps
                )
            },
        )?;
        check(
            o.random_steps < self.total_steps,
            "online.total_steps",
            || {
                format!(
                    "must exceed random_steps ({}), got {}",
                    o.random_steps, self.total_steps
                )
            },
        )?;
        if let Some(w) = o.query_window {
            check(w >= o.segment_len, "online.query_window", || {
                format!(
                    "must hold a segment (at least segment_len {}), got {w}",
                    o.segment_len
                )
            })?;
        }
        if let Some(sub) = s.subsample {
            check(
                (2..=o.segment_len).contains(&sub),
                "sampler.subsample",
                || format!("must be in 2..={}, got {sub}", o.segment_len),
            )?;
        }
        check(
            (0.0..=1.0).contains(&s.discount),
            "sampler.discount",
            || format!("must be in [0, 1], got {}", s.discount),
        )?;
        check(self.eval_every != Some(0), "online.eval_every", || {
            "must be positive when set".into()
        })
    }
}
