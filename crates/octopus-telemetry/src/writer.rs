//! Writing cycle records into an MCAP file (off the real-time thread).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use prost::Message;

use crate::record::CycleRecord;
use crate::schema::{CYCLE_MESSAGE, CycleMsg, EVENT_MESSAGE, EventMsg, file_descriptor_set};

/// Topic of the per-cycle messages.
pub const CYCLE_TOPIC: &str = "/octopus/cycle";
/// Topic of the event messages.
pub const EVENT_TOPIC: &str = "/octopus/events";

/// Why the log could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Creating or writing the file failed.
    #[error("{file}: {source}")]
    Io {
        /// The log file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{file}: MCAP: {source}")]
    Mcap {
        /// The log file.
        file: PathBuf,
        /// The MCAP error.
        source: mcap::McapError,
    },
}

/// An open MCAP log with the octopus channels.
pub struct LogWriter {
    file: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    cycle_channel: u16,
    event_channel: u16,
    cycle_seq: u32,
    event_seq: u32,
    buf: Vec<u8>,
    msg: CycleMsg,
    written: u64,
}

impl LogWriter {
    /// Creates `path` (zstd-compressed chunks) and writes the schema, the
    /// channels and `metadata` (robot, scenario, start time …).
    pub fn create(path: &Path, metadata: &BTreeMap<String, String>) -> Result<Self, WriteError> {
        let file = path.to_path_buf();
        let io = |source| WriteError::Io {
            file: file.clone(),
            source,
        };
        let f = File::create(path).map_err(io)?;
        let mc = |source| WriteError::Mcap {
            file: path.to_path_buf(),
            source,
        };
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(1 << 20))
            .profile("");
        let mut mcap = opts.create(BufWriter::new(f)).map_err(mc)?;
        let schema_data = file_descriptor_set();
        let cycle_schema = mcap
            .add_schema(CYCLE_MESSAGE, "protobuf", &schema_data)
            .map_err(mc)?;
        let event_schema = mcap
            .add_schema(EVENT_MESSAGE, "protobuf", &schema_data)
            .map_err(mc)?;
        let none = BTreeMap::new();
        let cycle_channel = mcap
            .add_channel(cycle_schema, CYCLE_TOPIC, "protobuf", &none)
            .map_err(mc)?;
        let event_channel = mcap
            .add_channel(event_schema, EVENT_TOPIC, "protobuf", &none)
            .map_err(mc)?;
        mcap.write_metadata(&Metadata {
            name: "octopus".to_string(),
            metadata: metadata.clone(),
        })
        .map_err(mc)?;
        Ok(LogWriter {
            file,
            mcap,
            cycle_channel,
            event_channel,
            cycle_seq: 0,
            event_seq: 0,
            buf: Vec::with_capacity(4096),
            msg: CycleMsg::default(),
            written: 0,
        })
    }

    /// Appends one cycle and its events.
    pub fn write(&mut self, r: &CycleRecord) -> Result<(), WriteError> {
        fill(&mut self.msg, r);
        self.buf.clear();
        self.msg
            .encode(&mut self.buf)
            .expect("a Vec grows to fit any message");
        let log_time = (r.time_s * 1e9).round().max(0.0) as u64;
        let header = MessageHeader {
            channel_id: self.cycle_channel,
            sequence: self.cycle_seq,
            log_time,
            publish_time: log_time,
        };
        self.cycle_seq = self.cycle_seq.wrapping_add(1);
        let file = &self.file;
        let mc = |source| WriteError::Mcap {
            file: file.clone(),
            source,
        };
        self.mcap
            .write_to_known_channel(&header, &self.buf)
            .map_err(mc)?;
        for e in r.events() {
            let ev = EventMsg {
                cycle: r.cycle,
                time_s: r.time_s,
                leg: e.leg as u32,
                kind: e.kind.to_string(),
                value: e.value,
            };
            self.buf.clear();
            ev.encode(&mut self.buf)
                .expect("a Vec grows to fit any message");
            let header = MessageHeader {
                channel_id: self.event_channel,
                sequence: self.event_seq,
                log_time,
                publish_time: log_time,
            };
            self.event_seq = self.event_seq.wrapping_add(1);
            self.mcap
                .write_to_known_channel(&header, &self.buf)
                .map_err(mc)?;
        }
        self.written += 1;
        Ok(())
    }

    /// Cycles written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Average encoded bytes per cycle message so far (before compression).
    pub fn last_message_bytes(&self) -> usize {
        self.msg.encoded_len()
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), WriteError> {
        let file = self.file.clone();
        self.mcap
            .finish()
            .map_err(|source| WriteError::Mcap { file, source })?;
        Ok(())
    }
}

fn put<const N: usize>(dst: &mut Vec<f64>, src: &[f64; N]) {
    dst.clear();
    dst.extend_from_slice(src);
}

fn put_axis(dst: &mut Vec<f64>, src: &[[f64; 3]; 6], axis: usize) {
    dst.clear();
    dst.extend(src.iter().map(|v| v[axis]));
}

fn put_u<T: Copy + Into<u32>>(dst: &mut Vec<u32>, src: &[T]) {
    dst.clear();
    dst.extend(src.iter().map(|&v| v.into()));
}

/// Copies a record into the protobuf message, reusing its vectors.
fn fill(m: &mut CycleMsg, r: &CycleRecord) {
    m.cycle = r.cycle;
    m.time_s = r.time_s;
    put(&mut m.target_position_m, &r.target_position_m);
    put(&mut m.position_m, &r.position_m);
    put(&mut m.velocity_m_s, &r.velocity_m_s);
    put(&mut m.current_a, &r.current_a);
    put_u(&mut m.status_word, &r.status_word);
    put_axis(&mut m.foot_x_m, &r.foot_position_m, 0);
    put_axis(&mut m.foot_y_m, &r.foot_position_m, 1);
    put_axis(&mut m.foot_z_m, &r.foot_position_m, 2);
    put_axis(&mut m.target_x_m, &r.foot_target_m, 0);
    put_axis(&mut m.target_y_m, &r.foot_target_m, 1);
    put_axis(&mut m.target_z_m, &r.foot_target_m, 2);
    put_axis(&mut m.force_x_n, &r.foot_force_n, 0);
    put_axis(&mut m.force_y_n, &r.foot_force_n, 1);
    put_axis(&mut m.force_z_n, &r.foot_force_n, 2);
    put_u(&mut m.contact, &r.contact);
    put_u(&mut m.leg_phase, &r.leg_phase);
    m.wake_latency_us = r.wake_latency_us;
    m.compute_us = r.compute_us;
    m.overruns = r.overruns;
    m.mode = r.mode as u32;
    m.fault = r.fault as u32;
    m.dropped = r.dropped;
    m.events_lost = r.events_lost as u32;
    put(&mut m.est_rpy_rad, &r.attitude.rpy_rad);
    put(&mut m.est_terrain_rp_rad, &r.attitude.terrain_rp_rad);
    m.est_height_m = r.attitude.height_above_support_m;
    m.est_stance_mask = r.attitude.stance_mask as u32;
    m.est_attitude_flags = r.attitude.flags as u32;
    match &r.truth {
        Some(t) => {
            m.has_truth = true;
            put_axis(&mut m.true_force_x_n, &t.foot_force_n, 0);
            put_axis(&mut m.true_force_y_n, &t.foot_force_n, 1);
            put_axis(&mut m.true_force_z_n, &t.foot_force_n, 2);
            put_u(&mut m.true_contact, &t.contact);
            put(&mut m.body_position_m, &t.body_position_m);
            put(&mut m.body_rpy_rad, &t.body_rpy_rad);
            put_axis(&mut m.true_foot_x_m, &t.foot_position_world_m, 0);
            put_axis(&mut m.true_foot_y_m, &t.foot_position_world_m, 1);
            put_axis(&mut m.true_foot_z_m, &t.foot_position_world_m, 2);
        }
        None => {
            m.has_truth = false;
            for v in [
                &mut m.true_force_x_n,
                &mut m.true_force_y_n,
                &mut m.true_force_z_n,
                &mut m.body_position_m,
                &mut m.body_rpy_rad,
                &mut m.true_foot_x_m,
                &mut m.true_foot_y_m,
                &mut m.true_foot_z_m,
            ] {
                v.clear();
            }
            m.true_contact.clear();
        }
    }
}
