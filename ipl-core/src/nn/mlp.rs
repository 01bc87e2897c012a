//! Runtime-sized ensemble MLP: `E` independent networks evaluated as one batched matmul.

pub use super::activation::{HiddenActivation, OutputActivation};
use super::fused::{mlp_forward, Plan};
use super::init::orthogonal;
use super::tensor::{t3, zeros3, Cpu, T3};
use crate::error::{IplError, Result};
use dfdx::prelude::*;
use rand::Rng;

/// The most bytes of parameters one network may need (2 GiB: 500 M f32 parameters, far beyond
/// any network of the paper, whose largest is under 1 M).
pub const MAX_NETWORK_BYTES: u64 = 2 << 30;

/// The layer widths `input → hidden… → output` of a network ([`Mlp::new`]'s `dims`).
pub fn layer_dims(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut dims = Vec::with_capacity(hidden.len() + 2);
    dims.push(input);
    dims.extend_from_slice(hidden);
    dims.push(output);
    dims
}

/// An ensemble of `E` MLPs with ReLU (or leaky ReLU) hidden layers, weights `[E, in, out]`,
/// biases `[E, 1, out]`.
///
/// Initialised as the reference does with `ortho_init`: every member's every layer orthogonal
/// (gain 1) on its own, biases 0.
#[derive(Debug, Clone)]
pub struct Mlp {
    params: Vec<T3>,
    dims: Vec<usize>,
    ensemble: usize,
    hidden: HiddenActivation,
    output: OutputActivation,
}

impl Mlp {
    /// Builds `ensemble` networks `dims[0] → dims[1] → … → dims[last]`.
    pub fn new(
        dev: &Cpu,
        ensemble: usize,
        dims: &[usize],
        output: OutputActivation,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        if ensemble == 0 || dims.len() < 2 || dims.contains(&0) {
            return Err(IplError::config(
                "network",
                format!(
                    "needs ensemble ≥ 1 and ≥ 2 positive layer sizes, got {ensemble} × {dims:?}"
                ),
            ));
        }
        // Refuse before allocating: an absurd width would otherwise abort the process.
        let count = dims
            .windows(2)
            .try_fold(0u64, |acc, w| {
                let (i, o) = (w[0] as u64, w[1] as u64);
                i.checked_mul(o)?.checked_add(o)?.checked_add(acc)
            })
            .and_then(|c| c.checked_mul(ensemble as u64));
        match count {
            Some(c) if c.saturating_mul(4) <= MAX_NETWORK_BYTES => {}
            _ => {
                return Err(IplError::config(
                    "network",
                    format!(
                        "{ensemble} × {dims:?} needs {} parameters ({} bytes of f32, before \
                         optimiser state), more than the {MAX_NETWORK_BYTES}-byte limit",
                        count.map_or("more than 2^64".to_string(), |c| c.to_string()),
                        count.map_or("more than 2^64".to_string(), |c| c
                            .saturating_mul(4)
                            .to_string()),
                    ),
                ))
            }
        }
        let mut params = Vec::with_capacity(2 * (dims.len() - 1));
        for w in dims.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let mut weight = Vec::with_capacity(ensemble * fan_in * fan_out);
            for _ in 0..ensemble {
                // orthogonal() gives the (out, in) matrix PyTorch stores; we store (in, out).
                let m = orthogonal(fan_out, fan_in, rng);
                for i in 0..fan_in {
                    weight.extend((0..fan_out).map(|o| m[o * fan_in + i]));
                }
            }
            params.push(t3(dev, weight, (ensemble, fan_in, fan_out))?);
            params.push(zeros3(dev, (ensemble, 1, fan_out)));
        }
        Ok(Self {
            params,
            dims: dims.to_vec(),
            ensemble,
            hidden: HiddenActivation::Relu,
            output,
        })
    }

    /// The same network with `hidden` after every hidden layer (parameters unchanged).
    pub fn with_hidden_activation(mut self, hidden: HiddenActivation) -> Self {
        self.hidden = hidden;
        self
    }

    /// The hidden layers' activation.
    pub fn hidden(&self) -> HiddenActivation {
        self.hidden
    }

    /// The output layer's activation.
    pub fn output(&self) -> OutputActivation {
        self.output
    }

    /// Number of ensemble members.
    pub fn ensemble(&self) -> usize {
        self.ensemble
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.dims[0]
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.dims[self.dims.len() - 1]
    }

    /// Number of scalar parameters (all members).
    pub fn num_params(&self) -> usize {
        self.params.iter().map(|p| p.shape().num_elements()).sum()
    }

    /// The parameter tensors, in layer order (weight, bias, weight, bias, …).
    pub fn params(&self) -> &[T3] {
        &self.params
    }

    /// Mutable parameter tensors, in the order of [`Mlp::params`].
    pub fn params_mut(&mut self) -> Vec<&mut T3> {
        self.params.iter_mut().collect()
    }

    /// Forward pass on `x: [E, B, in]` → `[E, B, out]`, recording on `x`'s tape if it has one.
    ///
    /// Parameters enter through `retaped`, so they keep their ids and their gradients land in
    /// the gradients of whatever tape `x` carries.
    pub fn forward<T: Tape<f32, Cpu>>(&self, x: T3<T>) -> Result<T3<T>> {
        self.forward_impl(x, None::<(f32, &mut super::tensor::Rng)>)
    }

    /// [`Mlp::forward`] in training mode with dropout: every hidden unit is zeroed with
    /// probability `p` and the survivors scaled by `1/(1 − p)` (inverted dropout, as PyTorch),
    /// masks drawn from `rng` so a run stays a pure function of its seed. `p = 0` is
    /// [`Mlp::forward`] and draws nothing.
    pub fn forward_dropout<T: Tape<f32, Cpu>>(
        &self,
        x: T3<T>,
        p: f32,
        rng: &mut impl Rng,
    ) -> Result<T3<T>> {
        if !(0.0..1.0).contains(&p) {
            return Err(IplError::config(
                "network.actor_dropout",
                format!("must be in [0, 1), got {p}"),
            ));
        }
        if p == 0.0 {
            return self.forward(x);
        }
        self.forward_impl(x, Some((p, rng)))
    }

    fn forward_impl<T: Tape<f32, Cpu>, R: Rng>(
        &self,
        x: T3<T>,
        mut dropout: Option<(f32, &mut R)>,
    ) -> Result<T3<T>> {
        let (e, b, d) = *x.shape();
        if e != self.ensemble || d != self.in_dim() {
            return Err(IplError::shape(
                "network input",
                format!("[{}, B, {}]", self.ensemble, self.in_dim()),
                (e, b, d),
            ));
        }
        // Masks in layer order, as the layer-by-layer forward would draw them.
        let masks = dropout.as_mut().map(|(p, rng)| {
            let keep = 1.0 / (1.0 - *p);
            self.dims[1..self.dims.len() - 1]
                .iter()
                .map(|&width| {
                    (0..e * b * width)
                        .map(|_| if rng.gen::<f32>() < *p { 0.0 } else { keep })
                        .collect()
                })
                .collect()
        });
        let plan = Plan {
            dims: self.dims.clone(),
            hidden: self.hidden,
            output: self.output,
            dropout: masks,
        };
        mlp_forward(x, &self.params, plan)
    }

    /// Replicates a shared input `[B, in]` (row-major values) as `[E, B, in]` for [`Mlp::forward`].
    pub fn shared_input(&self, dev: &Cpu, rows: &[f32], batch: usize) -> Result<T3> {
        let mut v = Vec::with_capacity(self.ensemble * rows.len());
        for _ in 0..self.ensemble {
            v.extend_from_slice(rows);
        }
        t3(dev, v, (self.ensemble, batch, self.in_dim()))
    }
}
