//! Pictures: masks overlaid on images, contact sheets of many, and fitness curves.

use cgp::Confusion;
use opencv::core::{self, Mat, Point, Rect, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// Overlay colours (BGR): true positives green, false positives red, misses cyan (a colour none of the scenes uses).
pub const HIT: [u8; 3] = [60, 200, 60];
pub const FALSE_ALARM: [u8; 3] = [40, 40, 230];
pub const MISS: [u8; 3] = [255, 255, 0];

/// The image with the prediction against the truth painted over it, half transparent.
pub fn overlay(image: &Mat, predicted: &Mat, truth: &Mat) -> opencv::Result<Mat> {
    let mut out = image.try_clone()?;
    let (p, t) = (predicted.data_bytes()?, truth.data_bytes()?);
    let px = out.data_bytes_mut()?;
    for i in 0..p.len() {
        let colour = match (p[i] != 0, t[i] != 0) {
            (true, true) => HIT,
            (true, false) => FALSE_ALARM,
            (false, true) => MISS,
            (false, false) => continue,
        };
        for c in 0..3 {
            px[3 * i + c] = ((px[3 * i + c] as u16 + colour[c] as u16) / 2) as u8;
        }
    }
    Ok(out)
}

/// Plain text in one colour.
fn put(img: &mut Mat, text: &str, at: Point, scale: f64, colour: Scalar) -> opencv::Result<()> {
    put_thick(img, text, at, scale, colour, 1)
}

fn put_thick(
    img: &mut Mat,
    text: &str,
    at: Point,
    scale: f64,
    colour: Scalar,
    thickness: i32,
) -> opencv::Result<()> {
    imgproc::put_text(
        img,
        text,
        at,
        imgproc::FONT_HERSHEY_SIMPLEX,
        scale,
        colour,
        thickness,
        imgproc::LINE_AA,
        false,
    )
}

pub(crate) fn label(img: &mut Mat, text: &str, at: Point, scale: f64) -> opencv::Result<()> {
    // A dark outline under light text stays readable on any image.
    put_thick(img, text, at, scale, Scalar::all(0.0), 3)?;
    put_thick(img, text, at, scale, Scalar::all(255.0), 1)
}

/// One tile of a contact sheet: what the camera saw beside the coloured overlay.
pub struct Tile<'a> {
    pub name: &'a str,
    pub image: &'a Mat,
    pub predicted: &'a Mat,
    pub truth: &'a Mat,
    pub confusion: Confusion,
}

/// A grid of tiles (image | overlay), each captioned with its name and MCC, under a title and
/// a colour key.
pub fn contact_sheet(title: &str, tiles: &[Tile], columns: usize) -> opencv::Result<Mat> {
    let mut pairs = Vec::with_capacity(tiles.len());
    for tile in tiles {
        let over = overlay(tile.image, tile.predicted, tile.truth)?;
        let gap = Mat::new_rows_cols_with_default(
            tile.image.rows(),
            6,
            core::CV_8UC3,
            Scalar::all(30.0),
        )?;
        let parts: Vector<Mat> = [tile.image.try_clone()?, gap, over].into_iter().collect();
        let mut pair = Mat::default();
        core::hconcat(&parts, &mut pair)?;
        pairs.push((
            format!("{}  MCC {:.2}", tile.name, tile.confusion.mcc()),
            pair,
        ));
    }
    let captioned: Vec<(&str, &Mat)> = pairs.iter().map(|(c, m)| (c.as_str(), m)).collect();
    let mut sheet = image_grid(title, &captioned, columns)?;
    let key = [("hit", HIT), ("false alarm", FALSE_ALARM), ("miss", MISS)];
    let mut x = 6;
    for (name, c) in key {
        imgproc::rectangle(
            &mut sheet,
            Rect::new(x, 26, 12, 12),
            Scalar::new(c[0] as f64, c[1] as f64, c[2] as f64, 0.0),
            -1,
            imgproc::LINE_8,
            0,
        )?;
        label(&mut sheet, name, Point::new(x + 16, 37), 0.4)?;
        x += 24 + 9 * name.len() as i32;
    }
    Ok(sheet)
}

/// Images in a grid under a title, each captioned at its top left. Images of another size than
/// the first are left out rather than distorted.
pub fn image_grid(title: &str, tiles: &[(&str, &Mat)], columns: usize) -> opencv::Result<Mat> {
    let Some((_, first)) = tiles.first() else {
        return Mat::new_rows_cols_with_default(40, 420, core::CV_8UC3, Scalar::all(30.0));
    };
    let (w, h) = (first.cols(), first.rows());
    let (pad, header) = (6, 44);
    let columns = columns.clamp(1, tiles.len());
    let rows = tiles.len().div_ceil(columns) as i32;
    let sheet_w = (columns as i32 * (w + pad) + pad)
        .max(420)
        .max(12 + 10 * title.len() as i32);
    let mut sheet = Mat::new_rows_cols_with_default(
        header + rows * (h + pad) + pad,
        sheet_w,
        core::CV_8UC3,
        Scalar::all(30.0),
    )?;
    label(&mut sheet, title, Point::new(pad, 18), 0.5)?;
    for (i, (caption, image)) in tiles.iter().enumerate() {
        if image.cols() != w || image.rows() != h || image.typ() != core::CV_8UC3 {
            continue;
        }
        let (col, row) = ((i % columns) as i32, (i / columns) as i32);
        let (x0, y0) = (pad + col * (w + pad), header + pad + row * (h + pad));
        let mut dst = sheet.roi_mut(Rect::new(x0, y0, w, h))?;
        image.copy_to(&mut dst)?;
        label(&mut sheet, caption, Point::new(x0 + 3, y0 + 14), 0.4)?;
    }
    Ok(sheet)
}

/// A line chart of one or more series over generations, with axes and a legend.
pub fn curve_chart(
    title: &str,
    x_label: &str,
    series: &[(&str, &[(f64, f64)])],
) -> opencv::Result<Mat> {
    let banded: Vec<(&str, &[(f64, f64)], &[(f64, f64, f64)])> =
        series.iter().map(|(n, s)| (*n, *s, &[][..])).collect();
    banded_chart(title, x_label, &banded)
}

/// A line chart whose series may each carry a band, (x, low, high) per point (an interval
/// around the line), drawn translucent in the line's colour beneath it.
pub fn banded_chart(
    title: &str,
    x_label: &str,
    series: &[(&str, &[(f64, f64)], &[(f64, f64, f64)])],
) -> opencv::Result<Mat> {
    let (w, h, left, right, top, bottom) = (640, 360, 56, 16, 34, 40);
    let mut img = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(255.0))?;
    let points: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|(_, s, band)| {
            s.iter()
                .copied()
                .chain(band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]))
        })
        .collect();
    let x_max = points.iter().map(|p| p.0).fold(1.0f64, f64::max);
    // The axis spans the data (to the next 0.05, within -1..1), so that a change of a few
    // hundredths in MCC is visible rather than flattened against a 0..1 axis.
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let y_max = (((hi + 0.02) * 20.0).ceil() / 20.0).clamp(-0.9, 1.0);
    let y_min = (((lo - 0.02) * 20.0).floor() / 20.0)
        .max(-1.0)
        .min(y_max - 0.1);
    let to_px = |x: f64, y: f64| {
        Point::new(
            left + ((x / x_max) * (w - left - right) as f64) as i32,
            h - bottom - (((y - y_min) / (y_max - y_min)) * (h - top - bottom) as f64) as i32,
        )
    };
    let grey = Scalar::all(200.0);
    let black = Scalar::all(0.0);
    for k in 0..=4 {
        let y = y_min + (y_max - y_min) * k as f64 / 4.0;
        let p = to_px(0.0, y);
        imgproc::line(
            &mut img,
            p,
            Point::new(w - right, p.y),
            grey,
            1,
            imgproc::LINE_8,
            0,
        )?;
        put(
            &mut img,
            &format!("{y:.3}"),
            Point::new(6, p.y + 4),
            0.4,
            black,
        )?;
    }
    imgproc::line(
        &mut img,
        to_px(0.0, y_min),
        to_px(x_max, y_min),
        black,
        1,
        imgproc::LINE_8,
        0,
    )?;
    imgproc::line(
        &mut img,
        to_px(0.0, y_min),
        to_px(0.0, y_max),
        black,
        1,
        imgproc::LINE_8,
        0,
    )?;
    put(
        &mut img,
        &format!("{x_label} (0..{x_max:.0})"),
        Point::new(w / 2 - 60, h - 12),
        0.45,
        black,
    )?;
    put(&mut img, title, Point::new(left, 22), 0.55, black)?;
    let palette = [
        Scalar::new(200.0, 80.0, 20.0, 0.0),
        Scalar::new(30.0, 30.0, 220.0, 0.0),
        Scalar::new(40.0, 160.0, 40.0, 0.0),
        Scalar::new(160.0, 40.0, 160.0, 0.0),
        Scalar::new(0.0, 140.0, 230.0, 0.0),
        Scalar::new(120.0, 120.0, 0.0, 0.0),
        Scalar::new(90.0, 90.0, 90.0, 0.0),
        Scalar::new(180.0, 150.0, 255.0, 0.0),
    ];
    // Bands first, each blended at a fifth of its colour, so that every line stays visible.
    for (k, (_, _, band)) in series.iter().enumerate() {
        if band.len() < 2 {
            continue;
        }
        let colour = palette[k % palette.len()];
        let outline: Vector<Point> = band
            .iter()
            .map(|&(x, lo, _)| to_px(x, lo))
            .chain(band.iter().rev().map(|&(x, _, hi)| to_px(x, hi)))
            .collect();
        let mut filled = img.try_clone()?;
        imgproc::fill_poly(
            &mut filled,
            &Vector::<Vector<Point>>::from_iter([outline]),
            colour,
            imgproc::LINE_AA,
            0,
            Point::new(0, 0),
        )?;
        let mut blended = Mat::default();
        core::add_weighted(&filled, 0.2, &img, 0.8, 0.0, &mut blended, -1)?;
        img = blended;
    }
    for (k, (name, s, _)) in series.iter().enumerate() {
        let colour = palette[k % palette.len()];
        let pts: Vector<Point> = s.iter().map(|&(x, y)| to_px(x, y)).collect();
        let mut lines = Vector::<Vector<Point>>::new();
        lines.push(pts);
        imgproc::polylines(&mut img, &lines, false, colour, 2, imgproc::LINE_AA, 0)?;
        // The legend sits in the lower right, where rising curves rarely are.
        let ly = h - bottom - 12 - 16 * (series.len() - 1 - k) as i32;
        imgproc::line(
            &mut img,
            Point::new(w - 190, ly - 4),
            Point::new(w - 170, ly - 4),
            colour,
            2,
            imgproc::LINE_8,
            0,
        )?;
        put(&mut img, name, Point::new(w - 165, ly), 0.4, black)?;
    }
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_band_is_tinted_beneath_its_line_and_widens_the_axis() {
        let line = [(0.0, 0.5), (1.0, 0.6), (2.0, 0.7)];
        let band = [(0.0, 0.3, 0.7), (1.0, 0.4, 0.8), (2.0, 0.5, 0.9)];
        let plain = curve_chart("t", "x", &[("a", &line[..])]).unwrap();
        let banded = banded_chart("t", "x", &[("a", &line[..], &band[..])]).unwrap();
        // Somewhere between the line and the band's edge: white without the band, tinted with it
        // (the axis also spans the band, so the line moves: compare a column's whitespace).
        let non_white = |m: &Mat| -> usize {
            let mut n = 0;
            for y in 40..320 {
                let p = m.at_2d::<core::Vec3b>(y, 400).unwrap();
                if p[0] < 250 || p[1] < 250 || p[2] < 250 {
                    n += 1;
                }
            }
            n
        };
        let (without, with) = (non_white(&plain), non_white(&banded));
        assert!(
            with > without + 40,
            "a column crosses {without} non-white pixels without the band, {with} with it"
        );
    }
}
