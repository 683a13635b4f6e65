//! Looking again: the eyes capture the scene as it is, nothing moves. The static baseline's
//! and the control's every action.

use super::{ActionOutcome, Kind, Stage, SETTLE_STEPS};
use crate::sim::SimError;
use serde::{Deserialize, Serialize};

/// Looking again. It has no parameters.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Look {}

impl Kind for Look {
    const NAME: &'static str = "look";

    fn moves_things(&self) -> bool {
        false
    }

    fn varied(&self, _rng: &mut dyn rand::RngCore) -> Look {
        Look {}
    }

    fn perform<E: From<SimError>>(
        &self,
        stage: &Stage,
        name: &str,
        _view: &mut dyn FnMut() -> Result<(), E>,
    ) -> Result<ActionOutcome, E> {
        stage.sim.step(SETTLE_STEPS)?;
        Ok(ActionOutcome::new(name, true, "looked again".into(), 0.0))
    }
}
