//! The bench's bar chart: baseline vs HyMeS per group, as SVG (plotters).

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

/// Draws grouped bars (label, baseline, hymes), values 0..1 shown as percent.
pub fn bars(path: &Path, groups: &[(String, f64, f64)], title: &str) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let width = 120 + 110 * groups.len() as u32;
    let root = SVGBackend::new(path, (width, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = groups.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(44)
        .build_cartesian_2d(0.0..n, 0.0..100.0)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups.len().max(1))
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            groups.get(i).map(|g| g.0.clone()).unwrap_or_default()
        })
        .y_desc("%")
        .draw()?;
    let baseline = RGBColor(150, 150, 150);
    let hymes = RGBColor(31, 119, 180);
    for (i, (_, b, h)) in groups.iter().enumerate() {
        let x = i as f64;
        chart.draw_series([
            Rectangle::new([(x + 0.12, 0.0), (x + 0.48, 100.0 * b)], baseline.filled()),
            Rectangle::new([(x + 0.52, 0.0), (x + 0.88, 100.0 * h)], hymes.filled()),
        ])?;
    }
    chart
        .draw_series([Rectangle::new(
            [(0.0, -1.0), (0.0, -1.0)],
            baseline.filled(),
        )])?
        .label("baseline (same policy, unsteered)")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], baseline.filled()));
    chart
        .draw_series([Rectangle::new([(0.0, -1.0), (0.0, -1.0)], hymes.filled())])?
        .label("HyMeS")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], hymes.filled()));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_an_svg_with_every_group() {
        let dir = std::env::temp_dir().join(format!("hymes-chart-{}", std::process::id()));
        let path = dir.join("chart.svg");
        let groups = vec![
            ("counting".to_string(), 0.2, 0.5),
            ("overall".to_string(), 0.4, 0.6),
        ];
        bars(&path, &groups, "TSR").expect("chart");
        let svg = std::fs::read_to_string(&path).expect("read");
        assert!(svg.starts_with("<svg") && svg.contains("counting") && svg.contains("HyMeS"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
