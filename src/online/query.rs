//! Choosing and labelling queries: the disagreement score of the agent's pair logits
//! ([`OfflineRL::preference_logits`]), and one feedback round (uniform, or the most disputed of
//! a candidate pool), answered by the scripted teacher ([`teacher_label`]).

use super::config::OnlineConfig;
use super::replay::ReplayBuffer;
use ipl_core::nn::Rng;
use ipl_core::{IplError, Metrics, OfflineRL, PreferenceBatch, Result};
use ipl_data::PreferenceDataset;
use ipl_envs::teacher_label;
use rand::Rng as _;
use serde::{Deserialize, Serialize};

/// The disagreement score of every query: the (population) standard deviation over the `E`
/// members of `sigmoid(logit)`, for `logits` row-major `[E, B]` (docs/algorithm.md §4.3).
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

/// How a round chose its queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum QueryMode {
    /// Uniform pairs of segments from the replay buffer.
    Uniform,
    /// The most disputed of `candidate_multiplier × queries` uniform candidates.
    Disagreement,
}

/// One feedback round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// Chooses, labels and records one round's queries.
pub(super) fn feedback_round<A: OfflineRL + ?Sized>(
    agent: &mut A,
    replay: &ReplayBuffer,
    cfg: &OnlineConfig,
    index: usize,
    step: u64,
    rng: &mut Rng,
    queries: &mut Vec<Query>,
) -> Result<FeedbackRound> {
    let len = cfg.schedule.segment_len;
    let k = cfg
        .schedule
        .queries_per_round
        .min(cfg.schedule.max_feedback - queries.len());
    let mut starts = replay.segment_starts(len);
    if let Some(window) = cfg.schedule.query_window {
        let oldest = replay.len().saturating_sub(window);
        starts.retain(|&s| s >= oldest);
    }
    if starts.is_empty() {
        let (field, place) = match cfg.schedule.query_window {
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
    let mode = if index < cfg.schedule.uniform_rounds {
        QueryMode::Uniform
    } else {
        QueryMode::Disagreement
    };
    let n_cand = match mode {
        QueryMode::Uniform => k,
        QueryMode::Disagreement => k * cfg.schedule.candidate_multiplier,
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
            let batch = replay.pairs(&candidates, len, vec![0.5; n_cand], cfg.sampler.discount)?;
            // an agent without a preference model (the true reward) has nothing to dispute:
            // one member at logit 0 keeps the first candidates, a uniform draw
            let (members, logits) = match agent.preference_logits(&batch) {
                Err(IplError::Unsupported { .. }) => (1, vec![0.0; n_cand]),
                scored => scored?,
            };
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
            label: teacher_label(r1, r2),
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

/// The preference buffer: every labelled query as one batch of segment pairs (what
/// [`OfflineRL::feedback_added`] receives).
pub(super) fn preference_buffer(
    replay: &ReplayBuffer,
    queries: &[Query],
    len: usize,
    discount: f32,
) -> Result<PreferenceBatch> {
    let pairs: Vec<(usize, usize)> = queries.iter().map(|q| (q.start_1, q.start_2)).collect();
    let labels = queries.iter().map(|q| q.label).collect();
    replay.pairs(&pairs, len, labels, discount)
}

/// The preference buffer as the dataset the preference sampler draws from (its arrays moved,
/// not copied).
pub(super) fn into_dataset(buffer: PreferenceBatch) -> Result<PreferenceDataset> {
    let b = buffer;
    PreferenceDataset::new(b.obs_1, b.action_1, b.obs_2, b.action_2, b.label)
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
}
