//! Leaning the head for another viewpoint: the eyes move, nothing in the scene does.

use super::{ActionOutcome, Kind, Stage, SETTLE_STEPS};
use crate::sim::SimError;
use serde::{Deserialize, Serialize};

/// Leaning the head by `lean` times the scene's `view.lean_degrees`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Lean {
    pub lean: f64,
}

/// The share of its angle a repeated lean keeps.
const KEPT: std::ops::Range<f64> = 0.55..1.0;

impl Kind for Lean {
    const NAME: &'static str = "lean";

    fn moves_things(&self) -> bool {
        false
    }

    fn varied(&self, rng: &mut dyn rand::RngCore) -> Lean {
        use rand::Rng;
        Lean {
            lean: self.lean * rng.random_range(KEPT),
        }
    }

    fn perform<E: From<SimError>>(
        &self,
        stage: &Stage,
        name: &str,
        _view: &mut dyn FnMut() -> Result<(), E>,
    ) -> Result<ActionOutcome, E> {
        // (Radians as `lean` times the converted angle, so that a lean replays bit for bit.)
        let radians = self.lean * stage.spec.view.lean_degrees.to_radians();
        let degrees = self.lean * stage.spec.view.lean_degrees;
        stage.sim.set_control("lean", radians)?;
        stage.sim.step(SETTLE_STEPS)?;
        Ok(ActionOutcome::new(
            name,
            true,
            format!("leaned {degrees:.0} degrees"),
            0.0,
        ))
    }
}
