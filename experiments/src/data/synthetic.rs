//! A generated tabletop scene: a red mug (the target) among distractors on a wooden table.
//!
//! It exists so that the README's command and the tests run on a fresh clone with no data
//! files. It is built to be learnable but not by one threshold: an orange ball shares the mug's
//! red channel and a pink box its hue neighbourhood; the wood grain is textured; the light's
//! strength and direction vary. As in the rendered datasets, `train/` has one lighting and
//! `test/` other lightings and placements. Other palettes make other problems: grey on grey
//! (one channel separates the mug), same colour (only shape separates a can from a ball and
//! boxes of its colour) and textured (the same can, ball and boxes striped in the two colours
//! of a checked table: texture finds the objects, only shape the can).

use crate::data::dataset::{Dataset, LabelledImage, Split};
use opencv::core::{self, Mat, Point, Rect, Scalar, Size};
use opencv::imgproc::{self, LINE_8};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the scene is lit: overall strength and the direction the brightness grows towards.
#[derive(Clone, Copy, Debug)]
pub struct Light {
    pub intensity: f64,
    pub angle: f64,
}

/// The colours of a generated scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Palette {
    /// A red mug on wood among an orange ball, a pink box and a green can.
    #[default]
    RedMug,
    /// Low contrast: a grey-blue mug on a grey table among grey things, darker and lighter.
    /// Brightness does not tell it apart; one channel (saturation) does, which is what makes
    /// a simple band hard to beat and easy for evolution to lose.
    GreyOnGrey,
    /// Shape alone: a can (a cylinder standing, seen from the side: tall, with rounded ends)
    /// among a ball and two boxes of its exact colour. No channel or band tells it apart; its
    /// outline does (taller than wide, where the boxes are near square and the ball round).
    SameColour,
    /// Texture and shape: the same layout as [`Palette::SameColour`] (a can among a ball and
    /// two boxes), on a checked table of two colours, every object striped in the table's
    /// same two colours. No colour tells anything apart; texture tells the objects from the
    /// table, and only the outline the can from the other objects.
    Textured,
}

impl Palette {
    /// BGR of the table's base (its mean is three quarters of it), the ball, the box, the can
    /// and the mug.
    fn colours(self) -> [[f64; 3]; 5] {
        match self {
            Palette::RedMug => [
                [70.0, 110.0, 150.0],
                [30.0, 120.0, 230.0],
                [150.0, 90.0, 210.0],
                [60.0, 150.0, 50.0],
                [40.0, 35.0, 200.0],
            ],
            Palette::GreyOnGrey => [
                [167.0, 167.0, 167.0],
                [95.0, 95.0, 95.0],
                [160.0, 160.0, 160.0],
                [120.0, 120.0, 120.0],
                [140.0, 126.0, 116.0],
            ],
            Palette::SameColour => [
                [70.0, 110.0, 150.0],
                [40.0, 35.0, 200.0],
                [40.0, 35.0, 200.0],
                [40.0, 35.0, 200.0],
                [40.0, 35.0, 200.0],
            ],
            // The table's and the stripes' two colours, dark wood and pale cream.
            Palette::Textured => [
                [60.0, 90.0, 130.0],
                [170.0, 200.0, 215.0],
                [170.0, 200.0, 215.0],
                [170.0, 200.0, 215.0],
                [170.0, 200.0, 215.0],
            ],
        }
    }
}

/// Image size, split sizes and colours of a generated dataset.
#[derive(Clone, Copy, Debug)]
pub struct Recipe {
    pub width: i32,
    pub height: i32,
    pub train: usize,
    pub test: usize,
    pub palette: Palette,
}

impl Default for Recipe {
    fn default() -> Self {
        Recipe {
            width: 160,
            height: 120,
            train: 8,
            test: 12,
            palette: Palette::RedMug,
        }
    }
}

/// A dataset of generated scenes; every random choice flows from `seed`.
pub fn dataset(recipe: Recipe, seed: u64) -> opencv::Result<Dataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let train_light = Light {
        intensity: 1.0,
        angle: 0.3,
    };
    let train = (0..recipe.train)
        .map(|i| scene(&mut rng, &recipe, train_light, i))
        .collect::<opencv::Result<Vec<_>>>()?;
    let test = (0..recipe.test)
        .map(|i| {
            let light = Light {
                intensity: rng.random_range(0.65..1.25),
                angle: rng.random_range(0.0..std::f64::consts::TAU),
            };
            scene(&mut rng, &recipe, light, i)
        })
        .collect::<opencv::Result<Vec<_>>>()?;
    let name = match recipe.palette {
        Palette::RedMug => format!("synthetic-mug-{seed}"),
        Palette::GreyOnGrey => format!("synthetic-grey-{seed}"),
        Palette::SameColour => format!("synthetic-same-{seed}"),
        Palette::Textured => format!("synthetic-textured-{seed}"),
    };
    Ok(Dataset {
        name,
        train: Split { images: train },
        test: Split { images: test },
        warnings: Vec::new(),
    })
}

fn bgr([b, g, r]: [f64; 3]) -> Scalar {
    Scalar::new(b, g, r, 0.0)
}

/// One scene: the table, three distractors, the mug (with [`Palette::SameColour`], the can),
/// then light and sensor noise.
pub fn scene(
    rng: &mut ChaCha8Rng,
    recipe: &Recipe,
    light: Light,
    index: usize,
) -> opencv::Result<LabelledImage> {
    if matches!(recipe.palette, Palette::SameColour | Palette::Textured) {
        return same_colour_scene(rng, recipe, light, index);
    }
    let (w, h) = (recipe.width, recipe.height);
    let [wood, ball_colour, box_colour, can_colour, mug_colour] = recipe.palette.colours();
    let mut image = table(rng, w, h, wood)?;
    let unit = (h as f64 / 120.0).max(0.1);
    let size = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
        ((rng.random_range(lo..hi) * unit).round() as i32).max(1)
    };
    let place = |rng: &mut ChaCha8Rng| {
        Point::new(
            rng.random_range(w / 8..(7 * w / 8).max(w / 8 + 1)),
            rng.random_range(h / 8..(7 * h / 8).max(h / 8 + 1)),
        )
    };

    // Distractors: an orange ball (red channel like the mug), a pink box (near its hue), a green can.
    let ball = place(rng);
    let r = size(rng, 9.0, 14.0);
    imgproc::circle(&mut image, ball, r, bgr(ball_colour), -1, LINE_8, 0)?;
    let bx = place(rng);
    let (bw, bh) = (size(rng, 14.0, 24.0), size(rng, 10.0, 18.0));
    imgproc::rectangle(
        &mut image,
        Rect::new(bx.x - bw / 2, bx.y - bh / 2, bw, bh),
        bgr(box_colour),
        -1,
        LINE_8,
        0,
    )?;
    let can = place(rng);
    let (cw, ch) = (size(rng, 7.0, 10.0), size(rng, 12.0, 18.0));
    imgproc::ellipse(
        &mut image,
        can,
        Size::new(cw, ch),
        0.0,
        0.0,
        360.0,
        bgr(can_colour),
        -1,
        LINE_8,
        0,
    )?;

    // The mug: a body and a handle, drawn last so that its mask is exactly what is visible.
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    let mug = place(rng);
    let (mw, mh) = (size(rng, 9.0, 14.0), size(rng, 11.0, 16.0));
    let side = if rng.random_bool(0.5) { 1 } else { -1 };
    let handle = Point::new(mug.x + side * mw, mug.y);
    let handle_r = (mh / 2).max(1);
    let thickness = ((3.0 * unit).round() as i32).max(1);
    for (target, colour) in [
        (&mut image, bgr(mug_colour)),
        (&mut mask, Scalar::all(255.0)),
    ] {
        imgproc::circle(target, handle, handle_r, colour, thickness, LINE_8, 0)?;
        imgproc::ellipse(
            target,
            mug,
            Size::new(mw, mh),
            0.0,
            0.0,
            360.0,
            colour,
            -1,
            LINE_8,
            0,
        )?;
    }
    shade(&mut image, rng, light)?;
    Ok(LabelledImage {
        name: format!("{index:03}.png"),
        image,
        mask,
    })
}

/// [`Palette::SameColour`]'s scene: on the table a ball, two near-square boxes and the can,
/// all of one colour, each placed where it does not touch another (so that every object is a
/// region of its own); then light and sensor noise. [`Palette::Textured`]'s is the same
/// layout on a checked table, its objects striped.
fn same_colour_scene(
    rng: &mut ChaCha8Rng,
    recipe: &Recipe,
    light: Light,
    index: usize,
) -> opencv::Result<LabelledImage> {
    let (w, h) = (recipe.width, recipe.height);
    let [wood, colour, ..] = recipe.palette.colours();
    let stripes = colour;
    let textured = recipe.palette == Palette::Textured;
    let unit = (h as f64 / 120.0).max(0.1);
    let mut image = if textured {
        checked_table(rng, w, h, unit, [wood, colour])?
    } else {
        table(rng, w, h, wood)?
    };
    // Textured objects are drawn as shapes here (255), then striped where they are.
    let mut shapes = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    let canvas = if textured { &mut shapes } else { &mut image };
    let colour = if textured {
        Scalar::all(255.0)
    } else {
        bgr(colour)
    };
    let size = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
        ((rng.random_range(lo..hi) * unit).round() as i32).max(1)
    };
    // Bounding boxes of what is drawn, so that the next object keeps clear of them.
    let mut taken: Vec<Rect> = Vec::new();
    let mut place = |rng: &mut ChaCha8Rng, bw: i32, bh: i32| {
        let margin = (4.0 * unit).round() as i32;
        let mut at = Rect::new(0, 0, bw, bh);
        for _ in 0..50 {
            at.x = rng.random_range(0..(w - bw).max(1));
            at.y = rng.random_range(0..(h - bh).max(1));
            let grown = Rect::new(
                at.x - margin,
                at.y - margin,
                bw + 2 * margin,
                bh + 2 * margin,
            );
            if taken.iter().all(|t| (*t & grown).area() == 0) {
                break;
            }
        }
        taken.push(at);
        at
    };
    let r = size(rng, 9.0, 13.0);
    let ball = place(rng, 2 * r + 1, 2 * r + 1);
    imgproc::circle(
        canvas,
        Point::new(ball.x + r, ball.y + r),
        r,
        colour,
        -1,
        LINE_8,
        0,
    )?;
    for _ in 0..2 {
        let side = size(rng, 14.0, 22.0);
        let other = ((side as f64 * rng.random_range(0.8..1.0)).round() as i32).max(1);
        let (bw, bh) = if rng.random_bool(0.5) {
            (side, other)
        } else {
            (other, side)
        };
        let at = place(rng, bw, bh);
        imgproc::rectangle(canvas, at, colour, -1, LINE_8, 0)?;
    }
    // The can: a body twice as tall as wide or more, with elliptic ends.
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    let (half, tall) = (size(rng, 5.0, 7.0), size(rng, 22.0, 30.0));
    let cap = (half / 3).max(1);
    let at = place(rng, 2 * half + 1, tall + 2 * cap + 1);
    let (cx, top) = (at.x + half, at.y + cap);
    for (target, c) in [(&mut *canvas, colour), (&mut mask, Scalar::all(255.0))] {
        can(target, c, Point::new(cx, top), half, tall, cap)?;
    }
    if textured {
        stripe(&mut image, &shapes, unit, [wood, stripes])?;
    }
    shade(&mut image, rng, light)?;
    Ok(LabelledImage {
        name: format!("{index:03}.png"),
        image,
        mask,
    })
}

/// A standing can seen from the side, filled with `c`: a body `2 half + 1` wide and `tall`
/// high from `top` (its centre's x and its top's y), with elliptic ends `cap` high.
fn can(
    target: &mut Mat,
    c: Scalar,
    top: Point,
    half: i32,
    tall: i32,
    cap: i32,
) -> opencv::Result<()> {
    imgproc::rectangle(
        target,
        Rect::new(top.x - half, top.y, 2 * half + 1, tall),
        c,
        -1,
        LINE_8,
        0,
    )?;
    for y in [top.y, top.y + tall] {
        imgproc::ellipse(
            target,
            Point::new(top.x, y),
            Size::new(half, cap),
            0.0,
            0.0,
            360.0,
            c,
            -1,
            LINE_8,
            0,
        )?;
    }
    Ok(())
}

/// Wood: a base colour with grain stripes of random frequency and phase, and fine noise.
fn table(rng: &mut ChaCha8Rng, w: i32, h: i32, [b, g, r]: [f64; 3]) -> opencv::Result<Mat> {
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))?;
    let freq = rng.random_range(0.15..0.35);
    let phase = rng.random_range(0.0..std::f64::consts::TAU);
    let wobble = rng.random_range(0.02..0.06);
    let bytes = m.data_bytes_mut()?;
    for y in 0..h {
        for x in 0..w {
            let grain = ((y as f64 + 6.0 * (x as f64 * wobble).sin()) * freq + phase).sin();
            let v = 0.75 + 0.2 * grain + rng.random_range(-0.08..0.08);
            let i = 3 * (y * w + x) as usize;
            bytes[i] = (b * v) as u8;
            bytes[i + 1] = (g * v) as u8;
            bytes[i + 2] = (r * v) as u8;
        }
    }
    Ok(m)
}

/// [`Palette::Textured`]'s table: squares of 8 pixels (at 120 high) in two colours, with
/// fine noise.
fn checked_table(
    rng: &mut ChaCha8Rng,
    w: i32,
    h: i32,
    unit: f64,
    colours: [[f64; 3]; 2],
) -> opencv::Result<Mat> {
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))?;
    let square = (8.0 * unit).max(1.0);
    let bytes = m.data_bytes_mut()?;
    for y in 0..h {
        for x in 0..w {
            let which = ((x as f64 / square) as i64 + (y as f64 / square) as i64) % 2;
            let v = 1.0 + rng.random_range(-0.08..0.08);
            let i = 3 * (y * w + x) as usize;
            for (k, c) in colours[which as usize].iter().enumerate() {
                bytes[i + k] = (c * v).clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok(m)
}

/// Diagonal stripes 3 pixels wide (at 120 high) of the two colours wherever `shapes` is set.
fn stripe(image: &mut Mat, shapes: &Mat, unit: f64, colours: [[f64; 3]; 2]) -> opencv::Result<()> {
    let (w, h) = (image.cols(), image.rows());
    let width = (3.0 * unit).max(1.0);
    let inside = shapes.data_bytes()?.to_vec();
    let bytes = image.data_bytes_mut()?;
    for y in 0..h {
        for x in 0..w {
            let k = (y * w + x) as usize;
            if inside[k] == 0 {
                continue;
            }
            let which = (((x + y) as f64 / width) as i64 % 2) as usize;
            for (c, v) in colours[which].iter().enumerate() {
                bytes[3 * k + c] = *v as u8;
            }
        }
    }
    Ok(())
}

/// Light falling off along a direction, then sensor noise.
fn shade(m: &mut Mat, rng: &mut ChaCha8Rng, light: Light) -> opencv::Result<()> {
    let (w, h) = (m.cols(), m.rows());
    let (c, s) = (light.angle.cos(), light.angle.sin());
    let bytes = m.data_bytes_mut()?;
    for y in 0..h {
        for x in 0..w {
            let along = ((x - w / 2) as f64 * c + (y - h / 2) as f64 * s) / w.max(1) as f64;
            let gain = light.intensity * (1.0 + 0.5 * along);
            let i = 3 * (y * w + x) as usize;
            for b in &mut bytes[i..i + 3] {
                let v = *b as f64 * gain + rng.random_range(-6.0..6.0);
                *b = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok(())
}
