//! The one reward source behind both sequence reward models (NMR's LSTM and the Preference
//! Transformer): a config ([`SequenceSpec`]) names the network and how its segment score is
//! scaled and optimised; [`SequenceReward`] fits it by Bradley-Terry during the first
//! `reward_steps` updates and reads the TD step's rewards through each transition's segment
//! prefix, from a cache of per-segment rewards once the network has stopped training.

use super::sequence::{self, TensorAdam};
use super::RewardSource;
use crate::flatten::{segment_steps, Flat, WindowRows};
use ipl_core::nn::{CheckpointReader, CheckpointWriter, Rng};
use ipl_core::{Batch, IplError, Metrics, PreferenceBatch, Result};
use rand::{Rng as _, SeedableRng};
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::sync::Mutex;

/// A network over segments with a hand-written backward pass: per-step outputs `[B·T]` of `B`
/// segments of `T` rows, where a step's output reads only that step and the ones before it.
pub trait SequenceNet: fmt::Debug + Clone + Send + Sync + 'static {
    /// What the forward pass keeps for the backward pass.
    type Trace;
    /// Per-step rewards of `segments` segments of `steps` `[s, a]` rows each (`x`,
    /// segment-major); with `dropout` (rate, rng) the training pass.
    fn forward(
        &self,
        x: &[f32],
        segments: usize,
        steps: usize,
        dropout: Option<(f32, &mut Rng)>,
    ) -> Result<(Vec<f32>, Self::Trace)>;
    /// The gradient of `Σ dr·r` with respect to every tensor, from the trace of the pass that
    /// gave `r`.
    fn backward(&self, trace: &Self::Trace, dr: &[f32]) -> Result<Vec<Vec<f32>>>;
    /// The tensors, row-major, in the order of [`SequenceNet::shapes`].
    fn params(&self) -> &[Vec<f32>];
    /// The tensors, to step or replace.
    fn params_mut(&mut self) -> &mut Vec<Vec<f32>>;
    /// Each tensor's shape (the checkpoint's).
    fn shapes(&self) -> Vec<Vec<usize>>;
    /// Number of scalar parameters.
    fn num_params(&self) -> usize {
        self.params().iter().map(Vec::len).sum()
    }
}

/// A sequence reward model's config: its network and how it is trained.
pub trait SequenceSpec: fmt::Debug + Clone + Send + Sync + 'static {
    /// The network.
    type Net: SequenceNet;
    /// Short name for tables (`nmr`, `pt`).
    const NAME: &'static str;
    /// The method label's prefix (`NMR` in `NMR-IQL`).
    const LABEL: &'static str;
    /// Whether a replay window's zero padding is masked out (PT: the padded steps are masked
    /// out of the attention, which gives the output of the trajectory's steps alone) rather
    /// than read as steps (NMR: the PT code's relabelling feeds the zeros to the LSTM first).
    const MASKS_PADDING: bool;
    /// Rejects fields the network cannot be built or trained with.
    fn validate(&self) -> Result<()>;
    /// The network for `obs_dim`/`act_dim` inputs, drawn from `rng`.
    fn network(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Self::Net;
    /// A segment's score is `scale · Σ_t r_t` (1: NMR's sum; 1/T: PT's mean).
    fn score_scale(&self, steps: usize) -> f32;
    /// The learning rate of optimiser step `t` (from 0).
    fn lr_at(&self, t: u64) -> f64;
    /// Adam(W)'s decoupled weight decay (0: plain Adam).
    fn weight_decay(&self) -> f64;
    /// Dropout rate of the training passes (0: none).
    fn dropout(&self) -> f32;
    /// The network trains during the first `reward_steps` updates only.
    fn reward_steps(&self) -> u64;
    /// The longest segment the network reads, if it has one (PT's timestep table).
    fn max_steps(&self) -> Option<usize> {
        None
    }
}

/// A sequence reward model as a [`RewardSource`]: NMR ([`super::NmrReward`]) and the Preference
/// Transformer ([`super::PtReward`]).
#[derive(Debug, Clone)]
pub struct SequenceReward<C: SequenceSpec> {
    cfg: C,
    net: C::Net,
    opt: TensorAdam,
    /// Dropout masks.
    rng: Rng,
    /// Per-segment TD rewards once the network has stopped training.
    frozen: FrozenRewards,
}

impl<C: SequenceSpec> SequenceReward<C> {
    /// The network for `obs_dim`/`act_dim` inputs, drawn from `rng` (which also seeds the
    /// dropout masks' own RNG), after `cfg` validates.
    pub fn new(cfg: C, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<Self> {
        cfg.validate()?;
        let net = cfg.network(obs_dim, act_dim, rng);
        let opt = TensorAdam::new(net.params());
        let own = Rng::seed_from_u64(rng.gen());
        Ok(Self {
            cfg,
            net,
            opt,
            rng: own,
            frozen: FrozenRewards::default(),
        })
    }

    /// The network.
    pub fn net(&self) -> &C::Net {
        &self.net
    }

    fn check_len(&self, steps: usize) -> Result<()> {
        match self.cfg.max_steps() {
            Some(max) if steps > max => Err(IplError::shape(
                "preference segments",
                format!("at most reward.max_steps = {max} steps"),
                steps,
            )),
            _ => Ok(()),
        }
    }

    /// One Adam(W) step of the Bradley-Terry loss (the mean BCE of the scaled segment-sum
    /// logits against the soft labels) on all steps of both segments of `pairs`; returns the
    /// loss before the step.
    pub fn train_step(&mut self, pairs: &PreferenceBatch) -> Result<f64> {
        pairs.validate()?;
        let (sa, layout) = segment_steps(pairs);
        let (b, s) = (layout.queries, layout.steps);
        self.check_len(s)?;
        let rate = self.cfg.dropout();
        let dropout = (rate > 0.0).then_some((rate, &mut self.rng));
        let (r, trace) = self.net.forward(&sa, 2 * b, s, dropout)?;
        let scale = self.cfg.score_scale(s);
        let (loss, dr) = sequence::bradley_terry(&r, pairs, s, scale);
        let grads = self.net.backward(&trace, &dr)?;
        let lr = self.cfg.lr_at(self.opt.steps());
        let decay = self.cfg.weight_decay();
        self.opt.update(self.net.params_mut(), &grads, lr, decay);
        Ok(loss)
    }

    /// Whether every training step has been taken: the network will not change again.
    fn trained(&self) -> bool {
        self.opt.steps() >= self.cfg.reward_steps()
    }

    fn pass(&self, rows: &[f32], segments: usize, steps: usize) -> Result<Vec<f32>> {
        Ok(self.net.forward(rows, segments, steps, None)?.0)
    }

    /// The output at the last step of `rows` read as one segment.
    fn last(&self, rows: &[f32], width: usize) -> Result<f32> {
        let r = self.pass(rows, 1, rows.len() / width)?;
        Ok(r[r.len() - 1])
    }

    /// Each replay transition's reward, read through its window: the last output of a pass
    /// over the whole padded window (NMR) or over the window's trajectory steps (PT). While the
    /// network trains, one pass over the windows of each length; once it is trained, a pass
    /// over each window alone, cached.
    fn window_rewards(&self, w: &WindowRows, width: usize) -> Result<Vec<f32>> {
        self.check_len(w.steps)?;
        let windows = w.sa.chunks_exact(w.steps * width).zip(&w.valid);
        let read: Vec<&[f32]> = windows
            .map(|(rows, &v)| match C::MASKS_PADDING {
                true => &rows[(w.steps - v) * width..],
                false => rows,
            })
            .collect();
        if self.trained() {
            return self.frozen.windows(&read, |rows| self.last(rows, width));
        }
        // the windows of each length, in one pass (NMR's are all W long)
        let mut by_len: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, rows) in read.iter().enumerate() {
            by_len.entry(rows.len() / width).or_default().push(i);
        }
        let mut out = vec![0.0; read.len()];
        for (steps, group) in by_len {
            let rows: Vec<f32> = group
                .iter()
                .flat_map(|&i| read[i].iter().copied())
                .collect();
            let r = self.pass(&rows, group.len(), steps)?;
            for (&i, r) in group.iter().zip(r.chunks_exact(steps)) {
                out[i] = r[steps - 1];
            }
        }
        Ok(out)
    }
}

impl<C: SequenceSpec> RewardSource for SequenceReward<C> {
    fn name(&self) -> &'static str {
        C::NAME
    }

    fn num_params(&self) -> usize {
        self.net.num_params()
    }

    fn update(&mut self, batch: &Batch, step: u64) -> Result<Metrics> {
        let mut m = Metrics::new();
        let reward_steps = self.cfg.reward_steps();
        let Some(pref) = super::training_pairs(batch, step, reward_steps, C::LABEL)? else {
            return Ok(m);
        };
        let lr = self.cfg.lr_at(self.opt.steps());
        m.insert("reward_loss".into(), self.train_step(pref)?);
        m.insert("reward_lr".into(), lr);
        Ok(m)
    }

    /// The per-step reward of each TD transition through its segment's prefix (a causal
    /// network: one pass over the segment gives every prefix's last output), which with
    /// D_o = D_p is the data's start; a replay transition through its window when it carries
    /// one (`sampler.replay_window`), else as a one-step segment (from a zero state, without
    /// context).
    fn rewards(&self, flat: &Flat, sa: &[f32]) -> Result<Vec<f32>> {
        let l = flat.layout;
        let width = flat.obs_dim + flat.act_dim;
        let (segments, replay) = sa.split_at(l.pref_len() * width);
        let mut r = Vec::with_capacity(l.len());
        // replay rows only: no segment to check or pass
        if l.pref_len() != 0 {
            self.check_len(l.steps)?;
            r = if self.trained() {
                let pass = |rows: &[f32]| self.pass(rows, 1, l.steps);
                self.frozen.segments(segments, l.steps * width, pass)?
            } else {
                self.pass(segments, l.queries * l.segments, l.steps)?
            };
        }
        match (&flat.replay_window, l.replay) {
            (_, 0) => {}
            (Some(w), _) => r.extend(self.window_rewards(w, width)?),
            (None, n) => r.extend(self.pass(replay, n, 1)?),
        }
        Ok(r)
    }

    fn save(&self, w: &mut CheckpointWriter) {
        let shapes = self.net.shapes();
        sequence::save(w, self.net.params(), &shapes, &self.opt, &self.rng);
    }

    fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        let (params, opt, rng) = sequence::load(r, &self.net.shapes())?;
        (*self.net.params_mut(), self.opt, self.rng) = (params, opt, rng);
        self.frozen = FrozenRewards::default();
        Ok(())
    }

    fn pair_logits(&self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        pairs.validate()?;
        let (sa, layout) = segment_steps(pairs);
        let (b, s) = (layout.queries, layout.steps);
        self.check_len(s)?;
        let r = self.pass(&sa, 2 * b, s)?;
        Ok((1, sequence::pair_scores(&r, b, s, self.cfg.score_scale(s))))
    }
}

/// The TD rewards of a network that no longer trains, one entry per distinct segment or
/// replay window. Each is computed by a pass over its segment (window) alone, so a reward does
/// not depend on which batch first held it, and a resumed run, whose cache starts empty, reads
/// the same bits.
#[derive(Debug)]
struct FrozenRewards {
    /// The segment's rows (their bits) → its per-step rewards.
    map: Mutex<HashMap<Vec<u32>, Vec<f32>>>,
    /// Two 64-bit hashes of a window's rows → its last output (a window's rows would cost a
    /// hundred times the memory; two distinct windows share a key with probability 2⁻¹²⁸).
    windows: Mutex<HashMap<(u64, u64), f32>>,
    /// Past this many stored floats (keys and rewards; a window's entry counts 5), new
    /// segments are computed but not kept: a data set of many distinct windows costs passes,
    /// not memory.
    capacity: usize,
}

impl Default for FrozenRewards {
    /// An empty cache of 64 MiB for segments and 64 MiB for windows.
    fn default() -> Self {
        Self {
            map: Mutex::default(),
            windows: Mutex::default(),
            capacity: 1 << 24,
        }
    }
}

/// Two 64-bit SipHashes of `rows`' bits under different prefixes.
fn window_key(rows: &[f32]) -> (u64, u64) {
    use std::hash::{DefaultHasher, Hash, Hasher};
    let half = |prefix: u8| {
        let mut h = DefaultHasher::new();
        prefix.hash(&mut h);
        rows.iter().for_each(|v| v.to_bits().hash(&mut h));
        rows.len().hash(&mut h);
        h.finish()
    };
    (half(0), half(1))
}

impl FrozenRewards {
    /// The per-step rewards of the segments of `rows`, `seg_len` floats each, from the cache
    /// or `pass(segment rows)`.
    fn segments(
        &self,
        rows: &[f32],
        seg_len: usize,
        pass: impl Fn(&[f32]) -> Result<Vec<f32>>,
    ) -> Result<Vec<f32>> {
        // the map is only read and extended: a panic elsewhere cannot leave it half-written
        let mut map = self.map.lock().unwrap_or_else(|e| e.into_inner());
        let mut out = Vec::new();
        for segment in rows.chunks_exact(seg_len) {
            let key: Vec<u32> = segment.iter().map(|v| v.to_bits()).collect();
            if let Some(r) = map.get(&key) {
                out.extend_from_slice(r);
                continue;
            }
            let r = pass(segment)?;
            out.extend_from_slice(&r);
            if (map.len() + 1) * (seg_len + r.len()) <= self.capacity {
                map.insert(key, r);
            }
        }
        Ok(out)
    }

    /// The last output of each window of `windows`, from the cache or `last(window rows)`.
    fn windows(
        &self,
        windows: &[&[f32]],
        last: impl Fn(&[f32]) -> Result<f32>,
    ) -> Result<Vec<f32>> {
        let mut map = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        let mut out = Vec::with_capacity(windows.len());
        for rows in windows {
            let key = window_key(rows);
            let r = match map.get(&key) {
                Some(&r) => r,
                None => {
                    let r = last(rows)?;
                    if (map.len() + 1) * 5 <= self.capacity {
                        map.insert(key, r);
                    }
                    r
                }
            };
            out.push(r);
        }
        Ok(out)
    }
}

/// A clone keeps the entries (a learner cloned mid-run does not recompute them).
impl Clone for FrozenRewards {
    fn clone(&self) -> Self {
        let map = self.map.lock().unwrap_or_else(|e| e.into_inner());
        let windows = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        Self {
            map: Mutex::new(map.clone()),
            windows: Mutex::new(windows.clone()),
            capacity: self.capacity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flatten::flatten;
    use crate::reward::sequence::test_pairs as pairs;
    use crate::reward::{NmrConfig, NmrReward};

    fn trained(seed: u64) -> NmrReward {
        let cfg = NmrConfig {
            dropout: 0.1,
            reward_steps: 3,
            ..crate::reward::nmr::tests::small()
        };
        let mut model = NmrReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(seed)).unwrap();
        let data = pairs(5, &[1.0, 0.0, 0.5], 0.0);
        for _ in 0..2 {
            model.train_step(&data).unwrap();
        }
        model
    }

    fn cached(model: &NmrReward) -> usize {
        model.frozen.map.lock().unwrap().len()
    }

    /// The TD rewards of `labels.len()` pairs: (from `rewards`, from one pass over the batch,
    /// from a pass over each segment alone).
    fn td(model: &NmrReward, labels: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let flat = flatten(Some(&pairs(5, labels, 0.3)), None);
        let sa = flat.obs_action();
        let l = flat.layout;
        let batch = model.pass(&sa, l.queries * l.segments, l.steps).unwrap();
        let alone = sa
            .chunks_exact(l.steps * 3)
            .flat_map(|segment| model.pass(segment, 1, l.steps).unwrap())
            .collect();
        (model.rewards(&flat, &sa).unwrap(), batch, alone)
    }

    /// The matmul kernel may sum in another order for another number of rows: a pass over one
    /// segment and one over a batch agree to rounding, not always to the bit.
    fn assert_close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "{x} against {y}");
        }
    }

    #[test]
    fn a_trained_network_reads_each_segments_own_pass_from_its_cache() {
        let mut model = trained(0);
        // one step short: still training, one pass over the batch, nothing cached
        let (r, batch, _) = td(&model, &[1.0, 0.0, 0.5]);
        assert_eq!(r, batch);
        assert_eq!(cached(&model), 0);
        model.train_step(&pairs(5, &[1.0, 0.0, 0.5], 0.0)).unwrap();
        let (r, batch, alone) = td(&model, &[1.0, 0.0]);
        assert_eq!(r, alone);
        assert_close(&r, &batch);
        assert_eq!(cached(&model), 4);
        // a larger batch holding those segments: two new, the rest from the cache
        let (r, _, alone) = td(&model, &[1.0, 0.0, 0.5]);
        assert_eq!(r, alone);
        assert_eq!(cached(&model), 6);
        assert_eq!(td(&model, &[0.0, 1.0]).0, td(&model, &[1.0, 0.0]).2);
        assert_eq!(cached(&model.clone()), 6);
    }

    #[test]
    fn a_full_cache_computes_new_segments_without_keeping_them() {
        let mut model = trained(6);
        model.train_step(&pairs(5, &[1.0, 0.0, 0.5], 0.0)).unwrap();
        // a window of 4 transitions: 12 floats of rows and 4 rewards an entry; room for two
        model.frozen.capacity = 32;
        let (r, _, alone) = td(&model, &[1.0, 0.0]);
        assert_eq!(r, alone);
        assert_eq!(cached(&model), 2);
        assert_eq!(td(&model, &[1.0, 0.0]).0, alone);
        assert_eq!(cached(&model), 2);
    }

    #[test]
    fn updates_train_during_the_reward_steps_only_and_report_loss_and_rate() {
        let mut model = trained(4);
        assert_eq!(model.name(), "nmr");
        let batch = Batch {
            preference: Some(pairs(5, &[1.0, 0.0], 0.0)),
            ..Batch::default()
        };
        let before = model.net().params().to_vec();
        let m = model.update(&batch, 2).unwrap();
        assert_eq!(m.keys().collect::<Vec<_>>(), ["reward_loss", "reward_lr"]);
        assert_eq!(m["reward_lr"], 1e-2);
        assert_ne!(model.net().params(), &before[..]);
        let after = model.net().params().to_vec();
        assert!(model.update(&batch, 3).unwrap().is_empty());
        assert_eq!(model.net().params(), &after[..]);
    }

    #[test]
    fn a_segment_past_the_longest_the_network_reads_is_refused_for_the_td_step() {
        let cfg = crate::reward::PtConfig {
            width: 4,
            layers: 1,
            heads: 1,
            inner: 4,
            head_hidden: 2,
            max_steps: 3,
            ..Default::default()
        };
        let model = crate::reward::PtReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(5)).unwrap();
        assert_eq!(model.name(), "pt");
        // segments of 5 steps give windows of 4 transitions
        let flat = flatten(Some(&pairs(5, &[1.0], 0.0)), None);
        let err = model.rewards(&flat, &flat.obs_action()).unwrap_err();
        assert!(matches!(err, IplError::Shape { .. }), "{err}");
        let flat = flatten(Some(&pairs(4, &[1.0], 0.0)), None);
        assert_eq!(model.rewards(&flat, &flat.obs_action()).unwrap().len(), 6);
    }

    #[test]
    fn training_passes_drop_units_and_evaluation_passes_do_not() {
        let data = pairs(5, &[1.0, 0.0, 0.5], 0.0);
        let bce = |model: &NmrReward| -> f64 {
            let (_, z) = model.pair_logits(&data).unwrap();
            let terms = z.iter().zip(data.label.iter());
            terms
                .map(|(z, y)| f64::from(z.max(0.0) + (-z.abs()).exp().ln_1p() - y * z))
                .sum::<f64>()
                / 3.0
        };
        // dropout 0.1: the loss a step reports is that of a pass with dropped units
        let mut model = trained(3);
        let evaluated = bce(&model);
        assert!((model.train_step(&data).unwrap() - evaluated).abs() > 1e-4);
        // dropout 0: the same pass
        let mut model = NmrReward::new(
            NmrConfig {
                dropout: 0.0,
                ..model.cfg.clone()
            },
            2,
            1,
            &mut Rng::seed_from_u64(3),
        )
        .unwrap();
        let evaluated = bce(&model);
        assert!((model.train_step(&data).unwrap() - evaluated).abs() < 1e-6);
    }

    #[test]
    fn loading_a_checkpoint_empties_the_cache() {
        let (mut model, mut other) = (trained(1), trained(2));
        for m in [&mut model, &mut other] {
            m.train_step(&pairs(5, &[1.0, 0.0, 0.5], 0.0)).unwrap();
        }
        td(&model, &[1.0, 0.0]);
        assert_eq!(cached(&model), 4);
        let dir = std::env::temp_dir().join(format!("ipl-seq-cache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("reward.safetensors");
        let mut w = CheckpointWriter::new();
        other.save(&mut w);
        w.write(&path).unwrap();
        model.load(&CheckpointReader::open(&path).unwrap()).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(cached(&model), 0);
        assert_eq!(td(&model, &[1.0, 0.0]).0, td(&other, &[1.0, 0.0]).0);
    }
}

#[cfg(test)]
mod spec_tests;

#[cfg(test)]
mod window_tests;
