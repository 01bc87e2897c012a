//! The Preference Transformer's reward network (docs/nmr_pt_spec.md §2), forward and backward
//! by hand on ipl's matmul kernel: per step an action token and a state token (each its dense
//! embedding plus a learned timestep embedding), a layer norm, pre-LN GPT-2 blocks with causal
//! self-attention and a ReLU MLP, a final layer norm, and a reward head on the state tokens.
//!
//! Shapes: `B` segments of `T` steps make `2T` tokens each, `[a_1, s_1, …, a_T, s_T]`, width `D`.
//! Dense layers are `y = x·W + b`, `W` row-major `[in, out]`.

use super::super::sequence::{dense, dropout_mask, lecun_normal, relu};
use super::super::sequence_model::SequenceNet;
use ipl_core::nn::{sgemm, MatRef, Rng};
use ipl_core::Result;
use rand::Rng as _;
use rand_distr::StandardNormal;

/// The widths of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Dims {
    /// Observation width.
    pub obs: usize,
    /// Action width.
    pub act: usize,
    /// Token width `D`.
    pub width: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads (each `D / heads` wide).
    pub heads: usize,
    /// The blocks' MLP width.
    pub inner: usize,
    /// The reward head's hidden width.
    pub head_hidden: usize,
    /// Rows of the timestep embedding − 1 (timesteps run 1..=T; 0 is padding).
    pub max_steps: usize,
}

/// Tensors before the blocks: state W, b; action W, b; timestep table; input LN γ, β.
const PRE: usize = 7;
/// Tensors per block: LN1 γ, β; qkv W, b; proj W, b; LN2 γ, β; fc W, b; out W, b.
const BLOCK: usize = 12;
/// Layer-norm ε (GPT2Config's).
const LN_EPS: f32 = 1e-5;
/// The score a causal mask writes over a later token's (the PT code's −1e4).
const MASKED: f32 = -1e4;

impl Dims {
    /// The shape of every tensor, in checkpoint order (the head's output bias last).
    pub fn shapes(&self) -> Vec<Vec<usize>> {
        let (d, i) = (self.width, self.inner);
        let mut s = vec![
            vec![self.obs, d],
            vec![d],
            vec![self.act, d],
            vec![d],
            vec![self.max_steps + 1, d],
            vec![d],
            vec![d],
        ];
        for _ in 0..self.layers {
            s.extend([
                vec![d],
                vec![d],
                vec![d, 3 * d],
                vec![3 * d],
                vec![d, d],
                vec![d],
                vec![d],
                vec![d],
                vec![d, i],
                vec![i],
                vec![i, d],
                vec![d],
            ]);
        }
        s.extend([
            vec![d],
            vec![d],
            vec![d, self.head_hidden],
            vec![self.head_hidden],
            vec![self.head_hidden, 1],
            vec![1],
        ]);
        s
    }

    fn last(&self) -> usize {
        PRE + BLOCK * self.layers
    }
}

/// The network's parameters, one `Vec` per tensor of [`Dims::shapes`].
#[derive(Debug, Clone)]
pub struct PtNet {
    /// Its widths.
    pub dims: Dims,
    /// The tensors, row-major.
    pub params: Vec<Vec<f32>>,
}

/// A layer norm's cache: the normalised rows and each row's `1/σ`.
#[derive(Debug, Default)]
struct NormCache {
    xhat: Vec<f32>,
    rstd: Vec<f32>,
}

/// One block's cache.
#[derive(Debug, Default)]
struct BlockCache {
    ln1: NormCache,
    a: Vec<f32>,
    qkv: Vec<f32>,
    /// Attention probabilities before dropout, `[B, heads, 2T, 2T]`, and the dropout scales.
    probs: Vec<f32>,
    attn_mask: Option<Vec<f32>>,
    merged: Vec<f32>,
    proj_mask: Option<Vec<f32>>,
    ln2: NormCache,
    m: Vec<f32>,
    f: Vec<f32>,
    out_mask: Option<Vec<f32>>,
}

/// What the forward pass keeps for the backward pass.
#[derive(Debug, Default)]
pub struct Trace {
    segments: usize,
    steps: usize,
    sa: Vec<f32>,
    ln_in: NormCache,
    embd_mask: Option<Vec<f32>>,
    blocks: Vec<BlockCache>,
    ln_f: NormCache,
    states: Vec<f32>,
    hidden: Vec<f32>,
}

/// Adds `W`'s and `b`'s gradients of `y = x·W + b` from `dy`, returns `dx`.
fn dense_back(
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    (n, i, o): (usize, usize, usize),
    (dw, db): (&mut Vec<f32>, &mut Vec<f32>),
) -> Result<Vec<f32>> {
    sgemm(dw, MatRef::new(x, n, i).t(), MatRef::new(dy, n, o), true)?;
    for row in dy.chunks_exact(o) {
        db.iter_mut().zip(row).for_each(|(g, d)| *g += d);
    }
    let mut dx = vec![0f32; n * i];
    sgemm(
        &mut dx,
        MatRef::new(dy, n, o),
        MatRef::new(w, i, o).t(),
        false,
    )?;
    Ok(dx)
}

fn layer_norm(x: &[f32], g: &[f32], b: &[f32], d: usize) -> (Vec<f32>, NormCache) {
    let mut y = vec![0f32; x.len()];
    let mut cache = NormCache {
        xhat: vec![0f32; x.len()],
        rstd: Vec::with_capacity(x.len() / d),
    };
    for (r, row) in x.chunks_exact(d).enumerate() {
        let mean = row.iter().sum::<f32>() / d as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let rstd = 1.0 / (var + LN_EPS).sqrt();
        cache.rstd.push(rstd);
        for j in 0..d {
            let xh = (row[j] - mean) * rstd;
            cache.xhat[r * d + j] = xh;
            y[r * d + j] = xh * g[j] + b[j];
        }
    }
    (y, cache)
}

fn layer_norm_back(
    c: &NormCache,
    g: &[f32],
    dy: &[f32],
    d: usize,
    (dg, db): (&mut Vec<f32>, &mut Vec<f32>),
) -> Vec<f32> {
    let mut dx = vec![0f32; dy.len()];
    for (r, row) in dy.chunks_exact(d).enumerate() {
        let xh = &c.xhat[r * d..(r + 1) * d];
        let (mut mean_d, mut mean_dx) = (0f32, 0f32);
        for j in 0..d {
            dg[j] += row[j] * xh[j];
            db[j] += row[j];
            let dxh = row[j] * g[j];
            mean_d += dxh;
            mean_dx += dxh * xh[j];
        }
        (mean_d, mean_dx) = (mean_d / d as f32, mean_dx / d as f32);
        for j in 0..d {
            dx[r * d + j] = c.rstd[r] * (row[j] * g[j] - mean_d - xh[j] * mean_dx);
        }
    }
    dx
}

/// Inverted dropout of rate `p` on `x` (in place); returns the scales, `None` without dropout.
fn drop(x: &mut [f32], dropout: &mut Option<(f32, &mut Rng)>) -> Option<Vec<f32>> {
    let (p, rng) = dropout.as_mut()?;
    let mask = dropout_mask(x.len(), *p, rng);
    x.iter_mut().zip(&mask).for_each(|(v, m)| *v *= m);
    Some(mask)
}

fn undrop(dy: &mut [f32], mask: &Option<Vec<f32>>) {
    if let Some(m) = mask {
        dy.iter_mut().zip(m).for_each(|(d, m)| *d *= m);
    }
}

impl PtNet {
    /// Initialised as flax does: dense kernels `lecun_normal`, the timestep table `N(0, 1/D)`,
    /// layer norms γ = 1, β = 0, biases zero.
    pub fn new(dims: Dims, rng: &mut Rng) -> Self {
        let shapes = dims.shapes();
        let d = dims.width;
        // the layer norms' γ: the input's, each block's two, the final one
        let gamma = |k: usize| {
            k == 5
                || k == dims.last()
                || (k >= PRE && k < dims.last() && matches!((k - PRE) % BLOCK, 0 | 6))
        };
        let params = shapes
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let n: usize = s.iter().product();
                match s.as_slice() {
                    _ if k == 4 => (0..n)
                        .map(|_| (rng.sample::<f64, _>(StandardNormal) / (d as f64).sqrt()) as f32)
                        .collect(),
                    &[rows, _] => lecun_normal(rows, n, rng),
                    _ if gamma(k) => vec![1.0; n],
                    _ => vec![0.0; n],
                }
            })
            .collect();
        Self { dims, params }
    }

    /// One pre-LN block on the tokens `h` (`[B·2T, D]`, in place), its tensors from `k`.
    fn block_forward(
        &self,
        h: &mut [f32],
        k: usize,
        segments: usize,
        dropout: &mut Option<(f32, &mut Rng)>,
    ) -> Result<BlockCache> {
        let (d, inner, heads) = (self.dims.width, self.dims.inner, self.dims.heads);
        let rows = h.len() / d;
        let len = rows / segments;
        let hd = d / heads;
        let p = &self.params;
        let (a, ln1) = layer_norm(h, &p[k], &p[k + 1], d);
        let qkv = dense(&a, &p[k + 2], &p[k + 3], rows, d, 3 * d)?;
        let scale = 1.0 / (hd as f32).sqrt();
        let mut probs = vec![0f32; segments * heads * len * len];
        for s in 0..segments {
            for hh in 0..heads {
                let at = |part: usize| &qkv[s * len * 3 * d + part * d + hh * hd..];
                let q = MatRef {
                    data: at(0),
                    rows: len,
                    cols: hd,
                    row: 3 * d,
                    col: 1,
                };
                let kk = MatRef { data: at(1), ..q };
                let pr = &mut probs[(s * heads + hh) * len * len..(s * heads + hh + 1) * len * len];
                sgemm(pr, q, kk.t(), false)?;
                for i in 0..len {
                    let row = &mut pr[i * len..(i + 1) * len];
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = if j > i { MASKED } else { *v * scale };
                    }
                    let max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                    let mut sum = 0f32;
                    row.iter_mut().for_each(|v| {
                        *v = (*v - max).exp();
                        sum += *v;
                    });
                    row.iter_mut().for_each(|v| *v /= sum);
                }
            }
        }
        let mut dropped = probs.clone();
        let attn_mask = drop(&mut dropped, dropout);
        let mut merged = vec![0f32; rows * d];
        for s in 0..segments {
            for hh in 0..heads {
                let pr = &dropped[(s * heads + hh) * len * len..(s * heads + hh + 1) * len * len];
                let v = MatRef {
                    data: &qkv[s * len * 3 * d + 2 * d + hh * hd..],
                    rows: len,
                    cols: hd,
                    row: 3 * d,
                    col: 1,
                };
                let mut out = vec![0f32; len * hd];
                sgemm(&mut out, MatRef::new(pr, len, len), v, false)?;
                for i in 0..len {
                    let dst = (s * len + i) * d + hh * hd;
                    merged[dst..dst + hd].copy_from_slice(&out[i * hd..(i + 1) * hd]);
                }
            }
        }
        let mut proj = dense(&merged, &p[k + 4], &p[k + 5], rows, d, d)?;
        let proj_mask = drop(&mut proj, dropout);
        h.iter_mut().zip(&proj).for_each(|(x, y)| *x += y);
        let (m, ln2) = layer_norm(h, &p[k + 6], &p[k + 7], d);
        let f: Vec<f32> = dense(&m, &p[k + 8], &p[k + 9], rows, d, inner)?
            .into_iter()
            .map(relu)
            .collect();
        let mut out = dense(&f, &p[k + 10], &p[k + 11], rows, inner, d)?;
        let out_mask = drop(&mut out, dropout);
        h.iter_mut().zip(&out).for_each(|(x, y)| *x += y);
        Ok(BlockCache {
            ln1,
            a,
            qkv,
            probs,
            attn_mask,
            merged,
            proj_mask,
            ln2,
            m,
            f,
            out_mask,
        })
    }

    /// The backward pass of the block whose tensors start at `k`, from the gradient `dh` of
    /// its output; returns that of its input.
    fn block_backward(
        &self,
        c: &BlockCache,
        k: usize,
        segments: usize,
        dh: Vec<f32>,
        g: &mut [Vec<f32>],
    ) -> Result<Vec<f32>> {
        let (d, inner) = (self.dims.width, self.dims.inner);
        let rows = dh.len() / d;
        let p = &self.params;
        // h_out = h_mid + drop(f·W_out + b): the MLP branch
        let mut dout = dh.clone();
        undrop(&mut dout, &c.out_mask);
        let (gw, rest) = g.split_at_mut(k + 11);
        let mut df = dense_back(
            &c.f,
            &p[k + 10],
            &dout,
            (rows, inner, d),
            (&mut gw[k + 10], &mut rest[0]),
        )?;
        df.iter_mut()
            .zip(&c.f)
            .for_each(|(dv, v)| *dv = if *v > 0.0 { *dv } else { 0.0 });
        let (gw, rest) = g.split_at_mut(k + 9);
        let dm = dense_back(
            &c.m,
            &p[k + 8],
            &df,
            (rows, d, inner),
            (&mut gw[k + 8], &mut rest[0]),
        )?;
        let (gw, rest) = g.split_at_mut(k + 7);
        let dmid_ln = layer_norm_back(&c.ln2, &p[k + 6], &dm, d, (&mut gw[k + 6], &mut rest[0]));
        let dmid: Vec<f32> = dh.iter().zip(&dmid_ln).map(|(a, b)| a + b).collect();
        // h_mid = h_in + drop(merged·W_proj + b): the attention branch
        let mut dproj = dmid.clone();
        undrop(&mut dproj, &c.proj_mask);
        let (gw, rest) = g.split_at_mut(k + 5);
        let dmerged = dense_back(
            &c.merged,
            &p[k + 4],
            &dproj,
            (rows, d, d),
            (&mut gw[k + 4], &mut rest[0]),
        )?;
        let dqkv = self.attention_backward(c, segments, &dmerged)?;
        let (gw, rest) = g.split_at_mut(k + 3);
        let da = dense_back(
            &c.a,
            &p[k + 2],
            &dqkv,
            (rows, d, 3 * d),
            (&mut gw[k + 2], &mut rest[0]),
        )?;
        let (gw, rest) = g.split_at_mut(k + 1);
        let din_ln = layer_norm_back(&c.ln1, &p[k], &da, d, (&mut gw[k], &mut rest[0]));
        Ok(dmid.iter().zip(&din_ln).map(|(a, b)| a + b).collect())
    }

    /// The gradient of the block's `q | k | v` (`[B·2T, 3D]`) from that of the merged heads'
    /// attention output: through `P'·V`, the attention dropout and the row softmax (masked
    /// scores are constants).
    fn attention_backward(
        &self,
        c: &BlockCache,
        segments: usize,
        dmerged: &[f32],
    ) -> Result<Vec<f32>> {
        let (d, heads) = (self.dims.width, self.dims.heads);
        let rows = dmerged.len() / d;
        let (len, hd) = (rows / segments, d / heads);
        let scale = 1.0 / (hd as f32).sqrt();
        let mut dqkv = vec![0f32; rows * 3 * d];
        let dropped: Vec<f32> = match &c.attn_mask {
            Some(m) => c.probs.iter().zip(m).map(|(p, m)| p * m).collect(),
            None => c.probs.clone(),
        };
        for s in 0..segments {
            for hh in 0..heads {
                let blk = (s * heads + hh) * len * len..(s * heads + hh + 1) * len * len;
                let view = |data: &[f32], part: usize| -> Vec<f32> {
                    (0..len)
                        .flat_map(|i| {
                            let at = (s * len + i) * 3 * d + part * d + hh * hd;
                            data[at..at + hd].to_vec()
                        })
                        .collect()
                };
                let (q, kk, v) = (view(&c.qkv, 0), view(&c.qkv, 1), view(&c.qkv, 2));
                let dout: Vec<f32> = (0..len)
                    .flat_map(|i| {
                        let at = (s * len + i) * d + hh * hd;
                        dmerged[at..at + hd].to_vec()
                    })
                    .collect();
                // out = P'·V: dP' = dout·Vᵀ, dV = P'ᵀ·dout
                let mut dp = vec![0f32; len * len];
                sgemm(
                    &mut dp,
                    MatRef::new(&dout, len, hd),
                    MatRef::new(&v, len, hd).t(),
                    false,
                )?;
                let mut dv = vec![0f32; len * hd];
                sgemm(
                    &mut dv,
                    MatRef::new(&dropped[blk.clone()], len, len).t(),
                    MatRef::new(&dout, len, hd),
                    false,
                )?;
                if let Some(m) = &c.attn_mask {
                    dp.iter_mut()
                        .zip(&m[blk.clone()])
                        .for_each(|(d, m)| *d *= m);
                }
                // softmax rows: dS = P ⊙ (dP − Σ_j dP·P); masked scores are constants
                let pr = &c.probs[blk];
                let mut ds = vec![0f32; len * len];
                for i in 0..len {
                    let dot: f32 = (0..len).map(|j| dp[i * len + j] * pr[i * len + j]).sum();
                    for j in 0..=i {
                        ds[i * len + j] = pr[i * len + j] * (dp[i * len + j] - dot) * scale;
                    }
                }
                let (mut dq, mut dk) = (vec![0f32; len * hd], vec![0f32; len * hd]);
                sgemm(
                    &mut dq,
                    MatRef::new(&ds, len, len),
                    MatRef::new(&kk, len, hd),
                    false,
                )?;
                sgemm(
                    &mut dk,
                    MatRef::new(&ds, len, len).t(),
                    MatRef::new(&q, len, hd),
                    false,
                )?;
                for i in 0..len {
                    let at = (s * len + i) * 3 * d + hh * hd;
                    for (part, src) in [(0, &dq), (1, &dk), (2, &dv)] {
                        dqkv[at + part * d..at + part * d + hd]
                            .copy_from_slice(&src[i * hd..(i + 1) * hd]);
                    }
                }
            }
        }
        Ok(dqkv)
    }
}

impl SequenceNet for PtNet {
    type Trace = Trace;

    /// Per-step rewards `[B·T]` (read at the state tokens) of `segments` segments of `steps`
    /// `[s, a]` rows each (`sa`, segment-major, timesteps 1..=T); with `dropout` the training
    /// pass.
    fn forward(
        &self,
        sa: &[f32],
        segments: usize,
        steps: usize,
        mut dropout: Option<(f32, &mut Rng)>,
    ) -> Result<(Vec<f32>, Trace)> {
        let (o, a, d) = (self.dims.obs, self.dims.act, self.dims.width);
        let n = segments * steps;
        let p = &self.params;
        let obs: Vec<f32> = sa
            .chunks_exact(o + a)
            .flat_map(|r| r[..o].to_vec())
            .collect();
        let act: Vec<f32> = sa
            .chunks_exact(o + a)
            .flat_map(|r| r[o..].to_vec())
            .collect();
        let es = dense(&obs, &p[0], &p[1], n, o, d)?;
        let ea = dense(&act, &p[2], &p[3], n, a, d)?;
        let mut tokens = vec![0f32; 2 * n * d];
        for row in 0..n {
            let t = row % steps + 1;
            let time = &p[4][t * d..(t + 1) * d];
            for j in 0..d {
                tokens[2 * row * d + j] = ea[row * d + j] + time[j];
                tokens[(2 * row + 1) * d + j] = es[row * d + j] + time[j];
            }
        }
        let (mut h, ln_in) = layer_norm(&tokens, &p[5], &p[6], d);
        let embd_mask = drop(&mut h, &mut dropout);
        let mut trace = Trace {
            segments,
            steps,
            sa: sa.to_vec(),
            ln_in,
            embd_mask,
            ..Trace::default()
        };
        for l in 0..self.dims.layers {
            let cache = self.block_forward(&mut h, PRE + BLOCK * l, segments, &mut dropout)?;
            trace.blocks.push(cache);
        }
        let f = self.dims.last();
        let (hf, ln_f) = layer_norm(&h, &p[f], &p[f + 1], d);
        trace.ln_f = ln_f;
        let states: Vec<f32> = (0..n)
            .flat_map(|row| hf[(2 * row + 1) * d..(2 * row + 2) * d].to_vec())
            .collect();
        let hh = self.dims.head_hidden;
        let hidden: Vec<f32> = dense(&states, &p[f + 2], &p[f + 3], n, d, hh)?
            .into_iter()
            .map(relu)
            .collect();
        let r = dense(&hidden, &p[f + 4], &p[f + 5], n, hh, 1)?;
        (trace.states, trace.hidden) = (states, hidden);
        Ok((r, trace))
    }

    /// The gradient of `Σ dr·r` with respect to every tensor, from the trace of the forward
    /// pass that gave `r`.
    fn backward(&self, trace: &Trace, dr: &[f32]) -> Result<Vec<Vec<f32>>> {
        let (o, a, d, hh) = (
            self.dims.obs,
            self.dims.act,
            self.dims.width,
            self.dims.head_hidden,
        );
        let (n, steps) = (trace.segments * trace.steps, trace.steps);
        let p = &self.params;
        let mut g: Vec<Vec<f32>> = p.iter().map(|t| vec![0.0; t.len()]).collect();
        let f = self.dims.last();
        // the head
        let (gw, rest) = g.split_at_mut(f + 5);
        let mut dhidden = dense_back(
            &trace.hidden,
            &p[f + 4],
            dr,
            (n, hh, 1),
            (&mut gw[f + 4], &mut rest[0]),
        )?;
        dhidden
            .iter_mut()
            .zip(&trace.hidden)
            .for_each(|(dv, v)| *dv = if *v > 0.0 { *dv } else { 0.0 });
        let (gw, rest) = g.split_at_mut(f + 3);
        let dstates = dense_back(
            &trace.states,
            &p[f + 2],
            &dhidden,
            (n, d, hh),
            (&mut gw[f + 2], &mut rest[0]),
        )?;
        let mut dhf = vec![0f32; 2 * n * d];
        for row in 0..n {
            dhf[(2 * row + 1) * d..(2 * row + 2) * d]
                .copy_from_slice(&dstates[row * d..(row + 1) * d]);
        }
        let (gw, rest) = g.split_at_mut(f + 1);
        let mut dh = layer_norm_back(&trace.ln_f, &p[f], &dhf, d, (&mut gw[f], &mut rest[0]));
        for l in (0..self.dims.layers).rev() {
            dh = self.block_backward(
                &trace.blocks[l],
                PRE + BLOCK * l,
                trace.segments,
                dh,
                &mut g,
            )?;
        }
        undrop(&mut dh, &trace.embd_mask);
        let (gw, rest) = g.split_at_mut(6);
        let dtokens = layer_norm_back(&trace.ln_in, &p[5], &dh, d, (&mut gw[5], &mut rest[0]));
        let (mut des, mut dea) = (vec![0f32; n * d], vec![0f32; n * d]);
        for row in 0..n {
            let t = row % steps + 1;
            for j in 0..d {
                let (da, ds) = (dtokens[2 * row * d + j], dtokens[(2 * row + 1) * d + j]);
                dea[row * d + j] = da;
                des[row * d + j] = ds;
                g[4][t * d + j] += da + ds;
            }
        }
        let obs: Vec<f32> = trace
            .sa
            .chunks_exact(o + a)
            .flat_map(|r| r[..o].to_vec())
            .collect();
        let act: Vec<f32> = trace
            .sa
            .chunks_exact(o + a)
            .flat_map(|r| r[o..].to_vec())
            .collect();
        let (gw, rest) = g.split_at_mut(1);
        dense_back(&obs, &p[0], &des, (n, o, d), (&mut gw[0], &mut rest[0]))?;
        let (gw, rest) = g.split_at_mut(3);
        dense_back(&act, &p[2], &dea, (n, a, d), (&mut gw[2], &mut rest[0]))?;
        Ok(g)
    }

    fn params(&self) -> &[Vec<f32>] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut Vec<Vec<f32>> {
        &mut self.params
    }

    fn shapes(&self) -> Vec<Vec<usize>> {
        self.dims.shapes()
    }
}
