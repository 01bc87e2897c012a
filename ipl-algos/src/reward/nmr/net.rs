//! The LSTM reward network of NMR (docs/nmr_pt_spec.md §1), forward and backward through time
//! by hand on ipl's matmul kernel: an MLP embedding of `[s, a]`, an LSTM over the segment, and
//! an MLP head on `[x_t, h_t]` giving one reward per step.
//!
//! Layout of every dense layer: `y = x·W + b`, `W` row-major `[in, out]`. The LSTM has an input
//! kernel `W_x [E, 4H]` without bias and a recurrent kernel `W_h [H, 4H]` with bias `b_h [4H]`,
//! the gates in the order i, f, g, o (flax's `LSTMCell`):
//! `z = x·W_x + h·W_h + b_h`, `c' = σ(z_f)⊙c + σ(z_i)⊙tanh(z_g)`, `h' = σ(z_o)⊙tanh(c')`,
//! carry `(c, h)` zero at the segment's first step.

use super::super::sequence::{dense, dropout_mask, lecun_normal, relu};
use super::super::sequence_model::SequenceNet;
use ipl_core::nn::{orthogonal, sgemm, MatRef, Rng};
use ipl_core::Result;

/// `(in, out)` of a chain of dense layers.
type Shapes = Vec<(usize, usize)>;

/// One dense layer's record: its input, its ReLU output before dropout, the dropout scales.
type LayerRecord = (Vec<f32>, Vec<f32>, Option<Vec<f32>>);

/// The widths of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Dims {
    /// `obs_dim + act_dim`.
    pub input: usize,
    /// The embedding MLP's widths (each layer ReLU); the last is the LSTM's input width `E`.
    pub embed: Vec<usize>,
    /// The LSTM's width `H`.
    pub hidden: usize,
    /// The head's hidden widths (ReLU) on `[x_t, h_t]`, then one linear output.
    pub head: Vec<usize>,
}

impl Dims {
    fn embed_out(&self) -> usize {
        *self.embed.last().unwrap_or(&self.input)
    }

    /// `(in, out)` of every dense layer: the embedding's, then the head's.
    fn dense(&self) -> (Shapes, Shapes) {
        let chain = |first: usize, widths: &[usize]| -> Shapes {
            let mut dims = Vec::new();
            let mut i = first;
            for &o in widths {
                dims.push((i, o));
                i = o;
            }
            dims
        };
        let embed = chain(self.input, &self.embed);
        let mut head = chain(self.embed_out() + self.hidden, &self.head);
        let last = head.last().map_or(self.embed_out() + self.hidden, |d| d.1);
        head.push((last, 1));
        (embed, head)
    }

    /// The shape of every parameter tensor, in checkpoint order: the embedding's `W, b` pairs,
    /// `W_x, W_h, b_h`, the head's `W, b` pairs (the output bias last).
    pub fn shapes(&self) -> Vec<Vec<usize>> {
        let (embed, head) = self.dense();
        let (e, h) = (self.embed_out(), self.hidden);
        let mut s = Vec::new();
        for (i, o) in embed {
            s.extend([vec![i, o], vec![o]]);
        }
        s.extend([vec![e, 4 * h], vec![h, 4 * h], vec![4 * h]]);
        for (i, o) in head {
            s.extend([vec![i, o], vec![o]]);
        }
        s
    }
}

/// The network's parameters, one `Vec` per tensor of [`Dims::shapes`].
#[derive(Debug, Clone)]
pub struct LstmNet {
    /// Its widths.
    pub dims: Dims,
    /// The tensors, row-major.
    pub params: Vec<Vec<f32>>,
}

/// What the forward pass keeps for the backward pass.
#[derive(Debug, Default)]
pub struct Trace {
    /// Every dense layer's input and its ReLU output before dropout, and the dropout scale
    /// mask (`None`: none), embedding then head (the output layer has no ReLU).
    layers: Vec<LayerRecord>,
    /// Gates i, f, g, o after their nonlinearities, `[T, B, 4H]` time-major.
    gates: Vec<f32>,
    /// Cell states `[T, B, H]` and `tanh` of them.
    cells: Vec<f32>,
    tanh_cells: Vec<f32>,
    /// Hidden states `[T, B, H]`.
    pub(crate) hiddens: Vec<f32>,
    segments: usize,
    steps: usize,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl LstmNet {
    /// Initialised as flax does: dense and input kernels `lecun_normal`, each gate's recurrent
    /// kernel orthogonal, every bias zero.
    pub fn new(dims: Dims, rng: &mut Rng) -> Self {
        let shapes = dims.shapes();
        let h = dims.hidden;
        let lstm_at = 2 * dims.embed.len();
        let params = shapes
            .iter()
            .enumerate()
            .map(|(k, s)| match (k, s.as_slice()) {
                (k, &[rows, cols]) if k == lstm_at + 1 => {
                    // one orthogonal [H, H] block per gate, side by side in [H, 4H]
                    let blocks: Vec<Vec<f32>> = (0..4).map(|_| orthogonal(h, h, rng)).collect();
                    (0..rows * cols)
                        .map(|idx| blocks[(idx % cols) / h][(idx / cols) * h + (idx % cols) % h])
                        .collect()
                }
                (_, &[rows, cols]) => lecun_normal(rows, rows * cols, rng),
                (_, s) => vec![0.0; s.iter().product()],
            })
            .collect();
        Self { dims, params }
    }

    /// Dense layer `k` (its `W` and `b` are tensors `k`, `k + 1`) on `input`, then ReLU and
    /// dropout when `hidden`; records its input and activation in `trace`.
    #[allow(clippy::too_many_arguments)]
    fn layer(
        &self,
        trace: &mut Trace,
        dropout: &mut Option<(f32, &mut Rng)>,
        input: Vec<f32>,
        k: usize,
        (i, o): (usize, usize),
        hidden: bool,
    ) -> Result<Vec<f32>> {
        let n = input.len() / i;
        let y = dense(&input, &self.params[k], &self.params[k + 1], n, i, o)?;
        if !hidden {
            trace.layers.push((input, y.clone(), None));
            return Ok(y);
        }
        let a: Vec<f32> = y.into_iter().map(relu).collect();
        let mask = dropout
            .as_mut()
            .map(|(p, rng)| dropout_mask(a.len(), *p, rng));
        let out = match &mask {
            Some(m) => a.iter().zip(m).map(|(v, m)| v * m).collect(),
            None => a.clone(),
        };
        trace.layers.push((input, a, mask));
        Ok(out)
    }

    /// The backward pass of dense layer `k`, trace entry `l`, from the gradient `dy` of its
    /// output (after dropout): adds to the gradients of `W` and `b`, returns that of its input.
    fn layer_back(
        &self,
        trace: &Trace,
        grads: &mut [Vec<f32>],
        (l, k): (usize, usize),
        (i, o): (usize, usize),
        dy: Vec<f32>,
    ) -> Result<Vec<f32>> {
        let (input, a, mask) = &trace.layers[l];
        let n = input.len() / i;
        // through dropout and ReLU (the output layer has neither)
        let dz: Vec<f32> = if l + 1 == trace.layers.len() {
            dy
        } else {
            dy.iter()
                .zip(a)
                .enumerate()
                .map(|(idx, (d, a))| match *a > 0.0 {
                    true => d * mask.as_ref().map_or(1.0, |m| m[idx]),
                    false => 0.0,
                })
                .collect()
        };
        sgemm(
            &mut grads[k],
            MatRef::new(input, n, i).t(),
            MatRef::new(&dz, n, o),
            false,
        )?;
        for row in dz.chunks_exact(o) {
            grads[k + 1].iter_mut().zip(row).for_each(|(g, d)| *g += d);
        }
        let mut dx = vec![0f32; n * i];
        sgemm(
            &mut dx,
            MatRef::new(&dz, n, o),
            MatRef::new(&self.params[k], i, o).t(),
            false,
        )?;
        Ok(dx)
    }

    /// The LSTM over the embedded rows `x` (`[B·T, E]`, segment-major): hidden states
    /// `[T, B, H]`, time-major; the gates and cells go to `trace`.
    fn lstm_forward(
        &self,
        x: &[f32],
        segments: usize,
        steps: usize,
        trace: &mut Trace,
    ) -> Result<Vec<f32>> {
        let (e, h, b) = (self.dims.embed_out(), self.dims.hidden, segments);
        let k = 2 * self.dims.embed.len();
        let (wx, wh, bh) = (&self.params[k], &self.params[k + 1], &self.params[k + 2]);
        // x·W_x for every row at once, then regrouped time-major
        let mut xw = vec![0f32; b * steps * 4 * h];
        sgemm(
            &mut xw,
            MatRef::new(x, b * steps, e),
            MatRef::new(wx, e, 4 * h),
            false,
        )?;
        trace.gates = vec![0f32; steps * b * 4 * h];
        trace.cells = vec![0f32; steps * b * h];
        trace.tanh_cells = vec![0f32; steps * b * h];
        trace.hiddens = vec![0f32; steps * b * h];
        let (mut c, mut hid) = (vec![0f32; b * h], vec![0f32; b * h]);
        let mut z = vec![0f32; b * 4 * h];
        for t in 0..steps {
            sgemm(
                &mut z,
                MatRef::new(&hid, b, h),
                MatRef::new(wh, h, 4 * h),
                false,
            )?;
            for s in 0..b {
                let zr = &mut z[s * 4 * h..(s + 1) * 4 * h];
                let xr = &xw[(s * steps + t) * 4 * h..(s * steps + t + 1) * 4 * h];
                let g = &mut trace.gates[(t * b + s) * 4 * h..(t * b + s + 1) * 4 * h];
                for j in 0..4 * h {
                    let pre = zr[j] + xr[j] + bh[j];
                    g[j] = if (2 * h..3 * h).contains(&j) {
                        pre.tanh()
                    } else {
                        sigmoid(pre)
                    };
                }
                for j in 0..h {
                    let (i, f, gg, o) = (g[j], g[h + j], g[2 * h + j], g[3 * h + j]);
                    let cell = f * c[s * h + j] + i * gg;
                    let tc = cell.tanh();
                    c[s * h + j] = cell;
                    hid[s * h + j] = o * tc;
                    let at = (t * b + s) * h + j;
                    trace.cells[at] = cell;
                    trace.tanh_cells[at] = tc;
                    trace.hiddens[at] = o * tc;
                }
            }
        }
        Ok(trace.hiddens.clone())
    }

    /// Back-propagation through time: fills `W_h`'s and `b_h`'s gradients (tensors `k + 1`,
    /// `k + 2`) and returns the gradient of `x·W_x`, `[B·T, 4H]` segment-major.
    fn lstm_backward(
        &self,
        trace: &Trace,
        dh_out: &[f32],
        grads: &mut [Vec<f32>],
        k: usize,
    ) -> Result<Vec<f32>> {
        let (b, steps, h) = (trace.segments, trace.steps, self.dims.hidden);
        let wh = &self.params[k + 1];
        let mut dxw = vec![0f32; b * steps * 4 * h];
        let (mut dh_next, mut dc_next) = (vec![0f32; b * h], vec![0f32; b * h]);
        let mut dz = vec![0f32; b * 4 * h];
        let zeros = vec![0f32; b * h];
        for t in (0..steps).rev() {
            let c_prev = match t {
                0 => &zeros[..],
                _ => &trace.cells[(t - 1) * b * h..t * b * h],
            };
            for s in 0..b {
                let g = &trace.gates[(t * b + s) * 4 * h..(t * b + s + 1) * 4 * h];
                for j in 0..h {
                    let at = (t * b + s) * h + j;
                    let (i, f, gg, o) = (g[j], g[h + j], g[2 * h + j], g[3 * h + j]);
                    let tc = trace.tanh_cells[at];
                    let dh = dh_out[at] + dh_next[s * h + j];
                    let dc = dh * o * (1.0 - tc * tc) + dc_next[s * h + j];
                    let z = &mut dz[s * 4 * h..(s + 1) * 4 * h];
                    z[j] = dc * gg * i * (1.0 - i);
                    z[h + j] = dc * c_prev[s * h + j] * f * (1.0 - f);
                    z[2 * h + j] = dc * i * (1.0 - gg * gg);
                    z[3 * h + j] = dh * tc * o * (1.0 - o);
                    dc_next[s * h + j] = dc * f;
                }
                dxw[(s * steps + t) * 4 * h..(s * steps + t + 1) * 4 * h]
                    .copy_from_slice(&dz[s * 4 * h..(s + 1) * 4 * h]);
            }
            let h_prev = match t {
                0 => &zeros[..],
                _ => &trace.hiddens[(t - 1) * b * h..t * b * h],
            };
            sgemm(
                &mut grads[k + 1],
                MatRef::new(h_prev, b, h).t(),
                MatRef::new(&dz, b, 4 * h),
                true,
            )?;
            for row in dz.chunks_exact(4 * h) {
                grads[k + 2].iter_mut().zip(row).for_each(|(g, d)| *g += d);
            }
            sgemm(
                &mut dh_next,
                MatRef::new(&dz, b, 4 * h),
                MatRef::new(wh, h, 4 * h).t(),
                false,
            )?;
        }
        Ok(dxw)
    }
}

impl SequenceNet for LstmNet {
    type Trace = Trace;

    /// Per-step rewards `[B·T]` of `segments` segments of `steps` rows each (`x`: `[B·T, input]`,
    /// segment-major); with `dropout` (rate, rng) the training pass. Returns the trace for
    /// the backward pass.
    fn forward(
        &self,
        x: &[f32],
        segments: usize,
        steps: usize,
        mut dropout: Option<(f32, &mut Rng)>,
    ) -> Result<(Vec<f32>, Trace)> {
        let n = segments * steps;
        let (embed, head) = self.dims.dense();
        let mut trace = Trace {
            segments,
            steps,
            ..Trace::default()
        };
        let mut v = x.to_vec();
        for (l, d) in embed.iter().enumerate() {
            v = self.layer(&mut trace, &mut dropout, v, 2 * l, *d, true)?;
        }
        let hs = self.lstm_forward(&v, segments, steps, &mut trace)?;
        let (e, h) = (self.dims.embed_out(), self.dims.hidden);
        let mut y: Vec<f32> = Vec::with_capacity(n * (e + h));
        for row in 0..n {
            let (b, t) = (row / steps, row % steps);
            y.extend_from_slice(&v[row * e..(row + 1) * e]);
            let at = (t * segments + b) * h;
            y.extend_from_slice(&hs[at..at + h]);
        }
        let base = 2 * embed.len() + 3;
        let last = head.len() - 1;
        for (l, d) in head.iter().enumerate() {
            y = self.layer(&mut trace, &mut dropout, y, base + 2 * l, *d, l != last)?;
        }
        Ok((y, trace))
    }

    /// The gradient of `Σ dr·r` with respect to every parameter tensor, from the trace of the
    /// forward pass that gave `r`.
    fn backward(&self, trace: &Trace, dr: &[f32]) -> Result<Vec<Vec<f32>>> {
        let (embed, head) = self.dims.dense();
        let (b, steps) = (trace.segments, trace.steps);
        let n = b * steps;
        let mut grads: Vec<Vec<f32>> = self.params.iter().map(|p| vec![0.0; p.len()]).collect();
        let base = 2 * embed.len() + 3;
        let mut dy = dr.to_vec();
        for (l, d) in head.iter().enumerate().rev() {
            dy = self.layer_back(trace, &mut grads, (embed.len() + l, base + 2 * l), *d, dy)?;
        }
        // dy: [N, E + H], the gradient of [x_t, h_t]
        let (e, h) = (self.dims.embed_out(), self.dims.hidden);
        let mut dx = vec![0f32; n * e];
        let mut dh_out = vec![0f32; steps * b * h];
        for row in 0..n {
            let (s, t) = (row / steps, row % steps);
            dx[row * e..(row + 1) * e].copy_from_slice(&dy[row * (e + h)..row * (e + h) + e]);
            let at = (t * b + s) * h;
            dh_out[at..at + h].copy_from_slice(&dy[row * (e + h) + e..(row + 1) * (e + h)]);
        }
        let k = 2 * embed.len();
        let x_in = match embed.len() {
            0 => None,
            l => Some(&trace.layers[l - 1]),
        };
        // the LSTM's input: the last embedding layer's output after dropout
        let x_lstm: Vec<f32> = match x_in {
            Some((_, a, Some(m))) => a.iter().zip(m).map(|(a, m)| a * m).collect(),
            Some((_, a, None)) => a.clone(),
            None => Vec::new(),
        };
        let dxw = self.lstm_backward(trace, &dh_out, &mut grads, k)?;
        sgemm(
            &mut grads[k],
            MatRef::new(&x_lstm, n, e).t(),
            MatRef::new(&dxw, n, 4 * h),
            false,
        )?;
        sgemm(
            &mut dx,
            MatRef::new(&dxw, n, 4 * h),
            MatRef::new(&self.params[k], e, 4 * h).t(),
            true,
        )?;
        let mut dy = dx;
        for (l, d) in embed.iter().enumerate().rev() {
            dy = self.layer_back(trace, &mut grads, (l, 2 * l), *d, dy)?;
        }
        Ok(grads)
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
