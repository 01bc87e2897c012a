//! The whole ensemble MLP as one taped operation on ipl's own kernel ([`super::sgemm`]).
//!
//! Layer by layer through dfdx, every layer would copy its input out of its tensor, build a
//! bias broadcast, an activation tensor and a backward closure for each; here the activations
//! stay in this op's own buffers from the input to the output, and the backward is three
//! kernels per layer (`∂x += g·Wᵀ`, `∂W += xᵀ·g`, `∂b += Σ_rows g`) with the activation's
//! derivative applied in place (docs/performance.md).

use super::gemm::{sgemm, MatRef};
use super::mlp::{HiddenActivation, OutputActivation};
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
    // acts[l] is layer l's input: acts[0] = x, then every hidden output after its activation
    // (and dropout); the last element is the network's output.
    let mut acts = vec![host(&x)?];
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
    let out_dim = plan.dims[layers];
    let y_values = acts[layers].to_vec();
    let y = dev
        .try_tensor_from_vec(y_values, (e, rows, out_dim))
        .map_err(backend_err)?;
    if T::OWNS_TAPE {
        let ghosts: Vec<_> = params.iter().map(|p| p.ghost()).collect();
        let (xg, yg) = (x.ghost(), y.ghost());
        tape.add_backward_op(move |grads| {
            let gy = grads.get_or_alloc_mut(&yg)?;
            let mut g = Scratch::overwritten(gy.len());
            g.copy_from_slice(gy);
            if plan.output == OutputActivation::Tanh {
                let y = &acts[layers];
                g.iter_mut()
                    .zip(y.iter())
                    .for_each(|(g, y)| *g *= 1.0 - y * y);
            }
            let kernel = |c: &mut [f32], a: MatRef, b: MatRef, accumulate: bool| {
                sgemm(c, a, b, accumulate).map_err(|_| CpuError::WrongNumElements)
            };
            for l in (0..layers).rev() {
                let (k, n) = (plan.dims[l], plan.dims[l + 1]);
                // member m's block of the output gradient, the layer input and the weights
                let g_m = |m: usize| MatRef::new(&g[m * rows * n..(m + 1) * rows * n], rows, n);
                let a_m =
                    |m: usize| MatRef::new(&acts[l][m * rows * k..(m + 1) * rows * k], rows, k);
                let w_m = |m: usize| MatRef::new(&weights[l][m * k * n..(m + 1) * k * n], k, n);
                let gw = grads.get_or_alloc_mut(&ghosts[2 * l])?;
                for m in 0..e {
                    kernel(
                        &mut gw[m * k * n..(m + 1) * k * n],
                        a_m(m).t(),
                        g_m(m),
                        true,
                    )?;
                }
                // the output layer's bias gradient; each hidden layer's comes with the
                // derivative pass that makes its g, below
                if l + 1 == layers {
                    bias_grad(grads.get_or_alloc_mut(&ghosts[2 * l + 1])?, &g, e, n);
                }
                // ∂(layer input) = g·Wᵀ: straight into x's gradient at the first layer, else
                // into a buffer that becomes the next layer's g after the activation's derivative
                if l == 0 {
                    let gx = grads.get_or_alloc_mut(&xg)?;
                    for m in 0..e {
                        kernel(
                            &mut gx[m * rows * k..(m + 1) * rows * k],
                            g_m(m),
                            w_m(m).t(),
                            true,
                        )?;
                    }
                } else {
                    let mut below = Scratch::overwritten(e * rows * k);
                    let mask = plan.dropout.as_ref().map(|d| d[l - 1].as_slice());
                    let gb = grads.get_or_alloc_mut(&ghosts[2 * l - 1])?;
                    let mut sums = vec![0.0f64; k];
                    for m in 0..e {
                        sums.fill(0.0);
                        let (lo, hi) = (m * rows, (m + 1) * rows);
                        let block = &mut below[lo * k..hi * k];
                        kernel(block, g_m(m), w_m(m).t(), false)?;
                        derivative_and_bias_sums(
                            block,
                            &acts[l][lo * k..hi * k],
                            mask.map(|d| &d[lo * k..hi * k]),
                            plan.hidden,
                            &mut sums,
                        );
                        add_sums(&mut gb[m * k..(m + 1) * k], &sums);
                    }
                    g = below;
                }
            }
            Ok(())
        });
    }
    Ok(y.put_tape(tape))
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
