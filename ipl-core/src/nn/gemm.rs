//! ipl's matmul kernel: `gemm` 0.19, single-threaded.
//!
//! dfdx 0.13 multiplies with `gemm` 0.15, whose f32 kernels stop at AVX2; the update spends most
//! of its time in `[N, 256] × [256, 256]` products (docs/performance.md). `gemm` 0.19 is pure
//! Rust and picks AVX-512 micro-kernels at run time, so the default build still needs nothing
//! but cargo.

use crate::error::{IplError, Result};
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
