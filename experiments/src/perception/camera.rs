//! The robot's eyes as calibrated cameras, the one camera model of evovis: what a box label
//! projects with, what a recording's calibration and transform messages say, and what stereo
//! localisation triangulates with.
//!
//! Cameras follow the computer-vision convention: in the camera's frame x points right, y down
//! and z forward (the viewing direction), and pixel (0, 0) is the top-left corner. That is also
//! the optical frame Foxglove expects. A camera is its intrinsics (focal lengths and principal
//! point, in pixels) and its pose: the transform from the camera's frame to the world's.
//! MuJoCo's cameras look along −z with y up; [`Camera::from_mujoco`] is the only place that
//! convention is turned into this one.
//!
//! It lives here, with the frames it describes, rather than in `detectors`: the labels and
//! recordings of this crate need it, and this crate does not depend on `detectors`. A detector
//! gives a mask's centroid (`detectors::summarise`); [`triangulate`] turns centroids seen by
//! two or more eyes into a point in the world.

use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Matrix4, Point2, Point3, Rotation3, Translation3, UnitQuaternion,
};

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Camera frame → world frame.
    pub pose: Isometry3<f64>,
}

impl Camera {
    /// A camera with square pixels and a vertical field of view in degrees (MuJoCo's `fovy`),
    /// the principal point at the image centre.
    pub fn from_fovy(width: u32, height: u32, fovy_degrees: f64, pose: Isometry3<f64>) -> Camera {
        let f = 0.5 * height as f64 / (0.5 * fovy_degrees.to_radians()).tan();
        Camera {
            width,
            height,
            fx: f,
            fy: f,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
            pose,
        }
    }

    /// A MuJoCo camera: its world position, its orientation as MuJoCo's row-major `cam_xmat`
    /// (whose columns are the camera's x right, y up and z backward axes in the world), its
    /// vertical field of view in degrees, and the image size.
    pub fn from_mujoco(
        position: [f64; 3],
        xmat: [f64; 9],
        fovy_degrees: f64,
        width: u32,
        height: u32,
    ) -> Camera {
        let m = Matrix3::from_row_slice(&xmat);
        // Computer-vision axes: x right (the same), y down (−y), z forward (−z).
        let cv = Matrix3::from_columns(&[
            m.column(0).into_owned(),
            -m.column(1).into_owned(),
            -m.column(2).into_owned(),
        ]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(cv));
        Camera::from_fovy(
            width,
            height,
            fovy_degrees,
            Isometry3::from_parts(
                Translation3::new(position[0], position[1], position[2]),
                rotation,
            ),
        )
    }

    pub fn intrinsics(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The 3×4 matrix taking homogeneous world points to homogeneous pixels.
    pub fn projection(&self) -> Matrix3x4<f64> {
        let world_to_camera = self.pose.inverse().to_homogeneous();
        self.intrinsics() * world_to_camera.fixed_view::<3, 4>(0, 0)
    }

    /// The pixel a world point falls on; `None` if it is not in front of the camera.
    pub fn project(&self, world: &Point3<f64>) -> Option<Point2<f64>> {
        self.project_with_depth(world).map(|(pixel, _)| pixel)
    }

    /// The pixel a world point falls on and its depth along the viewing direction (metres);
    /// `None` if it is not in front of the camera.
    pub fn project_with_depth(&self, world: &Point3<f64>) -> Option<(Point2<f64>, f64)> {
        let c = self.pose.inverse_transform_point(world);
        if c.z <= 1e-9 {
            return None;
        }
        Some((
            Point2::new(self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy),
            c.z,
        ))
    }

    /// The target's 3-D position from where it is seen (a mask centroid, say) in this and
    /// other calibrated views; views that do not see it are left out.
    pub fn locate(views: &[(Camera, Option<Point2<f64>>)]) -> Option<Point3<f64>> {
        let seen: Vec<(&Camera, Point2<f64>)> = views
            .iter()
            .filter_map(|(c, p)| p.map(|p| (c, p)))
            .collect();
        triangulate(&seen)
    }
}

/// The world point whose projections best match the given pixels, by the linear (DLT) least
/// squares method. Needs two or more views; `None` for fewer or for a degenerate configuration
/// (all cameras at one place, or the point at infinity).
pub fn triangulate(views: &[(&Camera, Point2<f64>)]) -> Option<Point3<f64>> {
    if views.len() < 2 {
        return None;
    }
    // Each view gives two linear equations in the homogeneous point X: (u p3 − p1) X = 0 and
    // (v p3 − p2) X = 0. X is the eigenvector of AᵀA with the smallest eigenvalue.
    let mut ata = Matrix4::<f64>::zeros();
    for (camera, pixel) in views {
        let p = camera.projection();
        // Scale rows by the focal length so that pixel units do not dominate.
        let scale = 1.0 / camera.fx.max(1e-12);
        for row in [pixel.x * p.row(2) - p.row(0), pixel.y * p.row(2) - p.row(1)] {
            let r = row * scale;
            ata += r.transpose() * r;
        }
    }
    let eigen = ata.symmetric_eigen();
    let k = eigen.eigenvalues.imin();
    let x = eigen.eigenvectors.column(k);
    if x[3].abs() < 1e-12 {
        return None;
    }
    Some(Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Two eyes 6 cm apart, 60 cm from the table's centre, looking at it.
    fn eyes() -> (Camera, Camera) {
        let target = Point3::new(0.0, 0.0, 0.0);
        let eye = |x: f64| {
            let position = Point3::new(x, -0.5, 0.35);
            let forward = (target - position).normalize();
            // A rotation whose z axis is `forward` and whose y axis points down in the world.
            let rotation = UnitQuaternion::face_towards(&forward, &Vector3::new(0.0, 0.0, -1.0));
            Camera::from_fovy(
                320,
                240,
                45.0,
                Isometry3::from_parts(Translation3::from(position.coords), rotation),
            )
        };
        (eye(-0.03), eye(0.03))
    }

    #[test]
    fn projects_the_point_it_looks_at_to_the_image_centre() {
        let (left, _) = eyes();
        let centre = left.project(&Point3::origin()).unwrap();
        assert!(
            (centre.x - 160.0).abs() < 1e-6 && (centre.y - 120.0).abs() < 1e-6,
            "{centre}"
        );
        // A point behind the camera is not seen.
        assert!(left.project(&Point3::new(-0.03, -1.0, 0.7)).is_none());
    }

    #[test]
    fn recovers_a_known_point_exactly_without_noise() {
        let (left, right) = eyes();
        let truth = Point3::new(0.05, 0.04, 0.03);
        let (pl, pr) = (
            left.project(&truth).unwrap(),
            right.project(&truth).unwrap(),
        );
        let found = triangulate(&[(&left, pl), (&right, pr)]).unwrap();
        assert!((found - truth).norm() < 1e-9, "{found} vs {truth}");
    }

    #[test]
    fn error_under_pixel_noise_stays_within_stereo_resolution() {
        let (left, right) = eyes();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for sigma in [0.5, 1.0, 2.0] {
            let mut errors = Vec::new();
            for _ in 0..500 {
                let truth = Point3::new(
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(0.0..0.1),
                );
                let mut noisy = |c: &Camera| {
                    let p = c.project(&truth).unwrap();
                    // A sum of uniforms approximates a Gaussian with the given spread.
                    let n = |rng: &mut ChaCha8Rng| {
                        (0..12).map(|_| rng.random_range(-0.5..0.5)).sum::<f64>() * sigma
                    };
                    Point2::new(p.x + n(&mut rng), p.y + n(&mut rng))
                };
                let (pl, pr) = (noisy(&left), noisy(&right));
                errors.push((triangulate(&[(&left, pl), (&right, pr)]).unwrap() - truth).norm());
            }
            errors.sort_by(f64::total_cmp);
            let median = errors[errors.len() / 2];
            println!(
                "pixel noise {sigma} px: median 3-D error {:.1} mm, 90th percentile {:.1} mm",
                median * 1e3,
                errors[errors.len() * 9 / 10] * 1e3
            );
            // Depth error of a stereo pair: z² σ / (f · baseline), about 1.5 cm per pixel here.
            let f = left.fx;
            let bound = 0.61f64.powi(2) * sigma / (f * 0.06);
            assert!(
                median < 1.5 * bound,
                "median error {median} m for {sigma} px (bound {bound} m)"
            );
        }
    }

    #[test]
    fn a_mujoco_camera_looks_along_its_minus_z_with_y_up() {
        // A MuJoCo camera at (0, -1, 0.5) looking along +y (world): its x is world +x, its y
        // (up) world +z, its z (backward) world −y. cam_xmat is row-major with those columns.
        let xmat = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0];
        let camera = Camera::from_mujoco([0.0, -1.0, 0.5], xmat, 45.0, 160, 120);
        let ahead = camera.project(&Point3::new(0.0, 0.0, 0.5)).unwrap();
        assert!(
            (ahead.x - 80.0).abs() < 1e-9 && (ahead.y - 60.0).abs() < 1e-9,
            "{ahead}"
        );
        // Higher in the world is higher in the image (smaller row), right is right.
        let above = camera.project(&Point3::new(0.0, 0.0, 0.6)).unwrap();
        let right = camera.project(&Point3::new(0.1, 0.0, 0.5)).unwrap();
        assert!(above.y < 60.0 && right.x > 80.0, "{above} {right}");
        assert!(
            camera.project(&Point3::new(0.0, -2.0, 0.5)).is_none(),
            "behind it"
        );
    }

    #[test]
    fn one_view_is_not_enough() {
        let (left, _) = eyes();
        assert!(triangulate(&[(&left, Point2::new(1.0, 2.0))]).is_none());
    }
}
