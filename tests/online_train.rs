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
    config::load(Path::new(preset), &tiny_sets(learner_net)).unwrap()
}

/// The `--set` values of [`tiny`].
fn tiny_sets(learner_net: &str) -> Vec<String> {
    [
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
    .collect()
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
    // stopped at the first episode end after the evaluation at 170: step 200 (50-step episodes)
    stopped_at_and_resumed_equals_uninterrupted(cfg, 160, None, "200");
}

/// `cfg` stopped at the first checkpoint after `stop_after` steps (at step `stopped_at`, with
/// checkpoints every `checkpoint_every` steps as well as at evaluations), then resumed, gives
/// what the run uninterrupted gives.
fn stopped_at_and_resumed_equals_uninterrupted(
    cfg: &config::RunConfig,
    stop_after: u64,
    checkpoint_every: Option<u64>,
    stopped_at: &str,
) {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
    let done = run::train(cfg, &opts(whole.clone())).unwrap();
    assert!(done.finished, "{}", cfg.label());
    let stopped = TrainOptions {
        stop_after: Some(stop_after),
        checkpoint_every,
        ..opts(split.clone())
    };
    assert!(!run::train(cfg, &stopped).unwrap().finished);
    let ckpt = run::checkpoint_meta(&split.join(run::LAST_CKPT)).unwrap();
    assert_eq!(ckpt["steps"], stopped_at, "{}", cfg.label());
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
    // the labelled queries too (their true returns round-trip through the checkpoint's JSON)
    for file in [run::EVAL_FILE, run::METRICS_FILE, run::FEEDBACK_FILE] {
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
fn a_checkpoint_between_evaluations_waits_for_an_episode_end_and_resumes_bit_identically() {
    let cfg = tiny("configs/builtin/online/ipl_sac.toml", "ipl");
    // due at step 120, written at the episode end at 150, before the evaluation at 170
    stopped_at_and_resumed_equals_uninterrupted(&cfg, 100, Some(120), "150");
    // a fresh run's first checkpoint: after the evaluation at step 0, at the episode start
    stopped_at_and_resumed_equals_uninterrupted(&cfg, 0, None, "0");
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

/// The online soak of scripts/soak-resume.sh in short: `ipl train` processes killed with
/// SIGKILL as soon as their logs reach given rows (an evaluation row is followed by the
/// checkpoint at the next episode end, so kills land around the replay buffer's, the labelled
/// queries' and PEBBLE's reward ensemble's checkpoint), each resumed, end where the
/// uninterrupted run ends: final agent, logs and labelled queries.
#[test]
fn online_runs_killed_at_their_checkpoints_resume_to_the_uninterrupted_run() {
    let bin = env!("CARGO_BIN_EXE_ipl");
    let tmp = tempfile::tempdir().unwrap();
    for (preset, net) in [("ipl_sac", "ipl"), ("pebble", "td")] {
        let train = |out: &Path, resume: bool| {
            let mut c = std::process::Command::new(bin);
            c.args([
                "train",
                &format!("configs/builtin/online/{preset}.toml"),
                "--quiet",
            ])
            .arg("--out")
            .arg(out)
            .args(resume.then_some("--resume"));
            for s in tiny_sets(net) {
                c.args(["--set", &s]);
            }
            c.stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null());
            c
        };
        let (whole, cut) = (
            tmp.path().join(format!("{preset}-whole")),
            tmp.path().join(preset),
        );
        assert!(train(&whole, false).status().unwrap().success());
        let rows =
            |file: &str| std::fs::read_to_string(cut.join(file)).map_or(0, |t| t.lines().count());
        let mut kills = 0;
        // (log, rows with the header): kill as soon as the log has that many lines
        for (file, want) in [
            (run::EVAL_FILE, 2),
            (run::METRICS_FILE, 3),
            (run::EVAL_FILE, 3),
            (run::METRICS_FILE, 7),
        ] {
            let mut child = train(&cut, cut.join(run::CONFIG_FILE).exists())
                .spawn()
                .unwrap();
            while rows(file) < want && child.try_wait().unwrap().is_none() {
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            if child.try_wait().unwrap().is_none() {
                child.kill().unwrap();
                kills += 1;
            }
            child.wait().unwrap();
        }
        assert!(
            kills >= 3,
            "{preset}: only {kills} of the runs were still going when killed"
        );
        assert!(train(&cut, true).status().unwrap().success());
        assert_eq!(
            checkpoint_file(&whole.join(run::LAST_CKPT)),
            checkpoint_file(&cut.join(run::LAST_CKPT)),
            "{preset}: final agent"
        );
        for file in [run::EVAL_FILE, run::METRICS_FILE, run::FEEDBACK_FILE] {
            assert_eq!(read(&whole, file), read(&cut, file), "{preset}: {file}");
        }
    }
}
