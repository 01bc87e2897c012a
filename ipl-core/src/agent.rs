//! The agent interface every learner implements ([`OfflineRL`]); the backend interface is in
//! [`crate::backend`].

use crate::batch::{Batch, PreferenceBatch};
use crate::error::{IplError, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// What a learner is built for: the data's observation and action widths, and the seed every
/// initial parameter (and the learner's own random stream) is drawn from. A named struct, so a
/// constructor call reads `AgentInit { obs_dim: 11, act_dim: 3, seed: 0 }`, not `11, 3, 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentInit {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// The seed of the networks and of the learner's RNG.
    pub seed: u64,
}

/// Scalar training metrics of one update, by name (`preference_loss`, `regularizer`, `td_loss`, `actor_loss`, …).
pub type Metrics = BTreeMap<String, f64>;

/// [`IplError::Diverged`] naming the first non-finite metric of `m` and `step`; `Ok` when every
/// metric is finite. Learners end an update with it, and the run loop checks an agent's
/// metrics with it whatever the agent.
pub fn check_finite(m: &Metrics, step: u64) -> Result<()> {
    match m.iter().find(|(_, v)| !v.is_finite()) {
        Some((k, v)) => Err(IplError::Diverged {
            metric: k.clone(),
            value: *v,
            step,
        }),
        None => Ok(()),
    }
}

/// An agent that learns from batches and acts (the interface of every learner in ipl).
///
/// Code that trains and measures an agent needs nothing else: here a generic loop that stops
/// once the agent explains held-out labels (any learner of `ipl-algos` fits; a do-nothing agent
/// stands in for one so the example runs on its own).
///
/// ```
/// use ipl_core::{label_accuracy, Batch, OfflineRL, PreferenceBatch, Result};
/// # use ipl_core::Metrics;
/// # use ndarray::{Array1, Array3};
/// # use std::path::Path;
///
/// /// Updates until the critics rank `held_out` like its labels do (or `max` updates).
/// fn train_until(
///     agent: &mut dyn OfflineRL,
///     batches: &mut dyn FnMut() -> Batch,
///     held_out: &PreferenceBatch,
///     max: u64,
/// ) -> Result<Option<f64>> {
///     let labels = held_out.label.to_vec();
///     let mut accuracy = None;
///     while agent.steps() < max {
///         agent.update(&batches())?;
///         let (_members, logits) = agent.preference_logits(held_out)?;
///         accuracy = label_accuracy(&logits, &labels);
///         if accuracy >= Some(0.9) {
///             break;
///         }
///     }
///     Ok(accuracy)
/// }
/// # /// Scores segment 2 by its first observation; learns nothing.
/// # struct FirstObs(u64);
/// # impl OfflineRL for FirstObs {
/// #     fn update(&mut self, _: &Batch) -> Result<Metrics> { self.0 += 1; Ok(Metrics::new()) }
/// #     fn act(&mut self, obs: &[f32], _: bool) -> Result<Vec<f32>> { Ok(vec![0.0; obs.len()]) }
/// #     fn obs_dim(&self) -> usize { 1 }
/// #     fn act_dim(&self) -> usize { 1 }
/// #     fn num_params(&self) -> usize { 0 }
/// #     fn steps(&self) -> u64 { self.0 }
/// #     fn save(&self, _: &Path) -> Result<()> { Ok(()) }
/// #     fn load(&mut self, _: &Path) -> Result<()> { Ok(()) }
/// #     fn preference_logits(&mut self, p: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
/// #         Ok((1, (0..p.pairs()).map(|b| p.obs_2[[b, 0, 0]] - p.obs_1[[b, 0, 0]]).collect()))
/// #     }
/// # }
///
/// let held_out = PreferenceBatch {
///     obs_1: Array3::from_elem((2, 2, 1), 0.0),
///     action_1: Array3::zeros((2, 2, 1)),
///     obs_2: Array3::from_shape_vec((2, 2, 1), vec![1.0, 1.0, -1.0, -1.0]).unwrap(),
///     action_2: Array3::zeros((2, 2, 1)),
///     label: Array1::from(vec![1.0, 0.0]),
///     discount: 0.99,
/// };
/// let mut agent = FirstObs(0);
/// let accuracy = train_until(&mut agent, &mut Batch::default, &held_out, 10)?;
/// assert_eq!((accuracy, agent.steps()), (Some(1.0), 1));
/// # Ok::<(), ipl_core::IplError>(())
/// ```
pub trait OfflineRL {
    /// One gradient update on `batch`; errors on malformed or non-finite input.
    fn update(&mut self, batch: &Batch) -> Result<Metrics>;
    /// Actions for observation rows `obs` (`[N, obs_dim]`, row-major) → `[N, act_dim]`: the mean
    /// action when `deterministic`, else a sample from the policy (using the agent's RNG).
    fn act(&mut self, obs: &[f32], deterministic: bool) -> Result<Vec<f32>>;
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn act_dim(&self) -> usize;
    /// Number of trainable scalar parameters (targets excluded).
    fn num_params(&self) -> usize;
    /// Number of updates made so far.
    fn steps(&self) -> u64;
    /// Writes every network, optimiser state, counter and the RNG to a safetensors file.
    fn save(&self, path: &Path) -> Result<()>;
    /// Restores the state written by [`OfflineRL::save`] from an agent of the same shape.
    fn load(&mut self, path: &Path) -> Result<()>;

    /// How the agent scores the segment pairs of `pairs` (labels are ignored):
    /// `(E, logits)`, `logits` row-major `[E, B]` with one row per critic or reward-model member,
    /// each the logit of `P(segment 2 ≻ segment 1)`. [`crate::label_accuracy`] turns them into
    /// the accuracy on held-out labels. Nothing is trained; learners that draw `V_targ` from a
    /// policy sample use their RNG. Agents without a preference model (oracle) return
    /// [`IplError::Unsupported`].
    fn preference_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        let _ = pairs;
        Err(IplError::Unsupported {
            learner: "this agent".into(),
            what: "scoring preference pairs (it has no preference model)".into(),
        })
    }

    /// Called by the online loop after every feedback round with the whole preference buffer,
    /// every labelled pair so far (PEBBLE trains its reward ensemble here). The default does
    /// nothing: learners that train on preference batches need no hook.
    fn feedback_added(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        let _ = feedback;
        Ok(Metrics::new())
    }
}
