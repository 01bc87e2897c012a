//! The `ipl` command line (feature `cli`): data tools (`ipl data inspect|convert`) and the
//! experiment subcommands of [`super::cli`]. Kept thin on purpose: it parses arguments and
//! prints; detection, checks and conversions live in `ipl_data::formats`, experiments in
//! [`crate::experiment`]. HDF5 formats (D4RL, robomimic, Minari) need the `hdf5` feature.

use super::cli::{EvalArgs, PlotArgs, ReportArgs, SweepArgs, TrainArgs};
use clap::{Args, Parser, Subcommand};
use ipl_data::{convert, inspect_with, ConvertOptions, JoinOptions};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "ipl", version, about = "Inverse Preference Learning tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect and convert data files.
    #[command(subcommand)]
    Data(DataCommand),
    /// Train one run from a config into a run directory (logs, evaluation, checkpoints).
    Train(TrainArgs),
    /// Re-evaluate a run's checkpoint.
    Eval(EvalArgs),
    /// Aggregate seeds into final value and max-of-mean, as a Markdown table.
    Report(ReportArgs),
    /// Learning curves (mean ± std band per label) to PNG and SVG.
    Plot(PlotArgs),
    /// Expand a sweep into a manifest; run it locally, or write SLURM / Kubernetes jobs.
    Sweep(SweepArgs),
}

#[derive(Subcommand)]
enum DataCommand {
    /// Print what a file holds: format, sizes, label counts, episodes, return range.
    Inspect {
        /// A file, a label or Minari folder, or a Minari dataset ID.
        file: PathBuf,
        #[command(flatten)]
        opts: Opts,
    },
    /// Convert between D4RL / robomimic / Minari / PT / Uni-RLHF and the ipl formats.
    ///
    /// OUT's extension picks the format: `.npz` (ipl preference or transition npz) or
    /// `.hdf5`/`.h5` (D4RL layout).
    Convert {
        /// Input: a file, a label or Minari folder, or a Minari dataset ID.
        input: PathBuf,
        /// Output file.
        output: PathBuf,
        #[command(flatten)]
        opts: Opts,
    },
}

#[derive(Args)]
struct Opts {
    /// For a label set: the D4RL or robomimic file its indices address.
    #[arg(long)]
    replay: Option<PathBuf>,
    /// Discount γ of the transition views.
    #[arg(long, default_value_t = 0.99)]
    gamma: f32,
    /// D4RL: scale rewards by 1000 / (max − min episode return).
    #[arg(long)]
    normalize_reward: bool,
    /// For a label set: segment length (default: from the file names, else 100).
    #[arg(long)]
    segment_len: Option<usize>,
    /// For a label set: take only the last N labelled queries.
    #[arg(long)]
    num_query: Option<usize>,
    /// For a label set: clip actions to ±this before slicing.
    #[arg(long, default_value_t = ipl_data::PT_CLIP_ACTION)]
    clip_action: f32,
    /// robomimic: observation keys to concatenate, comma-separated, in order.
    #[arg(long, value_delimiter = ',')]
    obs_keys: Option<Vec<String>>,
}

impl From<Opts> for ConvertOptions {
    fn from(o: Opts) -> Self {
        ConvertOptions {
            gamma: o.gamma,
            normalize_reward: o.normalize_reward,
            replay: o.replay,
            join: JoinOptions {
                segment_len: o.segment_len,
                num_query: o.num_query,
                clip_action: o.clip_action,
            },
            obs_keys: o.obs_keys,
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Data(DataCommand::Inspect { file, opts }) => {
            print!("{}", inspect_with(&file, &opts.into())?)
        }
        Command::Data(DataCommand::Convert {
            input,
            output,
            opts,
        }) => println!("{}", convert(&input, &output, &opts.into())?),
        Command::Train(a) => a.run()?,
        Command::Eval(a) => a.run()?,
        Command::Report(a) => a.run()?,
        Command::Plot(a) => a.run()?,
        Command::Sweep(a) => a.run()?,
    }
    Ok(())
}

/// The `ipl` program: parses the process's arguments, runs the command, prints the error chain
/// on failure. A crate that registers its own backends (`#[typetag::serde]` on
/// [`ipl_algos::BackendSpec`]) gets the same program with them by calling this from its `main`.
pub fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
