//! Without MuJoCo the simulator says which command installs it (its own process: it changes
//! EVOVIS_VENV, which every simulator in the process reads).

use experiments::sim::{SimError, Simulator};

#[test]
fn a_missing_venv_names_the_setup_command() {
    // SAFETY: the only test in this process; no other thread reads the environment.
    unsafe { std::env::set_var("EVOVIS_VENV", "/nonexistent/venv") };
    let err = match Simulator::new("<mujoco/>", &Default::default(), 16, 16, &[], None) {
        Err(e) => e,
        Ok(_) => panic!("a simulator without MuJoCo"),
    };
    assert!(matches!(err, SimError::Setup { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("./setup") && text.contains("/nonexistent/venv"),
        "{text}"
    );
}
