//! The file's shape, exactly as serde reads it: unknown keys are rejected.

use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDescription {
    pub name: String,
    pub tripods: Vec<Vec<i64>>,
    pub drive: RawDrive,
    pub mass: RawMass,
    pub legs: Vec<RawLeg>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDrive {
    pub counts_per_m: f64,
    pub encoder_counts_per_rev: f64,
    pub screw_lead_m: f64,
    pub gear_ratio: f64,
    pub screw_efficiency: f64,
    pub torque_constant_nm_per_a: f64,
    pub rated_current_a: f64,
    pub peak_current_a: f64,
    pub max_speed_m_s: f64,
    pub coulomb_friction_n: f64,
    pub viscous_friction_n_s_per_m: f64,
    pub reflected_inertia_kg: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMass {
    pub body_mass_kg: f64,
    pub body_com_m: [f64; 3],
    pub body_inertia_kg_m2: [f64; 3],
    pub thigh_mass_kg: f64,
    pub thigh_com_t_m: [f64; 3],
    pub thigh_inertia_kg_m2: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLeg {
    pub number: i64,
    pub name: String,
    pub side: RawSide,
    pub origin_m: [f64; 3],
    pub rotation: RawRotation,
    pub u1_m: [f64; 3],
    pub u2_m: [f64; 3],
    pub u3_m: [f64; 3],
    pub s2_m: [f64; 3],
    pub s3_m: [f64; 3],
    pub foot_m: [f64; 3],
    pub foot_radius_m: f64,
    pub stroke_l1_m: [f64; 2],
    pub stroke_l2_m: [f64; 2],
    pub stroke_l3_m: [f64; 2],
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum RawSide {
    Left,
    Right,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawRotation {
    pub ry_deg: Option<f64>,
    pub rz_deg: Option<f64>,
    pub matrix: Option<[[f64; 3]; 3]>,
}
