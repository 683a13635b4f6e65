//! Which action the robot performs next.
//!
//! Every strategy is a pure function of the job's seed, the step and what the job has measured
//! so far (the history of actions and the validation-MCC change each brought, and the current
//! detectors' uncertainty on each action's latest views), so a resumed job chooses exactly what
//! the uninterrupted one would have.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq)]
pub enum Strategy {
    /// The actions in turn.
    RoundRobin,
    /// Uniformly at random (seeded).
    Random,
    /// Each action once, then always the one with the largest mean improvement so far.
    Greedy,
    /// UCB1 over actions, rewarded by the improvement each brought; `exploration` weighs the
    /// bonus in MCC units.
    Ucb { exploration: f64 },
    /// Each action once, then the one whose latest views the current detectors are least sure
    /// of (see [`crate::interaction::uncertainty`]): act where segmentation is most uncertain.
    Uncertainty,
}

pub const NAMES: &str = "round_robin, random, greedy, ucb, uncertainty";

impl Strategy {
    pub fn parse(name: &str, exploration: f64) -> Result<Strategy, String> {
        Ok(match name {
            "round_robin" => Strategy::RoundRobin,
            "random" => Strategy::Random,
            "greedy" => Strategy::Greedy,
            "ucb" => Strategy::Ucb { exploration },
            "uncertainty" => Strategy::Uncertainty,
            _ => return Err(format!("`{name}` is not a strategy ({NAMES})")),
        })
    }

    /// The index into `actions` to perform at `step` (1-based: step 0 is the baseline).
    /// `history` holds (action, improvement) of steps 1..step.
    pub fn choose(
        &self,
        actions: &[String],
        history: &[(String, f64)],
        uncertainty: &BTreeMap<String, f64>,
        step: usize,
        seed: u64,
    ) -> usize {
        let n = actions.len();
        let tried = |a: &str| history.iter().filter(|(h, _)| h == a).count();
        let mean = |a: &str| {
            let gains: Vec<f64> = history
                .iter()
                .filter(|(h, _)| h == a)
                .map(|(_, g)| *g)
                .collect();
            gains.iter().sum::<f64>() / gains.len().max(1) as f64
        };
        let untried = actions.iter().position(|a| tried(a) == 0);
        // The first index with the largest score (ties go to the earlier action).
        let best = |score: &dyn Fn(&str) -> f64| {
            (0..n).fold(0, |b, i| {
                if score(&actions[i]) > score(&actions[b]) {
                    i
                } else {
                    b
                }
            })
        };
        match self {
            Strategy::RoundRobin => (step.max(1) - 1) % n,
            Strategy::Random => {
                let mut rng = ChaCha8Rng::seed_from_u64(
                    seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                rng.random_range(0..n)
            }
            Strategy::Greedy => untried.unwrap_or_else(|| best(&mean)),
            Strategy::Ucb { exploration } => untried.unwrap_or_else(|| {
                let t = history.len().max(1) as f64;
                best(&|a| mean(a) + exploration * (2.0 * t.ln() / tried(a) as f64).sqrt())
            }),
            Strategy::Uncertainty => {
                untried.unwrap_or_else(|| best(&|a| uncertainty.get(a).copied().unwrap_or(0.0)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["static", "lean_left", "lean_right"]
            .map(String::from)
            .to_vec()
    }

    fn h(pairs: &[(&str, f64)]) -> Vec<(String, f64)> {
        pairs.iter().map(|(a, g)| (a.to_string(), *g)).collect()
    }

    #[test]
    fn round_robin_cycles_and_random_is_seeded() {
        let a = names();
        let none = BTreeMap::new();
        let picks: Vec<usize> = (1..=5)
            .map(|s| Strategy::RoundRobin.choose(&a, &[], &none, s, 0))
            .collect();
        assert_eq!(picks, [0, 1, 2, 0, 1]);
        let draw = |seed| -> Vec<usize> {
            (1..=12)
                .map(|s| Strategy::Random.choose(&a, &[], &none, s, seed))
                .collect()
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
        assert!((0..3).all(|i| draw(3).contains(&i)), "{:?}", draw(3));
    }

    #[test]
    fn greedy_tries_each_once_then_repeats_the_best() {
        let a = names();
        let none = BTreeMap::new();
        let g = Strategy::Greedy;
        assert_eq!(g.choose(&a, &h(&[("static", 0.0)]), &none, 2, 0), 1);
        let all = h(&[("static", 0.0), ("lean_left", 0.05), ("lean_right", 0.02)]);
        assert_eq!(g.choose(&a, &all, &none, 4, 0), 1);
        // Once it stops helping, its mean falls below the runner-up's.
        let mut more = all.clone();
        more.push(("lean_left".into(), -0.02));
        assert_eq!(g.choose(&a, &more, &none, 5, 0), 2);
    }

    #[test]
    fn ucb_explores_a_rarely_tried_action_and_uncertainty_follows_the_scores() {
        let a = names();
        let none = BTreeMap::new();
        let mut history = h(&[("static", 0.0), ("lean_left", 0.03), ("lean_right", 0.025)]);
        for _ in 0..20 {
            history.push(("lean_left".into(), 0.03));
        }
        let greedy_pick = Strategy::Greedy.choose(&a, &history, &none, 24, 0);
        let ucb_pick = Strategy::Ucb { exploration: 0.05 }.choose(&a, &history, &none, 24, 0);
        assert_eq!(greedy_pick, 1);
        assert_eq!(
            ucb_pick, 2,
            "the bonus of an action tried once outweighs 0.005 MCC"
        );
        let scores: BTreeMap<String, f64> =
            [("static", 0.1), ("lean_left", 0.4), ("lean_right", 0.2)]
                .map(|(a, s)| (a.to_string(), s))
                .into();
        assert_eq!(
            Strategy::Uncertainty.choose(&a, &history, &scores, 24, 0),
            1
        );
        assert!(Strategy::parse("bandit", 0.1).unwrap_err().contains("ucb"));
    }
}
