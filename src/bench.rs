//! The paper's update shapes as benchmark workloads, shared by the criterion benches
//! (`cargo bench`), the interleaved comparison with PyTorch (`benches/pytorch/compare.py`) and
//! its loss-equality check (docs/performance.md).
//!
//! Each workload is a shipped preset (the method, its widths and batch sizes exactly as a run
//! uses them) with the observation and action widths of its data, fed random batches of the
//! preset's shape, so no data file is needed.

use crate::experiment::config::{parse, RunConfig};
use crate::testing::random_batch_shaped;
use anyhow::{Context, Result};
use ipl_core::nn::{matmul_flops, sgemm, MatRef};
use ipl_core::{AgentInit, Batch, OfflineRL};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// One benchmarked update shape.
#[derive(Debug, Clone, Copy)]
pub struct Workload {
    /// Short name (`hopper-labels`, `metaworld`, …).
    pub name: &'static str,
    /// What it is, for tables.
    pub about: &'static str,
    /// The preset's TOML text.
    pub preset: &'static str,
    /// Observation width of the preset's data.
    pub obs: usize,
    /// Action width of the preset's data.
    pub act: usize,
}

macro_rules! preset {
    ($path:literal) => {
        include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/", $path))
    };
}

/// Every workload: the four rows of the performance table first, then the other learners.
pub const WORKLOADS: &[Workload] = &[
    Workload {
        name: "hopper-labels",
        about: "IPL-IQL, D4RL hopper, D_o = D_p: 8 pairs × 2 × 63, [256,256]",
        preset: preset!("d4rl/hopper-medium-expert-v2/ipl_iql_labels_only.toml"),
        obs: 11,
        act: 3,
    },
    Workload {
        name: "hopper-replay",
        about: "IPL-IQL, D4RL hopper, 8 pairs × 2 × 63 + 256 replay, [256,256]",
        preset: preset!("d4rl/hopper-medium-expert-v2/ipl_iql.toml"),
        obs: 11,
        act: 3,
    },
    Workload {
        name: "metaworld",
        about: "IPL-IQL, MetaWorld: obs 39, act 4, [256]×3, 16 pairs × 2 × 15",
        preset: preset!("metaworld/assembly/500/ipl_iql.toml"),
        obs: 39,
        act: 4,
    },
    Workload {
        name: "mr-hopper",
        about: "MR-IQL, D4RL hopper, D_o = D_p: reward net on 1024 steps + IQL on 1008",
        preset: preset!("d4rl/hopper-medium-expert-v2/mr_iql_labels_only.toml"),
        obs: 11,
        act: 3,
    },
    Workload {
        name: "xql-hopper",
        about: "IPL-XQL, D4RL hopper-medium-replay: 8 pairs × 2 × 63 + 256 replay",
        preset: preset!("d4rl/hopper-medium-replay-v2/ipl_xql.toml"),
        obs: 11,
        act: 3,
    },
    Workload {
        name: "awac-64",
        about: "IPL-AWAC, MetaWorld parameter efficiency: [64,64], 16 pairs × 2 × 15",
        preset: preset!("parameter_efficiency/assembly/ipl_awac_64.toml"),
        obs: 39,
        act: 4,
    },
    Workload {
        name: "robomimic",
        about: "IPL-IQL, robomimic lift-mh: obs 49, act 7, [256,256], actor dropout 0.1",
        preset: preset!("robomimic/lift-mh/ipl_iql.toml"),
        obs: 49,
        act: 7,
    },
];

/// The workload called `name`.
pub fn workload(name: &str) -> Result<&'static Workload> {
    WORKLOADS.iter().find(|w| w.name == name).with_context(|| {
        let names: Vec<_> = WORKLOADS.iter().map(|w| w.name).collect();
        format!(
            "no workload `{name}`; the workloads are {}",
            names.join(", ")
        )
    })
}

impl Workload {
    /// The preset, parsed.
    pub fn config(&self) -> Result<RunConfig> {
        parse(self.preset, &[]).with_context(|| format!("workload {}", self.name))
    }

    /// The preset's agent, initialised from `seed`.
    pub fn agent(&self, seed: u64) -> Result<Box<dyn OfflineRL + Send>> {
        Ok(self.config()?.method.build(AgentInit {
            obs_dim: self.obs,
            act_dim: self.act,
            seed,
        })?)
    }

    /// `(pairs, states per segment, replay transitions)` of one batch.
    pub fn batch_shape(&self) -> Result<(usize, usize, usize)> {
        let s = self.config()?.sampler;
        let seg = s
            .subsample
            .context("every workload preset sets sampler.subsample")?;
        Ok((s.pref_batch, seg, s.replay_batch))
    }

    /// `(rows, width)` of the update's main product `[rows, width] × [width, width]`: the
    /// transitions of one batch through the first hidden layer's width.
    pub fn main_layer(&self) -> Result<(usize, usize)> {
        let (pairs, seg, replay) = self.batch_shape()?;
        let cfg = self.config()?;
        Ok((
            pairs * 2 * (seg - 1) + replay,
            cfg.method.learner.network().hidden[0],
        ))
    }

    /// `count` random batches of the preset's shape, drawn from `seed`.
    pub fn batches(&self, seed: u64, count: usize) -> Result<Vec<Batch>> {
        let (pairs, seg, replay) = self.batch_shape()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok((0..count)
            .map(|_| random_batch_shaped(&mut rng, self.obs, self.act, pairs, seg, replay))
            .collect())
    }
}

/// Matmul FLOPs of one update of `agent` on `batch` (the update is done).
pub fn flops_of_update(agent: &mut dyn OfflineRL, batch: &Batch) -> Result<u64> {
    let before = matmul_flops();
    agent.update(batch)?;
    Ok(matmul_flops() - before)
}

/// The three products of one `[rows, k] × [k, n]` layer in an update (forward, input gradient,
/// weight gradient) on buffers allocated once, for timing ipl's kernel at an update's shape.
#[derive(Debug, Clone)]
pub struct LayerProducts {
    rows: usize,
    k: usize,
    n: usize,
    x: Vec<f32>,
    w: Vec<f32>,
    g: Vec<f32>,
    y: Vec<f32>,
    gx: Vec<f32>,
    gw: Vec<f32>,
}

impl LayerProducts {
    /// Buffers for a `[rows, k] × [k, n]` layer.
    pub fn new(rows: usize, k: usize, n: usize) -> Self {
        let fill = |len: usize| {
            (0..len)
                .map(|i| (i as f32 * 0.37).sin())
                .collect::<Vec<_>>()
        };
        Self {
            rows,
            k,
            n,
            x: fill(rows * k),
            w: fill(k * n),
            g: fill(rows * n),
            y: vec![0.0; rows * n],
            gx: vec![0.0; rows * k],
            gw: vec![0.0; k * n],
        }
    }

    /// FLOPs of one [`LayerProducts::run`].
    pub fn flops(&self) -> u64 {
        3 * 2 * (self.rows * self.k * self.n) as u64
    }

    /// `y = x·W`, `∂x = g·Wᵀ`, `∂W = xᵀ·g` once.
    pub fn run(&mut self) -> Result<()> {
        let (rows, k, n) = (self.rows, self.k, self.n);
        let (x, w, g) = (
            MatRef::new(&self.x, rows, k),
            MatRef::new(&self.w, k, n),
            MatRef::new(&self.g, rows, n),
        );
        sgemm(&mut self.y, x, w, false)?;
        sgemm(&mut self.gx, g, w.t(), false)?;
        sgemm(&mut self.gw, x.t(), g, false)?;
        Ok(())
    }
}

/// Single-thread rate of ipl's kernel in GFLOP/s on [`LayerProducts`] of a `[rows, k] × [k, n]`
/// layer, run for about `seconds` after one warm-up round.
pub fn sgemm_gflops(rows: usize, k: usize, n: usize, seconds: f64) -> Result<f64> {
    let mut products = LayerProducts::new(rows, k, n);
    products.run()?;
    let (start, mut rounds) = (Instant::now(), 0u64);
    while rounds == 0 || start.elapsed().as_secs_f64() < seconds {
        products.run()?;
        rounds += 1;
    }
    Ok((products.flops() * rounds) as f64 / start.elapsed().as_secs_f64() / 1e9)
}
