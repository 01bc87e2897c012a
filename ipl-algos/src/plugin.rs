//! The open registries a config picks from by `name = "…"`: preference models and regularisers
//! (backends are [`crate::BackendSpec`]); [`Plugin`], the box a config holds one in, is
//! `ipl-core`'s, shared by every registry (environments and data sources too).
//!
//! A type becomes selectable from every config by implementing the math trait
//! ([`PreferenceModel`], [`Regularizer`]) and registering it with one attribute, in any crate
//! linked into the program:
//!
//! ```
//! use ipl_algos::plugin::{Plugin, RegularizerSpec};
//! use ipl_core::nn::dfdx::prelude::*;
//! use ipl_core::nn::{backend_err, GradTape, T0, T2};
//! use ipl_core::{Layout, Regularizer, Result};
//!
//! /// ψ(r) = mean |r|.
//! #[derive(Debug, serde::Serialize, serde::Deserialize)]
//! struct MeanAbs;
//!
//! impl Regularizer for MeanAbs {
//!     fn penalty(&self, rewards: T2<GradTape>, _: &Layout) -> Result<T0<GradTape>> {
//!         rewards.try_abs().and_then(|a| a.try_mean()).map_err(backend_err)
//!     }
//! }
//!
//! #[typetag::serde(name = "mean_abs")]
//! impl RegularizerSpec for MeanAbs {}
//!
//! // `[method.learner] regularizer = "mean_abs"` (or `{ name = "mean_abs" }`) now selects it
//! let r: Plugin<dyn RegularizerSpec> = serde_json::from_str(r#""mean_abs""#)?;
//! assert_eq!(r.name(), "mean_abs");
//! # Ok::<(), serde_json::Error>(())
//! ```

pub use ipl_core::plugin::{Accepts, Plugin, Registry};
use ipl_core::{BradleyTerry, LogitPenalty, PlackettLuce, PreferenceModel, Regularizer, L2};
use std::fmt;

/// A preference model selectable by name: `[method.learner] preference = "…"` (a bare name, or
/// a table `{ name = "…", … }` whose other keys are the type's fields). Registered here:
/// `bradley_terry` (the default), `plackett_luce` and `logit_l2` (Bradley-Terry with an L2
/// penalty on the segment-sum logit, `{ name = "logit_l2", weight = 0.01 }`).
#[typetag::serde(tag = "name")]
pub trait PreferenceSpec: PreferenceModel + fmt::Debug + Send + Sync {
    /// How method labels name it (`IPL-IQL (Plackett-Luce)`); by default the registered name.
    fn label(&self) -> String {
        self.typetag_name().to_string()
    }
}

/// A regulariser ψ selectable by name: `[method.learner] regularizer = "…"` (or a table).
/// Registered here: `l2`, the default.
#[typetag::serde(tag = "name")]
pub trait RegularizerSpec: Regularizer + fmt::Debug + Send + Sync {
    /// How method labels name it; by default the registered name.
    fn label(&self) -> String {
        self.typetag_name().to_string()
    }
}

#[typetag::serde(name = "bradley_terry")]
impl PreferenceSpec for BradleyTerry {}

#[typetag::serde(name = "plackett_luce")]
impl PreferenceSpec for PlackettLuce {
    fn label(&self) -> String {
        "Plackett-Luce".into()
    }
}

#[typetag::serde(name = "logit_l2")]
impl PreferenceSpec for LogitPenalty {
    fn label(&self) -> String {
        format!("logit L2 {}", self.weight)
    }
}

#[typetag::serde(name = "l2")]
impl RegularizerSpec for L2 {}

ipl_core::registry!(PreferenceSpec, "name");

ipl_core::registry!(RegularizerSpec, "name");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bare_name_and_a_table_give_the_same_registered_type() {
        let bare: Plugin<dyn PreferenceSpec> = serde_json::from_str(r#""plackett_luce""#).unwrap();
        let table: Plugin<dyn PreferenceSpec> =
            serde_json::from_str(r#"{"name": "plackett_luce"}"#).unwrap();
        assert_eq!(bare, table);
        assert_eq!(bare.name(), "plackett_luce");
        assert!(bare.as_ranking().is_some());
        let penalty: Plugin<dyn PreferenceSpec> =
            serde_json::from_str(r#"{"name": "logit_l2", "weight": 0.01}"#).unwrap();
        assert_eq!(penalty.label(), "logit L2 0.01");
        assert!(penalty.as_ranking().is_none());
        assert_ne!(bare, Plugin::of(BradleyTerry));
        let l2: Plugin<dyn RegularizerSpec> =
            serde_json::from_str(r#"{"name": "l2", "replay_weight": 0.5}"#).unwrap();
        assert_eq!(l2.clone(), l2);
        assert_ne!(l2, Plugin::of(L2::default()));
        assert_eq!(
            serde_json::to_string(&l2).unwrap(),
            r#"{"name":"l2","replay_weight":0.5}"#
        );
    }

    #[test]
    fn an_unknown_name_lists_the_registered_ones() {
        let err = serde_json::from_str::<Plugin<dyn PreferenceSpec>>(r#""bradly_terry""#)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bradly_terry") && err.contains("`bradley_terry`"),
            "{err}"
        );
    }
}
