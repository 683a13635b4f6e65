//! The robot's own held-out frames, and the keep-or-replace decision they make.
//!
//! A retrained detector is judged by what the robot has, never by the validation views (which
//! only score): after the baseline, one eye of every step's captures is held out of training
//! (the right eye at odd steps, the left at even ones), labelled by the job's own label source.
//! Those frames choose among the retrained candidates, decide whether the choice replaces its
//! parent, and give the action its reward (the change it brought there). The two eyes stand
//! 6 cm apart: a held-out view is close to one that trains, but never the same pixels, and a
//! detector that forgets an earlier view shows it on that view's held-out partner.
//!
//! Looking again at a scene that did not move yields the same pixels: a step whose training
//! frames all repeat earlier ones (within [`REPEAT_GREY_LEVELS`] and [`REPEAT_MASK_SHARE`])
//! leaves the training set as it was, so nothing is retrained (more generations on the same
//! data only drift among equals, which is how the control used to fall).

use anyhow::Context;
use cgp::{Genome, Sample};
use experiments::data::dataset::{LabelledImage, Split};
use experiments::data::frame::Eye;
use opencv::core::{self, Mat};
use opencv::prelude::*;

/// The eye whose captures at `step` are held out of training (none at the baseline, step 0,
/// which trains on both: it has no parent to be compared with).
pub fn held_out_eye(step: i64) -> Option<Eye> {
    match step {
        s if s < 1 => None,
        s if s % 2 == 1 => Some(Eye::RightEye),
        _ => Some(Eye::LeftEye),
    }
}

/// Mean absolute difference (grey levels per channel) below which two images are one view.
pub const REPEAT_GREY_LEVELS: f64 = 0.5;
/// Share of pixels on which two masks may differ and still be one label.
pub const REPEAT_MASK_SHARE: f64 = 0.001;

/// A target's labelled frames so far, as the robot divides them.
pub struct RobotSplit {
    /// The frames evolution fits.
    pub fit: Split,
    /// The held-out frames that judge candidates (empty before the first action).
    pub holdout: Split,
    /// Whether every fit frame of the latest step repeats an earlier fit frame (so the
    /// training set did not change).
    pub repeats_earlier: bool,
}

/// Divides `split` (every labelled frame of steps `0..=step`) by the held-out eye of each
/// frame's step; `step_of` gives a frame's (step, eye) by name.
pub fn divide(
    split: Split,
    step: i64,
    step_of: impl Fn(&str) -> Option<(i64, Eye)>,
) -> anyhow::Result<RobotSplit> {
    let mut fit = Vec::new();
    let mut holdout = Vec::new();
    for image in split.images {
        let (s, eye) = step_of(&image.name)
            .with_context(|| format!("labelled frame {} is not among the job's", image.name))?;
        if held_out_eye(s) == Some(eye) {
            holdout.push((s, image));
        } else {
            fit.push((s, image));
        }
    }
    // A target that only one eye labels: it trains on everything, judged by its fit.
    if fit.is_empty() {
        fit = std::mem::take(&mut holdout);
    }
    let (latest, earlier): (Vec<_>, Vec<_>) = fit.iter().partition(|(s, _)| *s == step);
    let repeats_earlier = step > 0
        && !latest.is_empty()
        && latest.iter().all(|(_, new)| {
            earlier
                .iter()
                .any(|(_, old)| same_view(new, old).unwrap_or(false))
        });
    let images = |v: Vec<(i64, LabelledImage)>| Split {
        images: v.into_iter().map(|(_, i)| i).collect(),
    };
    Ok(RobotSplit {
        fit: images(fit),
        holdout: images(holdout),
        repeats_earlier,
    })
}

/// Whether `a` and `b` are the same view with the same label (to within rendering noise).
fn same_view(a: &LabelledImage, b: &LabelledImage) -> opencv::Result<bool> {
    if a.image.size()? != b.image.size()? || a.mask.size()? != b.mask.size()? {
        return Ok(false);
    }
    let pixels = (a.image.total() * a.image.channels() as usize).max(1) as f64;
    let grey = core::norm2(&a.image, &b.image, core::NORM_L1, &core::no_array())? / pixels;
    if grey >= REPEAT_GREY_LEVELS {
        return Ok(false);
    }
    let mut differ = Mat::default();
    core::compare(
        &masked(&a.mask)?,
        &masked(&b.mask)?,
        &mut differ,
        core::CMP_NE,
    )?;
    let share = core::count_non_zero(&differ)? as f64 / a.mask.total().max(1) as f64;
    Ok(share <= REPEAT_MASK_SHARE)
}

/// A mask as 0 and 255 (a label is non-zero on the object, whatever its value).
fn masked(mask: &Mat) -> opencv::Result<Mat> {
    let mut out = Mat::default();
    core::compare(mask, &core::Scalar::all(0.0), &mut out, core::CMP_NE)?;
    Ok(out)
}

/// What retraining a target chose, on the robot's own evidence.
pub struct Choice {
    pub genome: Genome,
    /// Whether it replaced its parent (always at the baseline).
    pub replaced: bool,
    /// MCC on the held-out frames of the chosen detector, and of its parent (`None` without
    /// held-out frames, or without a parent).
    pub holdout_mcc: Option<f64>,
    pub parent_holdout_mcc: Option<f64>,
}

impl Choice {
    /// The parent kept as it is (its held-out MCC as before and after).
    pub fn keep(parent: &Genome, holdout: &[Sample]) -> Choice {
        let held = (!holdout.is_empty()).then(|| cgp::evaluate(parent, holdout).mcc());
        Choice {
            genome: parent.clone(),
            replaced: false,
            holdout_mcc: held,
            parent_holdout_mcc: held,
        }
    }

    /// The reward of the step's action for this target: the change it brought on the held-out
    /// frames (0 without them).
    pub fn gain(&self) -> f64 {
        match (self.holdout_mcc, self.parent_holdout_mcc) {
            (Some(after), Some(before)) => after - before,
            _ => 0.0,
        }
    }
}

/// Chooses among `candidates` (each island's final parent, fittest first) and `parent`: the
/// candidate with the best held-out MCC (then the better fit on `fit`, the samples evolution
/// fitted) replaces the parent only if it is better on the held-out frames by more than
/// `margin`. Without held-out frames the fittest candidate (the first) replaces it if it fits
/// better by more than `margin`, as the loop chose before it held frames out.
pub fn choose(
    candidates: &[&Genome],
    parent: Option<&Genome>,
    fit: &[Sample],
    holdout: &[Sample],
    margin: f64,
) -> Choice {
    let score = |g: &Genome, samples: &[Sample]| cgp::evaluate(g, samples).mcc();
    let judged = !holdout.is_empty();
    let judge = if judged { holdout } else { fit };
    // The best candidate and its score on the judging frames.
    let (best, best_score) = if judged {
        candidates
            .iter()
            .enumerate()
            .map(|(i, g)| (i, score(g, holdout), score(g, fit)))
            .fold(None, |b: Option<(usize, f64, f64)>, c| match b {
                Some(b) if (c.1, c.2) <= (b.1, b.2) => Some(b),
                _ => Some(c),
            })
            .map(|(i, held, _)| (i, held))
            .expect("at least one candidate")
    } else {
        (0, score(candidates[0], fit))
    };
    let parent_score = parent.map(|p| score(p, judge));
    let replaced = parent_score.is_none_or(|p| best_score > p + margin);
    let (genome, score) = match (parent, parent_score) {
        (Some(p), Some(s)) if !replaced => (p.clone(), s),
        _ => (candidates[best].clone(), best_score),
    };
    Choice {
        genome,
        replaced,
        holdout_mcc: judged.then_some(score),
        parent_holdout_mcc: parent_score.filter(|_| judged),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Rect, Scalar, CV_8UC1, CV_8UC3};
    use rand::SeedableRng;
    use std::collections::BTreeMap;

    /// A 24×16 view: a red square at `x` on grey, and its mask.
    fn view(x: i32) -> (Mat, Mat) {
        let mut image =
            Mat::new_rows_cols_with_default(16, 24, CV_8UC3, Scalar::all(120.0)).unwrap();
        let mut mask = Mat::new_rows_cols_with_default(16, 24, CV_8UC1, Scalar::all(0.0)).unwrap();
        let square = Rect::new(x, 4, 8, 8);
        Mat::roi_mut(&mut image, square)
            .unwrap()
            .set_to(&Scalar::new(30.0, 30.0, 220.0, 0.0), &core::no_array())
            .unwrap();
        Mat::roi_mut(&mut mask, square)
            .unwrap()
            .set_to(&Scalar::all(255.0), &core::no_array())
            .unwrap();
        (image, mask)
    }

    fn samples(xs: &[i32]) -> Vec<Sample> {
        xs.iter()
            .map(|&x| {
                let (image, mask) = view(x);
                Sample::new(&image, &mask).unwrap()
            })
            .collect()
    }

    /// A detector that finds the red square (the best colour band, as a genome) and one that
    /// does not (a random genome that scores below it on the held-out views).
    fn good_and_poor(fit: &[Sample], holdout: &[Sample]) -> (Genome, Genome) {
        let shape = cgp::Shape {
            nodes: 12,
            levels_back: 12,
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let base = Genome::random(shape, &mut rng);
        let good = detectors::baseline::best_start(fit, &base, shape)
            .unwrap()
            .expect("a colour band")
            .genome;
        let good_mcc = cgp::evaluate(&good, holdout).mcc();
        assert!(good_mcc > 0.9, "the band's held-out MCC {good_mcc}");
        let poor = std::iter::repeat_with(|| Genome::random(shape, &mut rng))
            .find(|g| cgp::evaluate(g, holdout).mcc() < good_mcc - 0.3)
            .unwrap();
        (good, poor)
    }

    #[test]
    fn a_candidate_replaces_its_parent_only_when_the_held_out_frames_say_it_is_better() {
        let (fit, holdout) = (samples(&[2, 6, 10]), samples(&[4, 12]));
        let (good, poor) = good_and_poor(&fit, &holdout);
        // Better on the held-out frames: it replaces the parent, and the reward is the gain.
        let c = choose(&[&poor, &good], Some(&poor), &fit, &holdout, 0.01);
        assert!(
            c.replaced && c.genome == good && c.gain() > 0.3,
            "{:?}",
            c.gain()
        );
        // Worse there (however it fits): the parent stays and the reward is nothing.
        let c = choose(&[&poor], Some(&good), &fit, &holdout, 0.01);
        assert!(!c.replaced && c.genome == good && c.gain() == 0.0);
        // Equal is not better: a candidate equal to its parent does not replace it.
        let c = choose(&[&good], Some(&good), &fit, &holdout, 0.0);
        assert!(!c.replaced);
        // A margin larger than any gain keeps every parent; without a parent the best is taken.
        let c = choose(&[&good], Some(&poor), &fit, &holdout, 2.0);
        assert!(!c.replaced && c.genome == poor);
        let c = choose(&[&poor, &good], None, &fit, &holdout, 2.0);
        assert!(c.replaced && c.genome == good && c.parent_holdout_mcc.is_none());
        // Never worse on the held-out frames than the parent, whatever the candidates.
        for (cands, parent) in [(vec![&poor], &good), (vec![&good, &poor], &poor)] {
            let c = choose(&cands, Some(parent), &fit, &holdout, 0.01);
            assert!(c.gain() >= 0.0);
        }
    }

    #[test]
    fn without_held_out_frames_the_fit_decides() {
        let fit = samples(&[2, 6, 10]);
        let (good, poor) = good_and_poor(&fit, &samples(&[4]));
        let c = choose(&[&good], Some(&poor), &fit, &[], 0.01);
        assert!(c.replaced && c.genome == good && c.holdout_mcc.is_none() && c.gain() == 0.0);
        let c = choose(&[&poor], Some(&good), &fit, &[], 0.01);
        assert!(!c.replaced && c.genome == good);
    }

    #[test]
    fn a_step_that_sees_the_same_view_again_repeats_earlier_frames() {
        let labelled = |name: &str, x: i32| {
            let (image, mask) = view(x);
            LabelledImage {
                name: name.into(),
                image,
                mask,
            }
        };
        let steps: BTreeMap<String, (i64, Eye)> = [
            ("a_l", (0, Eye::LeftEye)),
            ("a_r", (0, Eye::RightEye)),
            ("b_l", (1, Eye::LeftEye)),
            ("b_r", (1, Eye::RightEye)),
        ]
        .map(|(n, s)| (n.to_string(), s))
        .into();
        let split = |b: i32| Split {
            images: vec![
                labelled("a_l", 2),
                labelled("a_r", 3),
                labelled("b_l", b),
                labelled("b_r", b + 1),
            ],
        };
        // Step 1 holds out its right eye; its left eye is step 0's left view again.
        let step_of = |name: &str| steps.get(name).copied();
        let again = divide(split(2), 1, step_of).unwrap();
        assert!(again.repeats_earlier);
        let names = |s: &Split| s.images.iter().map(|i| i.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&again.fit), ["a_l", "a_r", "b_l"]);
        assert_eq!(names(&again.holdout), ["b_r"]);
        // A view the robot had not seen: the training set changed.
        let moved = divide(split(12), 1, step_of).unwrap();
        assert!(!moved.repeats_earlier);
        // The baseline trains on both eyes and repeats nothing.
        let base = divide(
            Split {
                images: vec![labelled("a_l", 2), labelled("a_r", 3)],
            },
            0,
            step_of,
        )
        .unwrap();
        assert!(!base.repeats_earlier && base.holdout.is_empty() && base.fit.len() == 2);
        // A frame the job does not know is an error that names it.
        let err = divide(
            Split {
                images: vec![labelled("stray", 2)],
            },
            0,
            step_of,
        )
        .err()
        .unwrap();
        assert!(err.to_string().contains("stray"), "{err}");
    }

    #[test]
    fn the_baseline_trains_on_both_eyes_and_later_steps_hold_one_out_in_turn() {
        assert_eq!(held_out_eye(-1), None);
        assert_eq!(held_out_eye(0), None);
        assert_eq!(held_out_eye(1), Some(Eye::RightEye));
        assert_eq!(held_out_eye(2), Some(Eye::LeftEye));
        assert_eq!(held_out_eye(7), Some(Eye::RightEye));
    }
}
