//! Serves 18 emulated Octopus III drives (follower plants) on a network
//! interface, e.g. one end of a veth pair:
//!
//! ```text
//! ip link add ecat0 type veth peer name ecat1 && ip link set ecat0 up && ip link set ecat1 up
//! cargo run -p octopus-ecat-emu --example serve -- ecat1
//! ```
//! then point the EtherCAT backend at `ecat0`.

use octopus_ecat_emu::net::SegmentServer;
use octopus_ecat_emu::{FollowerPlant, Segment};
use octopus_robot::RobotDescription;
use std::sync::{Arc, Mutex};

fn main() {
    let Some(interface) = std::env::args().nth(1) else {
        eprintln!("usage: serve INTERFACE");
        std::process::exit(2);
    };
    let desc = RobotDescription::octopus3();
    let plant = FollowerPlant::new(&desc, 0.8, 0.02);
    let segment = Arc::new(Mutex::new(Segment::for_robot(&desc, Box::new(plant))));
    let _server = match SegmentServer::start(&interface, segment.clone()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{interface}: {e}");
            std::process::exit(1);
        }
    };
    eprintln!("serving 18 emulated drives on {interface}; Ctrl-C to stop");
    loop {
        std::thread::sleep(std::time::Duration::from_secs(5));
        let s = segment.lock().map(|s| s.stats()).unwrap_or_default();
        eprintln!(
            "{} frames, {} cycles, {} rejected",
            s.frames, s.cycles, s.rejected
        );
    }
}
