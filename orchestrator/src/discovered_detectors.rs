//! Detectors learned from `discovered` labels: the target's masks that a discovery trial made
//! from nothing but what the robot saw and did (`experiments::papers::trials`), against a detector
//! learned from the oracle's masks of the same views, both scored on validation views of the
//! pile placed anew (oracle masks; they never train).
//!
//! The target is whatever object the trial picked by a property (the discovered object
//! nearest a point, `TrialSettings::target_near`), view by view; all its masks train, even
//! those that are mostly another object or two at once. Which true object it is only the
//! scoring needs to know: the label under most of its masks, whose oracle masks train the
//! other detector and score both.

use cgp::evolve::Evolution;
use cgp::program::evaluate;
use cgp::settings::Settings;
use cgp::Sample;
use experiments::data::collect::{mask_of, CollectError};
use experiments::data::validation::validation_episode;
use experiments::papers::trials::Trial;
use experiments::sim::SceneSpec;

/// What learning from discovery measured on one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnedFromDiscovery {
    /// The true object the discovered target is (its label).
    pub true_object: u8,
    /// Views that trained: every view after a push with a discovered mask.
    pub training_views: usize,
    /// How many of them were mostly that object.
    pub on_target: usize,
    /// The discovered masks against the oracle's on those views (MCC over all their pixels).
    pub label_mcc: f64,
    /// Validation MCC of the detector evolved on discovered masks, and on the oracle's.
    pub discovered_mcc: f64,
    pub oracle_mcc: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Collect(#[from] CollectError),
    #[error("evolution")]
    Settings(#[from] cgp::settings::SettingsError),
    #[error("a training image")]
    Sample(#[from] cgp::SampleError),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// Evolves both detectors on `trial`'s views of `spec` (its pile) and scores them; `None` when
/// no view after a push has a discovered mask on an object.
pub fn learn_from_trial(
    trial: &Trial,
    spec: &SceneSpec,
    settings: &Settings,
    seed: u64,
) -> Result<Option<LearnedFromDiscovery>, LearnError> {
    // The first view, before any push, sees the pile unsegmented: the views after pushes
    // train, every one with a discovered mask (which object each is, no one checks: the labels
    // choose nothing).
    let views: Vec<_> = trial
        .views
        .iter()
        .skip(1)
        .filter(|v| v.mask_pixels > 0)
        .collect();
    // For the oracle's detector and the validation views: the true object most of them are.
    let mut votes = [0usize; 256];
    for v in &views {
        votes[v.true_object as usize] += 1;
    }
    let Some((target, _)) = votes
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, &n)| n > 0)
        .max_by_key(|&(l, &n)| (n, std::cmp::Reverse(l)))
    else {
        return Ok(None);
    };
    let target = target as u8;
    let mut discovered = Vec::new();
    let mut oracle = Vec::new();
    let mut labels = cgp::Confusion::default();
    for v in &views {
        let truth = mask_of(&v.view.labels, target)?;
        let sample = Sample::new(&v.view.image, &truth)?;
        labels = labels + sample.confusion_of_mask(&v.mask);
        oracle.push(sample);
        discovered.push(Sample::new(&v.view.image, &v.mask)?);
    }
    let mut validation = Vec::new();
    for f in &validation_episode(spec, seed)?.frames {
        validation.push(Sample::new(&f.image, &mask_of(&f.labels, target)?)?);
    }
    let evolve = |samples: &[Sample]| -> Result<f64, LearnError> {
        let mut evolution = Evolution::new(samples, settings.clone(), seed)?;
        evolution.run(|_| true);
        Ok(evaluate(evolution.best(), &validation).mcc())
    };
    Ok(Some(LearnedFromDiscovery {
        true_object: target,
        training_views: views.len(),
        on_target: votes[target as usize],
        label_mcc: labels.mcc(),
        discovered_mcc: evolve(&discovered)?,
        oracle_mcc: evolve(&oracle)?,
    }))
}
