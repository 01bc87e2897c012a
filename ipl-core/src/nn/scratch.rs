//! Reused host buffers for the fused network op.
//!
//! One update asks for the same buffer sizes every time; fresh allocations of that size would
//! be zero-filled and page-faulted in again at each update. A buffer from here holds whatever
//! its last user left: every caller overwrites all of it before reading (bias rows, a tensor
//! copy, a non-accumulating matmul), so results do not depend on the stale values.

use std::cell::RefCell;
use std::ops::{Deref, DerefMut};

/// Buffers kept per thread at most (an update of the largest preset holds about 60 at once).
const KEEP: usize = 256;

thread_local! {
    static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// A buffer of `len` values with unspecified (but initialised) contents, returned to this
/// thread's pool when dropped.
#[derive(Debug)]
pub(super) struct Scratch(Vec<f32>);

impl Scratch {
    /// A buffer of exactly `len` values that the caller will overwrite completely.
    pub(super) fn overwritten(len: usize) -> Self {
        let reused = POOL
            .try_with(|p| {
                let mut p = p.borrow_mut();
                let i = p.iter().position(|v| v.len() == len)?;
                Some(p.swap_remove(i))
            })
            .ok()
            .flatten();
        Self(reused.unwrap_or_else(|| vec![0.0; len]))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        // During thread teardown the pool may be gone; the buffer is then simply freed.
        let _ = POOL.try_with(|p| {
            let mut p = p.borrow_mut();
            if p.len() < KEEP {
                p.push(v);
            }
        });
    }
}

impl Deref for Scratch {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}
