//! Contact and release from image motion alone (Arsenio, *Embodied Vision*, sections 3–4).
//!
//! A motion mask per frame: the difference of successive Gaussian-blurred frames above a
//! threshold. An *implicit contact* is the moment a stationary object starts moving with the
//! actor that touched it, "a sudden expansion of the optical flow": motion appears at once
//! away from all motion of the last 0.5 s (what was stationary starts to move), while the
//! actor has been moving all through that history, and goes on in the next frame (2
//! consecutive frames). A *release* is the actor losing the object: after a contact, the
//! motion that started there (followed from frame to frame) stops, and stays stopped in the
//! next frame. Both are stamped at the first frame of their run. (A whole-image area rule
//! fails in MuJoCo: the arm's own motion is ten times the pushed box's.)
//!
//! The object's mask from one poke ([`poke_mask`]): in each frame from contact to release, the
//! motion that is not the actor (the actor's motion just before contact, moved on at the
//! actor's velocity), covered as the paper does by overlapping windows, each window's moving
//! points wrapped in a convex polygon, the polygons unioned; then the union over the poke's
//! frames. The paper averages its frames' templates instead; but an untextured object's
//! frame difference is only its leading and trailing edges, a different strip in each frame,
//! and no pixel would be in half of them. So the mask is the region the object swept: itself
//! and its path, wider than the object by how far it was pushed.

use opencv::core::{self, Mat, Point, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// The parameters of event detection, named as in the paper where it names them. Lengths and
/// areas are in pixels of a frame [`EventSettings::reference_width`] wide; on frames of another
/// width they scale with it ([`EventSettings::at_width`]), so that the same settings see the
/// same events in a 128×128 eye as in a 320×240 one. Every function here takes them so stated.
#[derive(Clone, Debug, PartialEq)]
pub struct EventSettings {
    /// Width of the frames the pixel lengths and areas below are stated for: 320.
    pub reference_width: i32,
    /// Frames per second of the sequence.
    pub fps: f64,
    /// How much motion history a change is judged against: 0.5 s.
    pub history_seconds: f64,
    /// How many consecutive frames an event's condition must hold: 2.
    pub hold_frames: usize,
    /// The Gaussian blur before differencing (σ, pixels).
    pub blur_sigma: f64,
    /// A pixel moved when its blurred grey level changed by more than this.
    pub threshold: f64,
    /// How far (pixels) new motion must be from the motion before it to be something else
    /// starting to move, not the actor's edge advancing.
    pub reach: f64,
    /// Windows with fewer moving pixels are noise.
    pub min_area: i32,
    /// The side of the overlapping windows a poke's moving points are covered by (pixels); they
    /// step by half of it, so each pixel is in four.
    pub window: i32,
    /// The side of the disc the actor's motion is widened by before it is taken out of a
    /// poke's mask (pixels, odd).
    pub actor_margin: i32,
}

impl Default for EventSettings {
    fn default() -> EventSettings {
        EventSettings {
            reference_width: 320,
            fps: 25.0,
            history_seconds: 0.5,
            hold_frames: 2,
            blur_sigma: 1.5,
            threshold: 10.0,
            reach: 5.0,
            min_area: 12,
            window: 32,
            actor_margin: 9,
        }
    }
}

impl EventSettings {
    /// These settings in pixels of frames `width` wide: every length times
    /// `width / reference_width`, every area times its square (at least a pixel, a window at
    /// least 2, the actor's margin odd); at the reference width they are these exactly.
    pub fn at_width(&self, width: i32) -> EventSettings {
        if width == self.reference_width || self.reference_width <= 0 {
            return self.clone();
        }
        let scale = f64::from(width) / f64::from(self.reference_width);
        EventSettings {
            blur_sigma: self.blur_sigma * scale,
            reach: self.reach * scale,
            min_area: ((f64::from(self.min_area) * scale * scale).round() as i32).max(1),
            window: ((f64::from(self.window) * scale).round() as i32).max(2),
            actor_margin: 2 * ((f64::from(self.actor_margin - 1) * scale / 2.0).round() as i32) + 1,
            reference_width: width,
            ..self.clone()
        }
    }
}

/// A detected event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    Contact { frame: usize },
    Release { frame: usize },
}

/// Each frame's motion mask (0/255) against the frame before it; the first frame's is empty.
pub fn motion_masks(frames: &[Mat], settings: &EventSettings) -> opencv::Result<Vec<Mat>> {
    let settings = &match frames.first() {
        Some(f) => settings.at_width(f.cols()),
        None => return Ok(Vec::new()),
    };
    let mut blurred = Vec::with_capacity(frames.len());
    for frame in frames {
        let mut grey = Mat::default();
        if frame.channels() == 3 {
            imgproc::cvt_color(frame, &mut grey, imgproc::COLOR_BGR2GRAY, 0)?;
        } else {
            grey = frame.try_clone()?;
        }
        let mut b = Mat::default();
        imgproc::gaussian_blur(
            &grey,
            &mut b,
            Size::new(0, 0),
            settings.blur_sigma,
            0.0,
            core::BORDER_REPLICATE,
        )?;
        blurred.push(b);
    }
    let mut masks = Vec::with_capacity(frames.len());
    for (k, b) in blurred.iter().enumerate() {
        let mut mask = Mat::zeros(b.rows(), b.cols(), core::CV_8UC1)?.to_mat()?;
        if k > 0 {
            let mut difference = Mat::default();
            core::absdiff(b, &blurred[k - 1], &mut difference)?;
            imgproc::threshold(
                &difference,
                &mut mask,
                settings.threshold,
                255.0,
                imgproc::THRESH_BINARY,
            )?;
        }
        masks.push(mask);
    }
    Ok(masks)
}

/// Contacts and releases in a sequence of motion masks ([`motion_masks`]).
///
/// A contact is motion that starts at once away from all motion of the history's frames
/// (farther than [`EventSettings::reach`]: not the actor's edge advancing, nor anything that
/// moved in the last 0.5 s: a stationary object), while the actor has been
/// moving all through the history, and that goes on in the next frame. A release, after a
/// contact, is the touched object's motion stopping: the motion that started at contact,
/// followed from frame to frame (what moves within `reach` of where it last moved), has
/// nothing moving near it, now and in the next frame.
pub fn events(masks: &[Mat], settings: &EventSettings) -> opencv::Result<Vec<Event>> {
    let settings = &match masks.first() {
        Some(m) => settings.at_width(m.cols()),
        None => return Ok(Vec::new()),
    };
    let history = ((settings.history_seconds * settings.fps).round() as usize).max(1);
    let areas: Vec<usize> = masks.iter().map(area).collect::<opencv::Result<_>>()?;
    let mut found = Vec::new();
    let mut open = false;
    let mut object = Mat::default();
    let mut k = history + 1;
    while k + 1 < masks.len() {
        if !open {
            let moving = areas[k - history..k]
                .iter()
                .all(|&a| a as i32 >= settings.min_area);
            if moving {
                let before: Vec<&Mat> = masks[k - history..k].iter().collect();
                let onset = far_from(&masks[k], &before, settings.reach)?;
                let goes_on = near_to(&masks[k + 1], &onset, settings.reach)?;
                if area(&onset)? as i32 >= settings.min_area && goes_on as i32 >= settings.min_area
                {
                    found.push(Event::Contact { frame: k });
                    object = onset;
                    open = true;
                    k += 1;
                    continue;
                }
            }
        } else {
            // The touched object's motion, followed from frame to frame; a release is that
            // motion stopping (nothing moving near where it last moved, now and next frame).
            let following = near(&masks[k], &object, settings.reach)?;
            if area(&following)? as i32 >= settings.min_area {
                object = following;
            } else if (near_to(&masks[k + 1], &object, settings.reach)? as i32) < settings.min_area
            {
                found.push(Event::Release { frame: k });
                open = false;
                k += 2;
                continue;
            }
        }
        k += 1;
    }
    Ok(found)
}

/// The pixels of `mask` farther than `reach` from every pixel of `others`.
pub(crate) fn far_from(mask: &Mat, others: &[&Mat], reach: f64) -> opencv::Result<Mat> {
    let mut union = others[0].try_clone()?;
    for other in &others[1..] {
        let mut u = Mat::default();
        core::bitwise_or(&union, *other, &mut u, &core::no_array())?;
        union = u;
    }
    let mut empty = Mat::default();
    core::bitwise_not(&union, &mut empty, &core::no_array())?;
    let mut distance = Mat::default();
    imgproc::distance_transform(&empty, &mut distance, imgproc::DIST_L2, 3, core::CV_32F)?;
    let mut far = Mat::default();
    imgproc::threshold(&distance, &mut far, reach, 255.0, imgproc::THRESH_BINARY)?;
    let mut far8 = Mat::default();
    far.convert_to(&mut far8, core::CV_8UC1, 1.0, 0.0)?;
    let mut out = Mat::default();
    core::bitwise_and(mask, &far8, &mut out, &core::no_array())?;
    Ok(out)
}

/// The pixels of `mask` within `reach` of a pixel of `of`.
pub(crate) fn near(mask: &Mat, of: &Mat, reach: f64) -> opencv::Result<Mat> {
    let far = far_from(mask, &[of], reach)?;
    let mut out = Mat::default();
    core::bitwise_xor(mask, &far, &mut out, &core::no_array())?;
    Ok(out)
}

/// How many pixels of `mask` are within `reach` of a pixel of `of`.
pub(crate) fn near_to(mask: &Mat, of: &Mat, reach: f64) -> opencv::Result<usize> {
    let far = far_from(mask, &[of], reach)?;
    Ok(area(mask)? - area(&far)?)
}

/// `mask` widened by a disc of the actor's margin ([`EventSettings::actor_margin`], in
/// `settings`' pixels): where the actor may be, give or take its blurred edge.
pub(crate) fn widened_by_margin(mask: &Mat, settings: &EventSettings) -> opencv::Result<Mat> {
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(settings.actor_margin, settings.actor_margin),
        Point::new(-1, -1),
    )?;
    let mut widened = Mat::default();
    imgproc::dilate(
        mask,
        &mut widened,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(widened)
}

/// The moving pixels of a mask.
pub fn area(mask: &Mat) -> opencv::Result<usize> {
    Ok(core::count_non_zero(mask)? as usize)
}

/// The pushed object's mask from one poke's motion masks, between its contact and release
/// frames (see the module doc); empty when nothing but the actor moved.
pub fn poke_mask(
    masks: &[Mat],
    contact: usize,
    release: usize,
    settings: &EventSettings,
) -> opencv::Result<Mat> {
    let (rows, cols) = (masks[0].rows(), masks[0].cols());
    let settings = &settings.at_width(cols);
    let mut swept = Mat::zeros(rows, cols, core::CV_8UC1)?.to_mat()?;
    if contact == 0 || contact >= release || release > masks.len() {
        return Mat::zeros(rows, cols, core::CV_8UC1)?.to_mat();
    }
    let actor = &masks[contact - 1];
    let centroid = |m: &Mat| -> opencv::Result<Option<(f64, f64)>> {
        let moments = imgproc::moments(m, true)?;
        Ok((moments.m00 > 0.0).then(|| (moments.m10 / moments.m00, moments.m01 / moments.m00)))
    };
    // The actor's motion per frame just before contact (its centroid's), which it keeps while
    // it pushes.
    let velocity = match (contact >= 2)
        .then(|| centroid(&masks[contact - 2]))
        .transpose()?
        .flatten()
        .zip(centroid(actor)?)
    {
        Some((a, b)) => (b.0 - a.0, b.1 - a.1),
        None => (0.0, 0.0),
    };
    let widened = widened_by_margin(actor, settings)?;
    for (offset, mask) in masks[contact..release].iter().enumerate() {
        // Where the actor's motion is now: its template moved on at its velocity.
        let steps = (offset + 1) as f64;
        let shift = Mat::from_slice_2d(&[
            [1.0f64, 0.0, velocity.0 * steps],
            [0.0, 1.0, velocity.1 * steps],
        ])?;
        let mut predicted = Mat::default();
        imgproc::warp_affine(
            &widened,
            &mut predicted,
            &shift,
            Size::new(cols, rows),
            imgproc::INTER_NEAREST,
            core::BORDER_CONSTANT,
            core::Scalar::all(0.0),
        )?;
        let mut not_actor = Mat::default();
        core::bitwise_not(&predicted, &mut not_actor, &core::no_array())?;
        let mut object = Mat::default();
        core::bitwise_and(mask, &not_actor, &mut object, &core::no_array())?;
        let mut union = Mat::default();
        core::bitwise_or(
            &swept,
            &hull_union(&object, settings)?,
            &mut union,
            &core::no_array(),
        )?;
        swept = union;
    }
    Ok(swept)
}

/// Arsenio's cover of moving points: overlapping windows, each window's moving points wrapped
/// in their convex hull (windows with fewer than `min_area` dropped), the hulls unioned.
fn hull_union(moving: &Mat, settings: &EventSettings) -> opencv::Result<Mat> {
    let (rows, cols) = (moving.rows(), moving.cols());
    let mut out = Mat::zeros(rows, cols, core::CV_8UC1)?.to_mat()?;
    let side = settings.window.max(2);
    let step = (side / 2).max(1);
    let mut hulls = Vector::<Vector<Point>>::new();
    let mut y = -step;
    while y < rows {
        let mut x = -step;
        while x < cols {
            // The window's moving points, read from its part of the image (clipped to it), in
            // the image's raster order.
            let (x0, y0) = (x.max(0), y.max(0));
            let (x1, y1) = ((x + side).min(cols), (y + side).min(rows));
            let mut inside = Vector::<Point>::new();
            if x1 > x0 && y1 > y0 {
                let window = Mat::roi(moving, core::Rect::new(x0, y0, x1 - x0, y1 - y0))?;
                core::find_non_zero(&window, &mut inside)?;
                inside = inside
                    .iter()
                    .map(|p| Point::new(p.x + x0, p.y + y0))
                    .collect();
            }
            if inside.len() as i32 >= settings.min_area {
                let mut hull = Vector::<Point>::new();
                imgproc::convex_hull(&inside, &mut hull, false, true)?;
                hulls.push(hull);
            }
            x += step;
        }
        y += step;
    }
    for hull in hulls.iter() {
        imgproc::fill_convex_poly(
            &mut out,
            &hull,
            core::Scalar::all(255.0),
            imgproc::LINE_8,
            0,
        )?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The cover as the paper states it: every window's points picked from all the points.
    fn hull_union_by_filtering(moving: &Mat, settings: &EventSettings) -> Mat {
        let (rows, cols) = (moving.rows(), moving.cols());
        let mut out = Mat::zeros(rows, cols, core::CV_8UC1)
            .unwrap()
            .to_mat()
            .unwrap();
        let mut points = Vector::<Point>::new();
        core::find_non_zero(moving, &mut points).unwrap();
        let (side, step) = (settings.window, settings.window / 2);
        let mut y = -step;
        while y < rows {
            let mut x = -step;
            while x < cols {
                let inside: Vector<Point> = points
                    .iter()
                    .filter(|p| p.x >= x && p.x < x + side && p.y >= y && p.y < y + side)
                    .collect();
                if inside.len() as i32 >= settings.min_area {
                    let mut hull = Vector::<Point>::new();
                    imgproc::convex_hull(&inside, &mut hull, false, true).unwrap();
                    imgproc::fill_convex_poly(
                        &mut out,
                        &hull,
                        core::Scalar::all(255.0),
                        imgproc::LINE_8,
                        0,
                    )
                    .unwrap();
                }
                x += step;
            }
            y += step;
        }
        out
    }

    #[test]
    fn the_cover_of_moving_points_is_the_papers_window_by_window() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (rows, cols, window) in [(48, 64, 13), (120, 160, 32), (37, 53, 8)] {
            let settings = EventSettings {
                window,
                min_area: 3,
                ..EventSettings::default()
            };
            let mut moving = Mat::zeros(rows, cols, core::CV_8UC1)
                .unwrap()
                .to_mat()
                .unwrap();
            for _ in 0..(rows * cols / 12) {
                let (r, c) = (rng.random_range(0..rows), rng.random_range(0..cols));
                *moving.at_2d_mut::<u8>(r, c).unwrap() = 255;
            }
            let ours = hull_union(&moving, &settings).unwrap();
            let reference = hull_union_by_filtering(&moving, &settings);
            let mut diff = Mat::default();
            core::absdiff(&ours, &reference, &mut diff).unwrap();
            assert_eq!(
                core::count_non_zero(&diff).unwrap(),
                0,
                "{rows}x{cols}, window {window}"
            );
            assert!(core::count_non_zero(&ours).unwrap() > 0);
        }
    }

    #[test]
    fn settings_scale_with_the_frame_width_and_are_exact_at_their_own() {
        let stated = EventSettings::default();
        assert_eq!(stated.at_width(320), stated);
        let small = stated.at_width(128);
        assert_eq!((small.reach, small.min_area, small.window), (2.0, 2, 13));
        assert!((small.blur_sigma - 0.6).abs() < 1e-12 && small.actor_margin == 5);
        assert_eq!(small.reference_width, 128);
        // Scaled once is scaled: the small settings at their own width are themselves.
        assert_eq!(small.at_width(128), small);
        let large = stated.at_width(640);
        assert_eq!((large.reach, large.min_area, large.window), (10.0, 48, 64));
        assert_eq!(large.actor_margin, 17);
    }
}
