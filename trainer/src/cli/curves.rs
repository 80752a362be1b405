//! Curves as PNG (plotters draws into a buffer, `image` writes it): the loss curve of a run, and
//! a generic multi-series plot.

use plotters::prelude::*;
use std::path::Path;
use tisa_trainer::checkpoint::{CheckpointError, LOSS_CURVE_FILE, METRICS_FILE};
use tisa_trainer::metrics::{read_metrics, MetricsRecord};

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{0}")]
    Metrics(#[from] CheckpointError),
    #[error("drawing {path}: {message}")]
    Draw { path: String, message: String },
}

/// One named line of (x, y) points.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draws `series` into a PNG at `path`.
pub fn plot(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().filter(finite).copied())
        .collect();
    if all.is_empty() {
        return Err(err(&"no points to draw"));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in &all {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    // Drawn into memory and written by `image` (plotters' own PNG encoder would build a second,
    // older `image`).
    let (width, height) = (900u32, 560u32);
    let mut pixels = vec![0u8; (width * height * 3) as usize];
    let root = BitMapBackend::with_buffer(&mut pixels, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().filter(finite).copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    drop(chart);
    drop(root);
    let picture = image::RgbImage::from_raw(width, height, pixels).ok_or_else(|| err(&"pixel buffer size"))?;
    picture.save(path).map_err(|e| err(&e))
}

/// `RUN/loss.png` from `RUN/metrics.jsonl`: total, action CE, segmentation and (with the head)
/// detection loss per step.
pub fn plot_run(run_dir: &Path) -> Result<(), PlotError> {
    let records = read_metrics(&run_dir.join(METRICS_FILE))?;
    let pick = |f: fn(&MetricsRecord) -> f64| records.iter().map(|r| (r.step as f64, f(r))).collect();
    let mut series = vec![
        Series {
            name: "total".into(),
            points: pick(|r| r.loss),
        },
        Series {
            name: "action CE".into(),
            points: pick(|r| r.ce),
        },
        Series {
            name: "map seg CE".into(),
            points: pick(|r| r.seg),
        },
    ];
    if records.iter().any(|r| r.det.is_some()) {
        series.push(Series {
            name: "detection set loss".into(),
            points: pick(|r| r.det.unwrap_or(f64::NAN)),
        });
    }
    plot(&run_dir.join(LOSS_CURVE_FILE), "training loss", "step", "loss", &series)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_trainer::metrics::MetricsWriter;

    fn record(step: usize, loss: f64) -> MetricsRecord {
        MetricsRecord {
            step,
            epoch: 0,
            lr: 1e-3,
            loss,
            ce: 0.8 * loss,
            seg: 0.2 * loss,
            det: None,
            det_class: None,
            det_box: None,
            token_accuracy: 0.5,
            samples_per_s: 10.0,
            elapsed_s: step as f64,
        }
    }

    #[test]
    fn a_run_s_loss_curve_is_drawn_from_its_metrics() {
        let dir = std::env::temp_dir().join(format!("tisa-curves-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // No metrics yet: an error that says why, no picture.
        let e = plot_run(&dir).unwrap_err();
        assert!(e.to_string().contains("no points"), "{e}");
        let mut metrics = MetricsWriter::open(&dir.join(METRICS_FILE), 0).unwrap();
        for step in 1..=20 {
            metrics.write(&record(step, 9.0 / step as f64)).unwrap();
        }
        plot_run(&dir).unwrap();
        let picture = image::open(dir.join(LOSS_CURVE_FILE)).unwrap();
        assert_eq!((picture.width(), picture.height()), (900, 560));
        // Not a blank canvas: the curves and axes are drawn in other colours than white.
        let rgb = picture.to_rgb8();
        let inked = rgb.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(inked > 2000, "{inked} inked pixels");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
