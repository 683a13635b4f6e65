//! What the cameras see: colour, depth and labels, rendered by the bridge and crossing as
//! bytes, made into OpenCV matrices and metres here.

use super::{SimError, Simulator};
use opencv::core::Mat;
use opencv::prelude::*;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// What a camera sees at one moment ([`Simulator::images`]).
pub struct Images {
    /// 8-bit BGR.
    pub image: Mat,
    /// Metres along the viewing axis, row by row.
    pub depth: Vec<f32>,
    /// The scene's labels (see [`Simulator::labels`]).
    pub labels: Mat,
}

impl Simulator {
    /// The bytes of the bridge's `method` image of `camera`.
    fn bytes(&self, method: &str, camera: &str) -> Result<Vec<u8>, SimError> {
        self.call(|s| {
            let b = s.call_method1(method, (camera,))?;
            Ok(b.downcast::<PyBytes>()?.as_bytes().to_vec())
        })
    }

    fn image(&self, method: &str, camera: &str, channels: i32) -> Result<Mat, SimError> {
        self.mat_of(method, camera, self.bytes(method, camera)?, channels)
    }

    /// `bytes`, a `method` image of `camera` with `channels` channels, as a matrix.
    fn mat_of(
        &self,
        method: &str,
        camera: &str,
        bytes: Vec<u8>,
        channels: i32,
    ) -> Result<Mat, SimError> {
        let expected = (self.width * self.height) as usize * channels as usize;
        if bytes.len() != expected {
            return Err(SimError::Bridge(format!(
                "{method}({camera}) gave {} bytes, expected {expected}",
                bytes.len()
            )));
        }
        let flat = Mat::from_slice(&bytes)?;
        Ok(flat.reshape(channels, self.height as i32)?.try_clone()?)
    }

    /// What a camera sees, as an 8-bit BGR image.
    pub fn rgb(&self, camera: &str) -> Result<Mat, SimError> {
        self.bgr("rgb", camera)
    }

    /// [`Simulator::rgb`] without shadows or reflections: several times faster in software,
    /// for a film that needs where things are rather than how they are lit.
    pub fn quick_rgb(&self, camera: &str) -> Result<Mat, SimError> {
        self.bgr("quick_rgb", camera)
    }

    fn bgr(&self, method: &str, camera: &str) -> Result<Mat, SimError> {
        bgr_of(&self.image(method, camera, 3)?)
    }

    /// Each pixel's depth along the camera's viewing axis, in metres, row by row: what a depth
    /// camera at the eye would measure (Patten et al.'s robot had one).
    pub fn depth(&self, camera: &str) -> Result<Vec<f32>, SimError> {
        self.depths_of(camera, self.bytes("depth", camera)?)
    }

    /// `bytes`, a depth image of `camera`, as metres.
    fn depths_of(&self, camera: &str, bytes: Vec<u8>) -> Result<Vec<f32>, SimError> {
        let expected = (self.width * self.height) as usize * 4;
        if bytes.len() != expected {
            return Err(SimError::Bridge(format!(
                "depth({camera}) gave {} bytes, expected {expected}",
                bytes.len()
            )));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    /// Exact per-pixel labels from segmentation rendering (see [`Simulator::new`]).
    pub fn labels(&self, camera: &str) -> Result<Mat, SimError> {
        self.image("labels", camera, 1)
    }

    /// What each of `cameras` sees now, colour, depth and labels, exactly as [`Simulator::rgb`],
    /// [`Simulator::depth`] and [`Simulator::labels`] give them; the first two cameras are
    /// rendered side by side (the second on the process's second render thread): the software renderer's
    /// own threads do not halve a frame's time, and two frames at once finish sooner.
    pub fn images(&self, cameras: &[&str]) -> Result<Vec<Images>, SimError> {
        let raw: Vec<(Vec<u8>, Vec<u8>, Vec<u8>)> = self.call(|s| {
            let all = s.call_method1("images", (cameras.to_vec(),))?;
            all.try_iter()?
                .map(|three| {
                    let (rgb, depth, labels): (Bound<PyBytes>, Bound<PyBytes>, Bound<PyBytes>) =
                        three?.extract()?;
                    Ok((
                        rgb.as_bytes().to_vec(),
                        depth.as_bytes().to_vec(),
                        labels.as_bytes().to_vec(),
                    ))
                })
                .collect()
        })?;
        if raw.len() != cameras.len() {
            return Err(SimError::Bridge(format!(
                "images gave {} cameras' images for {}",
                raw.len(),
                cameras.len()
            )));
        }
        raw.into_iter()
            .zip(cameras)
            .map(|((rgb, depth, labels), camera)| {
                Ok(Images {
                    image: bgr_of(&self.mat_of("rgb", camera, rgb, 3)?)?,
                    depth: self.depths_of(camera, depth)?,
                    labels: self.mat_of("labels", camera, labels, 1)?,
                })
            })
            .collect()
    }
}

/// An RGB image as BGR, OpenCV's order.
fn bgr_of(rgb: &Mat) -> Result<Mat, SimError> {
    let mut bgr = Mat::default();
    opencv::imgproc::cvt_color(rgb, &mut bgr, opencv::imgproc::COLOR_RGB2BGR, 0)?;
    Ok(bgr)
}
