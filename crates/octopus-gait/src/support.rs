//! Static stability: the support polygon of the supporting feet (projected on
//! the horizontal x–z plane, body level) and how far inside it the centre of
//! mass lies.

use octopus_kinematics::{LEG_COUNT, Vec3};

/// The support situation of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportReport {
    /// Legs the gait counts as supporting (in stance).
    pub legs: u8,
    /// Of those, legs on the left side.
    pub left: u8,
    /// Of those, legs on the right side.
    pub right: u8,
    /// Signed distance of the centre of mass from the nearest edge of the
    /// support polygon (m): positive inside. `-inf` with fewer than 3 feet.
    pub margin_m: f64,
    /// Centre of mass in B (m).
    pub com_m: Vec3,
}

impl SupportReport {
    /// At least three supporting legs, not all on one side, and the centre
    /// of mass strictly inside their polygon.
    pub fn is_stable(&self) -> bool {
        self.legs >= 3 && self.left >= 1 && self.right >= 1 && self.margin_m > 0.0
    }
}

/// Signed distance of `p` from the nearest edge of the convex hull of
/// `points[..n]` (x–z plane): positive inside, negative outside, `-inf` for
/// fewer than three points. No allocation.
pub fn support_margin_m(points: &[[f64; 2]; LEG_COUNT], n: usize, p: [f64; 2]) -> f64 {
    if n < 3 {
        return f64::NEG_INFINITY;
    }
    // Andrew's monotone chain on at most six points, in fixed arrays.
    let mut pts = [[0.0; 2]; LEG_COUNT];
    pts[..n].copy_from_slice(&points[..n]);
    let pts = &mut pts[..n];
    pts.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull = [[0.0; 2]; 2 * LEG_COUNT];
    let mut k = 0;
    for &q in pts.iter() {
        while k >= 2 && cross(hull[k - 2], hull[k - 1], q) <= 0.0 {
            k -= 1;
        }
        hull[k] = q;
        k += 1;
    }
    let lower = k + 1;
    for &q in pts.iter().rev().skip(1) {
        while k >= lower && cross(hull[k - 2], hull[k - 1], q) <= 0.0 {
            k -= 1;
        }
        hull[k] = q;
        k += 1;
    }
    // hull[..k] is counter-clockwise with hull[k-1] == hull[0].
    if k < 4 {
        // Degenerate (collinear): no area, no support.
        return f64::NEG_INFINITY;
    }
    let mut margin = f64::INFINITY;
    for e in 0..k - 1 {
        let (a, b) = (hull[e], hull[e + 1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        margin = margin.min(cross(a, b, p) / len);
    }
    margin
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[[f64; 2]]) -> ([[f64; 2]; LEG_COUNT], usize) {
        let mut a = [[0.0; 2]; LEG_COUNT];
        a[..v.len()].copy_from_slice(v);
        (a, v.len())
    }

    #[test]
    fn triangle_margin_is_the_distance_to_the_nearest_edge() {
        // Right triangle (0,0), (1,0), (0,1): from (0.2, 0.3) the nearest
        // edge is x = 0 at 0.2; the hypotenuse is (1 - 0.5)/sqrt 2 = 0.354 away.
        let (a, n) = pts(&[[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]);
        assert!((support_margin_m(&a, n, [0.2, 0.3]) - 0.2).abs() < 1e-12);
        assert!((support_margin_m(&a, n, [0.45, 0.45]) - 0.1 / 2f64.sqrt()).abs() < 1e-12);
        // Outside: negative distance.
        assert!((support_margin_m(&a, n, [-0.1, 0.5]) + 0.1).abs() < 1e-12);
    }

    #[test]
    fn interior_points_do_not_change_the_hull() {
        let (a, n) = pts(&[
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
            [1.5, 0.5],
        ]);
        assert!((support_margin_m(&a, n, [1.0, 0.7]) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn too_few_or_collinear_feet_give_no_support() {
        let (a, n) = pts(&[[0.0, 0.0], [1.0, 0.0]]);
        assert_eq!(support_margin_m(&a, n, [0.5, 0.0]), f64::NEG_INFINITY);
        let (a, n) = pts(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert_eq!(support_margin_m(&a, n, [1.0, 1.0]), f64::NEG_INFINITY);
    }
}
