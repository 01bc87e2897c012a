//! Where a two-phase learner's rewards come from: the dataset (oracle) or a Markovian reward
//! network trained on the preferences (the MR baseline).

use crate::config::RewardModelConfig;
use crate::flatten::{segment_steps, Flat};
use dfdx::prelude::*;
use ipl_core::nn::{
    backend_err, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Mlp, OutputActivation,
    Rng,
};
use ipl_core::{Batch, BradleyTerry, IplError, Metrics, PreferenceModel, Result};

/// Supplies `r(s, a)` for the TD target of a reward-supervised learner.
pub trait RewardSource {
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
}

/// The dataset's own reward (oracle IQL, IPL-REFERENCE §5.2).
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
/// IPL-REFERENCE §5.1 and quirk 7).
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
        let dims: Vec<usize> = std::iter::once(obs_dim + act_dim)
            .chain(cfg.hidden.iter().copied())
            .chain(std::iter::once(1))
            .collect();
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
        if step >= self.cfg.reward_steps {
            return Ok(m);
        }
        let pref = batch.preference.as_ref().ok_or_else(|| {
            IplError::config(
                "batch.preference",
                "the MR reward model needs preference batches",
            )
        })?;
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
}
