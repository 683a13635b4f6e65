//! `Plane`: one image channel that rayon's threads read at once. Its own module because both
//! a sample's input channels and a program's step images are planes, and neither module
//! should need the other for it.

use opencv::core::Mat;

/// A single-channel image that is shared, read-only, between threads.
///
/// `cv::Mat` is not `Sync` in the bindings because it can be mutated through `&mut`; a `Plane`
/// gives out only `&Mat`, and OpenCV's read-only operations on a `Mat` are thread-safe (its
/// reference count is atomic), so sharing one between rayon tasks is sound.
pub struct Plane(Mat);

// SAFETY: see the type's documentation: no `&mut Mat` is reachable through a `Plane`.
unsafe impl Sync for Plane {}

impl Plane {
    pub fn new(mat: Mat) -> Plane {
        Plane(mat)
    }
    pub fn mat(&self) -> &Mat {
        &self.0
    }
}
