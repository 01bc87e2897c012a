//! `ipl report` and `ipl plot` on hand-written run directories (no training).

use ipl::experiment::plot::plot;
use ipl::experiment::report::{aggregate, read_curve, report};
use std::path::{Path, PathBuf};

fn fake_run(root: &Path, name: &str, seed: u64, scores: &[f64]) -> PathBuf {
    let dir = root.join(format!("{name}-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = ipl::experiment::config::load(
        Path::new("configs/builtin/ipl_iql.toml"),
        &[format!("name=\"{name}\""), format!("train.seed={seed}")],
    )
    .unwrap();
    std::fs::write(dir.join("config.toml"), cfg.to_toml().unwrap()).unwrap();
    let mut csv = String::from(ipl::experiment::run::EVAL_HEADER);
    csv.push('\n');
    // The report reads the paper's metric (score_mean), not the return: make them differ.
    for (i, r) in scores.iter().enumerate() {
        let step = i as u64 * 10;
        let ret = r - 1000.0;
        csv.push_str(&format!(
            "{step},{},{ret},0,0,50,{r},0,d4rl_score\n",
            step + 1
        ));
    }
    std::fs::write(dir.join("eval.csv"), csv).unwrap();
    dir
}

#[test]
fn report_gives_final_value_and_max_of_the_seed_mean_with_std() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = vec![
        fake_run(tmp.path(), "A", 1, &[0.0, 6.0, 2.0]),
        fake_run(tmp.path(), "A", 2, &[0.0, 2.0, 4.0]),
        fake_run(tmp.path(), "B", 1, &[1.0, 1.0]),
    ];
    let curves: Vec<_> = dirs.iter().map(|d| read_curve(d).unwrap()).collect();
    let aggs = aggregate(&curves);
    assert_eq!(aggs.len(), 2);
    let a = &aggs[0];
    assert_eq!((a.label.as_str(), a.seeds), ("A", 2));
    // Final: mean(2, 4) = 3 ± 1. Max of the seed mean: step 10, mean(6, 2) = 4 ± 2.
    assert_eq!(a.final_value(), Some((20, 3.0, 1.0)));
    assert_eq!(a.max_of_mean(), Some((10, 4.0, 2.0)));
    let table = report(&dirs).unwrap();
    // the built-in IPL-IQL preset's parameters, for the built-in data's widths (6 / 2)
    assert!(
        table.contains("| A | 2 | d4rl_score | 3.00 ± 1.00 | 4.00 ± 2.00 | 10 | 70791 |"),
        "{table}"
    );
    // B's mean is 1 at both steps: the maximum is reported at the first step that reaches it.
    assert_eq!(aggs[1].max_of_mean(), Some((0, 1.0, 0.0)));
    assert!(
        table.contains("| B | 1 | d4rl_score | 1.00 ± 0.00 | 1.00 ± 0.00 | 0 |"),
        "{table}"
    );
    // A folder that is not a run is named.
    let err = report(&[tmp.path().to_path_buf()]).unwrap_err();
    assert!(
        format!("{err:#}").contains("not a run directory"),
        "{err:#}"
    );
}

#[test]
fn report_reads_runs_written_before_the_score_columns_as_returns() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = fake_run(tmp.path(), "Old", 1, &[0.0]);
    let old = "step,updates,return_mean,return_std,success_rate,length_mean\n0,1,-7.5,0,0,50\n";
    std::fs::write(dir.join("eval.csv"), old).unwrap();
    let c = read_curve(&dir).unwrap();
    assert_eq!(
        (c.metric.as_str(), c.points.as_slice()),
        ("return", &[(0, -7.5)][..])
    );
    // A row with a column missing names the file, the line and the expected columns.
    std::fs::write(
        dir.join("eval.csv"),
        format!("{}\n0", ipl::experiment::run::EVAL_HEADER),
    )
    .unwrap();
    let err = format!("{:#}", read_curve(&dir).unwrap_err());
    assert!(
        err.contains("eval.csv line 2") && err.contains("score_mean"),
        "{err}"
    );
}

#[test]
fn plot_writes_a_png_and_an_svg() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = vec![
        fake_run(tmp.path(), "IPL", 1, &[-60.0, -40.0, -30.0]),
        fake_run(tmp.path(), "IPL", 2, &[-62.0, -45.0, -28.0]),
        fake_run(tmp.path(), "MR", 1, &[-60.0, -50.0, -35.0]),
    ];
    let (png, svg) = plot(&dirs, &tmp.path().join("out/curves"), "test").unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 5000);
    let s = std::fs::read_to_string(&svg).unwrap();
    assert!(
        s.contains("<svg") && s.contains("polyline"),
        "{}",
        &s[..200.min(s.len())]
    );
    // --out below a regular file: the error names the folder and the file in the way
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    let err = format!(
        "{:#}",
        plot(&dirs, &file.join("sub/curves"), "t").unwrap_err()
    );
    assert!(
        err.contains(&file.join("sub").display().to_string())
            && err.contains(&format!("{} is a file, not a folder", file.display())),
        "{err}"
    );
}

#[test]
fn non_finite_and_huge_curves_are_named_errors_not_nan_rows_or_a_hang() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = fake_run(tmp.path(), "N", 1, &[0.0, 1.0]);
    let csv = format!(
        "{}\n0,1,0,0,0,50,NaN,0,return\n",
        ipl::experiment::run::EVAL_HEADER
    );
    std::fs::write(dir.join("eval.csv"), csv).unwrap();
    let err = format!("{:#}", report(std::slice::from_ref(&dir)).unwrap_err());
    assert!(err.contains("line 2") && err.contains("finite"), "{err}");
    // ±1e308 is finite, but the axis range around it is not: refused, and promptly.
    let huge = fake_run(tmp.path(), "H", 1, &[1e308, -1e308]);
    let err = format!(
        "{:#}",
        plot(&[huge], &tmp.path().join("p"), "t").unwrap_err()
    );
    assert!(err.contains("too wide"), "{err}");
}
