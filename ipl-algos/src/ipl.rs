//! Inverse Preference Learning: the critic is trained so that its implicit rewards
//! `r = Q(s, a) − γ·V_targ(s')` explain the preferences, with no reward network and no TD term.
//! Any [`ValueUpdate`] backend supplies `V_targ` and extracts the policy.

use crate::actor_critic::{ActorCritic, RowWeights};
use crate::config::IplConfig;
use crate::flatten::{flatten, flatten_rankings, Flat};
use dfdx::prelude::*;
use ipl_core::losses::clip_next_value;
use ipl_core::nn::{backend_err, t2, CheckpointReader, CheckpointWriter, GradTape, Rng, T0, T2};
use ipl_core::{
    bce_by_label_kind, check_finite, label_accuracy, reduce_ensemble, AgentInit, Batch, IplError,
    Known, Layout, Metrics, OfflineRL, PreferenceBatch, PreferenceModel, RankingBatch, Reduction,
    Regularizer, Result, Transitions, ValueUpdate,
};
use std::path::Path;

/// The generic inverse preference learner `InversePreference<V, P, R>` (docs/algorithm.md §2.2).
#[derive(Debug, Clone)]
pub struct InversePreference<V, P, R> {
    cfg: IplConfig,
    ac: ActorCritic,
    backend: V,
    preference: P,
    regularizer: R,
}

impl<V: ValueUpdate, P: PreferenceModel, R: Regularizer> InversePreference<V, P, R> {
    /// Builds the learner; `make_backend` draws the backend's networks from the learner's RNG
    /// (after the actor and critics), so one seed fixes every initial parameter.
    pub fn new(
        cfg: IplConfig,
        init: AgentInit,
        make_backend: impl FnOnce(&IplConfig, usize, &mut Rng) -> Result<V>,
        preference: P,
        regularizer: R,
    ) -> Result<Self> {
        cfg.validate()?;
        let (ac, backend) =
            ActorCritic::with_backend(&cfg.network, init, |obs, rng| make_backend(&cfg, obs, rng))?;
        Ok(Self {
            cfg,
            ac,
            backend,
            preference,
            regularizer,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IplConfig {
        &self.cfg
    }

    /// The networks (for inspection and tests).
    pub fn actor_critic(&self) -> &ActorCritic {
        &self.ac
    }

    /// The backend.
    pub fn backend(&self) -> &V {
        &self.backend
    }

    /// Mutable networks and backend, for surgery (initialisations, ablations) and tests.
    pub fn parts_mut(&mut self) -> (&mut ActorCritic, &mut V) {
        (&mut self.ac, &mut self.backend)
    }

    /// One update on K-way rankings (the paper's appendix "IPL with Rankings"): the same
    /// critic, value and actor steps as [`OfflineRL::update`], with the preference loss replaced
    /// by the ranking model's negative log-likelihood of each query's order. `replay` is D_o.
    /// [`OfflineRL::update`] comes here for a batch that carries rankings.
    ///
    /// Errors: [`IplError::Unsupported`] when the preference model has no ranking form
    /// ([`PreferenceModel::as_ranking`]: Bradley-Terry has none, Plackett-Luce has).
    pub fn update_rankings(
        &mut self,
        rankings: &RankingBatch,
        replay: Option<&Transitions>,
    ) -> Result<Metrics> {
        let model = self
            .preference
            .as_ranking()
            .ok_or_else(|| IplError::Unsupported {
                learner: "this preference model".into(),
                what: "K-way rankings (choose `preference = \"plackett_luce\"`)".into(),
            })?;
        rankings.validate()?;
        if let Some(r) = replay {
            r.validate()?;
            // as `Batch::validate` does for pairs: the flat arrays take one width for all rows
            let (o, a) = (rankings.obs.shape()[3], rankings.action.shape()[3]);
            if r.obs_dim() != o || r.act_dim() != a {
                return Err(IplError::shape(
                    "replay vs ranking batch",
                    format!("obs/act widths {o}/{a}"),
                    (r.obs_dim(), r.act_dim()),
                ));
            }
        }
        let flat = flatten_rankings(rankings, replay);
        let order: Vec<usize> = rankings.order.iter().copied().collect();
        let k = flat.layout.segments;
        let objective = |r: T2<GradTape>, layout: &Layout| {
            let (e, values) = (r.shape().0, r.as_vec());
            let loss = model.ranking_loss(r, layout, &order)?;
            // top-1 accuracy: the segment ranked first has the largest implicit return
            let top1 = (0..e)
                .flat_map(|row| (0..layout.queries).map(move |q| (row, q)))
                .filter(|&(row, q)| {
                    let best = order[q * k];
                    let ret = |seg| layout.segment_return(&values, row, q, seg);
                    let best_return = ret(best);
                    (0..k).all(|j| j == best || ret(j) < best_return)
                })
                .count();
            let mut m = Metrics::new();
            m.insert(
                "rank_top1_accuracy".into(),
                top1 as f64 / (e * layout.queries) as f64,
            );
            Ok((loss, m))
        };
        let (ac, backend) = (&mut self.ac, &mut self.backend);
        train_step(&self.cfg, ac, backend, &self.regularizer, &flat, objective)
    }
}

/// The shared body of one IPL update on flattened transitions: value step, implicit rewards
/// `r = Q − γ·V_targ(s')`, critic on `objective(r) + λ·ψ(r)`, actor, Polyak targets.
/// `objective` returns the taped preference (or ranking) loss and its own metrics.
fn train_step<V: ValueUpdate, R: Regularizer>(
    cfg: &IplConfig,
    ac: &mut ActorCritic,
    backend: &mut V,
    regularizer: &R,
    flat: &Flat,
    objective: impl FnOnce(T2<GradTape>, &Layout) -> Result<(T0<GradTape>, Metrics)>,
) -> Result<Metrics> {
    flat.check_widths("batch", ac.obs_dim(), ac.act_dim())?;
    let (n, e, layout) = (flat.layout.len(), ac.critic.ensemble(), flat.layout);
    let sa = flat.obs_action();

    // 1. q̂(s, a) = min_e Q̄_e(s, a): the value target and the advantage, from the targets
    //    before anything moves.
    let q_target = ac.target_min(&sa, n)?;
    let step = flat.step_data(&q_target);

    // 2. The backend's value step (IQL: expectile regression of V on q̂).
    let value = backend.update_value(&mut ac.call(&step))?;

    // 3. V_targ(s') from the just-updated backend, optionally clipped to ±1/(λ(1−γ)); with it,
    //    from the same pass where the backend has one, the updated V(s) the actor reads in 5.
    let (mut v_next, v_now) = backend.target_and_current_value(&mut ac.call(&step))?;
    clip_targets(cfg, &mut v_next, &flat.discount);

    // 4. Critic: implicit rewards r_e = Q_e(s, a) − γ·V_targ(s'); V_targ is a constant here,
    //    so the gradient flows only into Q. Loss = preference loss + λ·ψ(r), no TD term.
    let q = ac.critic_taped(&sa, n)?;
    let q_values = q.as_vec();
    let q_mean = q_values.iter().map(|v| *v as f64).sum::<f64>() / (e * n) as f64;
    let q_online = reduce_ensemble(&q_values, n, Reduction::Mean);
    let r = implicit_rewards(ac, q, &flat.discount, &v_next)?;
    let r_values = r.as_vec();
    let (pref_loss, pref_metrics) = objective(r.with_empty_tape(), &layout)?;
    let reg = regularizer.penalty(r, &layout)?;
    let (pref_value, reg_value) = (
        pref_loss.array() as f64,
        cfg.lambda as f64 * reg.array() as f64,
    );
    let critic_loss = pref_loss
        .try_add(reg.try_mul(cfg.lambda).map_err(backend_err)?)
        .map_err(backend_err)?;
    ac.critic_step(critic_loss)?;

    // 5. Actor on D_p ∪ D_o: advantage-weighted log-likelihood with the backend's weights
    //    (IQL: exp(β(q̂ − V(s))) with the updated V, docs/algorithm.md §2.6), or SAC's
    //    reparameterised objective against the just-updated critics (docs/algorithm.md §3.4).
    let u = layout.mean_weights(cfg.policy_replay_weight);
    let known = Known {
        v: v_now.as_deref(),
        q: Some(&q_online),
    };
    let (actor_loss, temperature) =
        ac.policy_step(backend.policy(), &step, known, RowWeights::Given(&u))?;

    // 6. Polyak target critics.
    ac.update_targets(cfg.network.tau);
    ac.steps += 1;

    let mut m = value.metrics;
    m.extend(temperature);
    m.extend(pref_metrics);
    m.insert("preference_loss".into(), pref_value);
    m.insert("regularizer".into(), reg_value);
    m.insert("actor_loss".into(), actor_loss);
    m.insert("q".into(), q_mean);
    m.insert("q_abs".into(), mean_abs(&q_values));
    m.insert(
        "reward".into(),
        r_values.iter().map(|v| *v as f64).sum::<f64>() / (e * n) as f64,
    );
    // the implicit rewards' spread 0.5·E[r²], the quantity λ bounds (the paper's reason for it)
    let r_sq = r_values.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>();
    m.insert("reward_sq_half".into(), 0.5 * r_sq / (e * n) as f64);
    if let Some(c) = replay_reward_correlation(&r_values, e, n, flat) {
        m.insert("reward_correlation".into(), c);
    }
    if let Some((last, rest)) = window_end_values(&v_next, &layout) {
        m.insert("v_next_abs_last".into(), last);
        m.insert("v_next_abs_rest".into(), rest);
    }
    check_finite(&m, ac.steps)?;
    Ok(m)
}

/// `V_targ(s')` clipped to ±1/(λ(1−γ)) when the config asks for it (docs/algorithm.md §2.4).
fn clip_targets(cfg: &IplConfig, v_next: &mut [f32], discount: &[f32]) {
    if cfg.target_clipping {
        clip_next_value(v_next, discount, cfg.lambda);
    }
}

/// The implicit rewards `r_e = Q_e(s, a) − γ·V_targ(s')` `[E, N]` from the taped critics `q`;
/// `V_targ` is a constant, so a loss on `r` reaches the critics only.
fn implicit_rewards(
    ac: &ActorCritic,
    q: T2<GradTape>,
    discount: &[f32],
    v_next: &[f32],
) -> Result<T2<GradTape>> {
    let (e, n) = *q.shape();
    let gv: Vec<f32> = (0..e)
        .flat_map(|_| discount.iter().zip(v_next).map(|(g, v)| g * v))
        .collect();
    q.try_sub(t2(&ac.dev, gv, e, n)?).map_err(backend_err)
}

/// The mean of |x| in f64 (0 for no values).
fn mean_abs(values: &[f32]) -> f64 {
    let sum: f64 = values.iter().map(|v| f64::from(v.abs())).sum();
    sum / values.len().max(1) as f64
}

impl<V: ValueUpdate + Clone, P: PreferenceModel, R: Regularizer> OfflineRL
    for InversePreference<V, P, R>
{
    fn update(&mut self, batch: &Batch) -> Result<Metrics> {
        batch.validate()?;
        if let Some(rankings) = &batch.rankings {
            return self.update_rankings(rankings, batch.replay.as_ref());
        }
        let pref = batch.preference.as_ref().ok_or_else(|| {
            IplError::config(
                "batch.preference",
                "inverse preference learning needs a preference (or ranking) batch every update",
            )
        })?;
        let flat = flatten(Some(pref), batch.replay.as_ref());
        let label = pref.label.to_vec();
        let model = &self.preference;
        let objective = |r: T2<GradTape>, layout: &Layout| {
            let (loss, logits) = model.loss(r, layout, &label)?;
            let mut m = Metrics::new();
            if let Some(a) = label_accuracy(&logits, &label) {
                m.insert("pref_accuracy".into(), a);
            }
            // the Bradley-Terry loss's parts from decided pairs and from ties (whatever the
            // model's own loss) and the logits' size: what tells a drift on ties from wrong
            // preferences
            let (decided, ties) = bce_by_label_kind(&logits, &label);
            m.insert("bt_loss_from_decided".into(), decided);
            m.insert("bt_loss_from_ties".into(), ties);
            m.insert("logit_abs".into(), mean_abs(&logits));
            Ok((loss, m))
        };
        let (ac, backend) = (&mut self.ac, &mut self.backend);
        train_step(&self.cfg, ac, backend, &self.regularizer, &flat, objective)
    }

    crate::actor_critic::forward_to_actor_critic!();

    fn num_params(&self) -> usize {
        self.ac.num_params() + self.backend.num_params()
    }

    fn save(&self, path: &Path) -> Result<()> {
        let mut w = CheckpointWriter::new();
        self.ac.save(&mut w);
        self.backend.save("backend", &mut w);
        w.meta("algorithm", format!("ipl-{}", self.backend.name()));
        w.write(path)
    }

    fn load(&mut self, path: &Path) -> Result<()> {
        let r = CheckpointReader::open(path)?;
        // restore into copies so that a failed load leaves the agent as it was
        let (mut ac, mut backend) = (self.ac.clone(), self.backend.clone());
        ac.load(&r)?;
        backend.load("backend", &r)?;
        (self.ac, self.backend) = (ac, backend);
        Ok(())
    }

    /// Each critic's logits from the implicit rewards `r_e = Q_e(s, a) − γ·V_targ(s')` of the
    /// current networks, with the same target clipping as [`OfflineRL::update`], reduced by the
    /// preference model. The backend's `V_targ` may draw from the learner's RNG (SAC, AWAC).
    fn preference_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        pairs.validate()?;
        let flat = flatten(Some(pairs), None);
        flat.check_widths("preference pairs", self.ac.obs_dim(), self.ac.act_dim())?;
        let (n, e, layout) = (flat.layout.len(), self.ac.critic.ensemble(), flat.layout);
        let sa = flat.obs_action();
        let q_target = self.ac.target_min(&sa, n)?;
        let step = flat.step_data(&q_target);
        let mut v_next = self.backend.target_value(&mut self.ac.call(&step))?;
        clip_targets(&self.cfg, &mut v_next, &flat.discount);
        let q = self.ac.critic_taped(&sa, n)?;
        let r = implicit_rewards(&self.ac, q, &flat.discount, &v_next)?;
        let dummy = vec![0.5; pairs.pairs()];
        let (_, logits) = self.preference.loss(r, &layout, &dummy)?;
        Ok((e, logits))
    }
}

/// Pearson correlation between the ensemble-mean implicit reward and the true reward on the
/// replay rows, when they carry one (a diagnostic: IPL never reads the true reward). `None`
/// when the rewards do not cover the replay rows, with fewer than two of them, or for a
/// constant series.
fn replay_reward_correlation(r: &[f32], e: usize, n: usize, flat: &Flat) -> Option<f64> {
    let truth = flat.replay_reward.as_ref()?;
    let from = flat.layout.pref_len();
    if from + truth.len() != n {
        return None;
    }
    // the ensemble's sum: a correlation does not see the mean's factor 1/E (and fewer than two
    // rows give a zero variance below)
    let implicit: Vec<f64> = (from..n)
        .map(|i| (0..e).map(|k| f64::from(r[k * n + i])).sum::<f64>())
        .collect();
    let truth: Vec<f64> = truth.iter().map(|v| f64::from(*v)).collect();
    let centred = |v: &[f64]| -> Vec<f64> {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| x - mean).collect()
    };
    let (dx, dy) = (centred(&implicit), centred(&truth));
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
    let (sxy, sxx, syy) = (dot(&dx, &dy), dot(&dx, &dx), dot(&dy, &dy));
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// Mean `|V_targ(s')|` (as the implicit rewards read it, after any clipping) over each
/// preference window's last transition and over its other transitions: a drift diagnostic
/// (docs/experiments.md). Inside a segment every `s'` is another transition's `s`, a state the
/// value step regresses on; a segment's final `s'` is not, so a window that ends there reads
/// `V` where nothing fits it. `None` without windows of two or more transitions.
fn window_end_values(v_next: &[f32], layout: &Layout) -> Option<(f64, f64)> {
    let (rows, t) = (layout.pref_len(), layout.steps);
    if rows == 0 || t < 2 {
        return None;
    }
    let (mut last, mut rest) = (0.0, 0.0);
    for (row, v) in v_next[..rows].iter().enumerate() {
        let v = f64::from(v.abs());
        if row % t == t - 1 {
            last += v;
        } else {
            rest += v;
        }
    }
    let windows = rows / t;
    Some((last / windows as f64, rest / (rows - windows) as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipl_core::Layout;

    #[test]
    fn window_end_values_split_each_windows_last_transition_from_the_rest() {
        // one pair of 3-transition windows, then one replay row (not counted)
        let v = [1.0, -2.0, 3.0, 4.0, 5.0, -7.0, 100.0];
        let (last, rest) = window_end_values(&v, &Layout::pairs(1, 3, 1)).unwrap();
        assert_eq!(
            (last, rest),
            ((3.0 + 7.0) / 2.0, (1.0 + 2.0 + 4.0 + 5.0) / 4.0)
        );
        assert_eq!(window_end_values(&v[..2], &Layout::pairs(1, 1, 0)), None);
        assert_eq!(window_end_values(&v, &Layout::pairs(0, 3, 7)), None);
    }

    #[test]
    fn reward_correlation_reads_only_replay_rows_of_the_ensemble_mean() {
        // one pair of 1-step segments (columns 0, 1), then 3 replay rows; 2 members
        let flat = Flat {
            replay_reward: Some(vec![0.0, 1.0, 2.0]),
            layout: Layout::pairs(1, 1, 3),
            ..Flat::default()
        };
        let r = [9.0, -9.0, 1.0, 2.0, 3.0, -9.0, 9.0, 3.0, 2.0, 7.0];
        // member mean on replay [2, 2, 5] against [0, 1, 2]: 3 / √(6 · 2) by hand
        let c = replay_reward_correlation(&r, 2, 5, &flat).unwrap();
        assert!((c - 3.0 / 12f64.sqrt()).abs() < 1e-12, "{c}");
        let constant = [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        assert_eq!(replay_reward_correlation(&constant, 2, 5, &flat), None);
        let unlabelled = Flat {
            replay_reward: None,
            ..flat
        };
        assert_eq!(replay_reward_correlation(&r, 2, 5, &unlabelled), None);
        // two replay rows: a perfect (anti-)correlation; one row: no variance
        let two = Flat {
            replay_reward: Some(vec![0.0, 1.0]),
            layout: Layout::pairs(1, 1, 2),
            ..Flat::default()
        };
        let r2 = [9.0, -9.0, 1.0, 2.0, 9.0, -9.0, 3.0, -5.0];
        let c = replay_reward_correlation(&r2, 2, 4, &two).unwrap();
        assert!((c + 1.0).abs() < 1e-12, "{c}");
        let one = Flat {
            replay_reward: Some(vec![1.0]),
            layout: Layout::pairs(1, 1, 1),
            ..Flat::default()
        };
        assert_eq!(replay_reward_correlation(&r2[..3], 1, 3, &one), None);
        // a constant true reward
        let flat_truth = Flat {
            replay_reward: Some(vec![1.0, 1.0]),
            layout: Layout::pairs(1, 1, 2),
            ..Flat::default()
        };
        assert_eq!(replay_reward_correlation(&r2, 2, 4, &flat_truth), None);
        // rewards for a different number of rows than the batch's replay part
        let short = Flat {
            replay_reward: Some(vec![0.0, 1.0]),
            layout: Layout::pairs(1, 1, 3),
            ..Flat::default()
        };
        assert_eq!(replay_reward_correlation(&r, 2, 5, &short), None);
    }
}
