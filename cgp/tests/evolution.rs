//! The evolver: random genomes never fail, runs are reproducible on any thread count, a resumed
//! run equals an uninterrupted one, and evolution learns a detector that generalises.

mod common;

use cgp::{evaluate, Evolution, Genome, Program, Sample, Settings, Shape};
use opencv::prelude::*;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scenes(n: usize, seed: u64, w: i32, h: i32) -> Vec<Sample> {
    common::disc_samples(n, seed, w, h)
}

fn settings(generations: u64) -> Settings {
    // Three islands that migrate often, so that tests cover lineages and migration.
    Settings {
        generations,
        islands: 3,
        migration_interval: 10,
        ..Settings::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn random_genomes_give_binary_masks_of_the_image_size(
        seed in any::<u64>(), w in 1i32..48, h in 1i32..48, nodes in 1usize..60, levels_back in 1usize..60
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let genome = Genome::random(Shape { nodes, levels_back, ..Default::default() }, &mut rng);
        prop_assert!(genome.validate().is_ok());
        let image = common::noise(w, h, 3, seed);
        let inputs = cgp::prepare_inputs(&image).unwrap();
        let mask = Program::compile(&genome).mask(&inputs);
        prop_assert_eq!((mask.cols(), mask.rows()), (w, h));
        prop_assert_eq!(mask.typ(), opencv::core::CV_8UC1);
        prop_assert!(common::is_binary(&mask));
    }

    #[test]
    fn mutants_stay_valid(seed in any::<u64>(), rate in 0.01f64..1.0) {
        let shape = Shape { nodes: 30, levels_back: 10, ..Default::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut genome = Genome::random(shape, &mut rng);
        for _ in 0..20 {
            genome = genome.mutated(shape, rate, &mut rng);
            prop_assert!(genome.validate().is_ok());
            for (i, node) in genome.nodes.iter().enumerate() {
                for &address in &node.inputs {
                    prop_assert!(address + shape.levels_back >= cgp::INPUTS + i, "levels-back exceeded");
                }
            }
        }
    }
}

/// Reusing the parent's images must give exactly what evaluating from scratch gives.
#[test]
fn reuse_gives_the_same_images_as_full_evaluation() {
    let samples = scenes(2, 9, 40, 30);
    let shape = Shape::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut parent = Genome::random(shape, &mut rng);
    let mut reused_steps = 0;
    for _ in 0..200 {
        let child = parent.mutated(shape, 0.05, &mut rng);
        let (pp, cp) = (Program::compile(&parent), Program::compile(&child));
        let reuse = cp.reuse_from(&pp);
        reused_steps += reuse.iter().filter(|&&r| r).count();
        for s in &samples {
            let parent_images = pp.run(&s.inputs, None);
            let memo = cp.run(&s.inputs, Some((&reuse, &parent_images)));
            let full = cp.run(&s.inputs, None);
            let (a, b) = (
                cp.output_image(&s.inputs, &memo),
                cp.output_image(&s.inputs, &full),
            );
            assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
        }
        parent = child;
    }
    assert!(reused_steps > 0, "the test never exercised reuse");
}

fn run_on_threads(threads: usize, samples: &[Sample]) -> (Genome, Vec<cgp::GenerationRecord>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut run = Evolution::new(samples, settings(40), 77).unwrap();
        run.run(|_| true);
        (run.best().clone(), run.history().to_vec())
    })
}

#[test]
fn same_seed_same_result_on_one_or_two_threads() {
    let samples = scenes(4, 1, 48, 36);
    let (g1, h1) = run_on_threads(1, &samples);
    let (g2, h2) = run_on_threads(2, &samples);
    assert_eq!(g1, g2);
    assert_eq!(h1, h2);
}

#[test]
fn single_active_mutation_always_changes_the_output_graph() {
    let shape = Shape::default();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut parent = Genome::random(shape, &mut rng);
    for _ in 0..300 {
        let child = cgp::Mutation::SingleActive.offspring(&parent, shape, &mut rng);
        let (pp, cp) = (Program::compile(&parent), Program::compile(&child));
        assert!(
            !cp.same_as(&pp, &cp.reuse_from(&pp)),
            "an offspring computes what its parent does"
        );
        assert!(child.validate().is_ok());
        parent = child;
    }
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    let samples = scenes(3, 2, 48, 36);
    let mut whole = Evolution::new(&samples, settings(60), 3).unwrap();
    whole.run(|_| true);

    let mut first = Evolution::new(&samples, settings(60), 3).unwrap();
    first.run(|e| e.generation() < 25);
    assert_eq!(first.generation(), 25);
    // Through JSON, as the orchestrator stores it.
    let text = serde_json::to_string(&first.checkpoint()).unwrap();
    drop(first);
    let mut resumed = Evolution::resume(&samples, serde_json::from_str(&text).unwrap()).unwrap();
    resumed.run(|_| true);

    assert_eq!(resumed.best(), whole.best());
    assert_eq!(resumed.history(), whole.history());
    assert_eq!(resumed.evaluations(), whole.evaluations());
}

#[test]
fn fitness_never_decreases_and_is_the_training_mcc() {
    let samples = scenes(3, 4, 48, 36);
    let mut run = Evolution::new(&samples, settings(50), 11).unwrap();
    run.run(|_| true);
    let fitness: Vec<f64> = run.history().iter().map(|r| r.fitness).collect();
    assert!(fitness.windows(2).all(|w| w[1] >= w[0]), "{fitness:?}");
    assert_eq!(evaluate(run.best(), &samples).mcc(), run.fitness());
}

/// The learning test: a red disc on a noisy table under varying light, with a yellow disc as
/// bright in red and a blue square. Train on 6 scenes, test on 12 others, 4 islands × 300
/// generations (well under a second).
#[test]
fn learns_a_detector_that_generalises_to_unseen_scenes() {
    let train = scenes(6, 10, 64, 48);
    let test = scenes(12, 20, 64, 48);
    let budget = Settings {
        generations: 300,
        islands: 4,
        migration_interval: 50,
        ..Settings::default()
    };
    for seed in [1, 2, 3] {
        let mut run = Evolution::new(&train, budget.clone(), seed).unwrap();
        run.run(|_| true);
        let test_mcc = evaluate(run.best(), &test).mcc();
        println!(
            "seed {seed}: train MCC {:.3}, test MCC {:.3} after {} generations",
            run.fitness(),
            test_mcc,
            run.generation()
        );
        assert!(
            test_mcc >= 0.9,
            "seed {seed}: test MCC {test_mcc:.3} on unseen scenes"
        );
    }
}

#[test]
fn bad_settings_are_named() {
    let samples = scenes(1, 1, 8, 8);
    let bad = Settings {
        mutation: cgp::Mutation::Point { rate: 0.0 },
        ..Settings::default()
    };
    let err = Evolution::new(&samples, bad, 0).err().unwrap();
    assert!(err.to_string().contains("mutation_rate"), "{err}");
    assert!(matches!(
        Evolution::new(&[], Settings::default(), 0),
        Err(cgp::evolve::SettingsError::NoSamples)
    ));
}

/// Retraining starts every island from the given genome, and refuses one of another shape.
#[test]
fn a_run_can_start_from_a_given_genome() {
    let samples = scenes(2, 6, 40, 30);
    let settings = settings(10);
    let parent = Genome::random(settings.shape, &mut ChaCha8Rng::seed_from_u64(9));
    let parents = vec![parent.clone(); settings.islands];
    let run = Evolution::from_parents(&samples, settings.clone(), 1, parents).unwrap();
    assert_eq!(run.best(), &parent);
    assert_eq!(run.fitness(), evaluate(&parent, &samples).mcc());
    let small = Genome::random(
        Shape {
            nodes: 5,
            levels_back: 5,
            ..Default::default()
        },
        &mut ChaCha8Rng::seed_from_u64(9),
    );
    let err = Evolution::from_parents(&samples, settings.clone(), 1, vec![small; settings.islands])
        .err()
        .unwrap();
    assert!(err.to_string().contains("5 nodes"), "{err}");
}

#[test]
fn a_run_with_patience_stops_once_no_island_improves_and_resumes_exactly() {
    let samples = scenes(3, 5, 48, 36);
    let patient = Settings {
        patience: Some(10),
        ..settings(2000)
    };
    let mut stalled = Evolution::new(&samples, patient.clone(), 7).unwrap();
    assert_eq!(stalled.run(|_| true), cgp::StopReason::Stalled);
    let end = stalled.generation();
    assert!((10..2000).contains(&end), "stopped at generation {end}");
    // The best parent, for one, did not improve in the last ten generations ...
    let last: Vec<f64> = stalled.history()[(end - 11) as usize..]
        .iter()
        .map(|r| r.fitness)
        .collect();
    assert!(last.windows(2).all(|w| w[0] == w[1]), "{last:?}");
    // ... and until it stopped, the run is the one without patience.
    let mut whole = Evolution::new(&samples, settings(end), 7).unwrap();
    whole.run(|_| true);
    assert_eq!(whole.history(), stalled.history());
    assert_eq!(whole.best(), stalled.best());
    // Interrupted halfway and resumed through JSON, it stops at the same generation.
    let mut first = Evolution::new(&samples, patient.clone(), 7).unwrap();
    first.run(|e| e.generation() < end / 2);
    let text = serde_json::to_string(&first.checkpoint()).unwrap();
    let mut resumed = Evolution::resume(&samples, serde_json::from_str(&text).unwrap()).unwrap();
    assert_eq!(resumed.run(|_| true), cgp::StopReason::Stalled);
    assert_eq!(resumed.history(), stalled.history());
    // No patience at all is not a setting.
    let never = Settings {
        patience: Some(0),
        ..settings(10)
    };
    let error = Evolution::new(&samples, never, 7)
        .err()
        .unwrap()
        .to_string();
    assert!(error.contains("patience"), "{error}");
}
