//! `ipl train` of online runs (`[data] source = "online"`): IPL-SAC and PEBBLE from the shipped
//! built-in presets train, log, evaluate, checkpoint (with the replay buffer and the loop's
//! state) and resume bit-identically.

use ipl::experiment::config;
use ipl::experiment::run::{self, TrainOptions};
use ipl::testing::checkpoint_file;
use std::path::{Path, PathBuf};

/// A preset shrunk to seconds: 400 environment steps, rounds every 100, evaluations at steps
/// that are not episode ends (170, 340), so checkpoints wait for the next episode boundary.
fn tiny(preset: &str, learner_net: &str) -> config::RunConfig {
    let sets: Vec<String> = [
        &format!("method.learner.{learner_net}.network.hidden=[16, 16]"),
        "data.online.random_steps=100",
        "data.online.feedback_every=100",
        "data.online.queries_per_round=20",
        "data.online.max_feedback=60",
        "sampler.replay_batch=32",
        "sampler.pref_batch=8",
        "train.steps=400",
        "train.log_every=50",
        "train.eval_every=170",
        "train.eval_episodes=2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    config::load(Path::new(preset), &sets).unwrap()
}

fn opts(out: PathBuf) -> TrainOptions {
    TrainOptions {
        out,
        ..TrainOptions::default()
    }
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap()
}

fn stopped_and_resumed_equals_uninterrupted(cfg: &config::RunConfig) {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
    let done = run::train(cfg, &opts(whole.clone())).unwrap();
    assert!(done.finished, "{}", cfg.label());
    let stopped = TrainOptions {
        stop_after: Some(160),
        ..opts(split.clone())
    };
    assert!(!run::train(cfg, &stopped).unwrap().finished);
    // stopped at the first episode end after the evaluation at 170: step 200 (50-step episodes)
    let ckpt = run::checkpoint_meta(&split.join(run::LAST_CKPT)).unwrap();
    assert_eq!(ckpt["steps"], "200", "{}", cfg.label());
    let resumed = TrainOptions {
        resume: true,
        ..opts(split.clone())
    };
    assert!(run::train(cfg, &resumed).unwrap().finished);
    assert_eq!(
        checkpoint_file(&whole.join(run::LAST_CKPT)),
        checkpoint_file(&split.join(run::LAST_CKPT)),
        "{}: final agent after a resume",
        cfg.label()
    );
    for file in [run::EVAL_FILE, run::METRICS_FILE] {
        assert_eq!(
            read(&whole, file),
            read(&split, file),
            "{}: {file}",
            cfg.label()
        );
    }
    // evaluated after steps 0, 170, 340 and 400, by environment step
    let steps: Vec<String> = read(&whole, run::EVAL_FILE)
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    assert_eq!(steps, ["0", "170", "340", "400"], "{}", cfg.label());
    // and `ipl eval` re-evaluates the final agent in the same task
    let row = run::eval_run(&whole, "last", Some(2)).unwrap();
    assert!(row.return_mean.is_finite());
}

#[test]
fn online_ipl_sac_trains_checkpoints_and_resumes_bit_identically() {
    let cfg = tiny("configs/builtin/online/ipl_sac.toml", "ipl");
    assert_eq!(cfg.label(), "IPL-SAC");
    stopped_and_resumed_equals_uninterrupted(&cfg);
}

#[test]
fn online_pebble_trains_checkpoints_and_resumes_bit_identically() {
    let mut cfg = tiny("configs/builtin/online/pebble.toml", "td");
    if let ipl::algos::LearnerConfig::Pebble { reward, .. } = &mut cfg.method.learner {
        reward.hidden = vec![16, 16];
        reward.max_epochs = 5;
    }
    stopped_and_resumed_equals_uninterrupted(&cfg);
    // the reward ensemble trained at each round (its epochs are logged with the round's
    // metrics in the checkpoint's loop state)
    let tmp = tempfile::tempdir().unwrap();
    let stopped = TrainOptions {
        stop_after: Some(160),
        ..opts(tmp.path().join("r"))
    };
    run::train(&cfg, &stopped).unwrap();
    let r =
        ipl::core::nn::CheckpointReader::open(&tmp.path().join("r").join(run::LAST_CKPT)).unwrap();
    let progress = r.meta("online.progress").unwrap();
    assert!(progress.contains("reward_epochs"), "{progress}");
}

#[test]
fn an_online_config_with_a_bad_schedule_is_refused_naming_the_field() {
    let err = config::load(
        Path::new("configs/builtin/online/ipl_sac.toml"),
        &["data.online.feedback_every=0".to_string()],
    )
    .unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("feedback_every"), "{msg}");
}
