//! Patten et al.'s segmentation score (section VI): each true object is given the segment that
//! overlaps it most; precision is the share of that segment's elements on the object, recall
//! the share of the object's elements in the segment, and a scene's F1 is the mean of its
//! objects' F1. Elements are points or pixels alike: anything labelled by object and by segment.

/// One object's score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectScore {
    pub object: u32,
    /// The segment that overlaps it most (none: no segment touches it).
    pub segment: Option<usize>,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

/// A scene's score.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentationScore {
    /// By object, in increasing order of its label.
    pub objects: Vec<ObjectScore>,
    /// The mean of the objects' F1 (0 for a scene with no object).
    pub f1: f64,
}

/// Scores `segments` (each element's segment, none for unsegmented) against `truth` (each
/// element's object, none for the background). Ties between segments go to the lower number,
/// so the score is a function of its inputs. Slices of different lengths are compared over
/// the shorter.
pub fn f1_score(truth: &[Option<u32>], segments: &[Option<usize>]) -> SegmentationScore {
    use std::collections::BTreeMap;
    let mut overlap: BTreeMap<u32, BTreeMap<usize, usize>> = BTreeMap::new();
    let mut object_size: BTreeMap<u32, usize> = BTreeMap::new();
    let mut segment_size: BTreeMap<usize, usize> = BTreeMap::new();
    for (t, s) in truth.iter().zip(segments) {
        if let Some(s) = *s {
            *segment_size.entry(s).or_default() += 1;
        }
        if let Some(t) = *t {
            *object_size.entry(t).or_default() += 1;
            if let Some(s) = *s {
                *overlap.entry(t).or_default().entry(s).or_default() += 1;
            }
        }
    }
    let objects: Vec<ObjectScore> = object_size
        .iter()
        .map(|(&object, &size)| {
            let best = overlap.get(&object).and_then(|by_segment| {
                by_segment
                    .iter()
                    .max_by_key(|&(&s, &n)| (n, std::cmp::Reverse(s)))
            });
            match best {
                Some((&segment, &shared)) => {
                    let precision = shared as f64 / segment_size[&segment] as f64;
                    let recall = shared as f64 / size as f64;
                    let f1 = 2.0 * precision * recall / (precision + recall);
                    ObjectScore {
                        object,
                        segment: Some(segment),
                        precision,
                        recall,
                        f1,
                    }
                }
                None => ObjectScore {
                    object,
                    segment: None,
                    precision: 0.0,
                    recall: 0.0,
                    f1: 0.0,
                },
            }
        })
        .collect();
    let f1 = if objects.is_empty() {
        0.0
    } else {
        objects.iter().map(|o| o.f1).sum::<f64>() / objects.len() as f64
    };
    SegmentationScore { objects, f1 }
}
