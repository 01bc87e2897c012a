//! One update of every learner × backend at the paper's shapes, the matmul kernel at the same
//! shapes, batch sampling and one evaluation episode (docs/performance.md).
//!
//! Throughput is in elements per second where an element is one floating-point operation of
//! the matmul kernel, so `thrpt` reads as FLOP/s: the update's rate next to the bare kernel's
//! (`sgemm`) at that update's main layer shape, measured in the same run.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ipl::bench::{flops_of_update, sgemm_gflops, LayerProducts, WORKLOADS};
use ipl::core::nn::dfdx::prelude::*;
use ipl::core::nn::{matmul_flops, t3, Cpu, GradTape, Mlp, OutputActivation, Rng, T3};
use ipl::core::{evaluate, AgentInit};
use ipl::data::{PreferenceDataset, Sampler, SamplerConfig, TransitionDataset};
use ndarray::{Array1, Array2, Array3};
use std::hint::black_box;
use std::time::Duration;

fn updates(c: &mut Criterion) {
    for w in WORKLOADS {
        let mut agent = w.agent(1).expect("workload agent");
        let batches = w.batches(2, 8).expect("workload batches");
        let flops = flops_of_update(agent.as_mut(), &batches[0]).expect("first update");
        let (rows, width) = w.main_layer().expect("shape");
        let kernel = sgemm_gflops(rows, width, width, 0.5).expect("sgemm");
        println!(
            "{}: {}; {:.3} GFLOP per update; kernel at [{rows}, {width}] × [{width}, {width}]: \
             {kernel:.1} GFLOP/s",
            w.name,
            w.about,
            flops as f64 / 1e9
        );
        let mut group = c.benchmark_group(format!("update/{}", w.name));
        group.throughput(Throughput::Elements(flops));
        group
            .sample_size(20)
            .measurement_time(Duration::from_secs(8));
        let mut i = 0;
        group.bench_function("update", |b| {
            b.iter(|| {
                i = (i + 1) % batches.len();
                black_box(agent.update(&batches[i]).expect("update"))
            })
        });
        let mut products = LayerProducts::new(rows, width, width);
        group.throughput(Throughput::Elements(products.flops()));
        group.bench_function("sgemm", |b| b.iter(|| products.run().expect("sgemm")));
        group.finish();
    }
}

/// The sampler on hopper-sized data: 100 labelled pairs of 100 steps and 100k transitions.
fn sampling(c: &mut Criterion) {
    let (obs, act, pairs, len, n) = (11, 3, 100, 100, 100_000);
    let f3 = |d| Array3::from_shape_fn((pairs, len, d), |(i, t, k)| ((i + t + k) as f32).sin());
    let prefs = PreferenceDataset::new(
        f3(obs),
        f3(act),
        f3(obs),
        f3(act),
        Array1::from_shape_fn(pairs, |i| (i % 2) as f32),
    )
    .expect("preference data");
    let f2 = |d| Array2::from_shape_fn((n, d), |(i, k)| ((i * 7 + k) as f32).cos());
    let replay = TransitionDataset::new(
        f2(obs),
        f2(act),
        f2(obs),
        Array1::from_elem(n, 0.99),
        Array1::zeros(n),
    )
    .expect("replay data");
    let cfg = SamplerConfig {
        pref_batch: 8,
        replay_batch: 256,
        subsample: Some(64),
        discount: 0.99,
        replay_window: None,
    };
    let mut sampler = Sampler::new(Some(prefs), Some(replay), cfg, 1).expect("sampler");
    c.bench_function("sample/hopper", |b| {
        b.iter(|| black_box(sampler.next_batch()))
    });
}

/// What stacking K seeds along the ensemble dimension could save: the critics' forward and
/// backward at hopper + replay's shape (1264 rows, 14 → 256 → 256 → 1, 2 members per seed)
/// for K = 5 seeds, as five calls of 2 members against one call of 10. The kernel makes one
/// product per member either way, so the difference is the work around it per call.
fn stacking(c: &mut Criterion) {
    let dev = Cpu::default();
    let mut rng = <Rng as rand::SeedableRng>::seed_from_u64(1);
    let (rows, dims, seeds, members) = (1264, [14, 256, 256, 1], 5, 2);
    let net = |e: usize, rng: &mut Rng| {
        Mlp::new(&dev, e, &dims, OutputActivation::Identity, rng).expect("network")
    };
    let input = |e: usize| {
        let v = (0..e * rows * dims[0])
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        t3(&dev, v, (e, rows, dims[0])).expect("input")
    };
    let step = |net: &Mlp, x: &T3| {
        let y = net
            .forward(x.clone().retaped::<GradTape>())
            .expect("forward");
        black_box(y.sum().backward());
    };
    let separate: Vec<(Mlp, T3)> = (0..seeds)
        .map(|_| (net(members, &mut rng), input(members)))
        .collect();
    let stacked = (net(seeds * members, &mut rng), input(seeds * members));
    let before = matmul_flops();
    step(&stacked.0, &stacked.1);
    let flops = matmul_flops() - before;
    let mut group = c.benchmark_group("stacking/critics-5-seeds");
    group.throughput(Throughput::Elements(flops));
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(8));
    group.bench_function("5 calls of 2 members", |b| {
        b.iter(|| separate.iter().for_each(|(n, x)| step(n, x)))
    });
    group.bench_function("1 call of 10 members", |b| {
        b.iter(|| step(&stacked.0, &stacked.1))
    });
    group.finish();
}

/// One deterministic evaluation episode: the built-in task, and native Hopper with `mujoco`.
fn evaluation(c: &mut Criterion) {
    let mut names = vec!["builtin"];
    if cfg!(feature = "mujoco") {
        names.push("hopper-v5");
    }
    for name in names {
        let task = ipl::envs::parse_task(name, None).expect("task");
        let mut env = task.make(0).expect("env");
        let (o, a) = (env.obs_dim(), env.act_dim());
        let text = include_str!("../configs/builtin/ipl_iql.toml");
        let cfg = ipl::experiment::config::parse(text, &[]).expect("preset");
        let mut agent = cfg
            .method
            .build(AgentInit {
                obs_dim: o,
                act_dim: a,
                seed: 1,
            })
            .expect("agent");
        c.bench_function(&format!("eval_episode/{name}"), |b| {
            b.iter(|| {
                let mut policy = |obs: &[f32]| agent.act(obs, true);
                black_box(evaluate(env.as_mut(), &mut policy, 1, 7).expect("episode"))
            })
        });
    }
}

/// One training step of the NMR and PT reward networks at the hopper shape: 8 pairs of whole
/// 100-step segments (the `nmr_iql_labels_only` and `pt_iql_labels_only` presets' batch), obs
/// 11, act 3, their default widths and dropout 0.1; FLOPs are the matmul kernel's.
fn reward_models(c: &mut Criterion) {
    use ipl::algos::{NmrConfig, NmrReward, PtConfig, PtReward};
    use ipl::core::PreferenceBatch;
    use rand::SeedableRng;
    let (pairs, len) = (8, 100);
    let seg = |d: usize, k: f32| {
        Array3::from_shape_fn((pairs, len, d), |(i, t, j)| {
            ((i * len + t + j) as f32 * 0.1 + k).sin()
        })
    };
    let batch = PreferenceBatch {
        obs_1: seg(11, 0.0),
        action_1: seg(3, 1.0),
        obs_2: seg(11, 2.0),
        action_2: seg(3, 3.0),
        label: Array1::from_shape_fn(pairs, |i| (i % 2) as f32),
        discount: 0.99,
    };
    let mut rng = Rng::seed_from_u64(1);
    let mut nmr = NmrReward::new(NmrConfig::default(), 11, 3, &mut rng).expect("NMR");
    let mut pt = PtReward::new(PtConfig::default(), 11, 3, &mut rng).expect("PT");
    let mut step = |name: &str| match name {
        "nmr" => nmr.train_step(&batch).expect("NMR step"),
        _ => pt.train_step(&batch).expect("PT step"),
    };
    for name in ["nmr", "pt"] {
        let before = matmul_flops();
        step(name);
        let flops = matmul_flops() - before;
        println!(
            "reward/{name}: 8 pairs of 100 steps (hopper), {:.3} GFLOP per step",
            flops as f64 / 1e9
        );
        let mut group = c.benchmark_group(format!("reward/{name}"));
        group.throughput(Throughput::Elements(flops));
        group
            .sample_size(10)
            .measurement_time(Duration::from_secs(10));
        group.bench_function("update", |b| b.iter(|| black_box(step(name))));
        group.finish();
    }
}

criterion_group!(
    benches,
    updates,
    stacking,
    sampling,
    evaluation,
    reward_models
);
criterion_main!(benches);
