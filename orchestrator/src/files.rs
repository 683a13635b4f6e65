//! Writing result files so that a crash or Ctrl-C never leaves a half-written one.

use anyhow::Context;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot replace", path.display()))
}

/// An image as PNG bytes.
pub fn png(image: &opencv::core::Mat) -> anyhow::Result<Vec<u8>> {
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", image, &mut buf, &opencv::core::Vector::new())
        .context("cannot encode PNG")?;
    Ok(buf.as_slice().to_vec())
}

/// Encodes an image as PNG and writes it atomically.
pub fn write_png(path: &Path, image: &opencv::core::Mat) -> anyhow::Result<()> {
    let bytes = png(image).with_context(|| path.display().to_string())?;
    write_atomic(path, &bytes)
}
