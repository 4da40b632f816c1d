//! Per-cycle bus time (send to receive) for 18 emulated drives over a veth
//! pair: our transport loop versus ethercrab's bundled `tx_rx_task`, same
//! run, same start-up, same exchange code. Each uses its own veth pair and
//! emulated segment (served by a thread on the peer end). Needs root.

use octopus_bus::cia402::ControlWord;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_ecat_emu::net::SegmentServer;
use octopus_ecat_emu::{FollowerPlant, Segment, VethPair};
use octopus_ethercat::{EthercatBus, EthercatConfig};
use octopus_robot::RobotDescription;
use std::sync::{Arc, Mutex};

fn main() {
    divan::main();
}

type Opener = fn(
    EthercatConfig,
    &RobotDescription,
    &str,
) -> Result<EthercatBus, octopus_ethercat::EthercatError>;

fn bench_transport(bencher: divan::Bencher, tag: &str, open: Opener) {
    let veth = match VethPair::create(&format!("ob{tag}")) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("SKIPPED: cannot create a veth pair: {e}");
            return;
        }
    };
    let desc = RobotDescription::octopus3();
    let plant = FollowerPlant::new(&desc, 0.8, 0.02);
    let segment = Arc::new(Mutex::new(Segment::for_robot(&desc, Box::new(plant))));
    let _server = SegmentServer::start(&veth.sub, segment).expect("serve");
    let config = EthercatConfig {
        pdu_timeout_us: 50_000,
        startup_pdu_timeout_us: 100_000,
        mailbox_timeout_ms: 1_000,
        dc_static_sync_iterations: 100,
        ..EthercatConfig::default()
    };
    // The benchmark thread stays at normal priority: with SCHED_FIFO on it
    // both transports measured ~100 µs slower here (see the report).
    let mut bus = match open(config, &desc, &veth.main) {
        Ok(b) => b,
        Err(e) => panic!("start-up over {}: {e}", veth.main),
    };
    let mut fb = BusFeedback::default();
    let cmds: [DriveCommand; AXIS_COUNT] = std::array::from_fn(|_| DriveCommand {
        target_position_m: 0.8,
        control_word: ControlWord::DISABLE_VOLTAGE,
        mode: OperationMode::CyclicSyncPosition,
    });
    bencher.bench_local(|| bus.exchange(&cmds, &mut fb));
}

/// Our AF_PACKET transport loop.
#[divan::bench(sample_count = 200, sample_size = 10)]
fn own_transport(bencher: divan::Bencher) {
    bench_transport(bencher, "o", EthercatBus::open);
}

/// ethercrab's bundled `tx_rx_task` (baseline; needs the `ethercrab-task`
/// feature).
#[cfg(feature = "ethercrab-task")]
#[divan::bench(sample_count = 200, sample_size = 10)]
fn ethercrab_tx_rx_task(bencher: divan::Bencher) {
    bench_transport(bencher, "e", EthercatBus::open_with_ethercrab_task);
}
