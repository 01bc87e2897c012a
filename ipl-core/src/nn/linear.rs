//! The ensemble affine layer `y = x·W + b` as one taped operation on ipl's own matmul kernel.
//!
//! dfdx 0.13 multiplies with `gemm` 0.15, whose f32 kernels stop at AVX2; the update spends most
//! of its time in `[N, 256] × [256, 256]` products (docs/performance.md). This layer calls
//! `gemm` 0.19 (pure Rust, AVX-512 micro-kernels chosen at run time, so the default build still
//! needs nothing but cargo) and fuses the bias: the forward writes `b` into the output and
//! accumulates `x·W` onto it, the backward is three kernels (`∂x += g·Wᵀ`, `∂W += xᵀ·g`,
//! `∂b += Σ_rows g`) with no broadcast tensor in between.

use super::tensor::{Cpu, T3};
use crate::error::{IplError, Result};
use dfdx::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Multiply-adds ×2 done by [`sgemm`] since the process started (a profiling counter: benches
/// read it to report FLOPs per update).
static MATMUL_FLOPS: AtomicU64 = AtomicU64::new(0);

/// Floating-point operations (2 per multiply-add) done by ipl's matmul kernel so far in this
/// process; the difference around one update is that update's matmul FLOPs.
pub fn matmul_flops() -> u64 {
    MATMUL_FLOPS.load(Ordering::Relaxed)
}

/// A row-major matrix view for [`sgemm`]: element `(i, j)` sits at `i·row + j·col`.
#[derive(Debug, Clone, Copy)]
pub struct MatRef<'a> {
    /// The values.
    pub data: &'a [f32],
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Stride between rows.
    pub row: usize,
    /// Stride between columns.
    pub col: usize,
}

impl<'a> MatRef<'a> {
    /// A contiguous row-major `rows × cols` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row: cols,
            col: 1,
        }
    }

    /// The transpose (a view: no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row: self.col,
            col: self.row,
            ..self
        }
    }

    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row + (self.cols - 1) * self.col < self.data.len()
    }
}

/// `c ← a·b` (or `c ← c + a·b` with `accumulate`), `c` contiguous row-major `[a.rows, b.cols]`,
/// single-threaded (one process per core is the sweep's unit of parallelism).
pub fn sgemm(c: &mut [f32], a: MatRef, b: MatRef, accumulate: bool) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if b.rows != k || c.len() != m * n || !a.fits() || !b.fits() {
        return Err(IplError::shape(
            "matmul operands",
            format!("[m, k] × [k, n] into m·n values within their buffers, got a {m}×{k}"),
            (b.rows, b.cols, c.len()),
        ));
    }
    MATMUL_FLOPS.fetch_add(2 * (m * k * n) as u64, Ordering::Relaxed);
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return Ok(());
    }
    // SAFETY: `fits` checked that every (i, j) both views address lies inside their slices, and
    // `c` holds exactly m·n contiguous values; gemm reads and writes nothing else.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col as isize,
            a.row as isize,
            b.data.as_ptr(),
            b.col as isize,
            b.row as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    Ok(())
}

/// `y[e] = x[e]·w[e] + b[e]` for every member `e`: `x: [E, B, K]`, `w: [E, K, N]`,
/// `b: [E, 1, N]` → `[E, B, N]`, recorded on the merged tape of the three.
pub fn linear<T: Tape<f32, Cpu>>(x: T3<T>, w: T3<T>, b: T3<T>) -> Result<T3<T>> {
    let (e, rows, k) = *x.shape();
    let n = w.shape().2;
    if *w.shape() != (e, k, n) || *b.shape() != (e, 1, n) {
        return Err(IplError::shape(
            "linear layer",
            format!("x [{e}, {rows}, {k}], W [{e}, {k}, N], b [{e}, 1, N]"),
            (*w.shape(), *b.shape()),
        ));
    }
    // A broadcast input (one observation batch shared by every critic) keeps its gradient in
    // its own strided layout; make it dense first (a no-op, with no copy, when it already is).
    let dense = |t: T3<T>| t.try_contiguous().map_err(super::tensor::backend_err);
    let (x, w, b) = (dense(x)?, dense(w)?, dense(b)?);
    let (x, x_tape) = x.split_tape();
    let (w, w_tape) = w.split_tape();
    let (b, b_tape) = b.split_tape();
    let mut tape = x_tape.merge(w_tape).merge(b_tape);
    let dev = x.device().clone();
    let (xv, wv, bv) = (host(&x), host(&w), host(&b));
    let mut out = Vec::with_capacity(e * rows * n);
    for member in 0..e {
        let bias = &bv[member * n..(member + 1) * n];
        for _ in 0..rows {
            out.extend_from_slice(bias);
        }
    }
    for member in 0..e {
        sgemm(
            &mut out[member * rows * n..(member + 1) * rows * n],
            MatRef::new(&xv[member * rows * k..(member + 1) * rows * k], rows, k),
            MatRef::new(&wv[member * k * n..(member + 1) * k * n], k, n),
            true,
        )?;
    }
    let y = dev
        .try_tensor_from_vec(out, (e, rows, n))
        .map_err(super::tensor::backend_err)?;
    if T::OWNS_TAPE {
        let (xg, wg, bg, yg) = (x.ghost(), w.ghost(), b.ghost(), y.ghost());
        let dims = (e, rows, k, n);
        tape.add_backward_op(move |grads| {
            // The output's gradient is taken out and put back, not copied.
            let gy = std::mem::take(&mut **grads.get_or_alloc_mut(&yg)?);
            input_grad(grads.get_or_alloc_mut(&xg)?, &gy, &wv, dims)?;
            weight_grad(grads.get_or_alloc_mut(&wg)?, &gy, &xv, dims)?;
            bias_grad(grads.get_or_alloc_mut(&bg)?, &gy, dims);
            **grads.get_or_alloc_mut(&yg)? = gy;
            Ok(())
        });
    }
    Ok(y.put_tape(tape))
}

/// The values of a dense tensor, by one memcpy (`as_vec` walks the strided index per element,
/// which costs as much as a quarter of an update).
fn host<T>(t: &Tensor<(usize, usize, usize), f32, Cpu, T>) -> Vec<f32> {
    let mut v = vec![0.0; t.shape().num_elements()];
    t.copy_into(&mut v);
    v
}

/// `[E, B, K, N]` of one layer call.
type Dims = (usize, usize, usize, usize);

// The shapes were checked in the forward; a mismatch in these would be a bug in this file.
fn kernel(c: &mut [f32], a: MatRef, b: MatRef) -> CpuResult {
    sgemm(c, a, b, true).map_err(|_| CpuError::WrongNumElements)
}

/// `∂x[e] += g[e]·W[e]ᵀ`.
fn input_grad(gx: &mut [f32], gy: &[f32], wv: &[f32], (e, rows, k, n): Dims) -> CpuResult {
    for m in 0..e {
        let g = MatRef::new(&gy[m * rows * n..(m + 1) * rows * n], rows, n);
        let w = MatRef::new(&wv[m * k * n..(m + 1) * k * n], k, n);
        kernel(&mut gx[m * rows * k..(m + 1) * rows * k], g, w.t())?;
    }
    Ok(())
}

/// `∂W[e] += x[e]ᵀ·g[e]`.
fn weight_grad(gw: &mut [f32], gy: &[f32], xv: &[f32], (e, rows, k, n): Dims) -> CpuResult {
    for m in 0..e {
        let g = MatRef::new(&gy[m * rows * n..(m + 1) * rows * n], rows, n);
        let x = MatRef::new(&xv[m * rows * k..(m + 1) * rows * k], rows, k);
        kernel(&mut gw[m * k * n..(m + 1) * k * n], x.t(), g)?;
    }
    Ok(())
}

/// `∂b[e] += Σ_rows g[e]`, summed in f64 in row order (deterministic). A bias whose gradient
/// is zero in exact arithmetic (a reward net's output bias under Bradley-Terry, which cancels
/// between the two segments) must get a gradient near zero, not f32 rounding noise: Adam
/// normalises any gradient to a full learning-rate step.
fn bias_grad(gb: &mut [f32], gy: &[f32], (e, rows, _, n): Dims) {
    let mut sums = vec![0.0f64; n];
    for m in 0..e {
        sums.fill(0.0);
        for row in gy[m * rows * n..(m + 1) * rows * n].chunks_exact(n) {
            for (s, g) in sums.iter_mut().zip(row) {
                *s += f64::from(*g);
            }
        }
        for (b, s) in gb[m * n..(m + 1) * n].iter_mut().zip(&sums) {
            *b += *s as f32;
        }
    }
}

type CpuResult = std::result::Result<(), CpuError>;
