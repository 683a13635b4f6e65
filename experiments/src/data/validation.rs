//! The validation views of a scene: what detectors are scored on and never train on, taken
//! under other lights, from other leans, and (if the scene says so) with the objects placed
//! anew as a deployed robot might meet them.

use crate::data::collect::{run_episode, CollectError, Episode, Session};
use crate::data::repertoire::{Action, Repertoire};
use crate::sim::{Placement, SceneSpec};

/// The validation views of a scene, which detectors never train on: the lights dimmed to 60%
/// and swung to the other side, and the head leaning half and three quarters of its range
/// either way (training sees upright and full leans). The objects are re-jittered (`seed` + 1)
/// or, if the scene has a `[validation]`, placed anew that many times (`seed` + 1 + k for the
/// kth placement, views named `val{k}_…`) as a deployed robot might meet them.
pub fn validation_episode(spec: &SceneSpec, seed: u64) -> Result<Episode, CollectError> {
    let mut other = spec.clone();
    for light in &mut other.light {
        light.direction[0] = -light.direction[0];
        light.direction[1] = -light.direction[1];
        light.intensity *= 0.6;
    }
    let views = Repertoire::from_toml(VALIDATION_VIEWS, "the validation views")?;
    let Some(deployment) = spec.validation else {
        let names: Vec<String> = views.action.iter().map(|a| a.name.clone()).collect();
        return run_episode(&other, &views, &names, seed.wrapping_add(1), None, |_| {});
    };
    let mut episode = Episode::empty(spec.target_label());
    for k in 0..deployment.placements {
        let mut session = Session::placed(
            &other,
            seed.wrapping_add(1 + k as u64),
            Placement::Deployment(deployment),
        )?;
        let actions: Vec<Action> = views
            .action
            .iter()
            .map(|a| Action {
                name: a.name.replacen("val", &format!("val{k}"), 1),
                kind: a.kind.clone(),
            })
            .collect();
        let first = k * actions.len();
        session.run(&actions, first, &mut episode, |_| {})?;
    }
    Ok(episode)
}

const VALIDATION_VIEWS: &str = r#"
[[action]]
name = "val_left_half"
kind = "lean"
lean = 0.5

[[action]]
name = "val_right_half"
kind = "lean"
lean = -0.5

[[action]]
name = "val_left_most"
kind = "lean"
lean = 0.75

[[action]]
name = "val_right_most"
kind = "lean"
lean = -0.75
"#;
