//! `ipl report`: aggregate seeds into the paper's two statistics (docs/algorithm.md D9): the final value
//! after training and the maximum over the learning curve of the seed mean, each with its std.

pub use super::evaluator::mean_std;
use super::run_dir::{CONFIG_FILE, EVAL_FILE};
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One run's learning curve in the paper's metric: (step, mean score) per evaluation.
#[derive(Debug, Clone)]
pub struct Curve {
    /// The run directory.
    pub dir: PathBuf,
    /// The group label (config `name`, else the method label).
    pub label: String,
    /// The metric's name (`d4rl_score`, `success_%`, `return`).
    pub metric: String,
    /// (step, mean score over the episodes) per evaluation, in step order.
    pub points: Vec<(u64, f64)>,
}

/// Reads a run directory's label and `eval.csv`.
pub fn read_curve(dir: &Path) -> Result<Curve> {
    let cfg = super::config::load(&dir.join(CONFIG_FILE), &[])
        .with_context(|| format!("{} is not a run directory", dir.display()))?;
    let path = dir.join(EVAL_FILE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    // Runs written before the score columns existed report the return.
    let col = |name: &str| header.iter().position(|h| *h == name);
    let value_col = col("score_mean").or(col("return_mean")).unwrap_or(2);
    let metric_col = col("metric");
    let mut metric = "return".to_string();
    let mut points = Vec::new();
    for (i, line) in lines.enumerate() {
        let cols: Vec<&str> = line.split(',').collect();
        let row = i + 2;
        let (Some(step), Some(value)) = (cols.first(), cols.get(value_col)) else {
            bail!(
                "{} line {row}: expected {} columns ({}), got {line:?}",
                path.display(),
                header.len(),
                header.join(",")
            );
        };
        let step = step
            .parse()
            .with_context(|| format!("{} line {row}: step {step:?}", path.display()))?;
        let value: f64 = value.parse().with_context(|| {
            format!(
                "{} line {row}: {} {value:?}",
                path.display(),
                header[value_col]
            )
        })?;
        if !value.is_finite() {
            bail!(
                "{} line {row}: {} is {value}, expected a finite number",
                path.display(),
                header[value_col]
            );
        }
        if let Some(m) = metric_col.and_then(|c| cols.get(c)) {
            metric = m.to_string();
        }
        points.push((step, value));
    }
    Ok(Curve {
        dir: dir.to_path_buf(),
        label: cfg.label(),
        metric,
        points,
    })
}

/// Mean and std across seeds at every step all seeds share.
#[derive(Debug, Clone)]
pub struct Aggregate {
    /// The group label.
    pub label: String,
    /// Seeds (runs) in the group.
    pub seeds: usize,
    /// The metric of the group's curves.
    pub metric: String,
    /// (step, mean, std) at every step present in every run.
    pub curve: Vec<(u64, f64, f64)>,
    /// Trainable parameters of the group's method for its data's widths, when [`report`]
    /// could read them (`None` from [`aggregate`]).
    pub parameters: Option<usize>,
}

impl Aggregate {
    /// Final value: mean ± std of the last shared evaluation.
    pub fn final_value(&self) -> Option<(u64, f64, f64)> {
        self.curve.last().copied()
    }
    /// The maximum over the curve of the seed mean, with the std there, at the first step
    /// that reaches it (`max_by` would give the last of tied steps).
    pub fn max_of_mean(&self) -> Option<(u64, f64, f64)> {
        self.curve
            .iter()
            .copied()
            .reduce(|best, p| if p.1 > best.1 { p } else { best })
    }
}

/// Groups curves by label (in order of first appearance of the label sorted by name).
pub fn aggregate(curves: &[Curve]) -> Vec<Aggregate> {
    let mut groups: BTreeMap<&str, Vec<&Curve>> = BTreeMap::new();
    for c in curves {
        groups.entry(&c.label).or_default().push(c);
    }
    groups
        .into_iter()
        .map(|(label, cs)| {
            let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for c in &cs {
                for &(s, r) in &c.points {
                    by_step.entry(s).or_default().push(r);
                }
            }
            let curve = by_step
                .into_iter()
                .filter(|(_, v)| v.len() == cs.len())
                .map(|(s, v)| {
                    let (m, sd) = mean_std(&v);
                    (s, m, sd)
                })
                .collect();
            Aggregate {
                label: label.to_string(),
                seeds: cs.len(),
                metric: cs[0].metric.clone(),
                curve,
                parameters: None,
            }
        })
        .collect()
}

/// The Markdown table of [`aggregate`]d runs.
pub fn markdown(aggs: &[Aggregate]) -> String {
    let mut s = String::from(
        "| method | seeds | metric | final (mean ± std) | max of seed mean (± std) | at step | parameters |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for a in aggs {
        let f = a
            .final_value()
            .map_or("–".into(), |(_, m, sd)| format!("{m:.2} ± {sd:.2}"));
        let (mx, at) = a
            .max_of_mean()
            .map_or(("–".into(), "–".into()), |(st, m, sd)| {
                (format!("{m:.2} ± {sd:.2}"), st.to_string())
            });
        let p = a.parameters.map_or("–".into(), |p| p.to_string());
        s.push_str(&format!(
            "| {} | {} | {} | {f} | {mx} | {at} | {p} |\n",
            a.label, a.seeds, a.metric
        ));
    }
    s
}

/// `ipl report DIR…` as a string, with each group's parameter count (read from its first
/// run's config and data).
pub fn report(dirs: &[PathBuf]) -> Result<String> {
    let curves = dirs
        .iter()
        .map(|d| read_curve(d))
        .collect::<Result<Vec<_>>>()?;
    let mut aggs = aggregate(&curves);
    for a in &mut aggs {
        let first = curves.iter().find(|c| c.label == a.label);
        a.parameters = first.and_then(|c| parameter_count(&c.dir));
    }
    Ok(markdown(&aggs))
}

/// The trainable parameters of a run's method for its data's widths; `None` where they cannot
/// be had here (an online run, whose widths are its environment's; a data file gone).
fn parameter_count(dir: &Path) -> Option<usize> {
    let cfg = super::config::load(&dir.join(CONFIG_FILE), &[]).ok()?;
    let (_, obs_dim, act_dim) = super::data::load_sampler(&cfg, cfg.train.seed).ok()?;
    let init = ipl_core::AgentInit {
        obs_dim,
        act_dim,
        seed: cfg.train.seed,
    };
    cfg.method.build(init).ok().map(|a| a.num_params())
}
