//! PNG plots of an evaluation: the absolute-error CDF and log-log CCDF, the
//! anchor-dropout curves, and one anchor's time series with NLOS shading.

use std::path::{Path, PathBuf};

use formats::dataset::Dataset;
use ndarray::Array3;
use plotters::prelude::*;

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}")]
pub struct PlotError {
    /// The PNG being drawn.
    pub path: PathBuf,
    /// The plotting library's error.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

fn err(path: &Path) -> impl Fn(Box<dyn std::error::Error + Send + Sync>) -> PlotError + '_ {
    move |source| PlotError { path: path.into(), source }
}

macro_rules! tryp {
    ($e:expr, $path:expr) => {
        $e.map_err(|e| err($path)(Box::new(e) as Box<dyn std::error::Error + Send + Sync>))?
    };
}

/// One method's output for plotting.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Method name.
    pub name: &'a str,
    /// Its output [E,T,N].
    pub d_hat: &'a Array3<f32>,
}

/// Sorted absolute errors over observed samples.
fn abs_errors(data: &Dataset, d_hat: &Array3<f32>) -> Vec<f64> {
    let mut v: Vec<f64> = d_hat
        .iter()
        .zip(data.d_gt.iter())
        .zip(data.mask.iter())
        .filter(|(_, m)| **m == 1)
        .map(|((h, g), _)| f64::from((h - g).abs()))
        .collect();
    v.sort_unstable_by(f64::total_cmp);
    v
}

/// At most `n` evenly spaced (value, cumulative share) points of sorted values.
fn cdf_points(sorted: &[f64], n: usize) -> Vec<(f64, f64)> {
    let len = sorted.len();
    if len == 0 {
        return Vec::new();
    }
    let stride = (len / n).max(1);
    (0..len).step_by(stride).chain([len - 1]).map(|i| (sorted[i], (i + 1) as f64 / len as f64)).collect()
}

/// `error_cdf.png`: CDF of |error| (left) and the log-log complementary CDF (right).
pub fn error_distribution(data: &Dataset, series: &[Series], path: &Path) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (1400, 560)).into_drawing_area();
    tryp!(root.fill(&WHITE), path);
    let (left, right) = root.split_horizontally(700);
    let curves: Vec<(String, Vec<(f64, f64)>)> =
        series.iter().map(|s| (s.name.to_string(), cdf_points(&abs_errors(data, s.d_hat), 2000))).collect();
    let x_max = curves.iter().flat_map(|(_, c)| c.iter().rev().find(|p| p.1 <= 0.995).map(|p| p.0)).fold(1.0, f64::max);
    let mut cdf = tryp!(
        ChartBuilder::on(&left)
            .caption("|error| CDF", ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, 0.0..1.0),
        path
    );
    tryp!(cdf.configure_mesh().x_desc("|d_hat - d_gt| (m)").y_desc("share of samples").draw(), path);
    for (i, (name, pts)) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        tryp!(cdf.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2))), path)
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    tryp!(cdf.configure_series_labels().position(SeriesLabelPosition::LowerRight).border_style(BLACK).draw(), path);

    let x_hi = curves.iter().flat_map(|(_, c)| c.last().map(|p| p.0)).fold(1.0, f64::max);
    let mut ccdf = tryp!(
        ChartBuilder::on(&right)
            .caption("|error| CCDF (log-log)", ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((1e-3..x_hi * 1.1).log_scale(), (1e-5..1.0).log_scale()),
        path
    );
    tryp!(ccdf.configure_mesh().x_desc("|d_hat - d_gt| (m)").y_desc("P(|error| > x)").draw(), path);
    for (i, (name, pts)) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let tail = pts.iter().filter(|p| p.0 > 1e-3 && p.1 < 1.0).map(|p| (p.0, (1.0 - p.1).max(1e-5)));
        tryp!(ccdf.draw_series(LineSeries::new(tail, color.stroke_width(2))), path)
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    tryp!(ccdf.configure_series_labels().position(SeriesLabelPosition::LowerLeft).border_style(BLACK).draw(), path);
    tryp!(root.present(), path);
    Ok(())
}

/// `dropout.png`: overall MSE against the anchor-dropout rate, one line per method.
pub fn dropout_curves(curves: &[(String, Vec<(f64, f64)>)], path: &Path) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    tryp!(root.fill(&WHITE), path);
    let y_max = curves.iter().flat_map(|(_, c)| c.iter().map(|p| p.1)).fold(0.0, f64::max) * 1.15 + 1e-9;
    let mut chart = tryp!(
        ChartBuilder::on(&root)
            .caption("Anchor dropout", ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..0.55, 0.0..y_max),
        path
    );
    tryp!(chart.configure_mesh().x_desc("share of anchors removed").y_desc("overall MSE (m^2)").draw(), path);
    for (i, (name, pts)) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        tryp!(chart.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2))), path)
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        tryp!(chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled()))), path);
    }
    tryp!(chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).border_style(BLACK).draw(), path);
    tryp!(root.present(), path);
    Ok(())
}

/// The episode and slot with the most NLOS switches among well-observed
/// streams: the most telling single anchor to plot.
pub fn telling_stream(data: &Dataset) -> Option<(usize, usize)> {
    let (episodes, steps, slots) = data.d_obs.dim();
    let mut best: Option<((usize, usize), usize)> = None;
    for e in 0..episodes {
        for s in (0..slots).filter(|&s| data.slot_valid[[e, s]] == 1) {
            let observed = (0..steps).filter(|&t| data.mask[[e, t, s]] == 1).count();
            if observed * 10 < steps * 9 {
                continue;
            }
            let switches = (1..steps).filter(|&t| data.nlos[[e, t, s]] != data.nlos[[e, t - 1, s]]).count();
            if best.is_none_or(|(_, b)| switches > b) {
                best = Some(((e, s), switches));
            }
        }
    }
    best.map(|(es, _)| es)
}

/// `timeseries.png`: one anchor's true, observed and denoised range over an
/// episode, NLOS steps shaded.
pub fn time_series(
    data: &Dataset,
    episode: usize,
    slot: usize,
    series: &[Series],
    path: &Path,
) -> Result<(), PlotError> {
    let steps = data.shape().steps;
    let observed = |t: usize| data.mask[[episode, t, slot]] == 1;
    let values = |a: &Array3<f32>| -> Vec<(f64, f64)> {
        (0..steps).filter(|&t| observed(t)).map(|t| (t as f64, f64::from(a[[episode, t, slot]]))).collect()
    };
    let truth: Vec<(f64, f64)> = (0..steps).map(|t| (t as f64, f64::from(data.d_gt[[episode, t, slot]]))).collect();
    let raw = values(&data.d_obs);
    let all = truth.iter().chain(&raw).map(|p| p.1);
    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let root = BitMapBackend::new(path, (1200, 560)).into_drawing_area();
    tryp!(root.fill(&WHITE), path);
    let mut chart = tryp!(
        ChartBuilder::on(&root)
            .caption(format!("test episode {episode}, slot {slot} (NLOS shaded)"), ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..steps as f64, (lo - 1.0)..(hi + 1.0)),
        path
    );
    tryp!(chart.configure_mesh().x_desc("step (20 ms)").y_desc("range (m)").draw(), path);
    let shade = RGBColor(255, 200, 140).mix(0.45).filled();
    tryp!(
        chart.draw_series(
            (0..steps)
                .filter(|&t| data.nlos[[episode, t, slot]] == 1)
                .map(|t| { Rectangle::new([(t as f64, lo - 1.0), (t as f64 + 1.0, hi + 1.0)], shade) })
        ),
        path
    );
    tryp!(chart.draw_series(LineSeries::new(truth, BLACK.stroke_width(3))), path)
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    let grey = RGBColor(150, 150, 150);
    tryp!(chart.draw_series(raw.iter().map(|p| Circle::new(*p, 2, grey.filled()))), path)
        .label("observed")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, grey.filled()));
    for (i, s) in series.iter().filter(|s| s.name != "raw").enumerate() {
        let color = Palette99::pick(i + 1).to_rgba();
        tryp!(chart.draw_series(LineSeries::new(values(s.d_hat), color.stroke_width(2))), path)
            .label(s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    tryp!(chart.configure_series_labels().position(SeriesLabelPosition::UpperRight).border_style(BLACK).draw(), path);
    tryp!(root.present(), path);
    Ok(())
}
