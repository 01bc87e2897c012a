//! The experiment subcommands' arguments and entry points (the `ipl` binary only dispatches).

use super::{config, plot, report, run, sweep};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

/// `ipl train CONFIG [--seed N | --seeds 1,2,3 [--jobs J]] [--set key=value]… [--out DIR] [--resume]`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The run config (TOML).
    pub config: PathBuf,
    /// Seed (overrides train.seed).
    #[arg(long, conflicts_with = "seeds")]
    pub seed: Option<u64>,
    /// Several seeds in this process, one run directory each (`<out>/seed<N>`, `--out`
    /// defaulting to `runs/<config stem>`), each bit-identical to its own `--seed N` run.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// With `--seeds`: how many seeds train at once, one thread each (default: the cores).
    #[arg(long, requires = "seeds")]
    pub jobs: Option<usize>,
    /// Override a field: `--set method.learner.ipl.lambda=0.3` (value parsed as TOML).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Run directory (default: `runs/<config stem>/seed<N>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from the run directory's last checkpoint (starts afresh if there is none).
    #[arg(long)]
    pub resume: bool,
    /// Stop at the first checkpoint after this many updates (simulates preemption).
    #[arg(long, hide = true)]
    pub stop_after: Option<u64>,
    /// Also checkpoint every N updates between evaluations (environment steps for an online
    /// run), for machines that may stop a run; the results do not depend on N.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    /// The resolved config (file, then `--set`, then `--seed`).
    pub fn resolve(&self) -> Result<config::RunConfig> {
        let mut set = self.set.clone();
        if let Some(s) = self.seed {
            set.push(format!("train.seed={s}"));
        }
        config::load(&self.config, &set)
    }

    /// Runs it.
    pub fn run(self) -> Result<()> {
        let cfg = self.resolve()?;
        let stem_dir = || {
            let stem = self
                .config
                .file_stem()
                .map_or("run".into(), |s| s.to_string_lossy().into_owned());
            PathBuf::from("runs").join(stem)
        };
        let opts = |out: PathBuf| run::TrainOptions {
            out,
            resume: self.resume,
            stop_after: self.stop_after,
            checkpoint_every: self.checkpoint_every,
            progress: !self.quiet,
        };
        if !self.seeds.is_empty() {
            let parent = self.out.clone().unwrap_or_else(stem_dir);
            let jobs = self.jobs.unwrap_or_else(|| {
                std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
            });
            let summaries =
                super::seeds::train_seeds(&cfg, &self.seeds, jobs, &opts(parent.clone()))?;
            for (seed, s) in self.seeds.iter().zip(&summaries) {
                print_summary(&parent.join(format!("seed{seed}")), s);
            }
            return Ok(());
        }
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| stem_dir().join(format!("seed{}", cfg.train.seed)));
        let s = run::train(&cfg, &opts(out.clone()))?;
        print_summary(&out, &s);
        Ok(())
    }
}

/// The line `ipl train` prints for a run.
fn print_summary(out: &Path, s: &run::RunSummary) {
    let ev = s.last_eval.map_or(String::new(), |e| {
        format!(", last eval return {:.3}", e.return_mean)
    });
    let state = if s.finished { "finished" } else { "stopped" };
    println!("{}: {state} after {} updates{ev}", out.display(), s.updates);
}

/// `ipl eval RUN_DIR [--checkpoint best|last] [--episodes N]`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Which checkpoint.
    #[arg(long, default_value = "best", value_parser = ["best", "last"])]
    pub checkpoint: String,
    /// Episodes (default: the run's train.eval_episodes).
    #[arg(long)]
    pub episodes: Option<usize>,
}

impl EvalArgs {
    /// Runs it.
    pub fn run(self) -> Result<()> {
        let e = run::eval_run(&self.run_dir, &self.checkpoint, self.episodes)?;
        println!(
            "{} ({}, step {}): return {:.3} ± {:.3}, success {:.2}",
            self.run_dir.display(),
            self.checkpoint,
            e.step,
            e.return_mean,
            e.return_std,
            e.success_rate
        );
        Ok(())
    }
}

/// `ipl report RUN_DIR…`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Run directories (seeds of one label are aggregated).
    #[arg(required = true)]
    pub run_dirs: Vec<PathBuf>,
}

impl ReportArgs {
    /// Runs it.
    pub fn run(self) -> Result<()> {
        print!("{}", report::report(&self.run_dirs)?);
        Ok(())
    }
}

/// `ipl plot RUN_DIR… --out FILE`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories (seeds of one label form one mean ± std band).
    #[arg(required = true)]
    pub run_dirs: Vec<PathBuf>,
    /// Output path; `.png` and `.svg` are written beside each other.
    #[arg(long)]
    pub out: PathBuf,
    /// Chart title.
    #[arg(long, default_value = "learning curves")]
    pub title: String,
}

impl PlotArgs {
    /// Runs it.
    pub fn run(self) -> Result<()> {
        let (png, svg) = plot::plot(&self.run_dirs, &self.out, &self.title)?;
        println!("wrote {} and {}", png.display(), svg.display());
        Ok(())
    }
}

/// `ipl sweep SWEEP.toml [--out DIR] [--local -j N | --slurm | --k8s]`, or
/// `ipl sweep run-index MANIFEST I`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    /// Run one index of a manifest.
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep file (TOML: base, grid, paired, set, out).
    pub sweep: Option<PathBuf>,
    /// Where the manifest and run directories go (default: the sweep's `out`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run every unfinished run here.
    #[arg(long)]
    pub local: bool,
    /// With --local: runs at once.
    #[arg(short = 'j', long, default_value_t = 1)]
    pub jobs: usize,
    /// Write a SLURM job-array script (OUT/sweep.sbatch).
    #[arg(long)]
    pub slurm: bool,
    /// Write a Kubernetes Indexed Job (OUT/sweep-job.yaml).
    #[arg(long)]
    pub k8s: bool,
    /// Array/Job parallelism (SLURM `%K`, K8s `parallelism`).
    #[arg(long, default_value_t = 16)]
    pub max_parallel: usize,
    /// Extra `#SBATCH` lines, e.g. `--sbatch=--partition=gpu`.
    #[arg(long = "sbatch")]
    pub sbatch: Vec<String>,
    /// Container image of the K8s job.
    #[arg(long, default_value = "ipl:latest")]
    pub image: String,
    /// The `ipl` command the scripts call (default: this executable).
    #[arg(long)]
    pub ipl: Option<String>,
}

/// `ipl sweep` subcommands.
#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Run (or resume; skip when finished) one run of a manifest.
    RunIndex {
        /// The manifest (`manifest.json`).
        manifest: PathBuf,
        /// The run's index.
        index: usize,
    },
}

impl SweepArgs {
    /// Runs it.
    pub fn run(self) -> Result<()> {
        if let Some(SweepCommand::RunIndex { manifest, index }) = self.command {
            let m = sweep::Manifest::read(&manifest)?;
            let ran = sweep::run_index(&m, index, false)?;
            let r = &m.runs[index];
            println!(
                "{}: {}",
                r.out.display(),
                if ran { "finished" } else { "already finished" }
            );
            return Ok(());
        }
        let file = self
            .sweep
            .ok_or_else(|| anyhow::anyhow!("give a sweep file or `run-index`"))?;
        let m = sweep::expand(&file, self.out.as_deref())?;
        let dir = match &self.out {
            Some(d) => d.clone(),
            None => sweep_out(&file)?,
        };
        let manifest = dir.join("manifest.json");
        m.write(&manifest)?;
        println!(
            "{}: {} runs, {} pending",
            manifest.display(),
            m.runs.len(),
            m.pending().len()
        );
        let exe = match self.ipl {
            Some(e) => e,
            None => std::env::current_exe()?.display().to_string(),
        };
        let abs = std::path::absolute(&manifest)?;
        if self.slurm {
            let p = dir.join("sweep.sbatch");
            run::write_atomic(
                &p,
                sweep::slurm_script(&m, &abs, &exe, self.max_parallel, &self.sbatch).as_bytes(),
            )?;
            println!(
                "wrote {} (submit with: sbatch {})",
                p.display(),
                p.display()
            );
        }
        if self.k8s {
            let p = dir.join("sweep-job.yaml");
            run::write_atomic(
                &p,
                sweep::k8s_job(&m, &abs, &exe, &self.image, self.max_parallel).as_bytes(),
            )?;
            println!("wrote {} (kubectl apply -f {})", p.display(), p.display());
        }
        if self.local {
            let (ran, skipped) =
                sweep::run_local(Path::new(&std::env::current_exe()?), &manifest, self.jobs)?;
            println!("ran {ran} runs, skipped {skipped} finished ones");
        }
        Ok(())
    }
}

/// The sweep file's `out` (default `runs/<stem>`).
fn sweep_out(file: &Path) -> Result<PathBuf> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let s: sweep::SweepFile =
        toml::from_str(&text).with_context(|| format!("sweep file {}", file.display()))?;
    Ok(s.out
        .unwrap_or_else(|| PathBuf::from("runs").join(file.file_stem().unwrap_or_default())))
}
