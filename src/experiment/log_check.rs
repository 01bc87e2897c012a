//! What a resumed run's logs must hold. A checkpoint records how many rows `eval.csv` and
//! `metrics.csv` had when it was taken; `--resume` cuts both logs back to the checkpoint's step
//! and refuses to go on when they then hold another number of rows (a log emptied or cut by a
//! crash inside its rewrite, or by hand), since continuing would silently lose the history.

use super::run_dir::{EVAL_FILE, METRICS_FILE};
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::path::Path;

/// The logs a checkpoint counts, with the metadata key of each count.
const COUNTED: [(&str, &str); 2] = [(EVAL_FILE, "eval_rows"), (METRICS_FILE, "metrics_rows")];

/// Data rows (the header not counted) of a CSV log; 0 when it does not exist.
fn rows(path: &Path) -> Result<usize> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(text.lines().skip(1).filter(|l| !l.is_empty()).count()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// The `run.*` metadata that records the logs' row counts, for a checkpoint taken now.
pub(super) fn rows_meta(dir: &Path) -> Result<Vec<(&'static str, String)>> {
    COUNTED
        .iter()
        .map(|(file, key)| Ok((*key, rows(&dir.join(file))?.to_string())))
        .collect()
}

/// After the logs were cut back to the checkpoint's step: each must hold the rows the
/// checkpoint `ckpt` (metadata `meta`) recorded. Checkpoints written before the counts existed
/// are not checked.
pub(super) fn check_rows(dir: &Path, meta: &HashMap<String, String>, ckpt: &Path) -> Result<()> {
    for (file, key) in COUNTED {
        let Some(want) = meta.get(key) else {
            continue;
        };
        let want: usize = want
            .parse()
            .with_context(|| format!("{}: run.{key} {want:?} is not a count", ckpt.display()))?;
        let path = dir.join(file);
        let have = rows(&path)?;
        if have != want {
            bail!(
                "{}: holds {have} rows up to the checkpoint, but {} was taken when it held {want}: \
                 the log was emptied or cut (a crash while it was rewritten, or an edit), and \
                 resuming would lose its history. Restore {file} from a copy, or train again \
                 into another --out",
                path.display(),
                ckpt.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_agree_or_the_log_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(dir.join(EVAL_FILE), "step,x\n0,1\n10,2\n").unwrap();
        let meta: HashMap<String, String> = rows_meta(dir)
            .unwrap()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        assert_eq!(meta["eval_rows"], "2");
        assert_eq!(meta["metrics_rows"], "0");
        let ckpt = dir.join("last.safetensors");
        check_rows(dir, &meta, &ckpt).unwrap();
        // emptied: the header alone, or no bytes at all
        for emptied in ["step,x\n", ""] {
            std::fs::write(dir.join(EVAL_FILE), emptied).unwrap();
            let err = check_rows(dir, &meta, &ckpt).unwrap_err().to_string();
            assert!(err.contains(&format!("{}: holds 0 rows", dir.join(EVAL_FILE).display())));
            assert!(err.contains("held 2"), "{err}");
        }
        // a checkpoint without the counts (an older ipl) is not checked
        check_rows(dir, &HashMap::new(), &ckpt).unwrap();
    }
}
