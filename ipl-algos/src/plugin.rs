//! The open registries a config picks from by `name = "…"`: preference models and regularisers
//! (backends are [`crate::BackendSpec`]), and [`Plugin`], the box a config holds one in.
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

use ipl_core::{BradleyTerry, PlackettLuce, PreferenceModel, Regularizer, Result, L2};
use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::ops::Deref;

/// A preference model selectable by name: `[method.learner] preference = "…"` (a bare name, or
/// a table `{ name = "…", … }` whose other keys are the type's fields). Registered here:
/// `bradley_terry` (the default) and `plackett_luce`.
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

#[typetag::serde(name = "l2")]
impl RegularizerSpec for L2 {}

/// A registered trait object held by a config: deserialised from a bare name (`"iql"`) or a
/// table with a `name` key, serialised as the table; copied and compared through that
/// representation, so every registered type is `Clone + PartialEq` without methods of its own.
pub struct Plugin<T: ?Sized>(Box<T>);

impl<T: ?Sized> Plugin<T> {
    /// Holds `inner`.
    pub fn new(inner: Box<T>) -> Self {
        Self(inner)
    }

    /// The held object, boxed.
    pub fn into_inner(self) -> Box<T> {
        self.0
    }
}

impl<T: ?Sized + Serialize> Plugin<T> {
    /// The registered name (the `name` key of the table).
    pub fn name(&self) -> String {
        match self.as_value().get("name") {
            Some(serde_json::Value::String(s)) => s.clone(),
            _ => String::new(),
        }
    }

    /// The config as plain data.
    fn as_value(&self) -> serde_json::Value {
        serde_json::to_value(&*self.0).expect("a registered config serialises")
    }
}

impl<T: ?Sized> Deref for Plugin<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T: ?Sized + fmt::Debug> fmt::Debug for Plugin<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl<T: ?Sized + Serialize> Serialize for Plugin<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

impl<'de, T: ?Sized> Deserialize<'de> for Plugin<T>
where
    Box<T>: DeserializeOwned,
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let value = match serde_json::Value::deserialize(d)? {
            serde_json::Value::String(name) => serde_json::json!({ "name": name }),
            table => table,
        };
        serde_json::from_value(value)
            .map(Self)
            .map_err(D::Error::custom)
    }
}

impl<T: ?Sized + Serialize> Clone for Plugin<T>
where
    Box<T>: DeserializeOwned,
{
    fn clone(&self) -> Self {
        Self(
            serde_json::from_value(self.as_value())
                .expect("a registered config deserialises from what it serialised"),
        )
    }
}

impl<T: ?Sized + Serialize> PartialEq for Plugin<T> {
    /// The same registered type with the same fields.
    fn eq(&self, other: &Self) -> bool {
        self.as_value() == other.as_value()
    }
}

impl<P: PreferenceSpec + 'static> From<P> for Plugin<dyn PreferenceSpec> {
    fn from(p: P) -> Self {
        Self(Box::new(p))
    }
}

impl<R: RegularizerSpec + 'static> From<R> for Plugin<dyn RegularizerSpec> {
    fn from(r: R) -> Self {
        Self(Box::new(r))
    }
}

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
        assert_ne!(bare, Plugin::from(BradleyTerry));
        let l2: Plugin<dyn RegularizerSpec> =
            serde_json::from_str(r#"{"name": "l2", "replay_weight": 0.5}"#).unwrap();
        assert_eq!(l2.clone(), l2);
        assert_ne!(l2, Plugin::from(L2::default()));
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
