//! Tensor aliases and host ↔ tensor conversions used across the crates.

use crate::error::{IplError, Result};
pub use dfdx::prelude::{Axis, Cpu, Gradients, NoneTape, OwnedTape, Tensor};
use dfdx::prelude::{TensorFrom, ZerosTensor};

/// The tape type that records operations for back-propagation.
pub type GradTape = OwnedTape<f32, Cpu>;
/// A scalar tensor.
pub type T0<T = NoneTape> = Tensor<(), f32, Cpu, T>;
/// A runtime-sized rank-1 tensor.
pub type T1<T = NoneTape> = Tensor<(usize,), f32, Cpu, T>;
/// A runtime-sized rank-2 tensor.
pub type T2<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
/// A runtime-sized rank-3 tensor (ensemble-leading: `[E, B, ·]`); also the layout of every
/// parameter (weights `[E, in, out]`, biases `[E, 1, out]`).
pub type T3<T = NoneTape> = Tensor<(usize, usize, usize), f32, Cpu, T>;

/// Maps a backend error to [`IplError::Backend`].
pub fn backend_err(e: impl std::fmt::Debug) -> IplError {
    IplError::Backend(format!("{e:?}"))
}

/// Builds a rank-1 tensor from host values.
pub fn t1(dev: &Cpu, values: Vec<f32>) -> T1 {
    let n = values.len();
    dev.tensor((values, (n,)))
}

/// Builds a rank-2 tensor `[rows, cols]`, checking the element count.
pub fn t2(dev: &Cpu, values: Vec<f32>, rows: usize, cols: usize) -> Result<T2> {
    if values.len() != rows * cols {
        return Err(IplError::shape(
            "tensor data",
            format!("{rows}×{cols} = {} values", rows * cols),
            values.len(),
        ));
    }
    Ok(dev.tensor((values, (rows, cols))))
}

/// Builds a rank-3 tensor `[a, b, c]`, checking the element count.
pub fn t3(dev: &Cpu, values: Vec<f32>, shape: (usize, usize, usize)) -> Result<T3> {
    let (a, b, c) = shape;
    if values.len() != a * b * c {
        return Err(IplError::shape(
            "tensor data",
            format!("{a}×{b}×{c} = {} values", a * b * c),
            values.len(),
        ));
    }
    Ok(dev.tensor((values, shape)))
}

/// A zero rank-3 tensor.
pub fn zeros3(dev: &Cpu, shape: (usize, usize, usize)) -> T3 {
    dev.zeros_like(&shape)
}

/// The random generator every ipl component uses: ChaCha8, seeded, portable, serialisable.
pub type Rng = rand_chacha::ChaCha8Rng;
