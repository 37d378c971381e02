//! The bench's bar chart: one bar per arm in each group, as SVG (plotters).

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

/// One bar of every group: its legend and colour.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    pub label: &'a str,
    pub rgb: (u8, u8, u8),
}

/// Draws grouped bars: per group (label, one value per series), values 0..1 shown as percent.
pub fn bars(
    path: &Path,
    series: &[Series<'_>],
    groups: &[(String, Vec<f64>)],
    title: &str,
) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let width = 120 + (40 + 35 * series.len() as u32) * groups.len() as u32;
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
    // The bars of a group share 0.76 of its width, from 0.12.
    let bar = 0.76 / series.len().max(1) as f64;
    for (i, (_, values)) in groups.iter().enumerate() {
        let x = i as f64 + 0.12;
        chart.draw_series(series.iter().zip(values).enumerate().map(|(k, (s, v))| {
            let left = x + bar * k as f64;
            let (r, g, b) = s.rgb;
            Rectangle::new(
                [(left + 0.02, 0.0), (left + bar - 0.02, 100.0 * v)],
                RGBColor(r, g, b).filled(),
            )
        }))?;
    }
    for s in series {
        let (r, g, b) = s.rgb;
        let colour = RGBColor(r, g, b);
        chart
            .draw_series([Rectangle::new([(0.0, -1.0), (0.0, -1.0)], colour.filled())])?
            .label(s.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    }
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
            ("counting".to_string(), vec![0.2, 0.5, 0.9]),
            ("overall".to_string(), vec![0.4, 0.6, 1.0]),
        ];
        let series = [
            Series {
                label: "baseline",
                rgb: (150, 150, 150),
            },
            Series {
                label: "HyMeS",
                rgb: (31, 119, 180),
            },
            Series {
                label: "oracle",
                rgb: (255, 127, 14),
            },
        ];
        bars(&path, &series, &groups, "TSR").expect("chart");
        let svg = std::fs::read_to_string(&path).expect("read");
        assert!(svg.starts_with("<svg") && svg.contains("counting"));
        for label in ["baseline", "HyMeS", "oracle"] {
            assert!(svg.contains(label), "{label}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
