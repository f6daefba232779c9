//! Plots of a bank and of evaluation results, drawn by plotters into RGB buffers with the
//! embedded font.

use super::text::{ensure_font, FAMILY};
use super::VizError;
use crate::bank::ExemplarBank;
use crate::predict::colour::{colour, VtiKind};
use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Size of [`plot_vti_distribution`]: three histograms side by side.
pub const VTI_DISTRIBUTION_SIZE: (u32, u32) = (960, 320);
/// Size of [`plot_coverage`].
pub const COVERAGE_SIZE: (u32, u32) = (720, 400);
/// Size of [`plot_learning_curve`].
pub const LEARNING_CURVE_SIZE: (u32, u32) = (720, 420);
/// Size of [`plot_error_by_clusters`]: two plots side by side.
pub const ERROR_BY_CLUSTERS_SIZE: (u32, u32) = (960, 380);

const N_BINS: usize = 20;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Runs `draw` on a white `size` canvas and returns the pixels.
fn render(size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Result<RgbImage, VizError> {
    if !ensure_font() {
        return Err(VizError::Draw("the embedded font is unusable".into()));
    }
    let (w, h) = size;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(&root).map_err(|e| VizError::Draw(e.to_string()))?;
        root.present().map_err(|e| VizError::Draw(e.to_string()))?;
    }
    RgbImage::from_raw(w, h, buf).ok_or_else(|| VizError::Draw("buffer size".into()))
}

fn rgb(c: image::Rgb<u8>) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// `(lo, hi)` of the finite values, widened to a non-empty range; `default` when none.
fn span(values: impl Iterator<Item = f64>, default: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return default;
    }
    if hi - lo < 1e-12 {
        let d = lo.abs().max(1.0) * 0.05;
        return (lo - d, hi + d);
    }
    (lo, hi)
}

/// Weighted histograms of the exemplar tag values (medians) of each VTI value (weight: the exemplar's
/// training chips), side by side; the x axis covers the value's colour range (widened to the
/// data) in 20 bins, each bar in the colour of its centre value. Size
/// [`VTI_DISTRIBUTION_SIZE`].
pub fn plot_vti_distribution(bank: &ExemplarBank) -> Result<RgbImage, VizError> {
    render(VTI_DISTRIBUTION_SIZE, |root| {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, 3));
        for (area, kind) in areas.iter().zip(VtiKind::ALL) {
            let tags: Vec<(f64, f64)> = bank
                .exemplars()
                .iter()
                .filter_map(|e| kind.of_exemplar(e).map(|t| (t.value, e.n_chips as f64)))
                .filter(|(m, _)| m.is_finite())
                .collect();
            let (lo, hi) = kind.bounds();
            let (lo, hi) = span(tags.iter().map(|t| t.0).chain([lo, hi]), kind.bounds());
            let bin_w = (hi - lo) / N_BINS as f64;
            let mut bins = [0.0f64; N_BINS];
            for &(m, w) in &tags {
                let b = (((m - lo) / bin_w) as usize).min(N_BINS - 1);
                bins[b] += w;
            }
            let y_max = bins.iter().cloned().fold(0.0, f64::max).max(1.0) * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!(
                        "{} ({}), {} exemplars",
                        kind.name(),
                        kind.unit(),
                        tags.len()
                    ),
                    (FAMILY, 16),
                )
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(48)
                .build_cartesian_2d(lo..hi, 0.0..y_max)?;
            chart
                .configure_mesh()
                .x_desc(format!("tag mean ({})", kind.unit()))
                .y_desc("training chips")
                .x_labels(6)
                .y_labels(6)
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style((FAMILY, 12))
                .draw()?;
            chart.draw_series(bins.iter().enumerate().filter(|(_, &c)| c > 0.0).map(
                |(i, &c)| {
                    let x0 = lo + i as f64 * bin_w;
                    let fill = rgb(colour(kind, Some(x0 + bin_w / 2.0), true));
                    Rectangle::new([(x0, 0.0), (x0 + bin_w, c)], fill.filled())
                },
            ))?;
            chart.draw_series(bins.iter().enumerate().filter(|(_, &c)| c > 0.0).map(
                |(i, &c)| {
                    let x0 = lo + i as f64 * bin_w;
                    Rectangle::new([(x0, 0.0), (x0 + bin_w, c)], BLACK.stroke_width(1))
                },
            ))?;
        }
        Ok(())
    })
}

/// The share of training chips of each exemplar, as bars sorted from largest to smallest
/// (x: rank from 1, y: percent of all chips). Size [`COVERAGE_SIZE`].
pub fn plot_coverage(bank: &ExemplarBank) -> Result<RgbImage, VizError> {
    let mut counts: Vec<u64> = bank.exemplars().iter().map(|e| e.n_chips).collect();
    counts.sort_unstable_by(|a, b| b.cmp(a));
    let total = counts.iter().sum::<u64>().max(1) as f64;
    let shares: Vec<f64> = counts.iter().map(|&c| 100.0 * c as f64 / total).collect();
    render(COVERAGE_SIZE, |root| {
        root.fill(&WHITE)?;
        let n = shares.len().max(1);
        let y_max = shares.first().copied().unwrap_or(0.0).max(1.0) * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "coverage: {} exemplars, {} training chips",
                    shares.len(),
                    counts.iter().sum::<u64>()
                ),
                (FAMILY, 18),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(0.5..n as f64 + 0.5, 0.0..y_max)?;
        chart
            .configure_mesh()
            .x_desc("exemplar rank (largest share first)")
            .y_desc("share of training chips (%)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.1}"))
            .label_style((FAMILY, 12))
            .draw()?;
        let fill = RGBColor(70, 110, 180);
        chart.draw_series(shares.iter().enumerate().map(|(i, &s)| {
            let rank = (i + 1) as f64;
            Rectangle::new([(rank - 0.4, 0.0), (rank + 0.4, s)], fill.filled())
        }))?;
        Ok(())
    })
}

/// A learning curve: `points` (drive time s, error) as a line with markers, in order of time,
/// and `baseline` (e.g. the error of always predicting the training mean) as a dashed
/// horizontal line. Non-finite points are left out. Size [`LEARNING_CURVE_SIZE`].
pub fn plot_learning_curve(
    points: &[(f64, f64)],
    baseline: Option<f64>,
    title: &str,
) -> Result<RgbImage, VizError> {
    let mut pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let baseline = baseline.filter(|b| b.is_finite());
    render(LEARNING_CURVE_SIZE, |root| {
        root.fill(&WHITE)?;
        let (x0, x1) = span(pts.iter().map(|p| p.0), (0.0, 1.0));
        let (_, y1) = span(pts.iter().map(|p| p.1).chain(baseline), (0.0, 1.0));
        let y1 = y1.max(0.0) * 1.1 + 1e-12;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, 0.0..y1)?;
        chart
            .configure_mesh()
            .x_desc("training drive (s)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_desc("error")
            .label_style((FAMILY, 12))
            .draw()?;
        let blue = RGBColor(40, 90, 200);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), blue.stroke_width(2)))?
            .label("bank")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], blue.stroke_width(2)));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, blue.filled())))?;
        if let Some(b) = baseline {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, b), (x1, b)],
                    8,
                    5,
                    grey.stroke_width(2),
                ))?
                .label("baseline")
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], grey.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FAMILY, 13))
            .draw()?;
        Ok(())
    })
}

/// Prediction error against the number of clusters: `points` are (clusters, resistance error,
/// roughness error), drawn as two line plots side by side (resistance left, roughness right),
/// each with its own y scale. Non-finite errors are left out. Size [`ERROR_BY_CLUSTERS_SIZE`].
pub fn plot_error_by_clusters(points: &[(usize, f64, f64)]) -> Result<RgbImage, VizError> {
    let mut pts = points.to_vec();
    pts.sort_by_key(|p| p.0);
    render(ERROR_BY_CLUSTERS_SIZE, |root| {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, 2));
        let series: [(VtiKind, Vec<(f64, f64)>); 2] = [
            (
                VtiKind::Resistance,
                pts.iter()
                    .map(|p| (p.0 as f64, p.1))
                    .filter(|p| p.1.is_finite())
                    .collect(),
            ),
            (
                VtiKind::Roughness,
                pts.iter()
                    .map(|p| (p.0 as f64, p.2))
                    .filter(|p| p.1.is_finite())
                    .collect(),
            ),
        ];
        let (x0, x1) = span(pts.iter().map(|p| p.0 as f64), (0.0, 1.0));
        for (area, (kind, s)) in areas.iter().zip(&series) {
            let (_, y1) = span(s.iter().map(|p| p.1), (0.0, 1.0));
            let y1 = y1.max(0.0) * 1.1 + 1e-12;
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{} error by number of clusters", kind.name()),
                    (FAMILY, 16),
                )
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, 0.0..y1)?;
            chart
                .configure_mesh()
                .x_desc("clusters")
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_desc(format!("error ({})", kind.unit()))
                .label_style((FAMILY, 12))
                .draw()?;
            let c = match kind {
                VtiKind::Resistance => RGBColor(200, 70, 40),
                _ => RGBColor(40, 90, 200),
            };
            chart.draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(2)))?;
            chart.draw_series(s.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
        }
        Ok(())
    })
}

/// Size of [`plot_eval_errors`]: three bar charts side by side.
pub const EVAL_ERRORS_SIZE: (u32, u32) = (960, 360);

/// One drive's row of the error table: its name, then the error and the training-mean
/// baseline of resistance, roughness and friction (fractions; `None` when not scored).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorRow {
    pub name: String,
    pub error: [Option<f64>; 3],
    pub baseline: [Option<f64>; 3],
}

/// The error table as bar charts, one per VTI side by side: for each row (drive) a blue bar
/// of the bank's error and a grey bar of the baseline's, in percent, the drive's name below
/// the pair. Missing values leave their bar out. Size [`EVAL_ERRORS_SIZE`].
pub fn plot_eval_errors(rows: &[ErrorRow]) -> Result<RgbImage, VizError> {
    render(EVAL_ERRORS_SIZE, |root| {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, 3));
        let n = rows.len().max(1) as f64;
        for (k, (area, kind)) in areas.iter().zip(VtiKind::ALL).enumerate() {
            let pct = |v: Option<f64>| v.filter(|x| x.is_finite()).map(|x| 100.0 * x);
            let (_, y1) = span(
                rows.iter()
                    .flat_map(|r| [pct(r.error[k]), pct(r.baseline[k])])
                    .flatten(),
                (0.0, 1.0),
            );
            let y1 = y1.max(1.0) * 1.15;
            let y0 = -0.1 * y1;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} error", kind.name()), (FAMILY, 16))
                .margin(8)
                .x_label_area_size(8)
                .y_label_area_size(48)
                .build_cartesian_2d(0.0..n, y0..y1)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .disable_x_axis()
                .y_desc("mean error (%)")
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style((FAMILY, 12))
                .draw()?;
            let blue = RGBColor(40, 90, 200);
            let grey = RGBColor(150, 150, 150);
            // the bank's bar, then the training-mean baseline's, side by side per row
            for (is_bank, colour, (x0, x1), label) in [
                (true, blue, (0.1, 0.48), "bank"),
                (false, grey, (0.52, 0.9), "training mean"),
            ] {
                chart
                    .draw_series(rows.iter().enumerate().filter_map(|(i, r)| {
                        let v = pct(if is_bank { r.error[k] } else { r.baseline[k] })?;
                        let x = i as f64;
                        Some(Rectangle::new(
                            [(x + x0, 0.0), (x + x1, v)],
                            colour.filled(),
                        ))
                    }))?
                    .label(label)
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                    });
            }
            let style = TextStyle::from((FAMILY, 11).into_font()).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            );
            chart.draw_series(rows.iter().enumerate().map(|(i, r)| {
                let name: String = r.name.chars().take(16).collect();
                Text::new(name, (i as f64 + 0.5, y0 / 2.0), style.clone())
            }))?;
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FAMILY, 12))
                .draw()?;
        }
        Ok(())
    })
}
