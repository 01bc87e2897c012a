//! One whole IPL-IQL update through the learner's own code paths, against the same update
//! computed independently in numpy (`tests/fixtures/make_update_fixture.py` →
//! `ipl_iql_update.json`): the reported losses (preference loss, λ·ψ, value and actor losses,
//! implicit reward), the gradients each optimiser took (Adam's first moment), the parameters of
//! every network after its step and the Polyak targets.

use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig};
use ipl::algos::methods::ipl_iql;
use ipl::core::nn::{CheckpointReader, CheckpointWriter};
use ipl::core::{AgentInit, Batch, OfflineRL, PreferenceBatch, Transitions};
use ipl::testing::checkpoint_tensors;
use ndarray::{Array1, Array2, Array3};
use serde_json::Value;

fn fixture() -> Value {
    serde_json::from_str(include_str!("fixtures/ipl_iql_update.json")).expect("fixture parses")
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
        }),
        rankings: None,
    }
}

/// The learner the fixture's config describes, with the fixture's parameters loaded.
fn learner(f: &Value) -> impl OfflineRL {
    let c = &f["config"];
    let network = NetworkConfig {
        hidden: c["hidden"]
            .as_array()
            .expect("widths")
            .iter()
            .map(|w| w.as_u64().expect("a width") as usize)
            .collect(),
        critic_ensemble: c["critic_ensemble"].as_u64().expect("E") as usize,
        lr: num(&c["lr"]),
        tau: num(&c["tau"]),
        actor_dropout: 0.0,
    };
    let ipl = IplConfig {
        network,
        lambda: num(&c["lambda"]) as f32,
        target_clipping: c["target_clipping"].as_bool().expect("a flag"),
        policy_replay_weight: Some(num(&c["policy_replay_weight"]) as f32),
    };
    let iql = IqlConfig {
        expectile: num(&c["expectile"]) as f32,
        beta: num(&c["beta"]) as f32,
        clip_score: num(&c["clip_score"]) as f32,
        value_replay_weight: Some(num(&c["value_replay_weight"]) as f32),
    };
    let init = AgentInit {
        obs_dim: c["obs_dim"].as_u64().expect("obs") as usize,
        act_dim: c["act_dim"].as_u64().expect("act") as usize,
        seed: 0,
    };
    let mut agent = ipl_iql(ipl, iql, Some(num(&c["chi2_replay_weight"]) as f32), init)
        .expect("the fixture's config is valid");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("before.safetensors");
    agent.save(&path).expect("save");
    let own = CheckpointReader::open(&path).expect("reads");
    let mut w = CheckpointWriter::from_checkpoint(&own);
    for (name, t) in f["before"].as_object().expect("tensors") {
        let shape: Vec<usize> = t["shape"]
            .as_array()
            .expect("shape")
            .iter()
            .map(|d| d.as_u64().expect("a dimension") as usize)
            .collect();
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

#[test]
fn one_ipl_iql_update_matches_numpy_in_losses_gradients_and_parameters() {
    let f = fixture();
    assert!(
        f["clipped_next_values"].as_u64().expect("a count") > 0,
        "the fixture exercises target clipping"
    );
    let mut agent = learner(&f);
    let metrics = agent.update(&batch(&f["batch"])).expect("update");
    for (name, want) in f["metrics"].as_object().expect("metrics") {
        let (got, want) = (metrics[name.as_str()], num(want));
        assert!(
            (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
            "{name}: learner {got}, numpy {want}"
        );
    }
    let after = checkpoint_tensors(&agent);
    for (name, want) in f["after"].as_object().expect("tensors") {
        let want = flat(if want.is_object() {
            &want["values"]
        } else {
            want
        });
        let got = &after[name];
        assert_eq!(got.len(), want.len(), "{name}: length");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            // m1 = 0.1·g: gradients to f32 accuracy; parameters to well under one Adam step
            // (lr = 1e-2 moves each by ≈ ±1e-2 when its gradient is not ≈ 0)
            let tol = if name.starts_with("optim.") {
                1e-6 + 1e-4 * w.abs()
            } else {
                2e-5
            };
            assert!((g - w).abs() <= tol, "{name}[{k}]: learner {g}, numpy {w}");
        }
    }
}
