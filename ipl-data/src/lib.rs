//! Data for inverse preference learning: the feedback dataset D_p (segment pairs with labels),
//! the unlabelled transition dataset D_o, their `.npz` format, and the seeded sampler that turns
//! them into one [`ipl_core::Batch`] per update step.
//!
//! Every loader validates shapes, ranges and finiteness up front and returns an
//! [`ipl_core::IplError`] that names the file, the field and the expected shape, so that bad
//! data fails before training starts rather than as a NaN thousands of steps later.
#![warn(missing_docs)]

pub mod npz;
pub mod preference;
pub mod sampler;
pub mod transitions;

pub use npz::{read_preferences_npz, write_preferences_npz, PREFERENCE_KEYS};
pub use preference::{LabelCounts, PreferenceDataset, ACTION_CLIP};
pub use sampler::{Sampler, SamplerConfig};
pub use transitions::{Episode, TransitionDataset};
