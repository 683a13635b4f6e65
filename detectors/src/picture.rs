//! Pictures: masks overlaid on images, and contact sheets of many.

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
