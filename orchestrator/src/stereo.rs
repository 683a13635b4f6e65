//! MuJoCo's cameras as the detectors crate's pinhole cameras, and stereo localisation of the
//! target from what both eyes see.

use detectors::localise::{triangulate, Camera};
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion};

/// A MuJoCo camera (position, row-major `cam_xmat` whose columns are the camera's x right, y up
/// and z backward axes in the world, vertical field of view) in computer-vision axes.
pub fn camera_from_mujoco(
    position: [f64; 3],
    xmat: [f64; 9],
    fovy: f64,
    width: u32,
    height: u32,
) -> Camera {
    let m = Matrix3::from_row_slice(&xmat);
    // Computer-vision axes: x right (same), y down (−y), z forward (−z).
    let cv = Matrix3::from_columns(&[
        m.column(0).into_owned(),
        -m.column(1).into_owned(),
        -m.column(2).into_owned(),
    ]);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(cv));
    Camera::from_fovy(
        width,
        height,
        fovy,
        Isometry3::from_parts(
            Translation3::new(position[0], position[1], position[2]),
            rotation,
        ),
    )
}

/// The target's 3-D position from its mask centroids in two or more calibrated views.
pub fn locate(views: &[(Camera, Option<(f64, f64)>)]) -> Option<Point3<f64>> {
    let seen: Vec<(&Camera, Point2<f64>)> = views
        .iter()
        .filter_map(|(c, p)| p.map(|(u, v)| (c, Point2::new(u, v))))
        .collect();
    triangulate(&seen)
}
