//! Terrain geometry and the compliant foot contact: flat ground (optionally
//! with a slope), axis-aligned boxes (bricks), spring–damper normal force and
//! Coulomb friction with stick/slip.
//!
//! World frame W: y up, gravity −y; at t = 0 the body frame B coincides with W
//! up to the body's height (forward is −z).

use nalgebra::Vector3;

type Vec3 = Vector3<f64>;

/// Which kind of surface a foot touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Surface {
    /// The ground (flat part or slope).
    Ground,
    /// The top face of box `index` (the contact normal is mostly +y).
    BoxTop(usize),
    /// A side (or bottom) face or edge of box `index`.
    BoxSide(usize),
}

/// An axis-aligned box in the world (a brick, or a stack of them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerrainBox {
    /// Minimum corner (m).
    pub min_m: Vec3,
    /// Maximum corner (m).
    pub max_m: Vec3,
}

/// A ramp: the ground rises at `angle_rad` going forward (towards −z) from
/// the line z = `start_z_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slope {
    /// Inclination (rad), 0 ≤ angle < 45°.
    pub angle_rad: f64,
    /// Where the ramp starts (m); the ground is flat for z ≥ start.
    pub start_z_m: f64,
}

/// The terrain: ground height, optional slope, boxes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Terrain {
    /// Height of the flat ground (m).
    pub ground_height_m: f64,
    /// Optional ramp.
    pub slope: Option<Slope>,
    /// Boxes standing on the ground.
    pub boxes: Vec<TerrainBox>,
}

/// Parameters of the compliant contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParameters {
    /// Normal stiffness (N/m).
    pub stiffness_n_per_m: f64,
    /// Normal damping (N·s/m), acts only while pressing.
    pub damping_n_s_per_m: f64,
    /// Tangential (stick) stiffness (N/m).
    pub tangential_stiffness_n_per_m: f64,
    /// Tangential damping while sticking (N·s/m).
    pub tangential_damping_n_s_per_m: f64,
    /// Coulomb friction coefficient μ.
    pub friction_coefficient: f64,
}

impl Default for ContactParameters {
    fn default() -> Self {
        ContactParameters {
            stiffness_n_per_m: 4.0e5,
            damping_n_s_per_m: 6.0e3,
            tangential_stiffness_n_per_m: 2.0e5,
            tangential_damping_n_s_per_m: 3.0e3,
            friction_coefficient: 0.8,
        }
    }
}

/// One touching pair: penetration depth and outward surface normal.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Touch {
    depth_m: f64,
    normal: Vec3,
}

impl Terrain {
    /// Number of contact primitives (ground + boxes): one friction anchor each per foot.
    pub fn primitive_count(&self) -> usize {
        1 + self.boxes.len()
    }

    /// Ground height and its upward normal below the point (x, z).
    fn ground_below(&self, x: f64, z: f64) -> (f64, Vec3) {
        let _ = x;
        match self.slope {
            Some(s) if z < s.start_z_m => {
                let (sn, cs) = s.angle_rad.sin_cos();
                // y = h0 + (start − z)·tan(a): the upward normal is ∝ (0, 1, tan a).
                (
                    self.ground_height_m + (s.start_z_m - z) * sn / cs,
                    Vec3::new(0.0, cs, sn),
                )
            }
            _ => (self.ground_height_m, Vec3::y()),
        }
    }

    /// Sphere (centre `c`, radius `r`) against primitive `k` (0 = ground, k ≥ 1 = box k−1).
    fn touch(&self, k: usize, c: &Vec3, r: f64) -> Option<Touch> {
        if k == 0 {
            let (h, n) = self.ground_below(c.x, c.z);
            // Distance from the centre to the (local) plane through (x, h, z).
            let d = (c - Vec3::new(c.x, h, c.z)).dot(&n);
            let depth = r - d;
            return (depth > 0.0).then_some(Touch {
                depth_m: depth,
                normal: n,
            });
        }
        let b = &self.boxes[k - 1];
        let q = Vec3::new(
            c.x.clamp(b.min_m.x, b.max_m.x),
            c.y.clamp(b.min_m.y, b.max_m.y),
            c.z.clamp(b.min_m.z, b.max_m.z),
        );
        let w = c - q;
        let d = w.norm();
        if d > 1e-12 {
            let depth = r - d;
            return (depth > 0.0).then(|| Touch {
                depth_m: depth,
                normal: w / d,
            });
        }
        // Centre inside the box: push out through the nearest face.
        let faces = [
            (c.x - b.min_m.x, -Vec3::x()),
            (b.max_m.x - c.x, Vec3::x()),
            (c.y - b.min_m.y, -Vec3::y()),
            (b.max_m.y - c.y, Vec3::y()),
            (c.z - b.min_m.z, -Vec3::z()),
            (b.max_m.z - c.z, Vec3::z()),
        ];
        let (dist, n) =
            faces.iter().copied().fold(
                (f64::INFINITY, Vec3::y()),
                |a, f| if f.0 < a.0 { f } else { a },
            );
        Some(Touch {
            depth_m: r + dist,
            normal: n,
        })
    }

    /// Gap between a sphere (centre `c`, radius `r`) and the nearest terrain
    /// surface: ground (or slope) and every box (m); negative when the sphere
    /// penetrates. Ground truth for tests and phase-triggered faults; the
    /// contact force does not use it.
    pub fn clearance(&self, c: &Vec3, r: f64) -> f64 {
        let (h, n) = self.ground_below(c.x, c.z);
        let mut gap = (c - Vec3::new(c.x, h, c.z)).dot(&n) - r;
        for b in &self.boxes {
            let q = Vec3::new(
                c.x.clamp(b.min_m.x, b.max_m.x),
                c.y.clamp(b.min_m.y, b.max_m.y),
                c.z.clamp(b.min_m.z, b.max_m.z),
            );
            let d = (c - q).norm();
            let d = if d > 0.0 {
                d
            } else {
                // Centre inside the box: minus the distance to the nearest face.
                -[
                    c.x - b.min_m.x,
                    b.max_m.x - c.x,
                    c.y - b.min_m.y,
                    b.max_m.y - c.y,
                    c.z - b.min_m.z,
                    b.max_m.z - c.z,
                ]
                .into_iter()
                .fold(f64::INFINITY, f64::min)
            };
            gap = gap.min(d - r);
        }
        gap
    }

    fn surface(k: usize, normal: &Vec3) -> Surface {
        if k == 0 {
            Surface::Ground
        } else if normal.y > std::f64::consts::FRAC_1_SQRT_2 {
            Surface::BoxTop(k - 1)
        } else {
            Surface::BoxSide(k - 1)
        }
    }

    /// Height of the highest walking surface (ground or box top) below (x, z).
    pub fn height_below(&self, x: f64, z: f64) -> f64 {
        self.support_below(x, z).0
    }

    /// Height of the highest walking surface below (x, z) and the height a
    /// sphere's centre rests above it per metre of radius (1 / normal_y: 1 on
    /// level surfaces, 1/cos(angle) on the slope).
    pub fn support_below(&self, x: f64, z: f64) -> (f64, f64) {
        let (g, n) = self.ground_below(x, z);
        let mut best = (g, 1.0 / n.y);
        for b in &self.boxes {
            if x >= b.min_m.x
                && x <= b.max_m.x
                && z >= b.min_m.z
                && z <= b.max_m.z
                && b.max_m.y > best.0
            {
                best = (b.max_m.y, 1.0);
            }
        }
        best
    }
}

/// Friction anchor of one (foot, primitive) pair: where the foot stuck.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Anchor {
    /// Whether the pair is in contact (the anchor is valid).
    pub active: bool,
    /// Anchor point (m, world).
    pub point_m: Vec3,
}

/// The result of one foot's contact evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FootContact {
    /// Total force the terrain applies to the foot (N, world).
    pub force_n: Vec3,
    /// Whether the ground pushes on the foot.
    pub ground: bool,
    /// Whether some box top pushes on it.
    pub box_top: bool,
    /// Whether some box side pushes on it.
    pub box_side: bool,
    /// The surface with the largest normal force, if any.
    pub main_surface: Option<Surface>,
    /// Whether any touching pair slides (friction at its Coulomb limit).
    pub sliding: bool,
}

/// Contact force on a foot sphere at centre `c` moving at `v` (world), radius
/// `r`, updating its friction `anchors` (one per primitive).
pub fn foot_contact(
    terrain: &Terrain,
    p: &ContactParameters,
    c: &Vec3,
    v: &Vec3,
    r: f64,
    anchors: &mut [Anchor],
) -> FootContact {
    let mut out = FootContact::default();
    let mut best = 0.0;
    for (k, anchor) in anchors.iter_mut().enumerate() {
        let Some(t) = terrain.touch(k, c, r) else {
            anchor.active = false;
            continue;
        };
        let n = t.normal;
        // The contact point moves with the sphere centre (foot spin ignored).
        let vn = v.dot(&n);
        let fn_ = (p.stiffness_n_per_m * t.depth_m - p.damping_n_s_per_m * vn).max(0.0);
        if !anchor.active {
            anchor.active = true;
            anchor.point_m = *c;
        }
        let mut d = c - anchor.point_m;
        d -= n * d.dot(&n);
        let vt = v - n * vn;
        let mut ft = -p.tangential_stiffness_n_per_m * d - p.tangential_damping_n_s_per_m * vt;
        let limit = p.friction_coefficient * fn_;
        let ft_norm = ft.norm();
        if ft_norm > limit {
            out.sliding = true;
            ft *= if ft_norm > 0.0 { limit / ft_norm } else { 0.0 };
            // Slip: move the anchor so the spring alone carries the Coulomb force.
            anchor.point_m = c + ft / p.tangential_stiffness_n_per_m;
        }
        if fn_ <= 0.0 {
            // Touching but separating faster than the spring pushes: no force.
            continue;
        }
        out.force_n += n * fn_ + ft;
        let s = Terrain::surface(k, &n);
        match s {
            Surface::Ground => out.ground = true,
            Surface::BoxTop(_) => out.box_top = true,
            Surface::BoxSide(_) => out.box_side = true,
        }
        if fn_ > best {
            best = fn_;
            out.main_surface = Some(s);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brick() -> Terrain {
        Terrain {
            ground_height_m: 0.0,
            slope: None,
            boxes: vec![TerrainBox {
                min_m: Vec3::new(0.0, 0.0, -1.0),
                max_m: Vec3::new(1.0, 0.1, 0.0),
            }],
        }
    }

    #[test]
    fn resting_foot_feels_the_spring_force_upwards() {
        let t = Terrain::default();
        let p = ContactParameters::default();
        let mut a = [Anchor::default(); 1];
        let c = Vec3::new(0.0, 0.04 - 0.001, 0.0);
        let f = foot_contact(&t, &p, &c, &Vec3::zeros(), 0.04, &mut a);
        assert!((f.force_n - Vec3::new(0.0, 400.0, 0.0)).norm() < 1e-9);
        assert_eq!(f.main_surface, Some(Surface::Ground));
    }

    #[test]
    fn foot_swinging_into_a_brick_side_feels_a_horizontal_force() {
        // Brick spans z in [-1, 0]; foot comes from z > 0 moving towards -z at mid height.
        let t = brick();
        let p = ContactParameters::default();
        let mut a = [Anchor::default(); 2];
        let c = Vec3::new(0.5, 0.05, 0.04 - 0.002);
        let f = foot_contact(&t, &p, &c, &Vec3::new(0.0, 0.0, -0.05), 0.04, &mut a);
        assert!(f.box_side && !f.box_top && !f.ground);
        assert!(
            f.force_n.z > 700.0 && f.force_n.y.abs() < 1e-9,
            "{:?}",
            f.force_n
        );
    }

    #[test]
    fn foot_landing_on_a_brick_feels_a_vertical_force() {
        let t = brick();
        let p = ContactParameters::default();
        let mut a = [Anchor::default(); 2];
        let c = Vec3::new(0.5, 0.14 - 0.002, -0.5);
        let f = foot_contact(&t, &p, &c, &Vec3::zeros(), 0.04, &mut a);
        assert_eq!(f.main_surface, Some(Surface::BoxTop(0)));
        assert!((f.force_n - Vec3::new(0.0, 800.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn friction_sticks_below_and_slides_at_the_coulomb_limit() {
        let t = Terrain::default();
        let p = ContactParameters::default();
        let mut a = [Anchor::default(); 1];
        let r = 0.04;
        let c0 = Vec3::new(0.0, r - 0.001, 0.0);
        foot_contact(&t, &p, &c0, &Vec3::zeros(), r, &mut a);
        // A small displacement sticks: spring force only.
        let c1 = c0 + Vec3::new(0.0005, 0.0, 0.0);
        let f = foot_contact(&t, &p, &c1, &Vec3::zeros(), r, &mut a);
        assert!(!f.sliding);
        assert!((f.force_n.x + 100.0).abs() < 1e-9);
        // A large one slides at mu * N = 320 N.
        let c2 = c0 + Vec3::new(0.01, 0.0, 0.0);
        let f = foot_contact(&t, &p, &c2, &Vec3::zeros(), r, &mut a);
        assert!(f.sliding);
        assert!((f.force_n.x + 320.0).abs() < 1e-9);
    }

    #[test]
    fn slope_rises_forward() {
        let t = Terrain {
            slope: Some(Slope {
                angle_rad: 20f64.to_radians(),
                start_z_m: 0.0,
            }),
            ..Terrain::default()
        };
        assert!((t.height_below(0.0, -1.0) - 20f64.to_radians().tan()).abs() < 1e-12);
        assert_eq!(t.height_below(0.0, 1.0), 0.0);
    }
}
