//! The whole ensemble MLP as one taped operation on ipl's own kernel ([`super::sgemm`]).
//!
//! Layer by layer through dfdx, every layer would copy its input out of its tensor, build a
//! bias broadcast, an activation tensor and a backward closure for each; here the activations
//! stay in this op's own buffers from the input to the output, and the backward is three
//! kernels per layer (`∂x += g·Wᵀ`, `∂W += xᵀ·g`, `∂b += Σ_rows g`) with the activation's
//! derivative applied in place (docs/performance.md).

use super::activation::{HiddenActivation, OutputActivation};
use super::gemm::{sgemm, MatRef};
use super::scratch::Scratch;
use super::tensor::{backend_err, Cpu, T3};
use super::wide::wide_fn;
use crate::error::Result;
use dfdx::prelude::*;

/// The layer structure of one call: widths `dims[0] → … → dims[L]`, the activations, and per
/// hidden layer an optional dropout multiplier (`0` or `1/(1 − p)` per unit, `[E, B, width]`).
pub(super) struct Plan {
    pub dims: Vec<usize>,
    pub hidden: HiddenActivation,
    pub output: OutputActivation,
    pub dropout: Option<Vec<Vec<f32>>>,
}

/// `y = f(x)` for the ensemble MLP with parameters `params` (weight, bias per layer, as
/// [`super::Mlp`] stores them). Gradients of the parameters land under their own ids in the
/// gradients of `x`'s tape, as if each layer had been recorded separately.
pub(super) fn mlp_forward<T: Tape<f32, Cpu>>(x: T3<T>, params: &[T3], plan: Plan) -> Result<T3<T>> {
    // A broadcast input (one observation batch shared by every critic) keeps its gradient in
    // its own strided layout; make it dense first (no copy when it already is).
    let x = x.try_contiguous().map_err(backend_err)?;
    let (x, mut tape) = x.split_tape();
    let (e, rows, _) = *x.shape();
    let dev = x.device().clone();
    let weights: Vec<Scratch> = params.iter().step_by(2).map(host).collect::<Result<_>>()?;
    let biases: Vec<Scratch> = params
        .iter()
        .skip(1)
        .step_by(2)
        .map(host)
        .collect::<Result<_>>()?;
    let layers = weights.len();
    let acts = forward_layers(host(&x)?, &weights, &biases, &plan, e, rows)?;
    let out_dim = plan.dims[layers];
    let y_values = acts[layers].to_vec();
    let y = dev
        .try_tensor_from_vec(y_values, (e, rows, out_dim))
        .map_err(backend_err)?;
    if T::OWNS_TAPE {
        let ghosts: Vec<_> = params.iter().map(|p| p.ghost()).collect();
        let (xg, yg) = (x.ghost(), y.ghost());
        tape.add_backward_op(move |grads| {
            let mut g = output_grad(grads.get_or_alloc_mut(&yg)?, &acts[layers], plan.output);
            for l in (0..layers).rev() {
                let layer = Blocks {
                    e,
                    rows,
                    k: plan.dims[l],
                    n: plan.dims[l + 1],
                    input: &acts[l],
                    weights: &weights[l],
                };
                layer.weight_grad(grads.get_or_alloc_mut(&ghosts[2 * l])?, &g)?;
                // the output layer's bias gradient; each hidden layer's comes with the
                // derivative pass that makes its g, below
                if l + 1 == layers {
                    bias_grad(grads.get_or_alloc_mut(&ghosts[2 * l + 1])?, &g, e, layer.n);
                }
                // ∂(layer input) = g·Wᵀ: straight into x's gradient at the first layer, else
                // into a buffer that becomes the next layer's g after the activation's derivative
                if l == 0 {
                    layer.input_grad(grads.get_or_alloc_mut(&xg)?, &g)?;
                } else {
                    let mask = plan.dropout.as_ref().map(|d| d[l - 1].as_slice());
                    let gb = grads.get_or_alloc_mut(&ghosts[2 * l - 1])?;
                    g = layer.hidden_grad(gb, &g, mask, plan.hidden)?;
                }
            }
            Ok(())
        });
    }
    Ok(y.put_tape(tape))
}

/// The forward pass on host buffers: `acts[l]` is layer l's input, `acts[0] = x`, then every
/// hidden output after its activation (and dropout); the last element is the network's output.
fn forward_layers(
    x: Scratch,
    weights: &[Scratch],
    biases: &[Scratch],
    plan: &Plan,
    e: usize,
    rows: usize,
) -> Result<Vec<Scratch>> {
    let layers = weights.len();
    let mut acts = vec![x];
    for l in 0..layers {
        let (k, n) = (plan.dims[l], plan.dims[l + 1]);
        let (act, mask) = match l + 1 < layers {
            true => (
                Activation::Hidden(plan.hidden),
                plan.dropout.as_ref().map(|d| d[l].as_slice()),
            ),
            false => (Activation::Output(plan.output), None),
        };
        let mut z = Scratch::overwritten(e * rows * n);
        for m in 0..e {
            let w = MatRef::new(&weights[l][m * k * n..(m + 1) * k * n], k, n);
            let bias = &biases[l][m * n..(m + 1) * n];
            let (lo, hi) = (m * rows, (m + 1) * rows);
            let block = &mut z[lo * n..hi * n];
            sgemm(
                block,
                MatRef::new(&acts[l][lo * k..hi * k], rows, k),
                w,
                false,
            )?;
            add_bias_and_activate(block, bias, act, mask.map(|d| &d[lo * n..hi * n]));
        }
        acts.push(z);
    }
    Ok(acts)
}

/// The gradient at the output layer's product: `gy`, times `1 − y²` under a tanh output.
fn output_grad(gy: &[f32], y: &[f32], output: OutputActivation) -> Scratch {
    let mut g = Scratch::overwritten(gy.len());
    g.copy_from_slice(gy);
    if output == OutputActivation::Tanh {
        g.iter_mut()
            .zip(y.iter())
            .for_each(|(g, y)| *g *= 1.0 - y * y);
    }
    g
}

/// `c ← a·b` (`+= ` when `accumulate`) with the kernel's error as the tape's error type.
fn kernel(
    c: &mut [f32],
    a: MatRef,
    b: MatRef,
    accumulate: bool,
) -> std::result::Result<(), CpuError> {
    sgemm(c, a, b, accumulate).map_err(|_| CpuError::WrongNumElements)
}

/// One layer `[rows, k] → [rows, n]` of every ensemble member, for the backward pass: the
/// layer's input (`acts[l]`) and its weights, cut per member `m`.
struct Blocks<'a> {
    e: usize,
    rows: usize,
    k: usize,
    n: usize,
    input: &'a [f32],
    weights: &'a [f32],
}

impl Blocks<'_> {
    /// Member m's block of the output gradient `g`.
    fn g_m<'g>(&self, g: &'g [f32], m: usize) -> MatRef<'g> {
        let (rows, n) = (self.rows, self.n);
        MatRef::new(&g[m * rows * n..(m + 1) * rows * n], rows, n)
    }

    /// Member m's block of the layer input.
    fn a_m(&self, m: usize) -> MatRef<'_> {
        let (rows, k) = (self.rows, self.k);
        MatRef::new(&self.input[m * rows * k..(m + 1) * rows * k], rows, k)
    }

    /// Member m's weights.
    fn w_m(&self, m: usize) -> MatRef<'_> {
        let (k, n) = (self.k, self.n);
        MatRef::new(&self.weights[m * k * n..(m + 1) * k * n], k, n)
    }

    /// `∂W += xᵀ·g` for every member.
    fn weight_grad(&self, gw: &mut [f32], g: &[f32]) -> std::result::Result<(), CpuError> {
        let (k, n) = (self.k, self.n);
        for m in 0..self.e {
            kernel(
                &mut gw[m * k * n..(m + 1) * k * n],
                self.a_m(m).t(),
                self.g_m(g, m),
                true,
            )?;
        }
        Ok(())
    }

    /// `∂x += g·Wᵀ` into the network input's gradient (the first layer).
    fn input_grad(&self, gx: &mut [f32], g: &[f32]) -> std::result::Result<(), CpuError> {
        let (rows, k) = (self.rows, self.k);
        for m in 0..self.e {
            kernel(
                &mut gx[m * rows * k..(m + 1) * rows * k],
                self.g_m(g, m),
                self.w_m(m).t(),
                true,
            )?;
        }
        Ok(())
    }

    /// `g·Wᵀ` through the hidden activation's derivative (and dropout `mask`) below this
    /// layer: the gradient at the layer beneath's product, returned, with that layer's bias
    /// gradient added to `gb` in the same pass.
    fn hidden_grad(
        &self,
        gb: &mut [f32],
        g: &[f32],
        mask: Option<&[f32]>,
        hidden: HiddenActivation,
    ) -> std::result::Result<Scratch, CpuError> {
        let (rows, k) = (self.rows, self.k);
        let mut below = Scratch::overwritten(self.e * rows * k);
        let mut sums = vec![0.0f64; k];
        for m in 0..self.e {
            sums.fill(0.0);
            let (lo, hi) = (m * rows, (m + 1) * rows);
            let block = &mut below[lo * k..hi * k];
            kernel(block, self.g_m(g, m), self.w_m(m).t(), false)?;
            derivative_and_bias_sums(
                block,
                &self.input[lo * k..hi * k],
                mask.map(|d| &d[lo * k..hi * k]),
                hidden,
                &mut sums,
            );
            add_sums(&mut gb[m * k..(m + 1) * k], &sums);
        }
        Ok(below)
    }
}

/// What follows a layer's product: a hidden layer's activation or the network's output one.
#[derive(Clone, Copy)]
enum Activation {
    Hidden(HiddenActivation),
    Output(OutputActivation),
}

wide_fn! {
    /// `z ← f(z + b) ⊙ mask` in place for the rows of `z` (width `b.len()`): the bias joins the
    /// activation's pass, `x·W + b` rounded as the kernel's own `b + x·W` would be (one addition of
    /// two f32 values); `mask` is a hidden layer's dropout multiplier.
    fn add_bias_and_activate(z: &mut [f32], bias: &[f32], act: Activation, mask: Option<&[f32]>) {
        if bias.is_empty() {
            return;
        }
        for row in z.chunks_exact_mut(bias.len()) {
            let pairs = row.iter_mut().zip(bias);
            match act {
                Activation::Hidden(HiddenActivation::Relu) => {
                    pairs.for_each(|(v, b)| *v = (*v + b).max(0.0))
                }
                Activation::Hidden(HiddenActivation::LeakyRelu(slope)) => pairs.for_each(|(v, b)| {
                    let x = *v + b;
                    *v = if x > 0.0 { x } else { x * slope }
                }),
                Activation::Output(OutputActivation::Identity) => pairs.for_each(|(v, b)| *v += b),
                Activation::Output(OutputActivation::Tanh) => {
                    pairs.for_each(|(v, b)| *v = (*v + b).tanh())
                }
            }
        }
        if let Some(mask) = mask {
            z.iter_mut().zip(mask).for_each(|(v, m)| *v *= m);
        }
    }
}

wide_fn! {
    /// `g ← g ⊙ act'(z) ⊙ mask` for the rows of `g` (width `sums.len()`), the derivative read from
    /// the sign of the layer's output `a` (for ReLU and leaky ReLU with a positive slope, `a > 0`
    /// exactly when `z > 0`; a unit that dropout zeroed has mask 0 whatever its sign), and in the
    /// same pass the layer's bias gradient: `sums += Σ_rows g` in f64, in row order, as
    /// [`bias_grad`] sums it.
    fn derivative_and_bias_sums(
        g: &mut [f32],
        a: &[f32],
        mask: Option<&[f32]>,
        act: HiddenActivation,
        sums: &mut [f64],
    ) {
        let n = sums.len();
        if n == 0 {
            return;
        }
        let off = match act {
            HiddenActivation::Relu => 0.0,
            HiddenActivation::LeakyRelu(slope) => slope,
        };
        for (r, (g_row, a_row)) in g.chunks_exact_mut(n).zip(a.chunks_exact(n)).enumerate() {
            g_row
                .iter_mut()
                .zip(a_row)
                .for_each(|(g, a)| *g *= if *a > 0.0 { 1.0 } else { off });
            if let Some(mask) = mask {
                g_row
                    .iter_mut()
                    .zip(&mask[r * n..(r + 1) * n])
                    .for_each(|(g, k)| *g *= k);
            }
            sums.iter_mut()
                .zip(g_row.iter())
                .for_each(|(s, g)| *s += f64::from(*g));
        }
    }
}

/// `∂b[e] += Σ_rows g[e]`, summed in f64 in row order (deterministic). A bias whose gradient
/// is zero in exact arithmetic (a reward net's output bias under Bradley-Terry, which cancels
/// between the two segments) must get a gradient near zero, not f32 rounding noise: Adam
/// normalises any gradient to a full learning-rate step.
fn bias_grad(gb: &mut [f32], g: &[f32], e: usize, n: usize) {
    let rows = g.len() / (e * n);
    let mut sums = vec![0.0f64; n];
    for m in 0..e {
        sums.fill(0.0);
        for row in g[m * rows * n..(m + 1) * rows * n].chunks_exact(n) {
            for (s, g) in sums.iter_mut().zip(row) {
                *s += f64::from(*g);
            }
        }
        add_sums(&mut gb[m * n..(m + 1) * n], &sums);
    }
}

/// `gb += sums`, each f64 sum rounded once to f32 (the last step of a bias gradient).
fn add_sums(gb: &mut [f32], sums: &[f64]) {
    for (b, s) in gb.iter_mut().zip(sums) {
        *b += *s as f32;
    }
}

/// The values of a dense tensor by one memcpy (`as_vec` walks the strided index per element).
fn host<T>(t: &Tensor<(usize, usize, usize), f32, Cpu, T>) -> Result<Scratch> {
    let mut v = Scratch::overwritten(t.shape().num_elements());
    t.copy_into(&mut v);
    Ok(v)
}
