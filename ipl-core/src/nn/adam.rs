//! Adam (PyTorch defaults) on dfdx's public Adam kernel, one instance per module.

use super::tensor::{backend_err, Cpu, Gradients, T3};
use crate::error::{IplError, Result};
use dfdx::prelude::*;
use dfdx::tensor_ops::AdamConfig;

type Buf = <Cpu as Storage<f32>>::Vec;

/// Adam state for one module: step counter and the two moment buffers per parameter.
#[derive(Debug, Clone)]
pub struct Adam {
    cfg: AdamConfig,
    step: i32,
    m1: Vec<Buf>,
    m2: Vec<Buf>,
}

impl Adam {
    /// Adam with learning rate `lr`, β = (0.9, 0.999), ε = 1e-8, no weight decay, for `params`.
    pub fn new(dev: &Cpu, lr: f64, params: &[&T3]) -> Result<Self> {
        let alloc = |p: &&T3| {
            dev.try_alloc_len(p.shape().num_elements())
                .map_err(backend_err)
        };
        Ok(Self {
            cfg: AdamConfig {
                lr,
                ..Default::default()
            },
            step: 0,
            m1: params.iter().map(alloc).collect::<Result<_>>()?,
            m2: params.iter().map(alloc).collect::<Result<_>>()?,
        })
    }

    /// The learning rate.
    pub fn lr(&self) -> f64 {
        self.cfg.lr
    }

    /// Sets the learning rate (for schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }

    /// Number of steps taken.
    pub fn steps(&self) -> i32 {
        self.step
    }

    /// One Adam step on `params` with the gradients recorded in `grads`.
    ///
    /// A parameter the loss did not reach gets a zero gradient (it still decays its moments),
    /// which never happens for the modules here: each loss reaches every parameter it steps.
    pub fn update(&mut self, params: Vec<&mut T3>, grads: &mut Gradients<f32, Cpu>) -> Result<()> {
        if params.len() != self.m1.len() {
            return Err(IplError::Backend(format!(
                "optimiser built for {} tensors, stepped with {}",
                self.m1.len(),
                params.len()
            )));
        }
        self.step += 1;
        for (i, p) in params.into_iter().enumerate() {
            let g = grads.get_or_alloc_mut(&*p).map_err(backend_err)?;
            self.cfg
                .try_update(self.step, p, &mut self.m1[i], &mut self.m2[i], g)
                .map_err(backend_err)?;
        }
        Ok(())
    }

    /// The state as named host vectors, for checkpoints.
    pub fn state(&self) -> (i32, Vec<&[f32]>, Vec<&[f32]>) {
        (
            self.step,
            self.m1.iter().map(|v| v.as_slice()).collect(),
            self.m2.iter().map(|v| v.as_slice()).collect(),
        )
    }

    /// Restores the state written by [`Adam::state`]; lengths must match.
    pub fn set_state(&mut self, step: i32, m1: &[Vec<f32>], m2: &[Vec<f32>]) -> Result<()> {
        if m1.len() != self.m1.len() || m2.len() != self.m2.len() {
            return Err(IplError::Backend(
                "optimiser state has the wrong tensor count".into(),
            ));
        }
        for (dst, src) in self.m1.iter_mut().zip(m1).chain(self.m2.iter_mut().zip(m2)) {
            if dst.len() != src.len() {
                return Err(IplError::Backend(
                    "optimiser moment has the wrong length".into(),
                ));
            }
            dst.copy_from_slice(src);
        }
        self.step = step;
        Ok(())
    }
}
