//! Load-time and peak-memory probe for the D4RL episode view, run by
//! `scripts/bench_d4rl_load.py` (which also runs h5py + numpy on the same file and prints the
//! ratios). Not a criterion bench: peak memory needs a fresh process per measurement.
//!
//! Usage: `cargo bench -p ipl-data --features hdf5 --bench d4rl_load -- FILE [REPEATS]`;
//! prints one JSON line.

use ipl_data::{read_d4rl_episodes, D4rlOptions};
use std::time::Instant;

/// A `/proc/self/status` field in bytes (`VmRSS`, `VmHWM`).
fn status_bytes(field: &str) -> u64 {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    text.lines()
        .find_map(|l| {
            let rest = l.strip_prefix(field)?.strip_prefix(':')?;
            rest.trim().strip_suffix("kB")?.trim().parse::<u64>().ok()
        })
        .map_or(0, |kb| kb * 1024)
}

fn main() {
    // cargo bench passes `--bench`; skip flags.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let Some(path) = args.first() else {
        eprintln!("usage: d4rl_load FILE [REPEATS] (see scripts/bench_d4rl_load.py)");
        return;
    };
    let repeats: usize = args.get(1).and_then(|r| r.parse().ok()).unwrap_or(3);
    let baseline = status_bytes("VmRSS");
    let mut times = Vec::new();
    let mut rows = 0;
    for _ in 0..repeats {
        let t0 = Instant::now();
        let view = match read_d4rl_episodes(path, &D4rlOptions::default()) {
            Ok(v) => v,
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(1);
            }
        };
        times.push(t0.elapsed().as_secs_f64());
        rows = view.transitions.len();
        drop(view);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{{\"loader\": \"ipl-data\", \"rows\": {rows}, \"median_s\": {:.4}, \"min_s\": {:.4}, \
         \"baseline_rss\": {baseline}, \"peak_rss\": {}}}",
        times[times.len() / 2],
        times[0],
        status_bytes("VmHWM")
    );
}
