//! Pixel-level segmentation metrics from a confusion count.
//!
//! The one place MCC, F1, IoU, precision and recall are defined: the evolver's fitness, the
//! baselines and the orchestrator's reports all use these, so their numbers agree.

use serde::{Deserialize, Serialize};

/// Pixel counts of a predicted mask against the true one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    pub tp: u64,
    pub fp: u64,
    pub tn: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
}

impl std::ops::Add for Confusion {
    type Output = Confusion;
    fn add(self, o: Confusion) -> Confusion {
        Confusion {
            tp: self.tp + o.tp,
            fp: self.fp + o.fp,
            tn: self.tn + o.tn,
            fn_: self.fn_ + o.fn_,
        }
    }
}

impl std::iter::Sum for Confusion {
    fn sum<I: Iterator<Item = Confusion>>(iter: I) -> Confusion {
        iter.fold(Confusion::default(), |a, b| a + b)
    }
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

impl Confusion {
    /// Matthews correlation coefficient in -1..=1; 0 where it is undefined (a row or column of
    /// the confusion matrix is empty).
    pub fn mcc(&self) -> f64 {
        let (tp, fp, tn, fn_) = (
            self.tp as f64,
            self.fp as f64,
            self.tn as f64,
            self.fn_ as f64,
        );
        let den = ((tp + fp) * (tp + fn_) * (tn + fp) * (tn + fn_)).sqrt();
        ratio(tp * tn - fp * fn_, den)
    }
    pub fn precision(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fp) as f64)
    }
    pub fn recall(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fn_) as f64)
    }
    pub fn f1(&self) -> f64 {
        ratio(
            2.0 * self.tp as f64,
            (2 * self.tp + self.fp + self.fn_) as f64,
        )
    }
    pub fn iou(&self) -> f64 {
        ratio(self.tp as f64, (self.tp + self.fp + self.fn_) as f64)
    }
    pub fn pixels(&self) -> u64 {
        self.tp + self.fp + self.tn + self.fn_
    }
    /// All five scores, for reports and files.
    pub fn scores(&self) -> Scores {
        Scores {
            mcc: self.mcc(),
            f1: self.f1(),
            iou: self.iou(),
            precision: self.precision(),
            recall: self.recall(),
        }
    }
}

/// The five scores of one confusion count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub mcc: f64,
    pub f1: f64,
    pub iou: f64,
    pub precision: f64,
    pub recall: f64,
}

impl std::fmt::Display for Scores {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "MCC {:.3}  F1 {:.3}  IoU {:.3}  precision {:.3}  recall {:.3}",
            self.mcc, self.f1, self.iou, self.precision, self.recall
        )
    }
}

/// The highest MCC an offspring can still reach after `so_far` over some images, with every
/// pixel of the remaining images counted correct. With the class totals fixed, MCC does not
/// decrease as a false negative becomes a true positive or a false positive a true negative,
/// so no completion of the count scores higher.
pub fn best_reachable(so_far: Confusion, total: Confusion) -> f64 {
    let (positives, negatives) = (total.tp + total.fn_, total.tn + total.fp);
    Confusion {
        tp: positives - so_far.fn_,
        fn_: so_far.fn_,
        tn: negatives - so_far.fp,
        fp: so_far.fp,
    }
    .mcc()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_inverted_predictions() {
        let perfect = Confusion {
            tp: 10,
            fp: 0,
            tn: 90,
            fn_: 0,
        };
        assert_eq!(perfect.mcc(), 1.0);
        assert_eq!(perfect.iou(), 1.0);
        let inverted = Confusion {
            tp: 0,
            fp: 90,
            tn: 0,
            fn_: 10,
        };
        assert_eq!(inverted.mcc(), -1.0);
        assert_eq!(inverted.f1(), 0.0);
    }

    #[test]
    fn undefined_mcc_is_zero() {
        // Predicting nothing: the predicted-positive column is empty.
        let none = Confusion {
            tp: 0,
            fp: 0,
            tn: 90,
            fn_: 10,
        };
        assert_eq!(none.mcc(), 0.0);
        assert_eq!(none.precision(), 0.0);
        assert_eq!(none.recall(), 0.0);
    }

    #[test]
    fn known_values() {
        let c = Confusion {
            tp: 6,
            fp: 2,
            tn: 10,
            fn_: 2,
        };
        assert!((c.mcc() - (60.0 - 4.0) / (8.0f64 * 8.0 * 12.0 * 12.0).sqrt()).abs() < 1e-12);
        assert!((c.f1() - 0.75).abs() < 1e-12);
        assert!((c.iou() - 0.6).abs() < 1e-12);
    }
}
