//! `history.png`: training loss and validation MSE per epoch (log scale)
//! beside the validation polygon IoU, with the stage boundary marked.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use denoisers::proposed::EpochRecord;

/// The plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The PNG.
    pub path: PathBuf,
    /// The plotting library's message.
    pub message: String,
}

/// Draw `history` to `path` (PNG, 1200 x 450).
pub fn plot_history(history: &[EpochRecord], path: &Path) -> Result<(), PlotError> {
    draw(history, path).map_err(|e| PlotError { path: path.into(), message: e.to_string() })
}

fn draw(history: &[EpochRecord], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(600);
    let epochs = history.len().max(1) as f64;
    let x = |i: usize| (i + 1) as f64;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let losses: Vec<f64> = history.iter().flat_map(|e| [e.train_loss, e.val_mse_m2]).filter(|v| positive(*v)).collect();
    let lo = losses.iter().copied().fold(f64::INFINITY, f64::min).min(1.0) * 0.8;
    let hi = losses.iter().copied().fold(0.0f64, f64::max).max(lo * 10.0) * 1.25;
    let stage2 = history.iter().position(|e| e.stage == 2).map(|i| i as f64 + 0.5);

    let mut chart = ChartBuilder::on(&left)
        .caption("loss per epoch", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.5..epochs + 0.5, (lo..hi).log_scale())?;
    chart.configure_mesh().x_desc("epoch").y_desc("loss / m^2").draw()?;
    let series = |f: fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        history.iter().enumerate().map(|(i, e)| (x(i), f(e))).filter(|(_, v)| positive(*v)).collect()
    };
    chart
        .draw_series(LineSeries::new(series(|e| e.train_loss), BLUE.stroke_width(2)))?
        .label("train loss (stage's own)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLUE));
    chart
        .draw_series(LineSeries::new(series(|e| e.val_mse_m2), RED.stroke_width(2)))?
        .label("validation range MSE")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], RED));
    if let Some(b) = stage2 {
        chart.draw_series(LineSeries::new([(b, lo), (b, hi)], BLACK.mix(0.4)))?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

    let ious: Vec<(f64, f64)> = history.iter().enumerate().filter_map(|(i, e)| e.val_iou.map(|v| (x(i), v))).collect();
    let (ilo, ihi) = ious.iter().fold((1.0f64, 0.0f64), |(a, b), (_, v)| (a.min(*v), b.max(*v)));
    let (ilo, ihi) = if ilo < ihi { (ilo - 0.02, ihi + 0.02) } else { (0.0, 1.0) };
    let mut chart = ChartBuilder::on(&right)
        .caption("validation polygon IoU", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.5..epochs + 0.5, ilo..ihi)?;
    chart.configure_mesh().x_desc("epoch").y_desc("IoU").draw()?;
    chart.draw_series(LineSeries::new(ious.clone(), GREEN.stroke_width(2)))?;
    chart.draw_series(ious.iter().map(|&p| Circle::new(p, 3, GREEN.filled())))?;
    if let Some(b) = stage2 {
        chart.draw_series(LineSeries::new([(b, ilo), (b, ihi)], BLACK.mix(0.4)))?;
    }
    root.present()?;
    Ok(())
}
