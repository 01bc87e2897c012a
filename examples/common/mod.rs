//! What the examples share: their command-line loop. Each example includes this file with
//! `mod common;` (a folder with no `main.rs`, so cargo does not take it for an example itself).

use anyhow::{Context, Result};

/// The next `--flag value` pair of the command line `args`, or `None` at its end. `--help`
/// (or `-h`) prints `usage` and exits with status 0; a flag without a value is an error.
/// Pairs are read one at a time, so an earlier flag's error is the one reported.
pub fn next_flag(
    args: &mut impl Iterator<Item = String>,
    usage: &str,
) -> Result<Option<(String, String)>> {
    let Some(flag) = args.next() else {
        return Ok(None);
    };
    if flag == "--help" || flag == "-h" {
        println!("{usage}");
        std::process::exit(0);
    }
    let value = args
        .next()
        .with_context(|| format!("{flag} needs a value"))?;
    Ok(Some((flag, value)))
}
