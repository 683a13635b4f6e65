//! Training with a holdout: which images are held out, that the start and every check are
//! candidates, that the choice is the best on the holdout, and that a resumed run is the same.

mod common;

use cgp::genome::Read;
use cgp::select::held_out;
use cgp::{Checks, Function, Genome, Node, Sample, Settings, Training, TrainingData};

/// Checks that choose the best score, however complex.
fn exact(every: u64) -> Checks {
    Checks {
        every,
        tolerance: 0.0,
    }
}

fn scenes(n: usize, seed: u64) -> Vec<Sample> {
    common::disc_samples(n, seed, 48, 36)
}

fn settings() -> Settings {
    Settings {
        islands: 3,
        migration_interval: 10,
        generations: 60,
        ..Settings::default()
    }
}

/// A poor start: everything brighter than mid-grey in R.
fn start(settings: &Settings, seed: u64) -> (String, Genome) {
    let step = Node {
        function: Function::Threshold,
        inputs: [0, 0],
        real: 0.0,
        ints: [0, 0],
        gabor: [0.0, 0.0],
    };
    let genome = Training::first_genome(settings, seed)
        .with_channel_program(settings.shape, 0, &[(step, [Read::Channel; 2])])
        .unwrap();
    ("R > 128".into(), genome)
}

#[test]
fn a_quarter_is_held_out_spread_over_the_split() {
    assert_eq!(held_out(3), Vec::<usize>::new());
    assert_eq!(held_out(4), vec![3]);
    assert_eq!(held_out(8), vec![3, 7]);
    assert_eq!(held_out(20), vec![3, 7, 11, 15, 19]);
}

#[test]
fn the_choice_is_the_best_candidate_on_the_holdout() {
    let (fit, holdout, relit) = (scenes(5, 1), scenes(2, 2), scenes(8, 3));
    let data = TrainingData {
        fit: &fit,
        relit: Some(&relit),
        holdout: &holdout,
    };
    let mut training = Training::new(
        data,
        settings(),
        4,
        Some(start(&settings(), 4)),
        vec![5, 6],
        exact(20),
    )
    .unwrap();
    training.run(|_| true);
    let selection = training.selection();
    let (genome, chosen) = training.chosen();
    // Two arms, islands shared out: 2 plain and 1 relit, checked at 0, 20, 40 and 60.
    assert_eq!(training.arms().count(), 2);
    assert_eq!(selection.candidates.len(), 4 * 3);
    let first = &selection.candidates[0];
    assert_eq!((first.generation, first.island), (0, 0));
    assert_eq!(selection.start.as_deref(), Some("R > 128"));
    let best = selection
        .candidates
        .iter()
        .map(|c| c.holdout_mcc.unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(chosen.holdout_mcc, Some(best));
    assert!(best >= first.holdout_mcc.unwrap());
    assert_eq!(cgp::evaluate(genome, &holdout).mcc(), best);
    assert_eq!(cgp::evaluate(genome, &fit).mcc(), chosen.fit_mcc);
    assert_eq!(selection.best_of_arms.len(), 2);
    // The evidence survives the detector file's JSON.
    let text = serde_json::to_string(&selection).unwrap();
    assert_eq!(
        serde_json::from_str::<cgp::Selection>(&text).unwrap(),
        selection
    );
}

#[test]
fn a_resumed_training_equals_an_uninterrupted_one() {
    let (fit, holdout, relit) = (scenes(4, 5), scenes(2, 6), scenes(8, 7));
    let data = TrainingData {
        fit: &fit,
        relit: Some(&relit),
        holdout: &holdout,
    };
    let mut whole =
        Training::new(data, settings(), 9, None, vec![4, 5], Checks::default()).unwrap();
    whole.run(|_| true);
    let mut first =
        Training::new(data, settings(), 9, None, vec![4, 5], Checks::default()).unwrap();
    first.run(|t| t.generation() < 25);
    let text = serde_json::to_string(&first.checkpoint()).unwrap();
    drop(first);
    let mut resumed = Training::resume(data, serde_json::from_str(&text).unwrap()).unwrap();
    resumed.run(|_| true);
    assert_eq!(resumed.chosen().0, whole.chosen().0);
    assert_eq!(resumed.selection(), whole.selection());
}

#[test]
fn without_a_holdout_one_arm_is_ranked_by_its_fit() {
    let (fit, relit) = (scenes(3, 8), scenes(6, 9));
    let data = TrainingData {
        fit: &fit,
        relit: Some(&relit),
        holdout: &[],
    };
    let mut training = Training::new(data, settings(), 2, None, vec![], exact(30)).unwrap();
    training.run(|_| true);
    assert_eq!(
        training.arms().map(|(arm, _)| arm).collect::<Vec<_>>(),
        vec![cgp::Arm::Relit]
    );
    let (_, chosen) = training.chosen();
    assert_eq!(chosen.holdout_mcc, None);
    let best_fit = training
        .selection()
        .candidates
        .iter()
        .map(|c| c.fit_mcc)
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(chosen.fit_mcc, best_fit);
}

#[test]
fn within_the_tolerance_the_simplest_candidate_is_chosen() {
    let (fit, holdout) = (scenes(5, 11), scenes(2, 12));
    let data = TrainingData {
        fit: &fit,
        relit: None,
        holdout: &holdout,
    };
    let choose = |tolerance| {
        let checks = Checks {
            every: 10,
            tolerance,
        };
        let mut training = Training::new(data, settings(), 5, None, vec![5, 6], checks).unwrap();
        training.run(|_| true);
        let (genome, chosen) = training.chosen();
        assert_eq!(cgp::Program::compile(genome).len(), chosen.active_steps);
        (chosen.clone(), training.selection().candidates)
    };
    let (best, candidates) = choose(0.0);
    let top = candidates
        .iter()
        .map(|c| c.score())
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(best.score(), top);
    // A tolerance as wide as MCC's range makes every candidate as good: the simplest wins.
    let (simplest, candidates) = choose(2.0);
    let fewest = candidates.iter().map(|c| c.active_steps).min().unwrap();
    assert_eq!(simplest.active_steps, fewest);
    // And a middling one takes nothing scoring worse than the best less the tolerance.
    let (middle, _) = choose(0.05);
    assert!(middle.score() >= top - 0.05);
    assert!(middle.active_steps <= best.active_steps);
}
