//! Presets in configs/ and `ipl sweep`: every preset parses, paper presets name their missing
//! data, manifests expand (grid × paired × base), local runs skip finished ones, and the SLURM /
//! Kubernetes files are valid and their commands run.

mod common;

use common::tomls;
use ipl::experiment::config;
use ipl::experiment::lock::WriterLock;
use ipl::experiment::run::{self, BuiltinSource, FilesSource, TrainOptions};
use ipl::experiment::sweep::{expand, Manifest};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[test]
fn every_preset_parses_and_paper_presets_name_their_missing_data() {
    let mut files = Vec::new();
    tomls(Path::new("configs"), &mut files);
    files.sort();
    let (mut presets, mut sweeps) = (0, 0);
    for f in &files {
        if f.starts_with("configs/sweeps") {
            let m = expand(f, Some(Path::new("/tmp/unused")))
                .unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
            assert!(!m.runs.is_empty());
            sweeps += 1;
            continue;
        }
        // Without the simulator features the paper presets are refused naming the feature
        // (docs/algorithm.md §6); with evaluation off they get as far as the missing data.
        let cfg = config::load(f, &[]).unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
        presets += 1;
        if let Err(e) = cfg.eval_task() {
            assert!(
                format!("{e:#}").contains("--features"),
                "{}: {e:#}",
                f.display()
            );
        }
        let cfg = config::load(f, &["eval.env=\"none\"".to_string()]).unwrap();
        // A checkout that has generated or converted a preset's data (docs/RESULTS.md) would
        // train it here instead: only a preset whose file is missing can be checked for it.
        if let Some(files) = cfg.data.view::<FilesSource>("files") {
            if files.preferences.exists() {
                continue;
            }
            let tmp = tempfile::tempdir().unwrap();
            let err = run::train(
                &cfg,
                &TrainOptions {
                    out: tmp.path().join("r"),
                    ..Default::default()
                },
            )
            .unwrap_err();
            let msg = format!("{err:#}");
            assert!(
                msg.contains("missing data file data/"),
                "{}: {msg}",
                f.display()
            );
        }
    }
    // 3 built-in + 36 D4RL + 36 robomimic + 40 MetaWorld + 20 parameter-efficiency presets, and
    // 2 built-in + 4 MetaWorld online ones.
    assert_eq!(presets, 141);
    assert_eq!(sweeps, 13);
    let ablations = Path::new("configs/sweeps/ablations_hopper_labels.toml");
    assert_eq!(expand(ablations, None).unwrap().runs.len(), 3 * 3);
    let lift_ablations = Path::new("configs/sweeps/ablations_lift_labels.toml");
    assert_eq!(expand(lift_ablations, None).unwrap().runs.len(), 3 * 3);
    let efficiency = Path::new("configs/sweeps/parameter_efficiency_short.toml");
    assert_eq!(expand(efficiency, None).unwrap().runs.len(), 6 * 2 * 3);
    let lift = Path::new("configs/sweeps/lift_ph_labels.toml");
    assert_eq!(expand(lift, None).unwrap().runs.len(), 2 * 3);
    let lambda = expand(Path::new("configs/sweeps/lambda_robomimic.toml"), None).unwrap();
    assert_eq!(lambda.runs.len(), 2 * 3 * 4);
    assert_eq!(
        expand(
            Path::new("configs/sweeps/metaworld_data_scaling.toml"),
            None
        )
        .unwrap()
        .runs
        .len(),
        10 * 4 * 5
    );
    // The MetaWorld cells docs/RESULTS.md reports: 2 tasks × 2 methods × 2 budgets × 3 seeds.
    let short = Path::new("configs/sweeps/metaworld_data_scaling_short.toml");
    assert_eq!(expand(short, None).unwrap().runs.len(), 2 * 2 * 2 * 3);
    // The online cells: IPL-SAC and PEBBLE on drawer-open × 3 seeds.
    let online = Path::new("configs/sweeps/metaworld_online_short.toml");
    assert_eq!(expand(online, None).unwrap().runs.len(), 2 * 3);
    // The parameter-efficiency table: 5 tasks × 4 models × 4 query budgets × 5 seeds.
    let pe = expand(Path::new("configs/sweeps/parameter_efficiency.toml"), None).unwrap();
    assert_eq!(pe.runs.len(), 5 * 4 * 4 * 5);
}

fn write_sweep(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("s.toml");
    let base = std::fs::canonicalize("configs/builtin/ipl_iql.toml").unwrap();
    std::fs::write(
        &p,
        format!("base = [{:?}]\n{body}", base.display().to_string()),
    )
    .unwrap();
    p
}

const TINY: &str = r#"set = ["method.learner.ipl.network.hidden=[8]", "data.task.pairs=40",
  "data.task.generator.expert=2", "data.task.generator.noisy_expert=2",
  "data.task.generator.wrong_goal=2", "data.task.generator.random=2",
  "sampler.replay_batch=16", "sampler.pref_batch=4", "train.steps=20", "train.log_every=10",
  "train.eval_every=10", "train.eval_episodes=1"]
"#;

/// A sweep of [`TINY`] runs over the grid or paired tables `tables`.
fn tiny_sweep(dir: &Path, tables: &str) -> PathBuf {
    write_sweep(dir, &format!("{TINY}{tables}"))
}

#[test]
fn manifests_cross_grid_keys_and_zip_paired_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tiny_sweep(
        tmp.path(),
        "[grid]\n\"train.seed\" = [1, 2]\n[paired]\n\"data.task.pairs\" = [40, 60]\n\"sampler.pref_batch\" = [4, 8]\n",
    );
    let m = expand(&s, Some(&tmp.path().join("out"))).unwrap();
    assert_eq!(m.runs.len(), 4);
    let combos: Vec<(u64, usize, usize)> = m
        .runs
        .iter()
        .map(|r| {
            let c = config::load(&r.config, &r.set).unwrap();
            let builtin: BuiltinSource = c.data.view("builtin").expect("built-in data");
            (c.train.seed, builtin.task.pairs, c.sampler.pref_batch)
        })
        .collect();
    assert_eq!(combos, [(1, 40, 4), (1, 60, 8), (2, 40, 4), (2, 60, 8)]);
    let dirs: std::collections::HashSet<_> = m.runs.iter().map(|r| r.out.clone()).collect();
    assert_eq!(dirs.len(), 4);
    assert!(
        m.runs[1].out.ends_with("seed=1,pairs=60,pref_batch=8"),
        "{:?}",
        m.runs[1].out
    );
    // The manifest round-trips.
    m.write(&tmp.path().join("m.json")).unwrap();
    assert_eq!(Manifest::read(&tmp.path().join("m.json")).unwrap(), m);

    let bad = write_sweep(
        tmp.path(),
        "[paired]\n\"train.seed\" = [1, 2]\n\"data.task.pairs\" = [40]\n",
    );
    assert!(format!("{:#}", expand(&bad, None).unwrap_err()).contains("paired key"));
    let bad = write_sweep(tmp.path(), "[grids]\n\"train.seed\" = [1]\n");
    assert!(format!("{:#}", expand(&bad, None).unwrap_err()).contains("did you mean `grid`?"));
    let bad = write_sweep(tmp.path(), "[grid]\n\"train.sed\" = [1]\n");
    assert!(format!("{:#}", expand(&bad, None).unwrap_err()).contains("did you mean `seed`?"));
}

/// `ipl sweep <sweep> --out <out> <extra…>`, run to its end.
fn sweep(sweep: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ipl"))
        .args(["sweep"])
        .arg(sweep)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// `ipl sweep run-index <manifest> <index>`, run to its end.
fn run_index(manifest: &Path, index: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ipl"))
        .args(["sweep", "run-index"])
        .arg(manifest)
        .arg(index)
        .output()
        .unwrap()
}

/// Asserts that a command succeeded, showing its stderr when not.
fn assert_success(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn local_runs_skip_finished_ones_and_slurm_and_k8s_files_run_their_indices() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tiny_sweep(tmp.path(), "[grid]\n\"train.seed\" = [1, 2, 3]\n");
    let out = tmp.path().join("out");
    let o = sweep(
        &s,
        &out,
        &[
            "--slurm",
            "--k8s",
            "--max-parallel",
            "2",
            "--sbatch=--partition=cpu",
        ],
    );
    assert_success(&o);
    let manifest = out.join("manifest.json");
    let m = Manifest::read(&manifest).unwrap();
    assert_eq!(m.pending().len(), 3);
    slurm_script_runs_its_task_id(&out, &m);
    k8s_job_runs_its_index(&out, &m);
    local_runs_skip_finished_ones(&s, &out, &manifest);
    let o = run_index(&manifest, "2");
    assert!(String::from_utf8_lossy(&o.stdout).contains("already finished"));
    let o = run_index(&manifest, "3");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("out of range"));
}

/// SLURM: valid bash, the array spans the manifest, and the script runs its task id (0) here.
fn slurm_script_runs_its_task_id(out: &Path, m: &Manifest) {
    let script = out.join("sweep.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(
        text.contains("#SBATCH --array=0-2%2\n") && text.contains("#SBATCH --partition=cpu\n"),
        "{text}"
    );
    assert!(Command::new("bash")
        .arg("-n")
        .arg(&script)
        .status()
        .unwrap()
        .success());
    let o = Command::new("bash")
        .arg(&script)
        .env("SLURM_ARRAY_TASK_ID", "0")
        .output()
        .unwrap();
    assert_success(&o);
    assert!(m.runs[0].out.join("done.json").exists());
}

/// K8s: an Indexed Job over the manifest whose container command runs its index (1) here.
fn k8s_job_runs_its_index(out: &Path, m: &Manifest) {
    let yaml = std::fs::read_to_string(out.join("sweep-job.yaml")).unwrap();
    for want in [
        "apiVersion: batch/v1\n",
        "kind: Job\n",
        "  completionMode: Indexed\n",
        "  completions: 3\n",
        "  parallelism: 2\n",
    ] {
        assert!(yaml.contains(want), "{want:?} in\n{yaml}");
    }
    assert!(!yaml.contains('\t'));
    let cmd_line = yaml
        .lines()
        .last()
        .unwrap()
        .trim()
        .strip_prefix("- ")
        .unwrap();
    let cmd: String = serde_json::from_str(cmd_line).unwrap();
    let o = Command::new("sh")
        .args(["-c", &cmd])
        .env("JOB_COMPLETION_INDEX", "1")
        .output()
        .unwrap();
    assert_success(&o);
    assert!(m.runs[1].out.join("done.json").exists());
}

/// Local (after SLURM and K8s ran runs 0 and 1): runs only the one left, then nothing; and
/// refuses a second local sweep while the manifest's lock is held.
fn local_runs_skip_finished_ones(s: &Path, out: &Path, manifest: &Path) {
    let local = |want: &str| {
        let o = sweep(s, out, &["--local", "-j", "2"]);
        let text = String::from_utf8_lossy(&o.stdout);
        assert_success(&o);
        assert!(text.contains(want), "{text}");
    };
    local("ran 1 runs, skipped 2 finished ones");
    local("ran 0 runs, skipped 3 finished ones");
    // One local sweep per manifest: while another process (this test) holds the manifest's
    // lock, a second `sweep --local` is refused at once, naming the holder.
    let held = WriterLock::file(&manifest.with_extension("lock"), "the test's").unwrap();
    let o = sweep(s, out, &["--local"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let holder = format!(
        "sweep manifest {} is in use by process {}",
        manifest.display(),
        std::process::id()
    );
    assert!(err.contains(&holder), "{err}");
    drop(held);
    local("ran 0 runs, skipped 3 finished ones");
}
