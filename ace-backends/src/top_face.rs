//! The top face of a box-like object from its world points: where it is and how it is turned.
//! Shared by the mask-conditioned policy (the grasp's yaw) and the tabletop classifier (its
//! crop is taken in the face's own frame).

use nalgebra::Point3;

/// Yaw of a square top face from its points, radians in [−π/4, π/4): the rotation whose
/// bounding box is smallest (a square's yaw is only defined up to quarter turns).
pub fn face_yaw(points: &[Point3<f64>]) -> f64 {
    let (mut best, mut best_area) = (0.0, f64::INFINITY);
    for k in 0..30 {
        let a = (k as f64) * (std::f64::consts::FRAC_PI_2 / 30.0) - std::f64::consts::FRAC_PI_4;
        let (u0, u1, v0, v1) = extent_along(points, a);
        let area = (u1 - u0) * (v1 - v0);
        if area < best_area {
            best_area = area;
            best = a;
        }
    }
    best
}

/// The points' bounding box along the axes turned by `yaw`: `(u0, u1, v0, v1)`.
pub fn extent_along(points: &[Point3<f64>], yaw: f64) -> (f64, f64, f64, f64) {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in points {
        let u = c * p.x + s * p.y;
        let v = -s * p.x + c * p.y;
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
    }
    (u0, u1, v0, v1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_of_a_rotated_square() {
        for a in [0.3f64, -0.6, 0.0] {
            let mut pts = Vec::new();
            for i in 0..20 {
                for j in 0..20 {
                    let (u, v) = (i as f64 / 19.0 - 0.5, j as f64 / 19.0 - 0.5);
                    pts.push(Point3::new(
                        u * a.cos() - v * a.sin(),
                        u * a.sin() + v * a.cos(),
                        0.0,
                    ));
                }
            }
            assert!((face_yaw(&pts) - a).abs() < 0.06, "{a}: {}", face_yaw(&pts));
            let (u0, u1, v0, v1) = extent_along(&pts, a);
            assert!((u1 - u0 - 1.0).abs() < 1e-6 && (v1 - v0 - 1.0).abs() < 1e-6);
        }
    }
}
