//! `metrics.csv`: one row per `log_every` window, one column per metric name.
//!
//! Not every update reports every metric (MR's reward network stops training once it is
//! fitted, so its `reward_loss` disappears from later windows). Each row is therefore written
//! in the column order of the file's header, with an empty field where the window has no
//! value; a metric the header lacks widens the header, and the earlier rows get empty fields.
//!
//! Runs written before the metrics had their present names ([`rename_old`]) are read, and
//! resumed, under the new names: the header is rewritten with them before the next row.

use anyhow::{Context, Result};
use ipl_core::fs::write_atomic;
use ipl_core::Metrics;
use std::io::{BufRead, Write};
use std::path::Path;

/// Appends the row of `step` with `means` to the metrics CSV at `path` (created with its
/// header if it does not exist).
pub(super) fn append_metrics(path: &Path, step: u64, means: &Metrics) -> Result<()> {
    let mut columns = read_header(path)?;
    let renamed = rename_old(&mut columns);
    let missing: Vec<&String> = means.keys().filter(|k| !columns.contains(k)).collect();
    if renamed || !missing.is_empty() {
        columns.extend(missing.into_iter().cloned());
        widen(path, &columns)?;
    }
    let mut row = step.to_string();
    for c in &columns {
        row.push(',');
        if let Some(v) = means.get(c) {
            row.push_str(&v.to_string());
        }
    }
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    writeln!(f, "{row}").with_context(|| format!("appending to {}", path.display()))?;
    Ok(())
}

/// Renames the metrics of one run that an earlier ipl logged under other names, in place;
/// whether any was. IPL's critic losses were `q_loss` (the preference loss) and `chi2_loss`
/// (λ·ψ(r)), now `preference_loss` and `regularizer`; the TD learners' `q_loss` is `td_loss`.
/// A run logged `chi2_loss` exactly when its learner was IPL, which tells the two `q_loss`es
/// apart.
pub(super) fn rename_old(names: &mut [String]) -> bool {
    let ipl = names.iter().any(|n| n == "chi2_loss");
    let mut renamed = false;
    for n in names.iter_mut() {
        let new = match n.as_str() {
            "chi2_loss" => "regularizer",
            "q_loss" if ipl => "preference_loss",
            "q_loss" => "td_loss",
            _ => continue,
        };
        *n = new.to_string();
        renamed = true;
    }
    renamed
}

/// The metric columns of the file's header (after `step`); empty if the file does not exist.
fn read_header(path: &Path) -> Result<Vec<String>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut first = String::new();
    std::io::BufReader::new(f)
        .read_line(&mut first)
        .with_context(|| format!("reading the header of {}", path.display()))?;
    let mut names = first.trim_end().split(',');
    match names.next() {
        Some("step") => Ok(names.map(str::to_string).collect()),
        _ => anyhow::bail!(
            "{}: the header must start with \"step\", found {:?}",
            path.display(),
            first.trim_end()
        ),
    }
}

/// Rewrites the file (atomically) with the header `step,<columns>`, padding its rows with
/// empty fields for the new columns.
fn widen(path: &Path, columns: &[String]) -> Result<()> {
    let header = std::iter::once("step")
        .chain(columns.iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join(",");
    let mut text = header + "\n";
    if path.exists() {
        let old =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        for line in old.lines().skip(1) {
            text.push_str(line);
            let fields = line.split(',').count();
            text.push_str(&",".repeat((columns.len() + 1).saturating_sub(fields)));
            text.push('\n');
        }
    }
    write_atomic(path, text.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_earlier_runs_columns_take_the_present_names_and_keep_their_values() {
        let dir = tempfile::tempdir().unwrap();
        let (ipl, mr) = (dir.path().join("ipl.csv"), dir.path().join("mr.csv"));
        std::fs::write(&ipl, "step,actor_loss,chi2_loss,q_loss\n9,1,2,3\n").unwrap();
        std::fs::write(&mr, "step,q_loss,reward_loss\n9,4,5\n").unwrap();
        let means = |pairs: &[(&str, f64)]| -> super::Metrics {
            pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect()
        };
        let row = means(&[
            ("actor_loss", 6.0),
            ("preference_loss", 8.0),
            ("regularizer", 7.0),
        ]);
        super::append_metrics(&ipl, 19, &row).unwrap();
        super::append_metrics(&mr, 19, &means(&[("td_loss", 6.0), ("reward_loss", 7.0)])).unwrap();
        assert_eq!(
            std::fs::read_to_string(&ipl).unwrap(),
            "step,actor_loss,regularizer,preference_loss\n9,1,2,3\n19,6,7,8\n"
        );
        assert_eq!(
            std::fs::read_to_string(&mr).unwrap(),
            "step,td_loss,reward_loss\n9,4,5\n19,6,7\n"
        );
    }

    use super::*;

    fn means(pairs: &[(&str, f64)]) -> Metrics {
        pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }

    #[test]
    fn rows_keep_the_header_columns_when_a_metric_is_absent_or_new() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        append_metrics(&path, 9, &means(&[("b", 2.0), ("a", 1.0)])).unwrap();
        append_metrics(&path, 19, &means(&[("b", 3.0)])).unwrap();
        append_metrics(&path, 29, &means(&[("a", 4.0), ("c", 5.5)])).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "step,a,b,c\n9,1,2,\n19,,3,\n29,4,,5.5\n");
    }

    #[test]
    fn a_file_without_a_step_header_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::write(&path, "loss\n1\n").unwrap();
        let err = append_metrics(&path, 9, &means(&[("a", 1.0)])).unwrap_err();
        assert!(format!("{err:#}").contains("metrics.csv"), "{err:#}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "loss\n1\n");
    }
}
