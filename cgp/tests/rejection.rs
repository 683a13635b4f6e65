//! Early rejection is exact: a run with it equals the run without it, on several datasets,
//! seeds and settings, on one thread or two; only the work differs.

mod common;

use cgp::evolve::best_reachable;
use cgp::{Checkpoint, Confusion, Evolution, Sample, Settings, Shape};
use proptest::prelude::*;

fn scenes(n: usize, seed: u64) -> Vec<Sample> {
    common::disc_samples(n, seed, 48, 36)
}

fn run(samples: &[Sample], settings: &Settings, seed: u64, on: bool, threads: usize) -> Checkpoint {
    let settings = Settings {
        early_rejection: on,
        ..settings.clone()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut run = Evolution::new(samples, settings, seed).unwrap();
        run.run(|_| true);
        run.checkpoint()
    })
}

/// The parts of a checkpoint that are the run's result (not how much work it took).
fn result(c: &Checkpoint) -> impl PartialEq + std::fmt::Debug {
    let history: Vec<(u64, f64, usize)> = c
        .history
        .iter()
        .map(|r| (r.generation, r.fitness, r.active_steps))
        .collect();
    (
        c.parents.clone(),
        c.fitness,
        c.rng_word_pos.clone(),
        history,
    )
}

#[test]
fn early_rejection_changes_nothing_but_the_work() {
    let python_like = Settings {
        shape: Shape {
            nodes: 30,
            levels_back: 30,
            ..Default::default()
        },
        islands: 1,
        lambda: 4,
        generations: 150,
        ..Settings::default()
    };
    let islands = Settings {
        islands: 3,
        migration_interval: 10,
        generations: 150,
        ..Settings::default()
    };
    let (mut spared, mut compared) = (0, 0);
    for data_seed in [1, 6, 12] {
        let samples = scenes(5, data_seed);
        for settings in [&python_like, &islands] {
            for seed in [2, 3] {
                let off = run(&samples, settings, seed, false, 2);
                let on = run(&samples, settings, seed, true, 2);
                assert_eq!(result(&on), result(&off), "data {data_seed}, seed {seed}");
                assert_eq!(off.spared.rejected, 0);
                assert_eq!(on.evaluations + on.spared.rejected, off.evaluations);
                // What is evaluated does not depend on the thread count either.
                let one_thread = run(&samples, settings, seed, true, 1);
                assert_eq!(one_thread.spared, on.spared);
                assert_eq!(one_thread.evaluations, on.evaluations);
                spared += on.spared.rejected;
                compared += 1;
            }
        }
    }
    assert_eq!(compared, 12);
    assert!(
        spared > 0,
        "no offspring was ever rejected: the comparison tested nothing"
    );
}

proptest! {
    /// The bound is an upper bound: no way of scoring the remaining pixels beats it.
    #[test]
    fn the_bound_is_never_below_a_completion(
        tp in 0u64..500, fp in 0u64..500, tn in 0u64..500, fn_ in 0u64..500,
        rem_p in 0u64..500, rem_n in 0u64..500,
        hit_p in 0.0f64..=1.0, hit_n in 0.0f64..=1.0,
    ) {
        let so_far = Confusion { tp, fp, tn, fn_ };
        let (tp_rest, tn_rest) = ((rem_p as f64 * hit_p) as u64, (rem_n as f64 * hit_n) as u64);
        let rest = Confusion { tp: tp_rest, fn_: rem_p - tp_rest, tn: tn_rest, fp: rem_n - tn_rest };
        let total = so_far + rest;
        prop_assert!(best_reachable(so_far, total) >= total.mcc() - 1e-12,
            "bound {} below the completion's {}", best_reachable(so_far, total), total.mcc());
    }
}
