//! The neural-network layer: the networks, optimisers and checkpoints of ipl, on dfdx.
//!
//! **Where dfdx shows.** dfdx's taped tensors are part of ipl's plugin API: a preference model
//! ([`crate::PreferenceModel::loss`]) and a regulariser ([`crate::Regularizer::penalty`]) take
//! the implicit rewards as a taped `[E, N]` tensor ([`T2`]`<`[`GradTape`]`>`) and return a
//! taped loss, so that a plugin writes its loss with dfdx's operations and the learner takes its
//! gradient; [`dfdx`] is re-exported here for them (`ipl_core::nn::dfdx::prelude::*`). The
//! learners of `ipl-algos`, which compose those losses, use dfdx too. Backends
//! ([`crate::ValueUpdate`]) never do: they see host arrays and [`crate::Nets`] only. What no
//! code outside this module needs to know is how a network runs: shapes, kernels and
//! parameter storage stay here.
//!
//! Everything the algorithms need from a deep-learning library sits behind this interface:
//! runtime-sized ensemble MLPs ([`Mlp`]), the two actors ([`Actor`]: the offline
//! [`GaussianActor`] and SAC's [`SquashedActor`]), Adam
//! ([`Adam`]), Polyak averaging ([`polyak`]), orthogonal initialisation and safetensors
//! checkpoints ([`CheckpointWriter`], [`CheckpointReader`]). Ensembles are a leading dimension, so
//! the twin critics run as one batched matmul. A faster kernel source can replace dfdx here
//! without touching the algorithms (docs/algorithm.md §11.1).

mod activation;
mod actor;
mod adam;
mod checkpoint;
mod fused;
mod gemm;
mod init;
mod mlp;
mod policy;
mod scratch;
mod squashed;
mod tensor;
mod wide;

pub use actor::{gaussian_nll, GaussianActor, LOG_STD_MAX, LOG_STD_MIN};
pub use adam::Adam;
pub use checkpoint::{CheckpointReader, CheckpointWriter};
pub use gemm::{matmul_flops, sgemm, MatRef};
pub use init::orthogonal;
pub use mlp::{layer_dims, HiddenActivation, Mlp, OutputActivation};
pub use policy::{Actor, ActorKind};
pub use squashed::SquashedActor;
pub use tensor::*;

/// Exponential moving average `target ← (1 − τ)·target + τ·online`, parameter by parameter.
pub fn polyak(target: &mut Mlp, online: &Mlp, tau: f64) {
    for (t, o) in target.params_mut().into_iter().zip(online.params()) {
        t.axpy(1.0 - tau, o, tau);
    }
}

#[cfg(test)]
mod squashed_tests;
#[cfg(test)]
mod tests;

/// The tensor library behind this module, for code that composes its own losses on [`T2`]
/// tensors (preference models, regularisers, tests).
pub use dfdx;
