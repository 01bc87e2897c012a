//! Where a two-phase learner's rewards come from: the dataset (oracle), or a reward model
//! trained on the preferences, chosen by name from the [`RewardSpec`] registry (`mr`, the
//! Markovian MLP of the MR baseline; `nmr`, the LSTM reward; `pt`, the Preference Transformer;
//! `brex`, B-REX's Bayesian linear reward).

use crate::config::{RewardEnsembleConfig, RewardModelConfig};
use crate::flatten::{segment_steps, Flat};
use dfdx::prelude::*;
use ipl_core::nn::{
    backend_err, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, HiddenActivation, Mlp,
    OutputActivation, Rng,
};
use ipl_core::{
    label_counts, Batch, BradleyTerry, IplError, Metrics, Plugin, PreferenceBatch, PreferenceModel,
    Result,
};
use ipl_data::PreferenceDataset;
use rand::seq::SliceRandom;
use rand::{Rng as _, SeedableRng};
use serde::Deserialize;
use std::fmt;

mod brex;
mod nmr;
mod pt;
mod sequence;
mod sequence_model;
pub use brex::{BrexConfig, BrexReward};
pub use nmr::{NmrConfig, NmrReward};
pub use pt::{PtConfig, PtReward};
pub use sequence_model::{SequenceNet, SequenceReward, SequenceSpec};

/// A reward model selectable by name: `[method.learner.reward] name = "…"` under the `mr`
/// learner, the rest of the table its fields. A table without `name` is the Markovian MLP
/// (`mr`), so configs written before the registry read as they did. Registered here: `mr`
/// ([`RewardModelConfig`]), `nmr` ([`NmrConfig`]), `pt` ([`PtConfig`]) and `brex`
/// ([`BrexConfig`]); any crate linked into the program can
/// register more with `#[typetag::serde(name = "…")]`.
#[typetag::serde(tag = "name")]
pub trait RewardSpec: fmt::Debug + Send + Sync {
    /// The method label's prefix (`MR` in `MR-IQL`).
    fn label(&self) -> String;
    /// Validates the fields and builds the reward model for `obs_dim`/`act_dim` inputs, drawing
    /// its initial weights from `rng` (the learner's, so a run stays a function of its seed).
    fn build(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<BoxedReward>;
}

ipl_core::registry!(RewardSpec, "name");

/// A reward source as the config-built learners hold it.
pub type BoxedReward = Box<dyn RewardSource>;

#[typetag::serde(name = "mr")]
impl RewardSpec for RewardModelConfig {
    fn label(&self) -> String {
        "MR".into()
    }

    fn build(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<BoxedReward> {
        Ok(Box::new(MarkovianReward::new(
            self.clone(),
            obs_dim,
            act_dim,
            rng,
        )?))
    }
}

/// The Markovian MLP, the reward model of a table that names none.
pub fn markovian() -> Plugin<dyn RewardSpec> {
    Plugin::of(RewardModelConfig::default())
}

/// Reads a `[method.learner.reward]` table, taking one without `name` as the Markovian MLP's.
pub fn reward_or_markovian<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<Plugin<dyn RewardSpec>, D::Error> {
    let mut value = serde_json::Value::deserialize(d)?;
    if let serde_json::Value::Object(table) = &mut value {
        table
            .entry("name")
            .or_insert_with(|| serde_json::Value::String("mr".into()));
    }
    serde_json::from_value(value).map_err(serde::de::Error::custom)
}

/// Copies a boxed reward source (what lets a learner holding one restore a checkpoint all or
/// nothing); implemented for every `RewardSource + Clone`.
pub trait CloneReward {
    /// A boxed copy.
    fn clone_boxed(&self) -> BoxedReward;
}

impl<T: RewardSource + Clone + 'static> CloneReward for T {
    fn clone_boxed(&self) -> BoxedReward {
        Box::new(self.clone())
    }
}

impl Clone for BoxedReward {
    fn clone(&self) -> Self {
        (**self).clone_boxed()
    }
}

/// Supplies `r(s, a)` for the TD target of a reward-supervised learner.
pub trait RewardSource: CloneReward + fmt::Debug + Send {
    /// Short name for tables (`oracle`, `mr`).
    fn name(&self) -> &'static str;
    /// Trainable parameters it owns.
    fn num_params(&self) -> usize;
    /// Called once per update before the TD step, with the whole batch (MR trains here).
    fn update(&mut self, batch: &Batch, step: u64) -> Result<Metrics>;
    /// Rewards of the TD transitions `flat` (`sa` are its `[s, a]` rows).
    fn rewards(&self, flat: &Flat, sa: &[f32]) -> Result<Vec<f32>>;
    /// Adds its state to a checkpoint.
    fn save(&self, w: &mut CheckpointWriter);
    /// Restores its state.
    fn load(&mut self, r: &CheckpointReader) -> Result<()>;
    /// Each member's logit of `P(segment 2 ≻ segment 1)` for the pairs of `pairs`:
    /// `(E, logits)`, row-major `[E, B]` ([`ipl_core::OfflineRL::preference_logits`]). The
    /// default, for sources without a preference model (oracle), is
    /// [`IplError::Unsupported`].
    fn pair_logits(&self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        let _ = pairs;
        Err(IplError::Unsupported {
            learner: format!("the {} reward", self.name()),
            what: "scoring preference pairs (it reads the dataset's reward)".into(),
        })
    }
    /// The online loop's hook after a feedback round, with every labelled pair so far
    /// ([`ipl_core::OfflineRL::feedback_added`]); by default nothing (sources that learn during
    /// the updates, or not at all).
    fn fit_feedback(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        let _ = feedback;
        Ok(Metrics::new())
    }
}

/// A boxed source is a source: every method forwards.
impl RewardSource for BoxedReward {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn num_params(&self) -> usize {
        (**self).num_params()
    }
    fn update(&mut self, batch: &Batch, step: u64) -> Result<Metrics> {
        (**self).update(batch, step)
    }
    fn rewards(&self, flat: &Flat, sa: &[f32]) -> Result<Vec<f32>> {
        (**self).rewards(flat, sa)
    }
    fn save(&self, w: &mut CheckpointWriter) {
        (**self).save(w)
    }
    fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        (**self).load(r)
    }
    fn pair_logits(&self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        (**self).pair_logits(pairs)
    }
    fn fit_feedback(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        (**self).fit_feedback(feedback)
    }
}

/// The pairs a reward model trains on at update `step`: the batch's, during the first
/// `reward_steps` updates (`None` after them); an error naming `model` for a batch without.
fn training_pairs<'a>(
    batch: &'a Batch,
    step: u64,
    reward_steps: u64,
    model: &str,
) -> Result<Option<&'a PreferenceBatch>> {
    if step >= reward_steps {
        return Ok(None);
    }
    let pref = batch.preference.as_ref().ok_or_else(|| {
        IplError::config(
            "batch.preference",
            format!("the {model} reward model needs preference batches"),
        )
    })?;
    Ok(Some(pref))
}

/// Each member's Bradley-Terry logit `Σ_t r̂_e(seg2) − Σ_t r̂_e(seg1)` under the reward
/// network `net`, over all S steps of both segments of every pair: `(E, logits)`, row-major
/// `[E, B]`.
fn reward_net_logits(net: &Mlp, dev: &Cpu, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
    pairs.validate()?;
    let (sa, layout) = segment_steps(pairs);
    let (e, n, b, t) = (net.ensemble(), layout.len(), pairs.pairs(), layout.steps);
    let r = net.forward(net.shared_input(dev, &sa, n)?)?.as_vec();
    let mut logits = vec![0f32; e * b];
    for m in 0..e {
        for q in 0..b {
            // segment_steps rows: [seg 1 of every pair (B·S), seg 2 of every pair (B·S)]
            let sum =
                |seg: usize| -> f32 { (0..t).map(|s| r[m * n + (seg * b + q) * t + s]).sum() };
            logits[m * b + q] = sum(1) - sum(0);
        }
    }
    Ok((e, logits))
}

/// The dataset's own reward (oracle IQL, docs/algorithm.md §4.2).
#[derive(Debug, Clone, Copy, Default)]
pub struct OracleReward;

impl RewardSource for OracleReward {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn num_params(&self) -> usize {
        0
    }

    fn update(&mut self, _batch: &Batch, _step: u64) -> Result<Metrics> {
        Ok(Metrics::new())
    }

    fn rewards(&self, flat: &Flat, _sa: &[f32]) -> Result<Vec<f32>> {
        match (&flat.replay_reward, flat.layout.pref_len()) {
            (Some(r), 0) => Ok(r.clone()),
            _ => Err(IplError::config(
                "batch.replay.reward",
                "oracle rewards need replay transitions that carry rewards (and no preference-only TD batch)",
            )),
        }
    }

    fn save(&self, _w: &mut CheckpointWriter) {}

    fn load(&mut self, _r: &CheckpointReader) -> Result<()> {
        Ok(())
    }
}

/// A Markovian reward network `r̂(s, a)` fit by Bradley-Terry on all S steps of both segments
/// during the first `reward_steps` updates, read live by the TD step (the reference's MR,
/// docs/algorithm.md §4.1 and §9 Q3).
#[derive(Debug, Clone)]
pub struct MarkovianReward {
    cfg: RewardModelConfig,
    net: Mlp,
    opt: Adam,
    dev: Cpu,
}

impl MarkovianReward {
    /// A reward network `obs_dim + act_dim → hidden → 1`.
    pub fn new(
        cfg: RewardModelConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        let dev = Cpu::default();
        let dims = ipl_core::nn::layer_dims(obs_dim + act_dim, &cfg.hidden, 1);
        let net = Mlp::new(&dev, 1, &dims, OutputActivation::Identity, rng)?;
        let opt = Adam::new(&dev, cfg.lr, &net.params().iter().collect::<Vec<_>>())?;
        Ok(Self { cfg, net, opt, dev })
    }

    /// The reward network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }
}

impl RewardSource for MarkovianReward {
    fn name(&self) -> &'static str {
        "mr"
    }

    fn num_params(&self) -> usize {
        self.net.num_params()
    }

    fn update(&mut self, batch: &Batch, step: u64) -> Result<Metrics> {
        let mut m = Metrics::new();
        let Some(pref) = training_pairs(batch, step, self.cfg.reward_steps, "MR")? else {
            return Ok(m);
        };
        let (sa, layout) = segment_steps(pref);
        let n = layout.len();
        let x = self
            .net
            .shared_input(&self.dev, &sa, n)?
            .retaped::<GradTape>();
        let r = self
            .net
            .forward(x)?
            .try_reshape_like(&(1, n))
            .map_err(backend_err)?;
        let (loss, _) = BradleyTerry.loss(r, &layout, &pref.label.to_vec())?;
        m.insert("reward_loss".into(), loss.array() as f64);
        let mut grads = loss.backward();
        self.opt.update(self.net.params_mut(), &mut grads)?;
        Ok(m)
    }

    fn rewards(&self, flat: &Flat, sa: &[f32]) -> Result<Vec<f32>> {
        let x = self.net.shared_input(&self.dev, sa, flat.layout.len())?;
        Ok(self.net.forward(x)?.as_vec())
    }

    fn save(&self, w: &mut CheckpointWriter) {
        w.mlp("reward", &self.net);
        w.adam("optim.reward", &self.opt);
    }

    fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        r.mlp("reward", &mut self.net)?;
        r.adam("optim.reward", &mut self.opt)
    }

    fn pair_logits(&self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        reward_net_logits(&self.net, &self.dev, pairs)
    }
}

/// PEBBLE's reward ensemble `r̂_e(s, a)` (docs/algorithm.md §4.4): `E` Markovian reward networks
/// fit together by Bradley-Terry on all S steps of both segments, the BCE averaged over pairs
/// and **summed** over members. It trains on the whole preference buffer after each feedback
/// round ([`RewardEnsemble::fit`]), not during the TD updates; the TD step reads the members'
/// mean reward.
#[derive(Debug, Clone)]
pub struct RewardEnsemble {
    cfg: RewardEnsembleConfig,
    net: Mlp,
    opt: Adam,
    dev: Cpu,
    /// Minibatch shuffles.
    rng: Rng,
    epochs: u64,
}

impl RewardEnsemble {
    /// `cfg.members` reward networks `obs_dim + act_dim → hidden → 1`, drawn from `rng` (which
    /// also seeds the ensemble's own shuffling RNG).
    pub fn new(
        cfg: RewardEnsembleConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        let dev = Cpu::default();
        let dims = ipl_core::nn::layer_dims(obs_dim + act_dim, &cfg.hidden, 1);
        let output = if cfg.tanh_output {
            OutputActivation::Tanh
        } else {
            OutputActivation::Identity
        };
        let net = Mlp::new(&dev, cfg.members, &dims, output, rng)?;
        let net = match cfg.leaky_slope {
            Some(slope) => net.with_hidden_activation(HiddenActivation::LeakyRelu(slope)),
            None => net,
        };
        let opt = Adam::new(&dev, cfg.lr, &net.params().iter().collect::<Vec<_>>())?;
        let own = Rng::seed_from_u64(rng.gen());
        Ok(Self {
            cfg,
            net,
            opt,
            dev,
            rng: own,
            epochs: 0,
        })
    }

    /// The ensemble (`[E, ·]` weights).
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Epochs trained so far, over all rounds.
    pub fn epochs(&self) -> u64 {
        self.epochs
    }

    /// Every member's reward on `[s, a]` rows, row-major `[E, N]`.
    pub fn member_rewards(&self, sa: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = self.net.shared_input(&self.dev, sa, n)?;
        Ok(self.net.forward(x)?.as_vec())
    }

    /// Trains on every pair of `data` in shuffled minibatches of `cfg.batch`, epoch after epoch,
    /// until an epoch's accuracy (over members and decided pairs, measured on the minibatches
    /// before each step) reaches `cfg.target_accuracy` or `cfg.max_epochs` epochs have run.
    /// Reports `reward_loss` (the last epoch's mean summed-BCE), `reward_accuracy` and
    /// `reward_epochs` (this call's).
    pub fn fit(&mut self, data: &PreferenceDataset) -> Result<Metrics> {
        let (n, len) = (data.len(), data.segment_len());
        let e = self.net.ensemble();
        let mut order: Vec<usize> = (0..n).collect();
        let (mut loss_mean, mut accuracy, mut epochs) = (0.0, 0.0, 0);
        while epochs < self.cfg.max_epochs {
            order.shuffle(&mut self.rng);
            let (mut loss_sum, mut batches, mut correct, mut decided) =
                (0.0, 0usize, 0usize, 0usize);
            for chunk in order.chunks(self.cfg.batch) {
                let pb = data.segments(chunk, 0, len, 1.0)?;
                let (sa, layout) = segment_steps(&pb);
                let rows = layout.len();
                let x = self
                    .net
                    .shared_input(&self.dev, &sa, rows)?
                    .retaped::<GradTape>();
                let r = self
                    .net
                    .forward(x)?
                    .try_reshape_like(&(e, rows))
                    .map_err(backend_err)?;
                let labels = pb.label.to_vec();
                let (loss, logits) = BradleyTerry.loss(r, &layout, &labels)?;
                // mean over (member, pair) × E = Σ_members mean_pairs BCE
                let loss = loss.try_mul(e as f32).map_err(backend_err)?;
                let (c, d) = label_counts(&logits, &labels);
                (correct, decided) = (correct + c, decided + d);
                loss_sum += loss.array() as f64;
                batches += 1;
                let mut grads = loss.backward();
                self.opt.update(self.net.params_mut(), &mut grads)?;
            }
            epochs += 1;
            self.epochs += 1;
            loss_mean = loss_sum / batches.max(1) as f64;
            accuracy = if decided == 0 {
                1.0
            } else {
                correct as f64 / decided as f64
            };
            if accuracy >= self.cfg.target_accuracy as f64 {
                break;
            }
        }
        let mut m = Metrics::new();
        m.insert("reward_loss".into(), loss_mean);
        m.insert("reward_accuracy".into(), accuracy);
        m.insert("reward_epochs".into(), epochs as f64);
        Ok(m)
    }
}

impl RewardSource for RewardEnsemble {
    fn name(&self) -> &'static str {
        "pebble"
    }

    fn num_params(&self) -> usize {
        self.net.num_params()
    }

    /// Nothing per update: the ensemble trains in [`RewardEnsemble::fit`].
    fn update(&mut self, _batch: &Batch, _step: u64) -> Result<Metrics> {
        Ok(Metrics::new())
    }

    /// The members' mean reward.
    fn rewards(&self, flat: &Flat, sa: &[f32]) -> Result<Vec<f32>> {
        let n = flat.layout.len();
        let r = self.member_rewards(sa, n)?;
        let e = self.net.ensemble();
        Ok((0..n)
            .map(|i| (0..e).map(|m| r[m * n + i]).sum::<f32>() / e as f32)
            .collect())
    }

    fn save(&self, w: &mut CheckpointWriter) {
        w.mlp("reward", &self.net);
        w.adam("optim.reward", &self.opt);
        w.rng("reward.rng", &self.rng);
        w.meta("reward.epochs", self.epochs);
    }

    fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        r.mlp("reward", &mut self.net)?;
        r.adam("optim.reward", &mut self.opt)?;
        self.rng = r.rng("reward.rng")?;
        self.epochs = r.meta_parse("reward.epochs")?;
        Ok(())
    }

    fn pair_logits(&self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        reward_net_logits(&self.net, &self.dev, pairs)
    }

    /// Trains on the whole preference buffer ([`RewardEnsemble::fit`]).
    fn fit_feedback(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        let p = feedback;
        let data = PreferenceDataset::new(
            p.obs_1.clone(),
            p.action_1.clone(),
            p.obs_2.clone(),
            p.action_2.clone(),
            p.label.clone(),
        )?;
        self.fit(&data)
    }
}

#[cfg(test)]
mod tests;
