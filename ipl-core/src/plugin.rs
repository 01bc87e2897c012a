//! [`Plugin`], the box a config holds a registered trait object in, and [`Registry`], what
//! makes a trait an open registry. Every pluggable part of ipl is one such trait, implemented
//! by a config type (a "spec") that builds the part and registered with one
//! `#[typetag::serde(name = "…")]` attribute in any crate linked into the program: backends,
//! preference models and regularisers (`ipl-algos`), environments (`ipl-envs`) and data
//! sources (the `ipl` crate).

use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::ops::Deref;

/// A registry trait object type (`dyn BackendSpec`, `dyn EnvSpec`, …): the key of a config
/// table that names the registered type (the trait's `#[typetag::serde(tag = "…")]`).
pub trait Registry {
    /// The naming key (`name` for most registries, `source` for data sources).
    const TAG: &'static str;
}

/// `dyn Spec: Accepts<P>` for every `P: Spec`: lets [`Plugin::of`] box any implementor of a
/// registry trait ([`registry!`] implements it); a `From` impl cannot do this across crates (it
/// would overlap with `From<T> for T`).
pub trait Accepts<U>: Registry {
    /// `u` boxed as the trait object.
    fn boxed(u: U) -> Box<Self>;
}

/// Makes the trait `$spec` a registry whose tables name the type by `$tag`: implements
/// [`Registry`] and [`Accepts`] for `dyn $spec`. Next to the trait's
/// `#[typetag::serde(tag = "…")]`, with the same tag:
///
/// ```
/// #[typetag::serde(tag = "name")]
/// pub trait ColorSpec: std::fmt::Debug {}
/// ipl_core::registry!(ColorSpec, "name");
///
/// #[derive(Debug, serde::Serialize, serde::Deserialize)]
/// struct Red;
/// #[typetag::serde(name = "red")]
/// impl ColorSpec for Red {}
///
/// assert_eq!(ipl_core::Plugin::<dyn ColorSpec>::of(Red).name(), "red");
/// ```
#[macro_export]
macro_rules! registry {
    ($spec:ident, $tag:literal) => {
        impl $crate::Registry for dyn $spec {
            const TAG: &'static str = $tag;
        }

        impl<S: $spec + 'static> $crate::Accepts<S> for dyn $spec {
            fn boxed(spec: S) -> Box<Self> {
                Box::new(spec)
            }
        }
    };
}

/// A registered trait object held by a config: deserialised from a bare name (`"iql"`) or a
/// table whose [`Registry::TAG`] key names the type, serialised as the table; copied and
/// compared through that representation, so every registered type is `Clone + PartialEq`
/// without methods of its own.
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

    /// Holds `spec`, any implementor of the registry trait `T`.
    pub fn of<U>(spec: U) -> Self
    where
        T: Accepts<U>,
    {
        Self(T::boxed(spec))
    }
}

impl<T: ?Sized + Serialize + Registry> Plugin<T> {
    /// The registered name (the [`Registry::TAG`] key of the table).
    pub fn name(&self) -> String {
        match self.as_value().get(T::TAG) {
            Some(serde_json::Value::String(s)) => s.clone(),
            _ => String::new(),
        }
    }
}

impl<T: ?Sized + Serialize + Registry> Plugin<T> {
    /// A copy of the held config as the registered type `U` of `name` (its fields), or `None`
    /// when another type is held: a look inside a trait object for code that knows the type
    /// (tests, tools), without a downcast method on every registered type.
    pub fn view<U: DeserializeOwned>(&self, name: &str) -> Option<U> {
        let mut value = self.as_value();
        let table = value.as_object_mut()?;
        match table.remove(T::TAG) {
            Some(serde_json::Value::String(n)) if n == name => serde_json::from_value(value).ok(),
            _ => None,
        }
    }
}

impl<T: ?Sized + Serialize> Plugin<T> {
    /// The config as plain data. A registered type serialises by construction (its fields
    /// derive `Serialize`); failing that would be a bug in the type, not an input error.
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

impl<'de, T: ?Sized + Registry> Deserialize<'de> for Plugin<T>
where
    Box<T>: DeserializeOwned,
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let value = match serde_json::Value::deserialize(d)? {
            serde_json::Value::String(name) => serde_json::json!({ T::TAG: name }),
            table => table,
        };
        serde_json::from_value(value)
            .map(Self)
            .map_err(D::Error::custom)
    }
}

impl<T: ?Sized + Serialize + Registry> Clone for Plugin<T>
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
