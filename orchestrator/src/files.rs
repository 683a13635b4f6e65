//! Writing result files so that a crash or Ctrl-C never leaves a half-written one.

use anyhow::Context;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot replace", path.display()))
}

/// Encodes an image as PNG and writes it atomically.
pub fn write_png(path: &Path, image: &opencv::core::Mat) -> anyhow::Result<()> {
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", image, &mut buf, &opencv::core::Vector::new())
        .with_context(|| format!("{}: cannot encode PNG", path.display()))?;
    write_atomic(path, buf.as_slice())
}
