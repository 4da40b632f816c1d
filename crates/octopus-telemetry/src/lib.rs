//! Telemetry of every control cycle.
//!
//! The real-time loop fills a fixed-size [`CycleRecord`] (no heap data) and
//! pushes it into a preallocated wait-free ring ([`channel`]); a writer thread
//! drains the ring into an MCAP file whose protobuf schema is embedded, so
//! Foxglove, PlotJuggler and Rerun open it without extra files. Dropped
//! records are counted and logged in every later record, never silent.
#![deny(missing_docs)]

mod reader;
mod record;
mod ring;
mod schema;
mod writer;

pub use reader::{LogContents, LogItem, LogReader, ReadError, read_log};
pub use record::{AXES, AttitudeRecord, CycleRecord, EventRecord, LEGS, MAX_EVENTS, TruthRecord};
pub use ring::{TelemetryConsumer, TelemetryProducer, channel};
pub use schema::{CycleMsg, EventMsg, file_descriptor_set};
pub use writer::{CYCLE_TOPIC, EVENT_TOPIC, LogWriter, WriteError};
