//! `ipl sweep`: a grid of runs (cartesian product over `[grid]` keys, zipped `[paired]` keys, ×
//! the base configs) as a manifest, and three ways to run it: locally with at most N at once,
//! as a SLURM job array, or as a Kubernetes Indexed Job. Every run is idempotent (`--resume`),
//! so a preempted task restarts where its last checkpoint left it, and finished runs are skipped.
//!
//! ```toml
//! base = ["../d4rl/hopper-medium-replay-v2/ipl_iql.toml"]  # relative to the sweep file
//! out = "runs/lambda"                                     # relative to the working directory
//! set = ["train.eval_episodes=10"]                        # applied to every run
//! [grid]
//! "method.learner.ipl.lambda" = [0.1, 0.5, 2.0]
//! "train.seed" = [1, 2, 3]
//! [paired]                                                # zipped: one axis of the product
//! "data.preferences" = ["a.npz", "b.npz"]
//! "data.replay" = ["a_replay.npz", "b_replay.npz"]
//! ```

use super::lock::WriterLock;
use super::run::{self, TrainOptions, DONE_FILE};
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A sweep file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Base configs (relative to the sweep file); each is crossed with the grid.
    pub base: Vec<PathBuf>,
    /// Where the run directories go (default: `runs/<sweep stem>`).
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Overrides applied to every run before the grid's.
    #[serde(default)]
    pub set: Vec<String>,
    /// Keys whose value lists are crossed.
    #[serde(default)]
    pub grid: toml::Table,
    /// Keys whose value lists (of one length) are zipped into one axis.
    #[serde(default)]
    pub paired: toml::Table,
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestRun {
    /// Its index (the array task id).
    pub index: usize,
    /// The base config.
    pub config: PathBuf,
    /// Its overrides (`key=value`, TOML values).
    pub set: Vec<String>,
    /// Its run directory.
    pub out: PathBuf,
}

/// The expanded sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The sweep file it came from.
    pub sweep: PathBuf,
    /// Every run, in index order.
    pub runs: Vec<ManifestRun>,
}

fn values(key: &str, v: &toml::Value) -> Result<Vec<toml::Value>> {
    match v {
        toml::Value::Array(a) if !a.is_empty() => Ok(a.clone()),
        _ => bail!("sweep key {key:?}: expected a non-empty list of values"),
    }
}

fn show(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => Path::new(s)
            .file_stem()
            .map_or(s.clone(), |f| f.to_string_lossy().into_owned()),
        other => other.to_string(),
    }
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.=,".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Expands a sweep file into its manifest (checking that every run's config parses).
pub fn expand(path: &Path, out: Option<&Path>) -> Result<Manifest> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let sweep: SweepFile = toml::from_str(&text).map_err(|e| {
        anyhow!(
            "{}: {}",
            path.display(),
            super::config::suggest(&e.to_string())
        )
    })?;
    if sweep.base.is_empty() {
        bail!("{}: `base` lists no config", path.display());
    }
    let root = path.parent().unwrap_or(Path::new(""));
    let out = out
        .map(Path::to_path_buf)
        .or(sweep.out.clone())
        .unwrap_or_else(|| PathBuf::from("runs").join(path.file_stem().unwrap_or_default()));
    // Axes: each grid key, then the paired keys as one axis.
    let mut axes: Vec<Vec<Vec<(String, toml::Value)>>> = Vec::new();
    for (k, v) in &sweep.grid {
        axes.push(
            values(k, v)?
                .into_iter()
                .map(|x| vec![(k.clone(), x)])
                .collect(),
        );
    }
    if !sweep.paired.is_empty() {
        let cols: Vec<(String, Vec<toml::Value>)> = sweep
            .paired
            .iter()
            .map(|(k, v)| Ok((k.clone(), values(k, v)?)))
            .collect::<Result<_>>()?;
        let n = cols[0].1.len();
        if let Some((k, c)) = cols.iter().find(|(_, c)| c.len() != n) {
            bail!(
                "paired key {k:?} has {} values, {:?} has {n}",
                c.len(),
                cols[0].0
            );
        }
        axes.push(
            (0..n)
                .map(|i| {
                    cols.iter()
                        .map(|(k, c)| (k.clone(), c[i].clone()))
                        .collect()
                })
                .collect(),
        );
    }
    let mut combos: Vec<Vec<(String, toml::Value)>> = vec![vec![]];
    for axis in &axes {
        combos = combos
            .iter()
            .flat_map(|c| axis.iter().map(move |a| [c.clone(), a.clone()].concat()))
            .collect();
    }
    // A base's path without `..`, extension and the folders all bases share names its runs.
    let names: Vec<Vec<String>> = sweep
        .base
        .iter()
        .map(|b| {
            b.with_extension("")
                .components()
                .filter_map(|c| match c {
                    std::path::Component::Normal(n) => Some(sanitize(&n.to_string_lossy())),
                    _ => None,
                })
                .collect()
        })
        .collect();
    let mut common = 0;
    while names
        .iter()
        .all(|n| n.len() > common + 1 && n[common] == names[0][common])
    {
        common += 1;
    }
    let mut runs = Vec::new();
    for (base, name) in sweep.base.iter().zip(&names) {
        let config = root.join(base);
        let stem = name[common..].join("/");
        for combo in &combos {
            let mut set = sweep.set.clone();
            set.extend(combo.iter().map(|(k, v)| format!("{k}={v}")));
            super::config::load(&config, &set)
                .with_context(|| format!("sweep run {} ({})", runs.len(), set.join(" ")))?;
            let name = combo
                .iter()
                .map(|(k, v)| format!("{}={}", k.rsplit('.').next().unwrap_or(k), show(v)))
                .collect::<Vec<_>>()
                .join(",");
            let dir = if name.is_empty() {
                stem.clone()
            } else {
                format!("{stem}/{}", sanitize(&name))
            };
            runs.push(ManifestRun {
                index: runs.len(),
                config: config.clone(),
                set,
                out: out.join(dir),
            });
        }
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(r) = runs.iter().find(|r| !seen.insert(r.out.clone())) {
        bail!(
            "two runs of the sweep share the directory {}",
            r.out.display()
        );
    }
    Ok(Manifest {
        sweep: path.to_path_buf(),
        runs,
    })
}

impl Manifest {
    /// Writes the manifest as JSON.
    pub fn write(&self, path: &Path) -> Result<()> {
        if let Some(p) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(p)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(self)? + "\n")?;
        Ok(())
    }

    /// Reads a manifest.
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Ok(serde_json::from_str(&text)?)
    }

    /// Runs not finished yet.
    pub fn pending(&self) -> Vec<usize> {
        self.runs
            .iter()
            .filter(|r| !r.out.join(DONE_FILE).exists())
            .map(|r| r.index)
            .collect()
    }
}

/// Runs (or resumes, or skips when finished) run `index` of a manifest; true when it ran.
pub fn run_index(manifest: &Manifest, index: usize, progress: bool) -> Result<bool> {
    let r = manifest.runs.get(index).ok_or_else(|| {
        anyhow!(
            "index {index} is out of range: the manifest has {} runs",
            manifest.runs.len()
        )
    })?;
    if r.out.join(DONE_FILE).exists() {
        return Ok(false);
    }
    let cfg = super::config::load(&r.config, &r.set)?;
    run::train(
        &cfg,
        &TrainOptions {
            out: r.out.clone(),
            resume: true,
            progress,
            ..TrainOptions::default()
        },
    )?;
    Ok(true)
}

/// Runs every pending run of the manifest at `path` with at most `jobs` child processes of `exe`
/// (`exe sweep run-index MANIFEST I`); returns (ran, skipped). One local sweep per manifest at
/// a time: a second is refused naming the first's pid (each run also locks its directory).
pub fn run_local(exe: &Path, path: &Path, jobs: usize) -> Result<(usize, usize)> {
    let _lock = WriterLock::file(
        &path.with_extension("lock"),
        &format!("sweep manifest {}", path.display()),
    )?;
    let m = Manifest::read(path)?;
    let pending = m.pending();
    let skipped = m.runs.len() - pending.len();
    let mut queue = pending.iter().copied();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut ran = 0;
    loop {
        while running.len() < jobs.max(1) {
            let Some(i) = queue.next() else { break };
            let log = std::fs::File::create(path.with_extension(format!("{i}.log")))?;
            let child = std::process::Command::new(exe)
                .args(["sweep", "run-index"])
                .arg(path)
                .arg(i.to_string())
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            running.push((i, child));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        let mut k = 0;
        while k < running.len() {
            if let Some(status) = running[k].1.try_wait()? {
                let (i, _) = running.swap_remove(k);
                if status.success() {
                    ran += 1;
                } else {
                    failed.push(i);
                }
            } else {
                k += 1;
            }
        }
    }
    if !failed.is_empty() {
        bail!(
            "sweep runs {failed:?} failed; see {}.<index>.log",
            path.with_extension("").display()
        );
    }
    Ok((ran, skipped))
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// A SLURM job-array script: `sbatch --array=0-(N−1)%K`, each task running its index.
pub fn slurm_script(
    m: &Manifest,
    manifest: &Path,
    exe: &str,
    max_parallel: usize,
    extra: &[String],
) -> String {
    let n = m.runs.len();
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "#SBATCH --job-name=ipl-sweep\n#SBATCH --array=0-{}%{max_parallel}\n",
        n.saturating_sub(1)
    ));
    s.push_str("#SBATCH --output=slurm-%A_%a.out\n#SBATCH --requeue\n");
    for e in extra {
        s.push_str(&format!("#SBATCH {e}\n"));
    }
    s.push_str(
        "# Submit with: sbatch THIS_FILE. Runs resume from their last checkpoint when requeued.\n",
    );
    s.push_str("set -euo pipefail\n");
    s.push_str(&format!(
        "exec {} sweep run-index {} \"$SLURM_ARRAY_TASK_ID\"\n",
        shell_quote(exe),
        shell_quote(&manifest.display().to_string())
    ));
    s
}

/// A Kubernetes Indexed Job running every index of the manifest.
pub fn k8s_job(
    m: &Manifest,
    manifest: &Path,
    exe: &str,
    image: &str,
    max_parallel: usize,
) -> String {
    let q = |s: &str| serde_json::to_string(s).expect("string");
    format!(
        "apiVersion: batch/v1
kind: Job
metadata:
  name: ipl-sweep
spec:
  completionMode: Indexed
  completions: {n}
  parallelism: {max_parallel}
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: ipl
          image: {image}
          command:
            - /bin/sh
            - -c
            - {cmd}
",
        n = m.runs.len(),
        image = q(image),
        cmd = q(&format!(
            "exec {} sweep run-index {} \"$JOB_COMPLETION_INDEX\"",
            shell_quote(exe),
            shell_quote(&manifest.display().to_string())
        )),
    )
}
