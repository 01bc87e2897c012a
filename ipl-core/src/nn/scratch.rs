//! Reused host buffers for the fused network op.
//!
//! One update asks for the same buffer sizes every time; fresh allocations of that size would
//! be zero-filled and page-faulted in again at each update. A buffer from here holds whatever
//! its last user left: every caller overwrites all of it before reading (bias rows, a tensor
//! copy, a non-accumulating matmul), so results do not depend on the stale values.
//!
//! The pool is bounded in bytes and forgets its oldest buffers first: calls whose sizes change
//! (evaluation, where the number of live episodes shrinks) must not grow it without end. (dfdx's
//! own allocation cache has no such bound; turned on, it kept every buffer a tensor built from a
//! host vector ever held and ran a 50 000-update run out of 24 GiB.)

use std::cell::RefCell;
use std::ops::{Deref, DerefMut};

/// Values kept per thread at most (64 MiB of f32, twice what one update of the largest preset
/// holds at once).
pub(super) const KEEP_VALUES: usize = 16 << 20;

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
            let mut held: usize = p.iter().map(Vec::len).sum();
            while !p.is_empty() && held + v.len() > KEEP_VALUES {
                held -= p.remove(0).len();
            }
            if held + v.len() <= KEEP_VALUES {
                p.push(v);
            }
        });
    }
}

/// Values this thread's pool holds now.
#[cfg(test)]
pub(super) fn pooled_values() -> usize {
    POOL.with(|p| p.borrow().iter().map(Vec::len).sum())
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
