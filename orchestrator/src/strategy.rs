//! Which action the robot performs next.
//!
//! Every strategy is a pure function of the job's seed, the step and what the robot itself has
//! measured so far (the history of actions and the change each brought on the robot's own
//! held-out frames, and the current detectors' uncertainty on each action's latest views), so a
//! resumed job chooses exactly what the uninterrupted one would have. No strategy sees the
//! validation views: they score the choices, and a real robot has no oracle masks of views it
//! has not met.

use crate::linucb::lin_ucb;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// Stored and written as its snake_case name (`round_robin`, `ucb`, …).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::VariantArray,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Strategy {
    /// The control: the same budget spent looking again (the static view, whatever actions the
    /// spec lists), so that what acting brings is measured against more of the same data.
    StaticOnly,
    /// The actions in turn.
    RoundRobin,
    /// Uniformly at random (seeded).
    Random,
    /// Each action once, then always the one with the largest mean improvement so far.
    Greedy,
    /// UCB1 over actions, rewarded by the improvement each brought; the spec's
    /// `ucb_exploration` weighs the bonus in MCC units.
    Ucb,
    /// Each action once, then the one whose latest views the current detectors are least sure
    /// of (see [`crate::interaction::uncertainty`]): act where segmentation is most uncertain.
    Uncertainty,
    /// Each action once, then LinUCB (Li et al., 2010), a contextual bandit: one ridge regression
    /// of the reward on what the robot knows of each action when it chooses ([`context`]: how
    /// unsure the detectors are of its latest views, how new it is, its mean reward so far),
    /// and the action with the largest estimate plus `ucb_exploration` times its standard error.
    #[serde(rename = "linucb")]
    #[strum(serialize = "linucb")]
    LinUcb,
    /// The ceiling, not a strategy: at each step it tries every feasible action from the same
    /// simulator state, retrains for each, and takes the one whose validation MCC is highest
    /// ([`Situation::tried`]). It reads the test on purpose; the report shows it as the headroom
    /// over `random`, never among the strategies compared.
    Hindsight,
}

/// What the robot knows of an action when it chooses: [1, the detectors' uncertainty on its
/// latest views (0 before it was taken), how new it is (1 / (1 + times taken)), its mean reward
/// so far (0 before it was taken)]. LinUCB learns how these predict the reward.
pub fn context(situation: &Situation, action: &str) -> Vec<f64> {
    let (taken, mean) = taken_and_mean(situation.history, action);
    vec![
        1.0,
        situation.uncertainty.get(action).copied().unwrap_or(0.0),
        1.0 / (1.0 + taken as f64),
        mean,
    ]
}

/// How often `action` was taken in `history`, and its mean reward (0 if never).
fn taken_and_mean(history: &[(String, f64)], action: &str) -> (usize, f64) {
    let (n, sum) = history
        .iter()
        .filter(|(h, _)| h == action)
        .fold((0, 0.0), |(n, sum), (_, r)| (n + 1, sum + r));
    (n, sum / n.max(1) as f64)
}

/// Strategies order by name, as reports list them.
impl Ord for Strategy {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.name().cmp(other.name())
    }
}

impl PartialOrd for Strategy {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Everything a strategy may look at when it chooses the next action.
pub struct Situation<'a> {
    /// The actions to choose from, by name.
    pub actions: &'a [String],
    /// (action, the change it brought on the robot's held-out frames) of steps 1..step.
    pub history: &'a [(String, f64)],
    /// The current detectors' uncertainty on each action's latest views.
    pub uncertainty: &'a BTreeMap<String, f64>,
    /// The [`context`] of the action taken at each step of `history`, as it was when chosen.
    pub contexts: &'a [Vec<f64>],
    /// Actions the robot knows it cannot perform from here: they failed since the target last
    /// moved (a grasp that gave up, a push that did not move it). No strategy chooses them.
    pub infeasible: &'a BTreeSet<String>,
    /// The validation MCC (mean over targets) each action reached when tried from here: the
    /// test, read by `hindsight` only, and empty for every other strategy.
    pub tried: &'a BTreeMap<String, f64>,
    /// The step to choose for (1-based: step 0 is the baseline).
    pub step: usize,
    pub seed: u64,
    /// UCB's exploration weight, in MCC units.
    pub ucb_exploration: f64,
    /// Try the actions once in an order drawn from the seed, not in list order (greedy, ucb,
    /// uncertainty).
    pub random_first_pass: bool,
}

/// What a strategy picked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pick {
    /// The action at this index of `Situation::actions`.
    Action(usize),
    /// Look again at the static view (the control's only move).
    LookAgain,
}

impl Strategy {
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// The strategy a stored job ran, by the name it was stored under (every job's, since
    /// jobs are written from this enum).
    pub fn of_stored(name: &str) -> Option<Strategy> {
        <Strategy as strum::VariantArray>::VARIANTS
            .iter()
            .copied()
            .find(|s| s.name() == name)
    }

    /// Whether it reads the validation views (`hindsight`, the ceiling): reported as the
    /// headroom, never compared as a strategy.
    pub fn is_ceiling(self) -> bool {
        self == Strategy::Hindsight
    }

    /// What to do at `situation.step`: among the feasible actions only, and looking again when
    /// none is.
    pub fn choose(self, situation: &Situation) -> Pick {
        let any_feasible = situation
            .actions
            .iter()
            .any(|a| !situation.infeasible.contains(a));
        match self {
            Strategy::StaticOnly => Pick::LookAgain,
            _ if !any_feasible => Pick::LookAgain,
            _ => Pick::Action(self.choose_action(situation)),
        }
    }

    /// The index into `situation.actions` to perform at `situation.step` (every strategy but
    /// the control).
    fn choose_action(self, situation: &Situation) -> usize {
        let Situation {
            actions,
            history,
            uncertainty,
            step,
            seed,
            ucb_exploration: exploration,
            random_first_pass,
            infeasible,
            contexts,
            tried: tries,
        } = *situation;
        let n = actions.len();
        let feasible = |i: usize| !infeasible.contains(&actions[i]);
        let ok: Vec<usize> = (0..n).filter(|&i| feasible(i)).collect();
        let tried = |a: &str| taken_and_mean(history, a).0;
        let mean = |a: &str| taken_and_mean(history, a).1;
        // The first pass: list order, or a permutation drawn from the seed.
        let mut order: Vec<usize> = (0..n).collect();
        if random_first_pass {
            order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0xF1F5_7FA5));
        }
        let untried = order
            .into_iter()
            .find(|&i| feasible(i) && tried(&actions[i]) == 0);
        // The first feasible index with the largest score (ties go to the earlier action).
        let best = |score: &dyn Fn(&str) -> f64| {
            ok.iter().copied().fold(ok[0], |b, i| {
                if score(&actions[i]) > score(&actions[b]) {
                    i
                } else {
                    b
                }
            })
        };
        match self {
            // In turn, skipping what cannot be done from here.
            Strategy::StaticOnly | Strategy::RoundRobin => {
                let start = (step.max(1) - 1) % n;
                (0..n)
                    .map(|k| (start + k) % n)
                    .find(|&i| feasible(i))
                    .unwrap_or(start)
            }
            Strategy::Random => {
                let mut rng = ChaCha8Rng::seed_from_u64(
                    seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                ok[rng.random_range(0..ok.len())]
            }
            Strategy::Greedy => untried.unwrap_or_else(|| best(&mean)),
            Strategy::Ucb => untried.unwrap_or_else(|| {
                let t = history.len().max(1) as f64;
                best(&|a| mean(a) + exploration * (2.0 * t.ln() / tried(a) as f64).sqrt())
            }),
            Strategy::Uncertainty => {
                untried.unwrap_or_else(|| best(&|a| uncertainty.get(a).copied().unwrap_or(0.0)))
            }
            Strategy::Hindsight => best(&|a| tries.get(a).copied().unwrap_or(f64::NEG_INFINITY)),
            Strategy::LinUcb => untried.unwrap_or_else(|| {
                // The steps whose context is known, aligned at the latest.
                let k = contexts.len().min(history.len());
                let taken: Vec<(&[f64], f64)> = contexts[contexts.len() - k..]
                    .iter()
                    .zip(&history[history.len() - k..])
                    .map(|(x, (_, r))| (x.as_slice(), *r))
                    .collect();
                let candidates: Vec<Vec<f64>> =
                    actions.iter().map(|a| context(situation, a)).collect();
                let scores = lin_ucb(&taken, &candidates, exploration);
                best(&|a| {
                    let i = actions.iter().position(|x| x == a).expect("an action");
                    scores[i]
                })
            }),
        }
    }
}
/// The control every strategy is compared with.
pub const CONTROL: Strategy = Strategy::StaticOnly;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strategies_order_by_name_and_read_back_from_it() {
        let mut all = <Strategy as strum::VariantArray>::VARIANTS.to_vec();
        all.sort();
        let names: Vec<&str> = all.iter().map(|s| s.name()).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(names, sorted);
        for s in all {
            assert_eq!(Strategy::of_stored(s.name()), Some(s));
        }
        assert_eq!(Strategy::of_stored("bandit"), None);
    }

    fn names() -> Vec<String> {
        ["static", "lean_left", "lean_right"]
            .map(String::from)
            .to_vec()
    }

    fn h(pairs: &[(&str, f64)]) -> Vec<(String, f64)> {
        pairs.iter().map(|(a, g)| (a.to_string(), *g)).collect()
    }

    /// What `strategy` picks at `step`, given the history and uncertainty (seed 0 unless said).
    fn pick(
        strategy: Strategy,
        actions: &[String],
        history: &[(String, f64)],
        uncertainty: &BTreeMap<String, f64>,
        step: usize,
        seed: u64,
        ucb_exploration: f64,
    ) -> usize {
        match strategy.choose(&Situation {
            actions,
            history,
            uncertainty,
            infeasible: &BTreeSet::new(),
            contexts: &[],
            tried: &BTreeMap::new(),
            step,
            seed,
            ucb_exploration,
            random_first_pass: false,
        }) {
            Pick::Action(i) => i,
            Pick::LookAgain => panic!("{strategy:?} looked again"),
        }
    }

    #[test]
    fn the_control_only_ever_looks_again() {
        let a = names();
        let none = BTreeMap::new();
        let history = h(&[("lean_left", 0.3)]);
        for step in 1..=10 {
            let situation = Situation {
                actions: &a,
                history: &history,
                uncertainty: &none,
                infeasible: &BTreeSet::new(),
                contexts: &[],
                tried: &BTreeMap::new(),
                step,
                seed: 9,
                ucb_exploration: 0.05,
                random_first_pass: false,
            };
            assert_eq!(Strategy::StaticOnly.choose(&situation), Pick::LookAgain);
            assert!(matches!(
                Strategy::Greedy.choose(&situation),
                Pick::Action(_)
            ));
        }
        assert_eq!(
            serde_json::to_string(&Strategy::StaticOnly).unwrap(),
            "\"static_only\""
        );
    }

    #[test]
    fn round_robin_cycles_and_random_is_seeded() {
        let a = names();
        let none = BTreeMap::new();
        let picks: Vec<usize> = (1..=5)
            .map(|s| pick(Strategy::RoundRobin, &a, &[], &none, s, 0, 0.05))
            .collect();
        assert_eq!(picks, [0, 1, 2, 0, 1]);
        let draw = |seed| -> Vec<usize> {
            (1..=12)
                .map(|s| pick(Strategy::Random, &a, &[], &none, s, seed, 0.05))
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
        assert_eq!(pick(g, &a, &h(&[("static", 0.0)]), &none, 2, 0, 0.05), 1);
        let all = h(&[("static", 0.0), ("lean_left", 0.05), ("lean_right", 0.02)]);
        assert_eq!(pick(g, &a, &all, &none, 4, 0, 0.05), 1);
        // Once it stops helping, its mean falls below the runner-up's.
        let mut more = all.clone();
        more.push(("lean_left".into(), -0.02));
        assert_eq!(pick(g, &a, &more, &none, 5, 0, 0.05), 2);
    }

    #[test]
    fn ucb_explores_a_rarely_tried_action_and_uncertainty_follows_the_scores() {
        let a = names();
        let none = BTreeMap::new();
        let mut history = h(&[("static", 0.0), ("lean_left", 0.03), ("lean_right", 0.025)]);
        for _ in 0..20 {
            history.push(("lean_left".into(), 0.03));
        }
        let greedy_pick = pick(Strategy::Greedy, &a, &history, &none, 24, 0, 0.05);
        let ucb_pick = pick(Strategy::Ucb, &a, &history, &none, 24, 0, 0.05);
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
            pick(Strategy::Uncertainty, &a, &history, &scores, 24, 0, 0.05),
            1
        );
        // Stored as the names specs use.
        assert_eq!(
            serde_json::to_string(&Strategy::RoundRobin).unwrap(),
            "\"round_robin\""
        );
        let bad = serde_json::from_str::<Strategy>("\"bandit\"")
            .unwrap_err()
            .to_string();
        assert!(bad.contains("bandit") && bad.contains("ucb"), "{bad}");
    }

    #[test]
    fn a_random_first_pass_tries_every_action_once_in_a_seeded_order() {
        let a: Vec<String> = ["rotate", "push", "lean_left", "lift_and_drop"]
            .map(String::from)
            .to_vec();
        let none = BTreeMap::new();
        let first_pass = |strategy: Strategy, seed: u64| -> Vec<usize> {
            let mut history: Vec<(String, f64)> = Vec::new();
            for step in 1..=a.len() {
                let i = match strategy.choose(&Situation {
                    actions: &a,
                    history: &history,
                    uncertainty: &none,
                    infeasible: &BTreeSet::new(),
                    contexts: &[],
                    tried: &BTreeMap::new(),
                    step,
                    seed,
                    ucb_exploration: 0.05,
                    random_first_pass: true,
                }) {
                    Pick::Action(i) => i,
                    Pick::LookAgain => panic!("looked again"),
                };
                history.push((a[i].clone(), 0.0));
            }
            history
                .iter()
                .map(|(n, _)| a.iter().position(|x| x == n).unwrap())
                .collect()
        };
        for strategy in [Strategy::Greedy, Strategy::Ucb, Strategy::Uncertainty] {
            let order = first_pass(strategy, 5);
            let mut sorted = order.clone();
            sorted.sort();
            assert_eq!(sorted, [0, 1, 2, 3], "{strategy:?}: each once, {order:?}");
            assert_eq!(order, first_pass(strategy, 5), "seeded");
        }
        let orders: std::collections::BTreeSet<Vec<usize>> = (0..8)
            .map(|seed| first_pass(Strategy::Greedy, seed))
            .collect();
        assert!(
            orders.len() > 1,
            "the order depends on the seed: {orders:?}"
        );
        assert!(!orders.iter().all(|o| o == &[0, 1, 2, 3]));
    }

    #[test]
    fn no_strategy_chooses_what_it_cannot_do_and_none_left_means_looking_again() {
        let a = ["push", "lean_left", "rotate"].map(String::from).to_vec();
        let history = h(&[("push", 0.3), ("lean_left", 0.0), ("rotate", 0.1)]);
        let unsure: BTreeMap<String, f64> = [("push".to_string(), 0.9)].into();
        let failed: BTreeSet<String> = ["push".to_string()].into();
        for strategy in [
            Strategy::RoundRobin,
            Strategy::Random,
            Strategy::Greedy,
            Strategy::Ucb,
            Strategy::Uncertainty,
            Strategy::LinUcb,
        ] {
            for step in 1..=12 {
                let pick = strategy.choose(&Situation {
                    actions: &a,
                    history: &history,
                    uncertainty: &unsure,
                    infeasible: &failed,
                    contexts: &[],
                    tried: &BTreeMap::new(),
                    step,
                    seed: step as u64,
                    ucb_exploration: 0.05,
                    random_first_pass: false,
                });
                assert!(
                    matches!(pick, Pick::Action(i) if a[i] != "push"),
                    "{strategy:?} at step {step}: {pick:?}"
                );
            }
            let all: BTreeSet<String> = a.iter().cloned().collect();
            let pick = strategy.choose(&Situation {
                actions: &a,
                history: &history,
                uncertainty: &unsure,
                infeasible: &all,
                contexts: &[],
                tried: &BTreeMap::new(),
                step: 4,
                seed: 1,
                ucb_exploration: 0.05,
                random_first_pass: false,
            });
            assert_eq!(pick, Pick::LookAgain, "{strategy:?}");
        }
        // Greedy's best (push, +0.3) is out of reach: the next best, rotate.
        let pick = Strategy::Greedy.choose(&Situation {
            actions: &a,
            history: &history,
            uncertainty: &unsure,
            infeasible: &failed,
            contexts: &[],
            tried: &BTreeMap::new(),
            step: 4,
            seed: 1,
            ucb_exploration: 0.05,
            random_first_pass: false,
        });
        assert_eq!(pick, Pick::Action(2));
    }

    #[test]
    fn linucb_learns_which_context_predicts_the_reward_and_explores_the_unsure() {
        // Rewards have followed the uncertainty of the action's views: the unsure action wins,
        // though its own mean reward so far is lower.
        let a = ["push", "lean_left"].map(String::from).to_vec();
        let history = h(&[
            ("push", 0.10),
            ("lean_left", 0.02),
            ("push", 0.01),
            ("lean_left", 0.12),
        ]);
        let contexts = vec![
            vec![1.0, 0.9, 1.0, 0.0],
            vec![1.0, 0.1, 1.0, 0.0],
            vec![1.0, 0.1, 0.5, 0.1],
            vec![1.0, 0.9, 0.5, 0.02],
        ];
        let choose = |unsure_push: f64, exploration: f64| {
            let uncertainty: BTreeMap<String, f64> = [
                ("push".to_string(), unsure_push),
                ("lean_left".to_string(), 1.0 - unsure_push),
            ]
            .into();
            Strategy::LinUcb.choose(&Situation {
                actions: &a,
                history: &history,
                uncertainty: &uncertainty,
                infeasible: &BTreeSet::new(),
                contexts: &contexts,
                tried: &BTreeMap::new(),
                step: 5,
                seed: 1,
                ucb_exploration: exploration,
                random_first_pass: false,
            })
        };
        assert_eq!(Strategy::LinUcb.name(), "linucb");
        assert_eq!(
            serde_json::from_str::<Strategy>("\"linucb\"").unwrap(),
            Strategy::LinUcb
        );
        assert_eq!(choose(0.9, 0.0), Pick::Action(0));
        assert_eq!(choose(0.1, 0.0), Pick::Action(1));
    }

    #[test]
    fn hindsight_takes_the_best_feasible_try_and_is_the_only_ceiling() {
        let a = ["push", "lean_left", "rotate"].map(String::from).to_vec();
        let tried: BTreeMap<String, f64> = [("push", 0.9), ("lean_left", 0.4), ("rotate", 0.7)]
            .map(|(k, v)| (k.to_string(), v))
            .into();
        let choose = |infeasible: &BTreeSet<String>| {
            Strategy::Hindsight.choose(&Situation {
                actions: &a,
                history: &[],
                uncertainty: &BTreeMap::new(),
                infeasible,
                contexts: &[],
                tried: &tried,
                step: 1,
                seed: 1,
                ucb_exploration: 0.05,
                random_first_pass: false,
            })
        };
        assert_eq!(choose(&BTreeSet::new()), Pick::Action(0));
        assert_eq!(choose(&["push".to_string()].into()), Pick::Action(2));
        let ceilings: Vec<Strategy> = <Strategy as strum::VariantArray>::VARIANTS
            .iter()
            .copied()
            .filter(|s| s.is_ceiling())
            .collect();
        assert_eq!(ceilings, [Strategy::Hindsight]);
    }
}
