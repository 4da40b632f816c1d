//! The EtherCAT drive bus backend on ethercrab: 18 CiA 402 servo drives in
//! cyclic synchronous position mode at 1 kHz, with our own fault-tolerant
//! transport loop over an AF_PACKET raw socket (or an in-process emulated
//! segment from `octopus-ecat-emu`).
#![deny(missing_docs)]

mod backend;
pub mod config;
pub mod dc;
mod error;
mod executor;
mod handoff;
mod image;
pub mod links;
pub mod transport;

pub use backend::{BusState, CycleStats, EthercatBus, MAX_PDI, MAX_SUBDEVICES};
pub use config::{
    CurrentSource, DriveModel, DriveProfile, DriveSlot, EthercatConfig, PdoEntry, SyncPolicy,
};
pub use dc::{DcCycle, DcPhaseLock};
pub use error::EthercatError;
pub use image::ImageLayout;
pub use links::{EmulatedLink, LinkFaults, ManualClock, RawSocketLink};
pub use transport::{Link, Transport, TransportCounts};
