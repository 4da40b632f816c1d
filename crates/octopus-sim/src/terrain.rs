//! Terrain geometry and the compliant foot contact: the ground (flat, the
//! legacy forward ramp, planar slope patches in any direction, a height map),
//! axis-aligned and rotated boxes, friction per region, spring–damper normal
//! force and Coulomb friction with stick/slip.
//!
//! World frame W: y up, gravity −y; at t = 0 the body frame B coincides with W
//! up to the body's height and the start yaw (forward is −z). Headings and
//! yaws are counter-clockwise seen from above (about +y): 0° = −z
//! (forward), 90° = −x (left), −90° = +x (right), as the gait's heading.

use nalgebra::Vector3;

type Vec3 = Vector3<f64>;

/// Which kind of surface a foot touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Surface {
    /// The ground (flat part or slope).
    Ground,
    /// The top face of box `index` (the contact normal is mostly +y);
    /// `index` counts `Terrain::boxes` first, then `Terrain::rotated_boxes`.
    BoxTop(usize),
    /// A side (or bottom) face or edge of box `index` (counted as for `BoxTop`).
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

/// A bounded planar patch of ground, inclined in any direction: inside its
/// rectangle (centred on `centre_xz_m`, `length_m` along the rise heading and
/// `width_m` across it) it replaces the ground below it. Outside the patch the
/// ground is what it would be without it (a patch whose edge is not at the
/// surrounding height leaves a step there, felt only from above: use boxes for
/// vertical faces).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlopePatch {
    /// Centre of the rectangle, world (x, z) (m).
    pub centre_xz_m: [f64; 2],
    /// Surface height at the centre (m).
    pub height_m: f64,
    /// Direction in which the surface rises (rad, CCW from above; 0 = −z).
    pub rise_heading_rad: f64,
    /// Inclination (rad), |angle| < 45°; negative falls along the heading.
    pub angle_rad: f64,
    /// Extent along the rise heading (m).
    pub length_m: f64,
    /// Extent across it (m).
    pub width_m: f64,
}

impl SlopePatch {
    /// Unit horizontal rise direction (x, z).
    fn direction(&self) -> (f64, f64) {
        let (s, c) = self.rise_heading_rad.sin_cos();
        (-s, -c)
    }

    /// Surface height and upward normal at (x, z) if inside the patch.
    fn at(&self, x: f64, z: f64) -> Option<(f64, Vec3)> {
        let (dx, dz) = self.direction();
        let (rx, rz) = (x - self.centre_xz_m[0], z - self.centre_xz_m[1]);
        let along = rx * dx + rz * dz;
        let across = -rx * dz + rz * dx;
        if along.abs() > 0.5 * self.length_m || across.abs() > 0.5 * self.width_m {
            return None;
        }
        let t = self.angle_rad.tan();
        // y = h + t·along: gradient t·d, normal ∝ (−t·dx, 1, −t·dz).
        let n = Vec3::new(-t * dx, 1.0, -t * dz).normalize();
        Some((self.height_m + t * along, n))
    }
}

/// A height map: heights on a regular grid in (x, z), bilinearly
/// interpolated; inside its extent it replaces the ground (and any patch).
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    /// World (x, z) of grid point (0, 0) (m).
    pub origin_xz_m: [f64; 2],
    /// Grid spacing (m), the same along x and z.
    pub cell_m: f64,
    /// Heights (m): `heights_m[row][column]`, row along +z, column along +x;
    /// every row the same length, at least 2 × 2.
    pub heights_m: Vec<Vec<f64>>,
}

impl HeightMap {
    /// Interpolated height and upward normal at (x, z) if inside the grid.
    fn at(&self, x: f64, z: f64) -> Option<(f64, Vec3)> {
        let rows = self.heights_m.len();
        let cols = self.heights_m.first().map_or(0, Vec::len);
        let u = (x - self.origin_xz_m[0]) / self.cell_m;
        let v = (z - self.origin_xz_m[1]) / self.cell_m;
        if rows < 2 || cols < 2 || !(0.0..=(cols - 1) as f64).contains(&u) {
            return None;
        }
        if !(0.0..=(rows - 1) as f64).contains(&v) {
            return None;
        }
        let c = (u.floor() as usize).min(cols - 2);
        let r = (v.floor() as usize).min(rows - 2);
        let (fu, fv) = (u - c as f64, v - r as f64);
        let h = &self.heights_m;
        let (h00, h01, h10, h11) = (h[r][c], h[r][c + 1], h[r + 1][c], h[r + 1][c + 1]);
        let y = h00 * (1.0 - fu) * (1.0 - fv)
            + h01 * fu * (1.0 - fv)
            + h10 * (1.0 - fu) * fv
            + h11 * fu * fv;
        let dy_dx = ((h01 - h00) * (1.0 - fv) + (h11 - h10) * fv) / self.cell_m;
        let dy_dz = ((h10 - h00) * (1.0 - fu) + (h11 - h01) * fu) / self.cell_m;
        Some((y, Vec3::new(-dy_dx, 1.0, -dy_dz).normalize()))
    }
}

/// A box rotated about the vertical: `half_extents_m` along its own x, y, z
/// axes, which are the world's turned by `yaw_rad` about +y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedBox {
    /// Centre (m, world).
    pub centre_m: Vec3,
    /// Half the size along each own axis (m).
    pub half_extents_m: Vec3,
    /// Rotation about +y (rad, CCW from above).
    pub yaw_rad: f64,
}

impl RotatedBox {
    /// World point into the box's frame (centred, unrotated).
    fn local_point(&self, p: &Vec3) -> Vec3 {
        let (s, c) = self.yaw_rad.sin_cos();
        let d = p - self.centre_m;
        // Ry(−yaw)·d.
        Vec3::new(c * d.x - s * d.z, d.y, s * d.x + c * d.z)
    }

    /// Box-frame direction into the world.
    fn world_direction(&self, v: &Vec3) -> Vec3 {
        let (s, c) = self.yaw_rad.sin_cos();
        Vec3::new(c * v.x + s * v.z, v.y, -s * v.x + c * v.z)
    }

    /// The box in its own frame, as an axis-aligned box.
    fn local_box(&self) -> TerrainBox {
        TerrainBox {
            min_m: -self.half_extents_m,
            max_m: self.half_extents_m,
        }
    }
}

/// A region of the ground (and everything standing on it) with its own
/// Coulomb friction coefficient: an axis-aligned rectangle in (x, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionRegion {
    /// Minimum world (x, z) (m).
    pub min_xz_m: [f64; 2],
    /// Maximum world (x, z) (m).
    pub max_xz_m: [f64; 2],
    /// Coulomb friction coefficient μ inside.
    pub friction_coefficient: f64,
}

/// The terrain: the ground (flat height, legacy ramp, patches, height map),
/// boxes, friction regions.
///
/// Ground height below (x, z): the height map where it covers the point, else
/// the last slope patch that covers it, else the legacy ramp, else
/// `ground_height_m`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Terrain {
    /// Height of the flat ground (m).
    pub ground_height_m: f64,
    /// Optional ramp.
    pub slope: Option<Slope>,
    /// Boxes standing on the ground.
    pub boxes: Vec<TerrainBox>,
    /// Planar ground patches, later ones over earlier ones.
    pub patches: Vec<SlopePatch>,
    /// Optional height map, over everything else on the ground.
    pub height_map: Option<HeightMap>,
    /// Boxes rotated about the vertical (contact primitives after `boxes`;
    /// [`Surface`] indexes them as `boxes.len() + j`).
    pub rotated_boxes: Vec<RotatedBox>,
    /// Friction regions, later ones over earlier ones; elsewhere the
    /// contact's own coefficient.
    pub friction_regions: Vec<FrictionRegion>,
}

/// Sphere (centre `c`, radius `r`) against an axis-aligned box.
fn box_touch(b: &TerrainBox, c: &Vec3, r: f64) -> Option<Touch> {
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

/// Signed distance from a point to an axis-aligned box (negative inside).
fn box_distance(b: &TerrainBox, c: &Vec3) -> f64 {
    let q = Vec3::new(
        c.x.clamp(b.min_m.x, b.max_m.x),
        c.y.clamp(b.min_m.y, b.max_m.y),
        c.z.clamp(b.min_m.z, b.max_m.z),
    );
    let d = (c - q).norm();
    if d > 0.0 {
        d
    } else {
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
    }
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
        1 + self.boxes.len() + self.rotated_boxes.len()
    }

    /// Ground height and its upward normal below the point (x, z).
    pub fn ground_below(&self, x: f64, z: f64) -> (f64, Vec3) {
        if let Some(g) = self.height_map.as_ref().and_then(|m| m.at(x, z)) {
            return g;
        }
        if let Some(g) = self.patches.iter().rev().find_map(|p| p.at(x, z)) {
            return g;
        }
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
        if k <= self.boxes.len() {
            return box_touch(&self.boxes[k - 1], c, r);
        }
        let rb = &self.rotated_boxes[k - 1 - self.boxes.len()];
        box_touch(&rb.local_box(), &rb.local_point(c), r).map(|t| Touch {
            depth_m: t.depth_m,
            normal: rb.world_direction(&t.normal),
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
            gap = gap.min(box_distance(b, c) - r);
        }
        for rb in &self.rotated_boxes {
            gap = gap.min(box_distance(&rb.local_box(), &rb.local_point(c)) - r);
        }
        gap
    }

    /// Coulomb friction coefficient at world (x, z): the last friction
    /// region covering it, else `default`.
    pub fn friction_at(&self, x: f64, z: f64, default: f64) -> f64 {
        self.friction_regions
            .iter()
            .rev()
            .find(|f| {
                (f.min_xz_m[0]..=f.max_xz_m[0]).contains(&x)
                    && (f.min_xz_m[1]..=f.max_xz_m[1]).contains(&z)
            })
            .map_or(default, |f| f.friction_coefficient)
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
        for rb in &self.rotated_boxes {
            let l = rb.local_point(&Vec3::new(x, 0.0, z));
            let top = rb.centre_m.y + rb.half_extents_m.y;
            if l.x.abs() <= rb.half_extents_m.x && l.z.abs() <= rb.half_extents_m.z && top > best.0
            {
                best = (top, 1.0);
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
        let mu = terrain.friction_at(c.x, c.z, p.friction_coefficient);
        let limit = mu * fn_;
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
            boxes: vec![TerrainBox {
                min_m: Vec3::new(0.0, 0.0, -1.0),
                max_m: Vec3::new(1.0, 0.1, 0.0),
            }],
            ..Terrain::default()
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

    #[test]
    fn a_patch_rising_to_the_left_has_the_height_and_normal_of_its_plane() {
        let a = 15f64.to_radians();
        let t = Terrain {
            patches: vec![SlopePatch {
                centre_xz_m: [0.0, 0.0],
                height_m: 0.1,
                rise_heading_rad: 90f64.to_radians(),
                angle_rad: a,
                length_m: 2.0,
                width_m: 1.0,
            }],
            ..Terrain::default()
        };
        // Rises towards -x (left): 0.5 m left of the centre it is 0.5·tan a higher.
        let (h, n) = t.ground_below(-0.5, 0.2);
        assert!((h - (0.1 + 0.5 * a.tan())).abs() < 1e-12);
        assert!((n - Vec3::new(a.sin(), a.cos(), 0.0)).norm() < 1e-12);
        // Outside the width (|z| > 0.5) the flat ground is back.
        assert_eq!(t.ground_below(-0.5, 0.6).0, 0.0);
        // A resting sphere feels the spring force along the plane's normal.
        let p = ContactParameters::default();
        let mut anchors = [Anchor::default(); 1];
        let c = Vec3::new(-0.5, h, 0.2) + n * (0.04 - 0.001);
        let f = foot_contact(&t, &p, &c, &Vec3::zeros(), 0.04, &mut anchors);
        assert!((f.force_n - n * 400.0).norm() < 1e-6, "{:?}", f.force_n);
    }

    #[test]
    fn a_height_map_of_a_plane_reproduces_the_plane() {
        // Heights sampled from y = 0.2·x − 0.1·z: bilinear interpolation is exact.
        let heights_m = (0..4)
            .map(|r| {
                (0..5)
                    .map(|c| 0.2 * (c as f64 * 0.5) - 0.1 * (r as f64 * 0.5))
                    .collect()
            })
            .collect();
        let t = Terrain {
            height_map: Some(HeightMap {
                origin_xz_m: [0.0, 0.0],
                cell_m: 0.5,
                heights_m,
            }),
            ..Terrain::default()
        };
        let (h, n) = t.ground_below(1.3, 0.7);
        assert!((h - (0.2 * 1.3 - 0.1 * 0.7)).abs() < 1e-12);
        assert!((n - Vec3::new(-0.2, 1.0, 0.1).normalize()).norm() < 1e-12);
        assert_eq!(t.ground_below(2.1, 0.7).0, 0.0, "outside the grid");
    }

    #[test]
    fn a_rotated_box_pushes_along_its_own_face_normal() {
        let yaw = 30f64.to_radians();
        let t = Terrain {
            rotated_boxes: vec![RotatedBox {
                centre_m: Vec3::new(0.0, 0.1, 0.0),
                half_extents_m: Vec3::new(0.5, 0.1, 0.3),
                yaw_rad: yaw,
            }],
            ..Terrain::default()
        };
        // The box's own +x face normal in the world is Ry(yaw)·x = (cos, 0, −sin).
        let nx = Vec3::new(yaw.cos(), 0.0, -yaw.sin());
        let c = Vec3::new(0.0, 0.1, 0.0) + nx * (0.5 + 0.04 - 0.002);
        let p = ContactParameters::default();
        let mut anchors = [Anchor::default(); 2];
        let f = foot_contact(&t, &p, &c, &Vec3::zeros(), 0.04, &mut anchors);
        assert_eq!(f.main_surface, Some(Surface::BoxSide(0)));
        assert!((f.force_n - nx * 800.0).norm() < 1e-6, "{:?}", f.force_n);
        // Its top is walkable at 0.2 m inside the turned footprint only.
        let inside = Vec3::new(0.0, 0.0, 0.0) + nx * 0.45;
        assert_eq!(t.height_below(inside.x, inside.z), 0.2);
        let outside = Vec3::new(0.0, 0.0, 0.0) + nx * 0.55;
        assert_eq!(t.height_below(outside.x, outside.z), 0.0);
        assert!((t.clearance(&(c + nx * 0.01), 0.04) - 0.008).abs() < 1e-12);
    }

    #[test]
    fn a_friction_region_sets_the_coulomb_limit_inside_it() {
        let t = Terrain {
            friction_regions: vec![FrictionRegion {
                min_xz_m: [0.0, -1.0],
                max_xz_m: [1.0, 1.0],
                friction_coefficient: 0.3,
            }],
            ..Terrain::default()
        };
        let p = ContactParameters::default();
        for (x, mu) in [(0.5, 0.3), (-0.5, 0.8)] {
            let mut a = [Anchor::default(); 1];
            let c0 = Vec3::new(x, 0.04 - 0.001, 0.0);
            foot_contact(&t, &p, &c0, &Vec3::zeros(), 0.04, &mut a);
            let f = foot_contact(
                &t,
                &p,
                &(c0 + Vec3::x() * 0.01),
                &Vec3::zeros(),
                0.04,
                &mut a,
            );
            assert!(f.sliding);
            assert!(
                (f.force_n.x + mu * 400.0).abs() < 1e-9,
                "{x}: {:?}",
                f.force_n
            );
        }
    }
}
