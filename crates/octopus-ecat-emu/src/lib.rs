//! An emulated EtherCAT segment: a line of SubDevices that answer real
//! EtherCAT frames (EtherType 0x88A4) the way ethercrab expects, each a
//! CiA 402 drive in cyclic synchronous position mode whose motor is a
//! pluggable plant (any [`octopus_bus::DriveBus`], SI units).
//!
//! It is a "virtual robot bus": tests connect the EtherCAT backend to it
//! in-process or over a veth pair ([`net::SegmentServer`]).
#![deny(missing_docs)]

pub mod al;
pub mod coe;
pub mod drive;
pub mod esc;
pub mod layout;
pub mod net;
pub mod od;
pub mod plant;
pub mod segment;
pub mod sii;
pub mod veth;

pub use drive::{CurrentActual, DriveConfig, DriveQuirks};
pub use plant::{FaultSwitch, FollowerPlant};
pub use segment::{Segment, SegmentStats};
pub use sii::Identity;
pub use veth::{VethError, VethPair};
