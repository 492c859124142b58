//! `history.png`: training loss and validation MSE per epoch (log scale)
//! beside the validation polygon IoU, with the stage boundary marked; where
//! the epochs carry them, a third panel with stage 1's terms on validation
//! (`L_pred`, both pretexts' losses, the features' spread and live share).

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

/// Draw `history` to `path` (PNG, 1200 x 450; 1800 x 450 with the stage-1 panel).
pub fn plot_history(history: &[EpochRecord], path: &Path) -> Result<(), PlotError> {
    draw(history, path).map_err(|e| PlotError { path: path.into(), message: e.to_string() })
}

fn draw(history: &[EpochRecord], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let diagnosed = history.iter().any(|e| e.diagnostics.is_some());
    let root = BitMapBackend::new(path, (if diagnosed { 1800 } else { 1200 }, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, rest) = root.split_horizontally(600);
    let (right, third) = rest.split_horizontally(600);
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
    if diagnosed {
        draw_diagnostics(history, &third, stage2)?;
    }
    root.present()?;
    Ok(())
}

type Panel<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Stage 1's terms per epoch on validation, log scale.
fn draw_diagnostics(
    history: &[EpochRecord],
    area: &Panel,
    stage2: Option<f64>,
) -> Result<(), Box<dyn std::error::Error>> {
    type Term = (&'static str, fn(&denoisers::proposed::Diagnostics) -> f64, RGBColor);
    let terms: [Term; 5] = [
        ("L_pred", |d| d.l_pred, BLUE),
        ("L_obs (reconstruct)", |d| d.l_reconstruct, RED),
        ("forecast loss", |d| d.l_forecast, MAGENTA),
        ("feature std (mean)", |d| d.feature_std, GREEN),
        ("live dimensions (share)", |d| d.live_dims, BLACK),
    ];
    let epochs = history.len().max(1) as f64;
    let values: Vec<f64> = history
        .iter()
        .filter_map(|e| e.diagnostics)
        .flat_map(|d| terms.iter().map(move |(_, f, _)| f(&d)))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min).min(0.1) * 0.8;
    let hi = values.iter().copied().fold(0.0f64, f64::max).max(lo * 10.0) * 1.25;
    let mut chart = ChartBuilder::on(area)
        .caption("stage-1 terms on validation", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.5..epochs + 0.5, (lo..hi).log_scale())?;
    chart.configure_mesh().x_desc("epoch").draw()?;
    for (name, f, colour) in terms {
        let points: Vec<(f64, f64)> = history
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.diagnostics.map(|d| ((i + 1) as f64, f(&d))))
            .filter(|(_, v)| v.is_finite() && *v > 0.0)
            .collect();
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour));
    }
    if let Some(b) = stage2 {
        chart.draw_series(LineSeries::new([(b, lo), (b, hi)], BLACK.mix(0.4)))?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use denoisers::proposed::Diagnostics;

    /// The width in a PNG's IHDR chunk.
    fn png_width(path: &Path) -> u32 {
        let bytes = std::fs::read(path).expect("the PNG");
        u32::from_be_bytes(bytes[16..20].try_into().expect("an IHDR"))
    }

    #[test]
    fn the_stage_1_panel_is_drawn_only_for_epochs_that_carry_its_terms() {
        let dir = std::env::temp_dir().join(format!("conemap-history-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a scratch dir");
        let record = |stage, epoch, diagnostics| EpochRecord {
            stage,
            epoch,
            train_loss: 0.5 / epoch as f64,
            val_mse_m2: 2.0 / epoch as f64,
            val_iou: Some(0.5 + 0.01 * epoch as f64),
            train_secs: 1.0,
            diagnostics,
        };
        let d = Diagnostics { l_pred: 0.01, l_reconstruct: 0.002, l_forecast: 0.4, feature_std: 0.1, live_dims: 1.0 };
        let old: Vec<EpochRecord> = (1..=3).map(|e| record(2, e, None)).collect();
        let new: Vec<EpochRecord> = [record(1, 1, Some(d)), record(2, 1, Some(d)), record(2, 2, Some(d))].into();
        plot_history(&old, &dir.join("old.png")).expect("drawn");
        plot_history(&new, &dir.join("new.png")).expect("drawn");
        assert_eq!(png_width(&dir.join("old.png")), 1200);
        assert_eq!(png_width(&dir.join("new.png")), 1800);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
