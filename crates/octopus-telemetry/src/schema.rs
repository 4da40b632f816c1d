//! The protobuf messages written to the log and their self-describing schema.
//!
//! The messages are encoded with prost; the schema (a `FileDescriptorSet`)
//! is built here from the same field table and embedded in the MCAP file, so
//! viewers decode the log without a `.proto` file.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

/// Protobuf package of the schema.
pub const PACKAGE: &str = "octopus";
/// Full name of the per-cycle message.
pub const CYCLE_MESSAGE: &str = "octopus.Cycle";
/// Full name of the event message.
pub const EVENT_MESSAGE: &str = "octopus.Event";

/// One control cycle (see [`crate::CycleRecord`] for meanings and units).
#[derive(Clone, PartialEq, Message)]
pub struct CycleMsg {
    /// Cycle number (contiguous from 0).
    #[prost(uint64, tag = "1")]
    pub cycle: u64,
    /// Control time since start (s).
    #[prost(double, tag = "2")]
    pub time_s: f64,
    /// Target actuator lengths, 18 axes (m).
    #[prost(double, repeated, tag = "3")]
    pub target_position_m: Vec<f64>,
    /// Actual actuator lengths (m).
    #[prost(double, repeated, tag = "4")]
    pub position_m: Vec<f64>,
    /// Actual actuator velocities (m/s).
    #[prost(double, repeated, tag = "5")]
    pub velocity_m_s: Vec<f64>,
    /// Motor currents (A).
    #[prost(double, repeated, tag = "6")]
    pub current_a: Vec<f64>,
    /// CiA 402 status words.
    #[prost(uint32, repeated, tag = "7")]
    pub status_word: Vec<u32>,
    /// Measured feet x, body frame, legs 1-6 (m).
    #[prost(double, repeated, tag = "8")]
    pub foot_x_m: Vec<f64>,
    /// Measured feet y, body frame (m).
    #[prost(double, repeated, tag = "9")]
    pub foot_y_m: Vec<f64>,
    /// Measured feet z, body frame (m).
    #[prost(double, repeated, tag = "10")]
    pub foot_z_m: Vec<f64>,
    /// Gait foot targets x, body frame (m).
    #[prost(double, repeated, tag = "11")]
    pub target_x_m: Vec<f64>,
    /// Gait foot targets y (m).
    #[prost(double, repeated, tag = "12")]
    pub target_y_m: Vec<f64>,
    /// Gait foot targets z (m).
    #[prost(double, repeated, tag = "13")]
    pub target_z_m: Vec<f64>,
    /// Estimated force on each foot x, body frame (N).
    #[prost(double, repeated, tag = "14")]
    pub force_x_n: Vec<f64>,
    /// Estimated force y (N).
    #[prost(double, repeated, tag = "15")]
    pub force_y_n: Vec<f64>,
    /// Estimated force z (N).
    #[prost(double, repeated, tag = "16")]
    pub force_z_n: Vec<f64>,
    /// Detector state per leg: bit 0 touchdown, bit 1 obstacle.
    #[prost(uint32, repeated, tag = "17")]
    pub contact: Vec<u32>,
    /// Gait phase code per leg.
    #[prost(uint32, repeated, tag = "18")]
    pub leg_phase: Vec<u32>,
    /// Loop wake-up latency (µs).
    #[prost(float, tag = "19")]
    pub wake_latency_us: f32,
    /// Cycle compute time (µs).
    #[prost(float, tag = "20")]
    pub compute_us: f32,
    /// Overruns since start.
    #[prost(uint32, tag = "21")]
    pub overruns: u32,
    /// Daemon mode code.
    #[prost(uint32, tag = "22")]
    pub mode: u32,
    /// Active fault code (0 none).
    #[prost(uint32, tag = "23")]
    pub fault: u32,
    /// Whether the truth fields are filled (simulation).
    #[prost(bool, tag = "24")]
    pub has_truth: bool,
    /// True force on each foot x, body frame (N).
    #[prost(double, repeated, tag = "25")]
    pub true_force_x_n: Vec<f64>,
    /// True force y (N).
    #[prost(double, repeated, tag = "26")]
    pub true_force_y_n: Vec<f64>,
    /// True force z (N).
    #[prost(double, repeated, tag = "27")]
    pub true_force_z_n: Vec<f64>,
    /// True contact: 0 none, 1 ground, 2 box top, 3 box side.
    #[prost(uint32, repeated, tag = "28")]
    pub true_contact: Vec<u32>,
    /// True body origin in the world (m).
    #[prost(double, repeated, tag = "29")]
    pub body_position_m: Vec<f64>,
    /// True body roll, pitch, yaw (rad).
    #[prost(double, repeated, tag = "30")]
    pub body_rpy_rad: Vec<f64>,
    /// True feet x in the world (m).
    #[prost(double, repeated, tag = "31")]
    pub true_foot_x_m: Vec<f64>,
    /// True feet y in the world (m).
    #[prost(double, repeated, tag = "32")]
    pub true_foot_y_m: Vec<f64>,
    /// True feet z in the world (m).
    #[prost(double, repeated, tag = "33")]
    pub true_foot_z_m: Vec<f64>,
    /// Records dropped before this one (ring full).
    #[prost(uint64, tag = "34")]
    pub dropped: u64,
    /// Events that did not fit this cycle.
    #[prost(uint32, tag = "35")]
    pub events_lost: u32,
    /// Estimated body roll, pitch, yaw (rad), same convention as
    /// `body_rpy_rad`. (Tags 60-64: the attitude estimate, issue 14.)
    #[prost(double, repeated, tag = "60")]
    pub est_rpy_rad: Vec<f64>,
    /// Estimated terrain roll and pitch under the robot (rad).
    #[prost(double, repeated, tag = "61")]
    pub est_terrain_rp_rad: Vec<f64>,
    /// Estimated body height above the stance feet's plane (m).
    #[prost(double, tag = "62")]
    pub est_height_m: f64,
    /// Stance feet of the attitude estimate (bit i = leg i + 1).
    #[prost(uint32, tag = "63")]
    pub est_stance_mask: u32,
    /// Bit 0: force sum corrected; bit 1: support plane valid.
    #[prost(uint32, tag = "64")]
    pub est_attitude_flags: u32,
}

/// One event.
#[derive(Clone, PartialEq, Message)]
pub struct EventMsg {
    /// Cycle number (contiguous from 0).
    #[prost(uint64, tag = "1")]
    pub cycle: u64,
    /// Control time since start (s).
    #[prost(double, tag = "2")]
    pub time_s: f64,
    /// Leg number 1-6, 0 for robot-wide.
    #[prost(uint32, tag = "3")]
    pub leg: u32,
    /// Event kind, e.g. touchdown.
    #[prost(string, tag = "4")]
    pub kind: String,
    /// Number that goes with the event.
    #[prost(double, tag = "5")]
    pub value: f64,
}

/// (name, tag, type, repeated) of every field of [`CycleMsg`], in tag order.
pub(crate) const CYCLE_FIELDS: &[(&str, i32, Type, bool)] = &[
    ("cycle", 1, Type::Uint64, false),
    ("time_s", 2, Type::Double, false),
    ("target_position_m", 3, Type::Double, true),
    ("position_m", 4, Type::Double, true),
    ("velocity_m_s", 5, Type::Double, true),
    ("current_a", 6, Type::Double, true),
    ("status_word", 7, Type::Uint32, true),
    ("foot_x_m", 8, Type::Double, true),
    ("foot_y_m", 9, Type::Double, true),
    ("foot_z_m", 10, Type::Double, true),
    ("target_x_m", 11, Type::Double, true),
    ("target_y_m", 12, Type::Double, true),
    ("target_z_m", 13, Type::Double, true),
    ("force_x_n", 14, Type::Double, true),
    ("force_y_n", 15, Type::Double, true),
    ("force_z_n", 16, Type::Double, true),
    ("contact", 17, Type::Uint32, true),
    ("leg_phase", 18, Type::Uint32, true),
    ("wake_latency_us", 19, Type::Float, false),
    ("compute_us", 20, Type::Float, false),
    ("overruns", 21, Type::Uint32, false),
    ("mode", 22, Type::Uint32, false),
    ("fault", 23, Type::Uint32, false),
    ("has_truth", 24, Type::Bool, false),
    ("true_force_x_n", 25, Type::Double, true),
    ("true_force_y_n", 26, Type::Double, true),
    ("true_force_z_n", 27, Type::Double, true),
    ("true_contact", 28, Type::Uint32, true),
    ("body_position_m", 29, Type::Double, true),
    ("body_rpy_rad", 30, Type::Double, true),
    ("true_foot_x_m", 31, Type::Double, true),
    ("true_foot_y_m", 32, Type::Double, true),
    ("true_foot_z_m", 33, Type::Double, true),
    ("dropped", 34, Type::Uint64, false),
    ("events_lost", 35, Type::Uint32, false),
    ("est_rpy_rad", 60, Type::Double, true),
    ("est_terrain_rp_rad", 61, Type::Double, true),
    ("est_height_m", 62, Type::Double, false),
    ("est_stance_mask", 63, Type::Uint32, false),
    ("est_attitude_flags", 64, Type::Uint32, false),
];

/// (name, tag, type, repeated) of every field of [`EventMsg`].
pub(crate) const EVENT_FIELDS: &[(&str, i32, Type, bool)] = &[
    ("cycle", 1, Type::Uint64, false),
    ("time_s", 2, Type::Double, false),
    ("leg", 3, Type::Uint32, false),
    ("kind", 4, Type::String, false),
    ("value", 5, Type::Double, false),
];

fn message(name: &str, fields: &[(&str, i32, Type, bool)]) -> DescriptorProto {
    DescriptorProto {
        name: Some(name.to_string()),
        field: fields
            .iter()
            .map(|&(n, tag, ty, repeated)| FieldDescriptorProto {
                name: Some(n.to_string()),
                number: Some(tag),
                label: Some(if repeated {
                    Label::Repeated
                } else {
                    Label::Optional
                } as i32),
                r#type: Some(ty as i32),
                json_name: Some(n.to_string()),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    }
}

/// The serialized `FileDescriptorSet` with both messages (proto3, packed repeated).
pub fn file_descriptor_set() -> Vec<u8> {
    let file = FileDescriptorProto {
        name: Some("octopus/telemetry.proto".to_string()),
        package: Some(PACKAGE.to_string()),
        message_type: vec![
            message("Cycle", CYCLE_FIELDS),
            message("Event", EVENT_FIELDS),
        ],
        syntax: Some("proto3".to_string()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A minimal wire-format walker: tag → (wire type, raw values). Written
    /// from the protobuf encoding spec, independent of prost's decoder.
    fn walk(mut buf: &[u8]) -> BTreeMap<i32, (u8, Vec<Vec<u8>>)> {
        fn varint(buf: &mut &[u8]) -> u64 {
            let mut v = 0u64;
            let mut shift = 0;
            loop {
                let b = buf[0];
                *buf = &buf[1..];
                v |= ((b & 0x7f) as u64) << shift;
                if b & 0x80 == 0 {
                    return v;
                }
                shift += 7;
            }
        }
        let mut out: BTreeMap<i32, (u8, Vec<Vec<u8>>)> = BTreeMap::new();
        while !buf.is_empty() {
            let key = varint(&mut buf);
            let (tag, wt) = ((key >> 3) as i32, (key & 7) as u8);
            let raw = match wt {
                0 => {
                    let start = buf;
                    varint(&mut buf);
                    start[..start.len() - buf.len()].to_vec()
                }
                1 => {
                    let v = buf[..8].to_vec();
                    buf = &buf[8..];
                    v
                }
                5 => {
                    let v = buf[..4].to_vec();
                    buf = &buf[4..];
                    v
                }
                2 => {
                    let n = varint(&mut buf) as usize;
                    let v = buf[..n].to_vec();
                    buf = &buf[n..];
                    v
                }
                other => panic!("unexpected wire type {other}"),
            };
            out.entry(tag).or_insert((wt, Vec::new())).1.push(raw);
        }
        out
    }

    #[test]
    fn every_encoded_field_matches_the_embedded_schema() {
        // Fill every field with a non-default value so each one is on the wire.
        let six = vec![1.5; 6];
        let m = CycleMsg {
            cycle: 7,
            time_s: 0.007,
            target_position_m: vec![0.8; 18],
            position_m: vec![0.8; 18],
            velocity_m_s: vec![0.01; 18],
            current_a: vec![1.0; 18],
            status_word: vec![0x237; 18],
            foot_x_m: six.clone(),
            foot_y_m: six.clone(),
            foot_z_m: six.clone(),
            target_x_m: six.clone(),
            target_y_m: six.clone(),
            target_z_m: six.clone(),
            force_x_n: six.clone(),
            force_y_n: six.clone(),
            force_z_n: six.clone(),
            contact: vec![1; 6],
            leg_phase: vec![2; 6],
            wake_latency_us: 3.0,
            compute_us: 4.0,
            overruns: 1,
            mode: 2,
            fault: 3,
            has_truth: true,
            true_force_x_n: six.clone(),
            true_force_y_n: six.clone(),
            true_force_z_n: six.clone(),
            true_contact: vec![1; 6],
            body_position_m: vec![0.0, 0.9, 0.0],
            body_rpy_rad: vec![0.01, 0.0, 0.0],
            true_foot_x_m: six.clone(),
            true_foot_y_m: six.clone(),
            true_foot_z_m: six,
            dropped: 5,
            events_lost: 1,
            est_rpy_rad: vec![0.01, 0.02, 0.03],
            est_terrain_rp_rad: vec![0.1, 0.2],
            est_height_m: 0.85,
            est_stance_mask: 63,
            est_attitude_flags: 3,
        };
        let wire = walk(&m.encode_to_vec());
        let set = FileDescriptorSet::decode(file_descriptor_set().as_slice()).unwrap();
        let cycle = &set.file[0].message_type[0];
        assert_eq!(
            cycle.field.len(),
            wire.len(),
            "every schema field is on the wire"
        );
        for f in &cycle.field {
            let (wt, vals) = &wire[&f.number()];
            let expected_wt = match (f.label(), f.r#type()) {
                (Label::Repeated, _) => 2, // proto3 packs repeated scalars
                (_, Type::Double | Type::Fixed64) => 1,
                (_, Type::Float) => 5,
                (_, Type::String) => 2,
                _ => 0,
            };
            assert_eq!(*wt, expected_wt, "field {}", f.name());
            assert_eq!(vals.len(), 1, "field {} appears once", f.name());
        }
        // A double field decodes to its value through the schema's type.
        let t = &wire[&2].1[0];
        assert_eq!(f64::from_le_bytes(t[..8].try_into().unwrap()), 0.007);
        // The packed position array holds 18 doubles.
        assert_eq!(wire[&4].1[0].len(), 18 * 8);
    }
}
