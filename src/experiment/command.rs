//! The `ipl` command line (feature `cli`): data tools (`ipl data inspect|convert`) and the
//! experiment subcommands of [`super::cli`]. Kept thin on purpose: it parses arguments and
//! prints; detection, checks and conversions live in `ipl_data::formats`, experiments in
//! [`crate::experiment`]. HDF5 formats (D4RL, robomimic, Minari) need the `hdf5` feature;
//! with it, `ipl data` reads in a memory-limited child process ([`super::isolate`]).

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
    ///
    /// With HDF5 support each runs in a child process whose memory is limited to
    /// IPL_DATA_MEMORY_MB MiB (default 4096), so a corrupt HDF5 file cannot exhaust the machine.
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
    let cli = Cli::parse();
    #[cfg(all(unix, feature = "hdf5"))]
    if let Command::Data(data) = &cli.command {
        match data_in_child(data) {
            Ok(Some(code)) => return ExitCode::from(u8::try_from(code).unwrap_or(1)),
            Ok(None) => {}
            Err(e) => return failure(e.into()),
        }
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => failure(e),
    }
}

fn failure(e: anyhow::Error) -> ExitCode {
    eprintln!("error: {}", chain_message(&e));
    ExitCode::FAILURE
}

/// The error and its causes joined by ": ", leaving out a cause that its parent's message
/// already ends with (the library's I/O errors quote their source).
fn chain_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    let mut last = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !last.ends_with(&text) {
            if !message.is_empty() {
                message.push_str(": ");
            }
            message.push_str(&text);
        }
        last = text;
    }
    message
}

/// `ipl data` with HDF5 support runs in a memory-limited child ([`super::isolate`]): in the
/// parent this returns the child's exit code; in the child it applies the limit and returns
/// `None`, and the command runs here.
#[cfg(all(unix, feature = "hdf5"))]
fn data_in_child(data: &DataCommand) -> Result<Option<i32>, super::isolate::IsolateError> {
    use super::isolate::*;
    if std::env::var_os(CHILD_ENV).is_some() {
        limit_address_space(limit_from_env(CHILD_ENV, DEFAULT_MEMORY_LIMIT_MB)?)?;
        return Ok(None);
    }
    let limit = limit_from_env(MEMORY_LIMIT_ENV, DEFAULT_MEMORY_LIMIT_MB)?;
    let file = match data {
        DataCommand::Inspect { file, .. } => file,
        DataCommand::Convert { input, .. } => input,
    };
    let args: Vec<_> = std::env::args_os().skip(1).collect();
    run_in_child(&args, file, limit).map(Some)
}

#[cfg(test)]
mod tests {
    use super::chain_message;

    #[test]
    fn a_cause_its_parent_already_quotes_is_printed_once() {
        let io = std::io::Error::other("No space left on device");
        let quoted = ipl_core::IplError::Io {
            path: "out.npz".into(),
            source: io,
        };
        let e = anyhow::Error::new(quoted).context("converting");
        assert_eq!(
            chain_message(&e),
            "converting: out.npz: No space left on device"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(chain_message(&plain), "outer: inner");
    }
}
