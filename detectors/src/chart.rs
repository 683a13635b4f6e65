//! Line charts (fitness curves, validation MCC per strategy) drawn with plotters: labelled
//! ticks on both axes, a legend, and interval bands beneath their lines.
//!
//! The font (DejaVu Sans, `assets/`) is compiled in, so a chart looks the same on every machine
//! and needs no system fonts. A chart comes back as a BGR `Mat`, like every other picture here.

use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;
use plotters::prelude::*;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const WIDTH: u32 = 720;
const HEIGHT: u32 = 400;

/// Line colours, distinguishable in print and by most colour-blind readers (Okabe–Ito).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(100, 100, 100),
    RGBColor(240, 228, 66),
];

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is ours and fixed: it always parses (the chart test draws text with it).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn chart_error(e: impl std::fmt::Display) -> opencv::Error {
    opencv::Error::new(core::StsError, format!("drawing a chart: {e}"))
}

/// A line chart of one or more series, with axes and a legend.
pub fn curve_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, &[(f64, f64)])],
) -> opencv::Result<Mat> {
    let banded: Vec<(&str, &[(f64, f64)], &[(f64, f64, f64)])> =
        series.iter().map(|(n, s)| (*n, *s, &[][..])).collect();
    banded_chart(title, x_label, y_label, &banded)
}

/// The y axis spans the data (to the next 0.05, within -1..1), so that a change of a few
/// hundredths in MCC is visible rather than flattened against a 0..1 axis.
fn y_range(points: &[(f64, f64)]) -> (f64, f64) {
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let y_max = (((hi + 0.02) * 20.0).ceil() / 20.0).clamp(-0.9, 1.0);
    let y_min = (((lo - 0.02) * 20.0).floor() / 20.0)
        .max(-1.0)
        .min(y_max - 0.1);
    (y_min, y_max)
}

/// A line chart whose series may each carry a band, (x, low, high) per point (an interval
/// around the line), drawn translucent in the line's colour beneath it.
pub fn banded_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, &[(f64, f64)], &[(f64, f64, f64)])],
) -> opencv::Result<Mat> {
    register_font();
    let points: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|(_, s, band)| {
            s.iter()
                .copied()
                .chain(band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]))
        })
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let x_min = points.iter().map(|p| p.0).fold(0.0f64, f64::min);
    let x_max = points.iter().map(|p| p.0).fold(1.0f64, f64::max);
    let (y_min, y_max) = y_range(&points);
    let mut rgb = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(chart_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x_min..x_max, y_min..y_max)
            .map_err(chart_error)?;
        // Whole-number ticks: a short x axis (a few pushes or steps) would otherwise get ticks
        // at halves, each printed as a whole number, twice.
        let x_ticks = ((x_max - x_min).ceil() as usize + 1).clamp(2, 10);
        chart
            .configure_mesh()
            .x_labels(x_ticks)
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.2}"))
            .label_style(("sans-serif", 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(chart_error)?;
        // Bands first, each at a fifth of its colour, so that every line stays visible.
        for (k, (_, _, band)) in series.iter().enumerate() {
            if band.len() < 2 {
                continue;
            }
            let colour = PALETTE[k % PALETTE.len()];
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|&(x, lo, _)| (x, lo))
                .chain(band.iter().rev().map(|&(x, _, hi)| (x, hi)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.2).filled(),
                )))
                .map_err(chart_error)?;
        }
        for (k, (name, line, _)) in series.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    line.iter().copied(),
                    colour.stroke_width(2),
                ))
                .map_err(chart_error)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        if !series.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(chart_error)?;
        }
        root.present().map_err(chart_error)?;
    }
    let flat = Mat::from_slice(&rgb)?;
    let rgb_mat = flat.reshape(3, HEIGHT as i32)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb_mat, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    Ok(bgr)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn non_white_in_column(m: &Mat, x: i32) -> usize {
        (40..HEIGHT as i32 - 50)
            .filter(|&y| {
                let p = m.at_2d::<core::Vec3b>(y, x).unwrap();
                p[0] < 250 || p[1] < 250 || p[2] < 250
            })
            .count()
    }

    #[test]
    fn a_band_is_tinted_beneath_its_line_and_the_axes_carry_labels() {
        let line = [(0.0, 0.5), (1.0, 0.6), (2.0, 0.7)];
        let band = [(0.0, 0.3, 0.7), (1.0, 0.4, 0.8), (2.0, 0.5, 0.9)];
        let plain = curve_chart("t", "x", "y", &[("a", &line[..])]).unwrap();
        let banded = banded_chart("t", "x", "y", &[("a", &line[..], &band[..])]).unwrap();
        assert_eq!((plain.cols(), plain.rows()), (WIDTH as i32, HEIGHT as i32));
        // A column through the plot: white without the band (but for the grid and the line),
        // tinted over the band's height with it.
        let (without, with) = (
            non_white_in_column(&plain, 450),
            non_white_in_column(&banded, 450),
        );
        assert!(
            with > without + 40,
            "a column crosses {without} non-white pixels without the band, {with} with it"
        );
        // Tick labels are drawn left of the plot: the label strip is not blank.
        let strip = (40..HEIGHT as i32 - 50)
            .flat_map(|y| (14..60).map(move |x| (x, y)))
            .filter(|&(x, y)| plain.at_2d::<core::Vec3b>(y, x).unwrap()[0] < 128)
            .count();
        assert!(strip > 50, "the y tick labels left {strip} dark pixels");
    }
}
