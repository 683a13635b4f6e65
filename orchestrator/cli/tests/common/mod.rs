//! Running the `evovis` binary from the integration tests.
#![allow(dead_code)]

use std::process::Command;

pub fn evovis(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_evovis"))
        .args(args)
        .output()
        .expect("evovis runs")
}

/// What a run printed, stdout then stderr.
pub fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}
