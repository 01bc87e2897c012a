//! Backends with a learned state value `V(s)`: IQL (expectile regression) and XQL (Gumbel /
//! linex regression). They differ only in the value loss and in the temperature of the
//! policy weights, so one implementation serves both, parameterised by a [`ValueLoss`].

use dfdx::prelude::*;
use ipl_core::losses::awr_weights;
use ipl_core::nn::{
    backend_err, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Mlp, OutputActivation,
    Rng, T0, T1,
};
use ipl_core::{
    AdvantageWeighted, Call, Known, Metrics, PolicyExtraction, Result, TargetAndCurrent, ValueStep,
    ValueUpdate,
};

/// How `V` is regressed onto `q̂ = min_e Q̄_e(s, a)` and how advantages become policy weights.
pub trait ValueLoss: Clone {
    /// Short name (`iql`, `xql`).
    fn name(&self) -> &'static str;
    /// `Σ_i u_i · ℓ(q̂_i − V_i)` for a taped `V` `[N]`.
    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>>;
    /// Policy-extraction weights for advantages `q̂ − V`.
    fn weights(&self, advantages: &[f32]) -> Vec<f32>;
    /// D_o's weight in the value-loss average.
    fn replay_weight(&self) -> Option<f32>;
}

/// A value network `V(s)` trained by a [`ValueLoss`], with `V_targ(s') = V(s')`.
#[derive(Debug, Clone)]
pub struct ValueNet<L> {
    loss: L,
    value: Mlp,
    opt: Adam,
    dev: Cpu,
}

impl<L: ValueLoss> ValueNet<L> {
    /// A value network `obs_dim → hidden → 1` and its Adam, drawn from `rng`.
    pub fn new(loss: L, obs_dim: usize, hidden: &[usize], lr: f64, rng: &mut Rng) -> Result<Self> {
        let dev = Cpu::default();
        let dims = ipl_core::nn::layer_dims(obs_dim, hidden, 1);
        let value = Mlp::new(&dev, 1, &dims, OutputActivation::Identity, rng)?;
        let opt = Adam::new(&dev, lr, &value.params().iter().collect::<Vec<_>>())?;
        Ok(Self {
            loss,
            value,
            opt,
            dev,
        })
    }

    /// The value network.
    pub fn value(&self) -> &Mlp {
        &self.value
    }

    /// Mutable value network (surgery and tests).
    pub fn value_mut(&mut self) -> &mut Mlp {
        &mut self.value
    }

    /// `V(s)` for observation rows, without gradient (the V ensemble has one member).
    fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = self.value.shared_input(&self.dev, obs, n)?;
        Ok(self.value.forward(x)?.as_vec())
    }
}

impl<L: ValueLoss> ValueUpdate for ValueNet<L> {
    fn name(&self) -> &'static str {
        self.loss.name()
    }

    fn num_params(&self) -> usize {
        self.value.num_params()
    }

    fn update_value(&mut self, call: &mut Call<'_>) -> Result<ValueStep> {
        let step = call.step;
        let n = step.len();
        let x = self
            .value
            .shared_input(&self.dev, step.obs, n)?
            .retaped::<GradTape>();
        let v = self
            .value
            .forward(x)?
            .try_reshape_like(&(n,))
            .map_err(backend_err)?;
        let v_before = v.as_vec();
        let u = step.layout.mean_weights(self.loss.replay_weight());
        let loss = self.loss.loss(v, step.q_target, &u)?;
        let value_loss = loss.array() as f64;
        let mut grads = loss.backward();
        self.opt.update(self.value.params_mut(), &mut grads)?;
        let mut metrics = Metrics::new();
        metrics.insert("value_loss".into(), value_loss);
        metrics.insert(
            "v".into(),
            v_before.iter().map(|v| *v as f64).sum::<f64>() / n as f64,
        );
        Ok(ValueStep {
            v_before: Some(v_before),
            metrics,
        })
    }

    fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>> {
        let step = call.step;
        self.values(step.next_obs, step.len())
    }

    /// One forward of `V` on the distinct rows of `s` and `s'` (each row once: along a
    /// segment `s'` is the next transition's `s`).
    fn target_and_current_value(&mut self, call: &mut Call<'_>) -> Result<TargetAndCurrent> {
        let step = call.step;
        let n = step.len();
        let (rows, count, next_row) = distinct_rows(step.obs, step.next_obs, n);
        let v = self.values(&rows, count)?;
        let v_next = next_row.iter().map(|&i| v[i]).collect();
        Ok((v_next, Some(v[..n].to_vec())))
    }

    fn policy(&mut self) -> PolicyExtraction<'_> {
        PolicyExtraction::WeightedLikelihood(self)
    }

    fn save(&self, prefix: &str, w: &mut CheckpointWriter) {
        w.mlp(&format!("{prefix}.value"), &self.value);
        w.adam(&format!("optim.{prefix}.value"), &self.opt);
    }

    fn load(&mut self, prefix: &str, r: &CheckpointReader) -> Result<()> {
        r.mlp(&format!("{prefix}.value"), &mut self.value)?;
        r.adam(&format!("optim.{prefix}.value"), &mut self.opt)
    }
}

impl<L: ValueLoss> AdvantageWeighted for ValueNet<L> {
    /// `q̂(s, a) − V(s)`, with the `V(s)` the learner knows, else the current one.
    fn advantage(&mut self, call: &mut Call<'_>, known: Known<'_>) -> Result<Vec<f32>> {
        let step = call.step;
        let v = match known.v {
            Some(v) => v.to_vec(),
            None => self.values(step.obs, step.len())?,
        };
        Ok(step.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        self.loss.weights(advantages)
    }
}

/// The observation rows one pass of `V` needs for both `V(s)` and `V(s')` of `n` transitions:
/// every `s`, then each `s'` that is not bit for bit the next transition's `s` (inside a
/// segment `s'_t = s_{t+1}`, so only each segment's last `s'` and the replay transitions' are
/// extra); their number; and for each transition the row that holds its `s'`.
fn distinct_rows(obs: &[f32], next_obs: &[f32], n: usize) -> (Vec<f32>, usize, Vec<usize>) {
    let d = obs.len().checked_div(n).unwrap_or(0);
    let (mut rows, mut count) = (obs.to_vec(), n);
    let mut next_row = Vec::with_capacity(n);
    for t in 0..n {
        let next = &next_obs[t * d..(t + 1) * d];
        let same = |s: &[f32]| s.iter().zip(next).all(|(a, b)| a.to_bits() == b.to_bits());
        if obs.get((t + 1) * d..(t + 2) * d).is_some_and(same) {
            next_row.push(t + 1);
        } else {
            next_row.push(count);
            rows.extend_from_slice(next);
            count += 1;
        }
    }
    (rows, count, next_row)
}

/// IQL's expectile loss `|τ − 1[q̂ − V < 0]|·(q̂ − V)²`, weights `min(exp(β·A), clip)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Expectile(pub crate::config::IqlConfig);

impl ValueLoss for Expectile {
    fn name(&self) -> &'static str {
        "iql"
    }

    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>> {
        ipl_core::losses::expectile_loss(v, q_target, self.0.expectile, u)
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.0.beta, self.0.clip_score)
    }

    fn replay_weight(&self) -> Option<f32> {
        self.0.value_replay_weight
    }
}

/// XQL's Gumbel (linex) loss `(e^z − z − 1)·e^{−max(max z, −1)}`, `z = min((q̂ − V)/α, max_z)`
/// (the XQL authors' batch-rescaled form), weights `min(exp(A/α), clip)` (Garg et al. 2023; the
/// paper's Algorithm 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Gumbel(pub crate::config::XqlConfig);

impl ValueLoss for Gumbel {
    fn name(&self) -> &'static str {
        "xql"
    }

    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>> {
        ipl_core::losses::linex_loss(v, q_target, self.0.alpha, self.0.max_z, u)
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, 1.0 / self.0.alpha, self.0.clip_score)
    }

    fn replay_weight(&self) -> Option<f32> {
        self.0.value_replay_weight
    }
}

/// The IQL backend.
pub type Iql = ValueNet<Expectile>;
/// The XQL backend.
pub type Xql = ValueNet<Gumbel>;

impl Iql {
    /// IQL with validated hyper-parameters.
    pub fn iql(
        cfg: crate::config::IqlConfig,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        Self::new(Expectile(cfg), obs_dim, hidden, lr, rng)
    }
}

impl Xql {
    /// XQL with validated hyper-parameters.
    pub fn xql(
        cfg: crate::config::XqlConfig,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        Self::new(Gumbel(cfg), obs_dim, hidden, lr, rng)
    }
}

#[cfg(test)]
mod tests {
    //! The backends' names, and the shared pass of `V(s)` and `V(s')`: which rows it
    //! evaluates, and that it gives what two separate passes give.
    use super::*;
    use crate::config::{IqlConfig, XqlConfig};
    use ipl_core::nn::{Actor, ActorKind, OutputActivation};
    use ipl_core::Layout;
    use ipl_core::{Nets, StepData};
    use rand::SeedableRng;

    #[test]
    fn the_backends_are_named_as_checkpoints_record_them() {
        // an IPL checkpoint's `algorithm` metadata is "ipl-" + this name
        let mut rng = Rng::seed_from_u64(0);
        let iql = Iql::iql(IqlConfig::default(), 3, &[4], 1e-3, &mut rng).unwrap();
        let xql = Xql::xql(XqlConfig::default(), 3, &[4], 1e-3, &mut rng).unwrap();
        assert_eq!((iql.name(), xql.name()), ("iql", "xql"));
    }

    #[test]
    fn the_shared_rows_are_every_s_and_each_next_state_that_does_not_follow() {
        // one segment s0 → s1 → s2 (two transitions), then a replay transition s5 → s6 and one
        // whose s' equals the next s only as a float (−0 against +0), which must not be shared
        let obs = [0.0, 1.0, 5.0, -0.0];
        let next = [1.0, 2.0, 6.0, 0.0];
        let (rows, count, next_row) = distinct_rows(&obs, &next, 4);
        assert_eq!(rows, [0.0, 1.0, 5.0, -0.0, 2.0, 6.0, 0.0]);
        assert_eq!(count, 7);
        assert_eq!(next_row, [1, 4, 5, 6]);
        assert_eq!(rows[3].to_bits(), (-0.0f32).to_bits());
        // two-wide rows: a match must cover the whole row (the first s' shares only its first
        // value with the second s), and the second s' is the third s
        let obs = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let next = [3.0, 9.0, 5.0, 6.0, 7.0, 8.0];
        let (rows, count, next_row) = distinct_rows(&obs, &next, 3);
        assert_eq!(rows[6..], [3.0, 9.0, 7.0, 8.0]);
        assert_eq!((count, next_row), (5, vec![3, 2, 4]));
        assert_eq!(distinct_rows(&[], &[], 0), (vec![], 0, vec![]));
    }

    #[test]
    fn one_shared_pass_gives_the_values_of_two_separate_ones() {
        const OBS: usize = 3;
        let dev = Cpu::default();
        let mut rng = Rng::seed_from_u64(11);
        let mut iql = Iql::iql(IqlConfig::default(), OBS, &[16, 16], 1e-3, &mut rng).unwrap();
        let critic = Mlp::new(
            &dev,
            2,
            &[OBS + 1, 8, 1],
            OutputActivation::Identity,
            &mut rng,
        );
        let critic = critic.unwrap();
        let actor = Actor::new(ActorKind::TanhMean, &dev, OBS, &[8], 1, &mut rng).unwrap();
        let nets = Nets {
            dev: &dev,
            critic: &critic,
            target_critic: &critic,
            actor: &actor,
        };
        // two segments of 4 observations (3 transitions each), then 2 replay transitions
        let state = |i: usize| -> Vec<f32> {
            (0..OBS)
                .map(|j| ((i * 5 + j * 3) % 7) as f32 * 0.3 - 1.0)
                .collect()
        };
        let (mut obs, mut next_obs) = (Vec::new(), Vec::new());
        for (s, s_next) in [
            (0, 1),
            (1, 2),
            (2, 3),
            (10, 11),
            (11, 12),
            (12, 13),
            (20, 21),
            (30, 31),
        ] {
            obs.extend(state(s));
            next_obs.extend(state(s_next));
        }
        let n = 8;
        let step = StepData {
            obs: &obs,
            action: &[0.0; 8],
            next_obs: &next_obs,
            discount: &[0.99; 8],
            layout: Layout::pairs(0, 0, n),
            q_target: &[0.5; 8],
        };
        let mut call = Call {
            step: &step,
            nets,
            rng: &mut rng,
        };
        let (v_next, v_now) = iql.target_and_current_value(&mut call).unwrap();
        let want_next = iql.target_value(&mut call).unwrap();
        let want_now = iql.values(&obs, n).unwrap();
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(close(&v_next, &want_next), "{v_next:?} vs {want_next:?}");
        let v_now = v_now.unwrap();
        assert!(close(&v_now, &want_now), "{v_now:?} vs {want_now:?}");
        assert_eq!((v_next.len(), v_now.len()), (n, n));
        // the advantage takes the shared V(s) as it would its own
        let known = Known {
            v: Some(&v_now),
            q: None,
        };
        let given = iql.advantage(&mut call, known).unwrap();
        let own = iql.advantage(&mut call, Known::default()).unwrap();
        assert!(close(&given, &own));
        assert!(want_now
            .iter()
            .zip(&want_next)
            .any(|(a, b)| (a - b).abs() > 1e-3));
    }
}
