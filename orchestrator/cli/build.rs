// The same run-time path to libpython as the experiments crate's tests get (a build script's
// link arguments reach only its own package's targets, so the binary needs its own).
include!("../../experiments/build.rs");
