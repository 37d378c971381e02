//! The loss curve as an SVG.

use std::path::Path;

use plotters::prelude::*;

/// Draws `losses` (one per optimiser step) with a moving average to `path`.
pub fn loss_curve(losses: &[f32], path: &Path) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let n = losses.len().max(2);
    let finite: Vec<f32> = losses
        .iter()
        .copied()
        .filter(|l| l.is_finite() && *l > 0.0)
        .collect();
    let lo = finite
        .iter()
        .copied()
        .fold(f32::INFINITY, f32::min)
        .clamp(1e-6, 1.0);
    let hi = finite.iter().copied().fold(0.0, f32::max).max(lo * 10.0);
    let mut chart = ChartBuilder::on(&root)
        .caption("flow-matching loss (eq. 2)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0..n, (lo..hi).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("step")
        .y_desc("loss")
        .draw()
        .map_err(|e| err(&e))?;
    let raw = losses
        .iter()
        .enumerate()
        .filter(|(_, l)| l.is_finite() && **l > 0.0)
        .map(|(i, l)| (i, *l));
    chart
        .draw_series(LineSeries::new(raw, RGBColor(180, 200, 230)))
        .map_err(|e| err(&e))?;
    let window = (losses.len() / 50).max(1);
    let smooth = (window..=losses.len()).map(|end| {
        let slice = &losses[end - window..end];
        (end - 1, slice.iter().sum::<f32>() / window as f32)
    });
    chart
        .draw_series(LineSeries::new(smooth, BLUE.stroke_width(2)))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}
