//! Data for inverse preference learning: the feedback dataset D_p (segment pairs with labels),
//! the unlabelled transition dataset D_o, the formats researchers already have them in, and
//! the seeded sampler that turns them into one [`ipl_core::Batch`] per update step.
//!
//! Formats, all read natively (no Python at run time):
//! * the project's own `.npz` files for preference pairs, K-way rankings and transitions
//!   ([`npz`]);
//! * Preference Transformer and Uni-RLHF human label pickles, joined with the replay data into
//!   segment pairs ([`labels`], [`pickle`], [`qlearning`]);
//! * with the `hdf5` feature: D4RL, robomimic and Minari HDF5 (module `h5`).
//!
//! Every loader validates shapes, ranges and finiteness up front and returns an
//! [`ipl_core::IplError`] that names the file, the field (dataset path inside the file), the
//! row or entry, and what was expected, so that bad data fails before training starts rather
//! than as a NaN thousands of steps later.
#![warn(missing_docs)]

pub mod formats;
#[cfg(feature = "hdf5")]
pub mod h5;
pub mod labels;
pub mod npz;
pub mod pickle;
pub mod preference;
pub mod qlearning;
pub mod ranking;
pub mod sampler;
pub mod transitions;

pub use formats::{
    convert, detect_format, inspect, inspect_with, ConvertOptions, DataFormat, Inspection,
};
#[cfg(feature = "hdf5")]
pub use h5::d4rl::{
    read_d4rl_episodes, read_d4rl_qlearning, summarize_d4rl, D4rlArrays, D4rlEpisodeView,
    D4rlOptions, D4rlSummary, EpisodeEnd, EpisodeSplit,
};
#[cfg(feature = "hdf5")]
pub use h5::minari::{minari_data_file, minari_datasets_root, read_minari, MinariDataset};
#[cfg(feature = "hdf5")]
pub use h5::robomimic::{
    read_robomimic, read_robomimic_demos, read_robomimic_qlearning, summarize_robomimic,
    RobomimicDemo, RobomimicOptions, RobomimicSummary, RobomimicView, ROBOMIMIC_OBS_KEYS,
};
pub use labels::{
    locate_labels, read_human_labels, HumanLabels, JoinOptions, LabelFiles, LabelLayout,
    LocatedLabels, PT_CLIP_ACTION, PT_DEFAULT_SEGMENT_LEN,
};
pub use npz::{
    npz_keys, read_preferences_npz, read_rankings_npz, read_transitions_npz, write_preferences_npz,
    write_rankings_npz, write_transitions_npz, PREFERENCE_KEYS, RANKING_KEYS, TRANSITION_KEYS,
};
pub use pickle::read_int_pickle;
pub use preference::{LabelCounts, PreferenceDataset, ACTION_CLIP};
pub use qlearning::QLearningView;
pub use ranking::RankingDataset;
pub use sampler::{Feedback, PreferenceStreamState, Sampler, SamplerConfig, SamplerState};
pub use transitions::{Episode, TransitionDataset};
