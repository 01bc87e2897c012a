//! `ipl train`: configs and overrides, logs, checkpoints, exact resume, divergence, eval/report.

use ipl::core::AgentInit;
use ipl::experiment::config;
use ipl::experiment::run::{self, TrainOptions};
use ipl::experiment::source::BuiltinSource;
use ipl::experiment::tensorboard::read_scalars;
use std::path::{Path, PathBuf};
use std::process::Command;

const PRESET: &str = "configs/builtin/ipl_iql.toml";

fn tiny(extra: &[&str]) -> Vec<String> {
    [
        "method.learner.ipl.network.hidden=[16, 16]",
        "data.task.pairs=60",
        "data.task.generator.expert=4",
        "data.task.generator.noisy_expert=4",
        "data.task.generator.wrong_goal=4",
        "data.task.generator.random=4",
        "sampler.replay_batch=32",
        "sampler.pref_batch=4",
        "train.steps=60",
        "train.log_every=10",
        "train.eval_every=20",
        "train.eval_episodes=2",
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect()
}

fn tensors(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut t: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.data().to_vec()))
        .collect();
    t.sort();
    t
}

fn opts(out: &Path) -> TrainOptions {
    TrainOptions {
        out: out.to_path_buf(),
        ..TrainOptions::default()
    }
}

/// The mean return of one row of an `eval.csv` (its third column).
fn eval_return(row: &str) -> f64 {
    row.split(',').nth(2).unwrap().parse().unwrap()
}

#[test]
fn overrides_apply_and_unknown_keys_suggest_the_nearest() {
    let cfg = config::load(Path::new(PRESET), &tiny(&["train.seed=7", "name=\"x y\""])).unwrap();
    assert_eq!(cfg.train.seed, 7);
    assert_eq!(cfg.train.steps, 60);
    assert_eq!(cfg.name.as_deref(), Some("x y"));
    let builtin: BuiltinSource = cfg.data.view("builtin").expect("builtin data expected");
    assert!(builtin.replay);
    assert_eq!(builtin.task.pairs, 60);
    // The resolved config re-parses to itself.
    assert_eq!(config::parse(&cfg.to_toml().unwrap(), &[]).unwrap(), cfg);

    for (set, want) in [
        ("train.step=3", "did you mean `steps`?"),
        ("method.learner.ipl.lamda=3", "did you mean `lambda`?"),
        ("method.backend.name=\"iqll\"", "did you mean `iql`?"),
        ("sampler.subsample_size=3", "did you mean `subsample`?"),
    ] {
        let err = config::load(Path::new(PRESET), &[set.to_string()]).unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains(want), "{set}: {msg}");
    }
    let err = config::load(Path::new(PRESET), &["train.steps=0".into()]).unwrap_err();
    assert!(format!("{err:#}").contains("train.steps"), "{err:#}");
    assert!(config::load(Path::new(PRESET), &["train".into()]).is_err());
}

#[test]
fn config_errors_point_into_the_users_own_file_or_name_the_override() {
    // a typo on line 5 of the user's file (with and without overrides)
    let text = std::fs::read_to_string(PRESET).unwrap();
    let (line, _) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.starts_with("lambda"))
        .unwrap();
    let typo = text.replacen("lambda = ", "lamda = ", 1);
    for sets in [vec![], tiny(&[])] {
        let msg = format!("{:#}", config::parse(&typo, &sets).unwrap_err());
        assert!(
            msg.contains(&format!("line {}", line + 1))
                && msg.contains("lamda = 0.5")
                && msg.contains("did you mean `lambda`?"),
            "{msg}"
        );
    }
    // an error only an override brings in is shown as that override, not as a line
    let msg = format!(
        "{:#}",
        config::parse(&text, &["train.step=3".to_string()]).unwrap_err()
    );
    assert!(
        msg.contains("--set train.step=3") && msg.contains("did you mean `steps`?"),
        "{msg}"
    );
    assert!(!msg.contains("line "), "{msg}");
}

#[test]
fn a_run_writes_config_git_logs_evals_and_checkpoints() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let s = run::train(&cfg, &opts(&out)).unwrap();
    assert!(s.finished);
    assert_eq!(s.updates, 60);
    for f in [
        "config.toml",
        "git_rev.txt",
        "metrics.csv",
        "eval.csv",
        "last.safetensors",
        "best.safetensors",
        "done.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    // the commit the program was built from (build.rs): a full hash in a git checkout
    let rev = std::fs::read_to_string(out.join("git_rev.txt")).unwrap();
    let rev = rev.trim();
    let hash = rev.len() == 40 && rev.chars().all(|c| c.is_ascii_hexdigit());
    assert!(hash || rev == "unknown", "git_rev.txt: {rev:?}");
    assert_eq!(config::load(&out.join("config.toml"), &[]).unwrap(), cfg);
    // docs/algorithm.md D3: eval after step 0, every multiple of eval_every, and after the last step.
    let eval = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    let steps: Vec<&str> = eval
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(steps, ["0", "20", "40", "59"]);
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 6);
    assert!(metrics.lines().next().unwrap().starts_with("step,"));
    // TensorBoard: one event file whose records (and CRCs) read back.
    let tb: Vec<PathBuf> = std::fs::read_dir(out.join("tb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(tb.len(), 1);
    let scalars = read_scalars(&tb[0]).unwrap();
    let evals: Vec<u64> = scalars
        .iter()
        .filter(|s| s.0 == "eval/return")
        .map(|s| s.1)
        .collect();
    assert_eq!(evals, [0, 20, 40, 59]);
    let first_eval = eval_return(eval.lines().nth(1).unwrap());
    let tb_first = scalars.iter().find(|s| s.0 == "eval/return").unwrap().2;
    assert_eq!(tb_first, first_eval as f32);
    assert!(scalars
        .iter()
        .any(|s| s.0 == "train/preference_loss" && s.1 == 9));
    // The best checkpoint holds the best return.
    let best = run::checkpoint_meta(&out.join("best.safetensors")).unwrap();
    let max = eval
        .lines()
        .skip(1)
        .map(eval_return)
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(best["best_score"].parse::<f64>().unwrap(), max);
    // A second run into the same folder without --resume is refused.
    assert!(run::train(&cfg, &opts(&out)).is_err());
}

#[test]
fn a_killed_and_resumed_run_matches_an_uninterrupted_one_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    for method in ["ipl", "mr"] {
        let file = format!("configs/builtin/{method}_iql.toml");
        let extra: Vec<&str> = if method == "mr" {
            vec![
                "method.learner.td.network.hidden=[16]",
                "method.learner.reward.hidden=[16]",
                "method.learner.reward.reward_steps=30",
            ]
        } else {
            vec![]
        };
        let mut sets = tiny(&extra);
        if method == "mr" {
            sets.remove(0);
        }
        let cfg = config::load(Path::new(&file), &sets).unwrap();
        let full = tmp.path().join(format!("{method}-full"));
        let cut = tmp.path().join(format!("{method}-cut"));
        run::train(&cfg, &opts(&full)).unwrap();
        // "Kill" after the first checkpoint past 25 updates (the one after step 40).
        let s = run::train(
            &cfg,
            &TrainOptions {
                stop_after: Some(25),
                ..opts(&cut)
            },
        )
        .unwrap();
        assert!(!s.finished);
        assert_eq!(s.updates, 41);
        assert!(!cut.join("done.json").exists());
        let s = run::train(
            &cfg,
            &TrainOptions {
                resume: true,
                ..opts(&cut)
            },
        )
        .unwrap();
        assert!(s.finished);
        assert_eq!(
            tensors(&full.join("last.safetensors")),
            tensors(&cut.join("last.safetensors"))
        );
        assert_eq!(
            tensors(&full.join("best.safetensors")),
            tensors(&cut.join("best.safetensors"))
        );
        for f in ["eval.csv", "metrics.csv"] {
            assert_eq!(
                std::fs::read_to_string(full.join(f)).unwrap(),
                std::fs::read_to_string(cut.join(f)).unwrap(),
                "{method} {f}"
            );
        }
        // Resuming a finished run does nothing; resuming with another config is refused.
        assert!(
            run::train(
                &cfg,
                &TrainOptions {
                    resume: true,
                    ..opts(&cut)
                }
            )
            .unwrap()
            .finished
        );
        let other = config::load(
            Path::new(&file),
            &[sets.clone(), vec!["train.seed=9".into()]].concat(),
        )
        .unwrap();
        assert!(run::train(
            &other,
            &TrainOptions {
                resume: true,
                ..opts(&cut)
            }
        )
        .is_err());
    }
}

#[test]
fn divergence_stops_naming_step_and_metric_and_keeps_the_last_good_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("div");
    let cfg = config::load(
        Path::new(PRESET),
        &tiny(&["method.learner.ipl.network.lr=1e10", "train.eval_every=1"]),
    )
    .unwrap();
    let err = run::train(&cfg, &opts(&out)).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("diverged at step"), "{msg}");
    assert!(msg.contains("non-finite"), "{msg}");
    let root = err.downcast_ref::<ipl::core::IplError>();
    assert!(
        matches!(root, Some(ipl::core::IplError::Diverged { .. })),
        "{err:?}"
    );
    assert!(out.join("diverged.txt").exists());
    // The checkpoint before the diverging step is still there, and a run resumes from it.
    let Some(ipl::core::IplError::Diverged { step, .. }) = root else {
        unreachable!()
    };
    assert!(*step >= 1, "diverged at step {step}: pick a smaller lr");
    let meta = run::checkpoint_meta(&out.join("last.safetensors")).unwrap();
    assert_eq!(meta["updates"], step.to_string());
    assert!(msg.contains(&format!("after {step} updates")), "{msg}");
}

#[test]
fn the_binary_trains_evaluates_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_ipl");
    let mut dirs = Vec::new();
    for seed in [1, 2] {
        let out = tmp.path().join(format!("seed{seed}"));
        let mut c = Command::new(bin);
        c.args([
            "train",
            PRESET,
            "--quiet",
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&out);
        for s in tiny(&[]) {
            c.args(["--set", &s]);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dirs.push(out);
    }
    let o = Command::new(bin)
        .args(["eval"])
        .arg(&dirs[0])
        .args(["--checkpoint", "last"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("step 59"), "{text}");
    // Re-evaluating `last` reproduces the final evaluation of the run.
    let eval = std::fs::read_to_string(dirs[0].join("eval.csv")).unwrap();
    let last = eval_return(eval.lines().last().unwrap());
    assert!(
        text.contains(&format!("return {last:.3}")),
        "{text} vs {last}"
    );

    let o = Command::new(bin)
        .arg("report")
        .args(&dirs)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.starts_with("| method | seeds |"), "{table}");
    assert!(table.contains("| IPL-IQL | 2 |"), "{table}");

    // A missing data file is named.
    let o = Command::new(bin)
        .args([
            "train",
            PRESET,
            "--quiet",
            "--set",
            "data={ source = \"files\", preferences = \"/nonexistent/p.npz\" }",
            "--out",
        ])
        .arg(tmp.path().join("missing"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("missing data file /nonexistent/p.npz"),
        "{err}"
    );
}

#[test]
fn a_symlink_loop_or_a_config_that_is_not_utf8_is_named_as_what_it_is() {
    let tmp = tempfile::tempdir().unwrap();
    let looped = tmp.path().join("loop.npz");
    std::os::unix::fs::symlink(&looped, &looped).unwrap();
    let set = format!("data={{ source = \"files\", preferences = {looped:?} }}");
    let cfg = config::load(Path::new(PRESET), &tiny(&[&set])).unwrap();
    let err = format!(
        "{:#}",
        run::train(&cfg, &opts(&tmp.path().join("r"))).unwrap_err()
    );
    assert!(
        err.contains("cannot be read") && err.contains("symbolic links"),
        "{err}"
    );
    // a run directory whose config.toml was overwritten with bytes that are not text
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let out = tmp.path().join("run");
    run::train(&cfg, &opts(&out)).unwrap();
    std::fs::write(out.join(run::CONFIG_FILE), [0xff, 0xfe, 0x00]).unwrap();
    let resume = TrainOptions {
        resume: true,
        ..opts(&out)
    };
    let err = format!("{:#}", run::train(&cfg, &resume).unwrap_err());
    assert!(
        err.contains("config.toml") && err.contains("UTF-8"),
        "{err}"
    );
}

#[test]
fn a_set_value_that_is_broken_toml_is_an_error_naming_the_override() {
    let base = Path::new("configs/builtin/ipl_iql.toml");
    let err = config::load(
        base,
        &["method.learner.ipl.network.hidden=[64,".to_string()],
    )
    .unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("hidden=[64,") && msg.contains("quote"),
        "{msg}"
    );
    // A bare word (a path, a name) is still a string.
    let cfg = config::load(base, &["name=plain-word".to_string()]).unwrap();
    assert_eq!(cfg.name.as_deref(), Some("plain-word"));
}

#[test]
fn a_failed_atomic_write_keeps_the_old_file_and_leaves_no_temporary() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("config.toml");
    run::write_atomic(&file, b"old\n").unwrap();
    run::write_atomic(&file, b"new\n").unwrap();
    assert_eq!(std::fs::read(&file).unwrap(), b"new\n");
    // Renaming onto a non-empty directory fails after the temporary was written: the error
    // names the target and the temporary is gone.
    let target = tmp.path().join("busy");
    std::fs::create_dir(&target).unwrap();
    std::fs::write(target.join("x"), b"x").unwrap();
    let err = format!("{:#}", run::write_atomic(&target, b"data").unwrap_err());
    assert!(err.contains("busy"), "{err}");
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(left.iter().all(|n| !n.ends_with(".tmp")), "{left:?}");
    assert_eq!(std::fs::read(&file).unwrap(), b"new\n");
}

#[test]
fn nmr_reading_replay_windows_trains_and_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let mut sets = tiny(&[
        "method.learner.td.network.hidden=[16]",
        "method.learner.reward={ name = \"nmr\", embed = [8], hidden = 4, head = [4], reward_steps = 30 }",
        "sampler.replay_window=6",
    ]);
    sets.remove(0);
    let cfg = config::load(Path::new("configs/builtin/mr_iql.toml"), &sets).unwrap();
    assert_eq!(cfg.method.label(), "NMR-IQL");
    let (full, cut) = (tmp.path().join("full"), tmp.path().join("cut"));
    run::train(&cfg, &opts(&full)).unwrap();
    // stopped after 41 updates, with the network trained (30 steps) and its window rewards
    // cached; the resumed run starts with an empty cache and computes the same bits
    let stopped = TrainOptions {
        stop_after: Some(35),
        ..opts(&cut)
    };
    assert_eq!(run::train(&cfg, &stopped).unwrap().updates, 41);
    let resume = TrainOptions {
        resume: true,
        ..opts(&cut)
    };
    assert!(run::train(&cfg, &resume).unwrap().finished);
    assert_eq!(
        tensors(&full.join("last.safetensors")),
        tensors(&cut.join("last.safetensors"))
    );
    let metrics = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    assert_eq!(
        metrics,
        std::fs::read_to_string(cut.join("metrics.csv")).unwrap()
    );
    // the windows reach the TD step: without them the run is another
    let plain: Vec<String> = sets
        .iter()
        .filter(|s| !s.starts_with("sampler.replay_window"))
        .cloned()
        .collect();
    let cfg = config::load(Path::new("configs/builtin/mr_iql.toml"), &plain).unwrap();
    let other = tmp.path().join("plain");
    run::train(&cfg, &opts(&other)).unwrap();
    assert_ne!(
        tensors(&full.join("last.safetensors")),
        tensors(&other.join("last.safetensors"))
    );
}

#[test]
fn a_checkpoint_between_evaluations_stops_and_resumes_a_run_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let (full, cut) = (tmp.path().join("full"), tmp.path().join("cut"));
    run::train(&cfg, &opts(&full)).unwrap();
    let every_7 = |o: TrainOptions| TrainOptions {
        checkpoint_every: Some(7),
        ..o
    };
    let stopped = every_7(TrainOptions {
        stop_after: Some(25),
        ..opts(&cut)
    });
    // the first checkpoint past 25 updates: the one at 28 (evaluations come after 21 and 41),
    // in the middle of a metrics row of 10 updates
    let s = run::train(&cfg, &stopped).unwrap();
    assert_eq!((s.finished, s.updates), (false, 28));
    let meta = run::checkpoint_meta(&cut.join("last.safetensors")).unwrap();
    assert_eq!(meta["updates"], "28");
    let never = TrainOptions {
        checkpoint_every: Some(0),
        ..opts(&tmp.path().join("never"))
    };
    let err = format!("{:#}", run::train(&cfg, &never).unwrap_err());
    assert!(err.contains("checkpoint_every must be at least 1"), "{err}");
    let resume = every_7(TrainOptions {
        resume: true,
        ..opts(&cut)
    });
    assert!(run::train(&cfg, &resume).unwrap().finished);
    for ckpt in ["last.safetensors", "best.safetensors"] {
        assert_eq!(
            tensors(&full.join(ckpt)),
            tensors(&cut.join(ckpt)),
            "{ckpt}"
        );
    }
    for f in ["eval.csv", "metrics.csv"] {
        assert_eq!(
            std::fs::read_to_string(full.join(f)).unwrap(),
            std::fs::read_to_string(cut.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn a_run_recorded_before_new_defaulted_fields_resumes_and_a_changed_one_does_not() {
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let stopped = TrainOptions {
        stop_after: Some(20),
        ..opts(&out)
    };
    run::train(&cfg, &stopped).unwrap();
    // As an older ipl wrote it: without the (defaulted) preference model and eval table.
    let recorded = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let older: String = recorded
        .lines()
        .filter(|l| !l.starts_with("preference =") && !l.starts_with("[eval]"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(older, recorded);
    std::fs::write(out.join("config.toml"), &older).unwrap();
    let resume = TrainOptions {
        resume: true,
        ..opts(&out)
    };
    assert!(run::train(&cfg, &resume).unwrap().finished);
    // A real difference is still refused.
    let other = config::load(Path::new(PRESET), &tiny(&["method.learner.ipl.lambda=0.3"])).unwrap();
    let err = format!("{:#}", run::train(&other, &resume).unwrap_err());
    assert!(err.contains("different config"), "{err}");
}

#[test]
fn an_agent_built_in_code_gets_the_run_directory_machinery() {
    use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig};
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("code");
    let built = |init: AgentInit| -> anyhow::Result<_> {
        let ipl = IplConfig {
            network: NetworkConfig {
                hidden: vec![8],
                ..NetworkConfig::default()
            },
            ..IplConfig::default()
        };
        let agent = ipl::algos::methods::ipl_iql(
            ipl,
            IqlConfig::default(),
            ipl::core::L2::default(),
            init,
        )?;
        Ok(Box::new(agent) as Box<dyn ipl::core::OfflineRL + Send>)
    };
    let done = ipl::experiment::train_with(&cfg, &opts(&out), built).unwrap();
    assert!(
        done.finished && out.join(run::LAST_CKPT).exists() && out.join(run::EVAL_FILE).exists()
    );
    // An agent of other widths than the data is refused before any update.
    let wrong = |init: AgentInit| -> anyhow::Result<_> {
        let agent = ipl::algos::methods::ipl_iql(
            IplConfig::default(),
            IqlConfig::default(),
            ipl::core::L2::default(),
            AgentInit {
                obs_dim: 99,
                ..init
            },
        )?;
        Ok(Box::new(agent) as Box<dyn ipl::core::OfflineRL + Send>)
    };
    let err = ipl::experiment::train_with(&cfg, &opts(&tmp.path().join("w")), wrong).unwrap_err();
    assert!(format!("{err:#}").contains("widths"), "{err:#}");
}

#[test]
fn seeds_trained_together_are_bit_identical_to_their_single_seed_runs() {
    use ipl::experiment::seeds::train_seeds;
    let dir = tempfile::tempdir().unwrap();
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let together = dir.path().join("together");
    let summaries = train_seeds(&cfg, &[3, 5], 2, &opts(&together)).unwrap();
    assert!(summaries.iter().all(|s| s.finished && s.updates == 60));
    let read = |p: PathBuf| std::fs::read_to_string(p).unwrap();
    for seed in [3, 5] {
        let mut single = cfg.clone();
        single.train.seed = seed;
        let alone = dir.path().join(format!("alone{seed}"));
        run::train(&single, &opts(&alone)).unwrap();
        let t = together.join(format!("seed{seed}"));
        assert_eq!(
            tensors(&t.join(run::LAST_CKPT)),
            tensors(&alone.join(run::LAST_CKPT)),
            "seed {seed}"
        );
        for f in [run::CONFIG_FILE, run::EVAL_FILE, run::METRICS_FILE] {
            assert_eq!(read(t.join(f)), read(alone.join(f)), "seed {seed}: {f}");
        }
    }
    assert_ne!(
        tensors(&together.join("seed3").join(run::LAST_CKPT)),
        tensors(&together.join("seed5").join(run::LAST_CKPT)),
        "each thread trains its own seed"
    );

    // One seed failing leaves the others' runs whole and is named in the error.
    let partial = dir.path().join("partial");
    std::fs::create_dir_all(partial.join("seed5")).unwrap();
    std::fs::copy(
        together.join("seed5").join(run::CONFIG_FILE),
        partial.join("seed5").join(run::CONFIG_FILE),
    )
    .unwrap();
    let err = format!(
        "{:#}",
        train_seeds(&cfg, &[3, 5], 2, &opts(&partial)).unwrap_err()
    );
    assert!(
        err.contains("1 of 2 seeds failed") && err.contains("seed 5:"),
        "{err}"
    );
    assert!(err.contains("already holds a run"), "{err}");
    assert!(partial.join("seed3").join(run::DONE_FILE).exists());
    let twice = format!(
        "{:#}",
        train_seeds(&cfg, &[4, 4], 2, &opts(&partial)).unwrap_err()
    );
    assert!(twice.contains("seed 4 is given twice"), "{twice}");
    let none = format!(
        "{:#}",
        train_seeds(&cfg, &[4], 0, &opts(&partial)).unwrap_err()
    );
    assert!(none.contains("--jobs: at least 1"), "{none}");
}

#[test]
fn a_second_writer_is_refused_naming_the_holder_and_a_killed_one_leaves_no_stale_lock() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_ipl");
    let out = tmp.path().join("run");
    // A run long enough to still be going while the second process tries.
    let train = |extra: &[&str]| {
        let mut c = Command::new(bin);
        c.args(["train", PRESET, "--quiet", "--resume", "--out"])
            .arg(&out)
            .args(extra);
        for s in tiny(&["train.steps=100000000"]) {
            c.args(["--set", &s]);
        }
        c
    };
    let mut first = train(&[]).spawn().unwrap();
    let lock = out.join(ipl::experiment::lock::LOCK_FILE);
    let pid = first.id().to_string();
    let start = std::time::Instant::now();
    // The holder writes its pid into the lock file once it holds the lock, and a checkpoint
    // at its first evaluation (step 0).
    while std::fs::read_to_string(&lock).map_or(true, |s| s.trim() != pid)
        || !out.join("last.safetensors").exists()
    {
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first run ended early"
        );
        assert!(
            start.elapsed().as_secs() < 120,
            "the first run never took the lock"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = train(&[]).output().unwrap();
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains(&format!(
            "run directory {} is in use by process {pid}",
            out.display()
        )),
        "{err}"
    );
    assert!(
        first.try_wait().unwrap().is_none(),
        "the refused process stopped the first"
    );
    // kill -9: the OS drops the lock with the process, so a resume takes it at once.
    first.kill().unwrap();
    first.wait().unwrap();
    let third = train(&["--stop-after", "1"]).output().unwrap();
    assert!(
        third.status.success(),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );
}

#[test]
fn a_resume_refuses_emptied_logs_and_names_an_empty_or_cut_config() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config::load(Path::new(PRESET), &tiny(&[])).unwrap();
    let stopped = |name: &str| {
        let out = tmp.path().join(name);
        let s = run::train(
            &cfg,
            &TrainOptions {
                stop_after: Some(25),
                ..opts(&out)
            },
        )
        .unwrap();
        assert!(!s.finished);
        out
    };
    let resume = |out: &Path| {
        run::train(
            &cfg,
            &TrainOptions {
                resume: true,
                ..opts(out)
            },
        )
        .map_err(|e| format!("{e:#}"))
    };
    // eval.csv emptied (header kept, or nothing at all) and metrics.csv cut short
    let cases = [
        ("eval.csv", None),
        ("eval.csv", Some("")),
        ("metrics.csv", Some("step,x\n")),
    ];
    for (k, (file, text)) in cases.into_iter().enumerate() {
        let out = stopped(&format!("logs{k}"));
        let path = out.join(file);
        let kept = match text {
            None => std::fs::read_to_string(&path)
                .unwrap()
                .lines()
                .next()
                .unwrap()
                .to_string(),
            Some(t) => t.to_string(),
        };
        std::fs::write(&path, kept).unwrap();
        let err = resume(&out).unwrap_err();
        assert!(
            err.contains(&format!("{}: holds 0 rows", path.display())) && err.contains("history"),
            "{err}"
        );
        // nothing was lost on the refusal: the checkpoint and the other log are untouched
        assert!(out.join("last.safetensors").exists());
    }
    // config.toml empty, or cut in the middle of a table
    let out = stopped("config");
    let path = out.join(run::CONFIG_FILE);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, "").unwrap();
    let err = resume(&out).unwrap_err();
    assert!(
        err.contains(&format!("{} is empty", path.display())) && err.contains("remove"),
        "{err}"
    );
    std::fs::write(&path, &text[..text.len() / 2]).unwrap();
    let err = resume(&out).unwrap_err();
    assert!(
        err.contains("cannot be read as a run config") && err.contains("cut short"),
        "{err}"
    );
    // the recovery the message gives: remove it and resume; the run finishes from its checkpoint
    std::fs::remove_file(&path).unwrap();
    let s = resume(&out).unwrap();
    assert!(s.finished);
}
