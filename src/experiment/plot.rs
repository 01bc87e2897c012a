//! `ipl plot`: learning curves (mean ± std band across seeds, one colour per label) as PNG and
//! SVG. Text needs a TrueType font: `IPL_PLOT_FONT`, else a DejaVu/Liberation font from the
//! usual system folders; without one the curves are drawn without labels.

use super::report::{aggregate, read_curve, Aggregate};
use anyhow::{anyhow, bail, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a font once; true when text can be drawn.
fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let from_env = std::env::var_os("IPL_PLOT_FONT").map(PathBuf::from);
        from_env
            .into_iter()
            .chain(FONT_CANDIDATES.iter().map(PathBuf::from))
            .filter_map(|p| std::fs::read(p).ok())
            .any(|bytes| {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
    })
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The y axis names the paper's metric of the curves (`eval d4rl_score`, …).
fn y_label(aggs: &[Aggregate]) -> String {
    let mut metrics: Vec<&str> = aggs.iter().map(|a| a.metric.as_str()).collect();
    metrics.dedup();
    format!("eval {}", metrics.join(" / "))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    aggs: &[Aggregate],
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let text = font_available();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (mut x1, mut y0, mut y1) = (1u64, f64::INFINITY, f64::NEG_INFINITY);
    for a in aggs {
        for &(s, m, sd) in &a.curve {
            if !(m - sd).is_finite() || !(m + sd).is_finite() {
                bail!(
                    "{}: the evaluation at step {s} is {m} ± {sd}, which cannot be plotted \
                     (a diverged run?)",
                    a.label
                );
            }
            x1 = x1.max(s);
            y0 = y0.min(m - sd);
            y1 = y1.max(m + sd);
        }
    }
    if !y0.is_finite() {
        bail!("no evaluations to plot");
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    if !(y0 - pad).is_finite() || !(y1 + pad).is_finite() {
        bail!("the curves span {y0} to {y1}, a range too wide to plot (a diverged run?)");
    }
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = b
        .build_cartesian_2d(0f64..x1 as f64, (y0 - pad)..(y1 + pad))
        .map_err(|e| anyhow!("{e}"))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("step")
            .y_desc(y_label(aggs))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.1}"));
    } else {
        mesh.disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0);
    }
    mesh.draw().map_err(|e| anyhow!("{e}"))?;
    for (i, a) in aggs.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let band: Vec<(f64, f64)> = a
            .curve
            .iter()
            .map(|&(s, m, sd)| (s as f64, m + sd))
            .chain(a.curve.iter().rev().map(|&(s, m, sd)| (s as f64, m - sd)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, c.mix(0.2).filled())))
            .map_err(|e| anyhow!("{e}"))?;
        let s = chart
            .draw_series(LineSeries::new(
                a.curve.iter().map(|&(s, m, _)| (s as f64, m)),
                c.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        if text {
            let label = format!("{} (n={})", a.label, a.seeds);
            s.label(label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Draws the runs' learning curves to `out` with `.png` and `.svg` extensions; returns both paths.
pub fn plot(dirs: &[PathBuf], out: &Path, title: &str) -> Result<(PathBuf, PathBuf)> {
    let curves = dirs
        .iter()
        .map(|d| read_curve(d))
        .collect::<Result<Vec<_>>>()?;
    let aggs = aggregate(&curves);
    let (png, svg) = (out.with_extension("png"), out.with_extension("svg"));
    if let Some(p) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        ipl_core::fs::create_dir_all(p)?;
    }
    draw(
        BitMapBackend::new(&png, (800, 500)).into_drawing_area(),
        &aggs,
        title,
    )?;
    draw(
        SVGBackend::new(&svg, (800, 500)).into_drawing_area(),
        &aggs,
        title,
    )?;
    Ok((png, svg))
}
