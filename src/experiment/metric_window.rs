//! The metric window: each update's metrics summed until the next `metrics.csv` row, and kept
//! in every checkpoint (exactly, as f64 bits) so that a resumed run logs the same rows.

use super::run_dir::METRICS_FILE;
use super::tensorboard::EventWriter;
use anyhow::{Context, Result};
use ipl_core::Metrics;
use std::collections::HashMap;
use std::path::Path;

/// The metrics of the updates since the last `metrics.csv` row, summed; saved in checkpoints
/// (exactly, as f64 bits) so that a resumed run logs the same rows.
#[derive(Debug, Clone, Default)]
pub(super) struct MetricsWindow {
    sum: Metrics,
    n: u64,
}

impl MetricsWindow {
    /// Adds one update's metrics.
    pub(super) fn add(&mut self, m: &Metrics) {
        for (k, v) in m {
            *self.sum.entry(k.clone()).or_default() += v;
        }
        self.n += 1;
    }

    /// Whether no update was added since the last row.
    pub(super) fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Writes the window's means as the `metrics.csv` row of `step` (and to TensorBoard),
    /// then empties it.
    pub(super) fn log(&mut self, dir: &Path, tb: &mut EventWriter, step: u64) -> Result<()> {
        let means: Metrics = self
            .sum
            .iter()
            .map(|(k, v)| (k.clone(), v / self.n as f64))
            .collect();
        for (k, v) in &means {
            tb.scalar(&format!("train/{k}"), step, *v as f32)?;
        }
        super::metrics_csv::append_metrics(&dir.join(METRICS_FILE), step, &means)?;
        *self = Self::default();
        Ok(())
    }

    /// The `run.*` metadata every run's checkpoint carries: this window and the best score.
    pub(super) fn run_meta(&self, best: Option<f64>) -> Vec<(&'static str, String)> {
        let bits: std::collections::BTreeMap<&String, u64> =
            self.sum.iter().map(|(k, v)| (k, v.to_bits())).collect();
        let mut m = vec![(
            "window",
            serde_json::to_string(&(self.n, bits)).expect("serialisable"),
        )];
        if let Some(b) = best {
            m.push(("best_score", b.to_string()));
        }
        m
    }

    /// The window [`MetricsWindow::run_meta`] recorded (empty when the checkpoint has none).
    pub(super) fn read(meta: &HashMap<String, String>) -> Result<Self> {
        let Some(w) = meta.get("window") else {
            return Ok(Self::default());
        };
        let (n, bits): (u64, std::collections::BTreeMap<String, u64>) = serde_json::from_str(w)
            .with_context(|| format!("checkpoint metadata run.window {w:?}"))?;
        // a window an earlier ipl saved holds its metrics under their former names
        let mut names: Vec<String> = bits.keys().cloned().collect();
        super::metrics_csv::rename_old(&mut names);
        let sum = names
            .into_iter()
            .zip(bits.into_values())
            .map(|(k, b)| (k, f64::from_bits(b)))
            .collect();
        Ok(Self { sum, n })
    }
}
