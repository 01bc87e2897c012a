//! Core of ipl: batch types, the traits that let backends plug into the generic inverse
//! preference learner, and the neural-network layer (the only module that touches dfdx).
#![warn(missing_docs)]

pub mod batch;
pub mod error;
pub mod nn;

pub use batch::{Batch, PreferenceBatch, Transitions};
pub use error::{IplError, Result};
