//! One whole update of IPL-IQL, IPL-XQL and MR-IQL through the learners' own code paths,
//! against the same updates computed independently in numpy
//! (`tests/fixtures/make_update_fixture.py` → `update_fixtures.json`): the reported losses
//! (preference loss, λ·ψ, value, actor and reward losses, implicit or learned reward), the
//! gradients each optimiser took (Adam's first moment), the parameters of every network after
//! its step and the Polyak targets.

use ipl::algos::config::{
    IplConfig, IqlConfig, NetworkConfig, RewardModelConfig, TdConfig, XqlConfig,
};
use ipl::algos::{LearnerConfig, MethodConfig};
use ipl::core::nn::{ActorKind, CheckpointReader, CheckpointWriter};
use ipl::core::{
    AgentInit, Batch, BradleyTerry, OfflineRL, Plugin, PreferenceBatch, Transitions, L2,
};
use ipl::testing::checkpoint_tensors;
use ndarray::{Array1, Array2, Array3};
use serde_json::Value;

fn fixture() -> Value {
    serde_json::from_str(include_str!("fixtures/update_fixtures.json")).expect("fixture parses")
}

fn num(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

fn flat(v: &Value) -> Vec<f32> {
    match v {
        Value::Array(items) => items.iter().flat_map(flat).collect(),
        x => vec![num(x) as f32],
    }
}

/// A fixture's list of sizes (small whole numbers, exact in f32).
fn usizes(v: &Value) -> Vec<usize> {
    let sizes = flat(v);
    assert!(
        sizes.iter().all(|d| d.fract() == 0.0 && *d >= 0.0),
        "sizes: {v}"
    );
    sizes.into_iter().map(|d| d as usize).collect()
}

fn array3(v: &Value) -> Array3<f32> {
    let rows = v.as_array().expect("array");
    let (a, b) = (rows.len(), rows[0].as_array().expect("array").len());
    let values = flat(v);
    let c = values.len() / (a * b);
    Array3::from_shape_vec((a, b, c), values).expect("a [B, S, D] array")
}

fn array2(v: &Value) -> Array2<f32> {
    let n = v.as_array().expect("array").len();
    let values = flat(v);
    let d = values.len() / n;
    Array2::from_shape_vec((n, d), values).expect("a [N, D] array")
}

fn batch(b: &Value) -> Batch {
    Batch {
        preference: Some(PreferenceBatch {
            obs_1: array3(&b["obs_1"]),
            action_1: array3(&b["action_1"]),
            obs_2: array3(&b["obs_2"]),
            action_2: array3(&b["action_2"]),
            label: Array1::from(flat(&b["label"])),
            discount: num(&b["discount"]) as f32,
        }),
        replay: Some(Transitions {
            obs: array2(&b["replay_obs"]),
            action: array2(&b["replay_action"]),
            next_obs: array2(&b["replay_next_obs"]),
            discount: Array1::from(flat(&b["replay_discount"])),
            reward: None,
            window: None,
        }),
        rankings: None,
    }
}

/// The method `case` of the fixture (`ipl_iql`, `ipl_xql` or `mr_iql`) as its config
/// describes it, with the case's parameters loaded.
fn learner(f: &Value, case: &str) -> Box<dyn OfflineRL + Send> {
    let c = &f["config"];
    let hidden = usizes(&c["hidden"]);
    let network = NetworkConfig {
        hidden: hidden.clone(),
        critic_ensemble: c["critic_ensemble"].as_u64().expect("E") as usize,
        lr: num(&c["lr"]),
        tau: num(&c["tau"]),
        actor_dropout: 0.0,
        actor: ActorKind::TanhMean,
    };
    let iql = IqlConfig {
        expectile: num(&c["expectile"]) as f32,
        beta: num(&c["beta"]) as f32,
        clip_score: num(&c["clip_score"]) as f32,
        value_replay_weight: Some(num(&c["value_replay_weight"]) as f32),
    };
    let xql = XqlConfig {
        alpha: num(&c["xql_alpha"]) as f32,
        max_z: num(&c["xql_max_z"]) as f32,
        clip_score: num(&c["clip_score"]) as f32,
        value_replay_weight: Some(num(&c["value_replay_weight"]) as f32),
    };
    let ipl = LearnerConfig::Ipl {
        ipl: IplConfig {
            network: network.clone(),
            lambda: num(&c["lambda"]) as f32,
            target_clipping: c["target_clipping"].as_bool().expect("a flag"),
            policy_replay_weight: Some(num(&c["policy_replay_weight"]) as f32),
        },
        preference: Plugin::of(BradleyTerry),
        regularizer: Plugin::of(L2 {
            replay_weight: Some(num(&c["chi2_replay_weight"]) as f32),
        }),
    };
    let method = match case {
        "ipl_iql" => MethodConfig {
            learner: ipl,
            backend: Plugin::of(iql),
        },
        "ipl_xql" => MethodConfig {
            learner: ipl,
            backend: Plugin::of(xql),
        },
        "mr_iql" => MethodConfig {
            learner: LearnerConfig::Mr {
                td: TdConfig {
                    network,
                    ..TdConfig::default()
                },
                reward: ipl::algos::Plugin::of(RewardModelConfig {
                    hidden,
                    lr: num(&c["lr"]),
                    ..RewardModelConfig::default()
                }),
            },
            backend: Plugin::of(iql),
        },
        other => panic!("no case {other}"),
    };
    let init = AgentInit {
        obs_dim: c["obs_dim"].as_u64().expect("obs") as usize,
        act_dim: c["act_dim"].as_u64().expect("act") as usize,
        seed: 0,
    };
    let mut agent = method.build(init).expect("the fixture's config is valid");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("before.safetensors");
    agent.save(&path).expect("save");
    let own = CheckpointReader::open(&path).expect("reads");
    let mut w = CheckpointWriter::from_checkpoint(&own);
    for (name, t) in f[case]["before"].as_object().expect("tensors") {
        let shape = usizes(&t["shape"]);
        let (own_shape, _) = own
            .tensor_any(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(own_shape, shape.as_slice(), "{name}: the learner's layout");
        w.tensor(name.clone(), &shape, &flat(&t["values"]));
    }
    w.write(&path).expect("write");
    agent.load(&path).expect("load the fixture's parameters");
    agent
}

/// One update of `case` from the fixture's parameters and batch against numpy.
fn matches_numpy(case: &str) {
    let f = fixture();
    let mut agent = learner(&f, case);
    let metrics = agent.update(&batch(&f["batch"])).expect("update");
    let want = f[case]["metrics"].as_object().expect("metrics");
    // Tolerances are set by the learner's f32 arithmetic, not by the fixture's last digits:
    // a metric is a chain of at most ~100 f32 operations on O(1) values (f32 ε ≈ 1.2e-7, so
    // ≲ 6e-6 relative whatever summation order the CPU's matmul kernel takes), while the
    // fixture's float64 central differences agree across CPUs to ~1e-9
    // (tests/fixtures/make_update_fixture.py, `same`).
    for (name, want) in want {
        let (got, want) = (metrics[name.as_str()], num(want));
        assert!(
            (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
            "{case} {name}: learner {got}, numpy {want}"
        );
    }
    let after = checkpoint_tensors(agent.as_ref());
    for (name, want) in f[case]["after"].as_object().expect("tensors") {
        let want = flat(if want.is_object() {
            &want["values"]
        } else {
            want
        });
        let got = &after[name];
        assert_eq!(got.len(), want.len(), "{case} {name}: length");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            // m1 = 0.1·g: gradients to f32 accuracy; parameters to well under one Adam step
            // (lr = 1e-2 moves each by ≈ ±1e-2 when its gradient is not ≈ 0)
            let tol = if name.starts_with("optim.") {
                1e-6 + 1e-4 * w.abs()
            } else {
                2e-5
            };
            assert!(
                (g - w).abs() <= tol,
                "{case} {name}[{k}]: learner {g}, numpy {w}"
            );
        }
    }
}

#[test]
fn one_ipl_iql_update_matches_numpy_in_losses_gradients_and_parameters() {
    let f = fixture();
    let case = &f["ipl_iql"];
    assert!(
        case["clipped_next_values"].as_u64() > Some(0)
            && case["clipped_policy_weights"].as_u64() > Some(0),
        "the fixture clips next values and policy weights, so both clips are on the path"
    );
    matches_numpy("ipl_iql");
}

#[test]
fn one_ipl_xql_update_matches_numpy_in_losses_gradients_and_parameters() {
    matches_numpy("ipl_xql");
}

#[test]
fn one_mr_iql_update_matches_numpy_in_losses_gradients_and_parameters() {
    matches_numpy("mr_iql");
}
