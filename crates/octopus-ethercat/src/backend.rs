//! The EtherCAT drive bus: start-up (drive map and identity check, PDO
//! mapping by SDO in PRE-OP, DC SYNC0, SAFE-OP, OP), the 1 kHz cyclic
//! exchange with working-counter and AL-state checks and per-cycle DC
//! drift compensation, the bad-cycle budget, AL error acknowledge and
//! re-initialisation after link loss.

use crate::config::{EthercatConfig, PdoEntry};
use crate::dc::{DcCycle, DcPhaseLock};
use crate::error::EthercatError;
use crate::executor::block_on;
use crate::image::ImageLayout;
use crate::links::{EmulatedLink, LinkFaults, RawSocketLink};
use crate::transport::{Link, Transport, TransportCounts};
use ethercrab::subdevice_group::{DcConfiguration, HasDc, NoDc, Op, PreOp};
use ethercrab::{
    DcSync, MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, SubDeviceGroup,
    SubDeviceState, Timeouts,
};
use octopus_bus::cia402::{Cia402State, ControlWord, Enabler};
use octopus_bus::{
    AXIS_COUNT, AxisId, BusError, BusFeedback, DriveBus, DriveCommand, OperationMode,
};
use octopus_ecat_emu::Segment;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The MainDevice's notion of time for DC set-up (ns): CLOCK_MONOTONIC, as
/// ethercrab's own `std::ethercat_now` on Unix (which needs its `std`
/// feature), so DC system time counts with the host's monotonic clock.
fn ethercat_now() -> u64 {
    octopus_rt::monotonic_ns()
}

/// Most SubDevices a segment may have (18 drives plus room to detect extras).
pub const MAX_SUBDEVICES: usize = 32;
/// Process image capacity (bytes).
pub const MAX_PDI: usize = 1024;
const MAX_FRAMES: usize = 16;
const OP_STATE: u16 = 0x08;
const MAX_PDU_DATA: usize = PduStorage::element_size(1100);

type Storage = PduStorage<MAX_FRAMES, MAX_PDU_DATA>;
type Group<S, DC> = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, ethercrab::DefaultLock, S, DC>;

enum RunningGroup {
    Dc(Group<Op, HasDc>),
    NoDc(Group<Op, NoDc>),
}

macro_rules! with_group {
    ($g:expr, $name:ident => $body:expr) => {
        match $g {
            RunningGroup::Dc($name) => $body,
            RunningGroup::NoDc($name) => $body,
        }
    };
}

/// The reply of one cyclic exchange, with or without the DC time.
enum Response {
    Plain(ethercrab::TxRxResponse<MAX_SUBDEVICES>),
    Dc(ethercrab::TxRxResponse<MAX_SUBDEVICES, ethercrab::subdevice_group::CycleInfo>),
}

impl Response {
    fn working_counter(&self) -> u16 {
        match self {
            Response::Plain(r) => r.working_counter,
            Response::Dc(r) => r.working_counter,
        }
    }

    fn states(&self) -> &[SubDeviceState] {
        match self {
            Response::Plain(r) => &r.subdevice_states,
            Response::Dc(r) => &r.subdevice_states,
        }
    }

    fn all_op(&self) -> bool {
        match self {
            Response::Plain(r) => r.all_op(),
            Response::Dc(r) => r.all_op(),
        }
    }

    /// The reference clock's system time when the frame passed it (ns).
    fn dc_system_time_ns(&self) -> Option<u64> {
        match self {
            Response::Plain(_) => None,
            Response::Dc(r) => Some(r.extra.dc_system_time),
        }
    }
}

/// Which loop moves the frames.
enum TransportKind {
    /// Ours (survives link faults).
    Own(Transport),
    /// ethercrab's bundled `tx_rx_task`, for comparison benchmarks only: it
    /// ends for good on a send error or a late reply (ethercrab issue 293).
    #[cfg(feature = "ethercrab-task")]
    Ethercrab(std::thread::JoinHandle<()>),
}

impl TransportKind {
    fn stats(&self) -> TransportCounts {
        match self {
            TransportKind::Own(t) => t.stats(),
            #[cfg(feature = "ethercrab-task")]
            TransportKind::Ethercrab(_) => TransportCounts::default(),
        }
    }

    fn link_up(&self) -> bool {
        match self {
            TransportKind::Own(t) => t.link_up(),
            #[cfg(feature = "ethercrab-task")]
            TransportKind::Ethercrab(h) => !h.is_finished(),
        }
    }
}

/// Where the backend is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusState {
    /// Cyclic exchange running, every drive in OP.
    Running,
    /// A drive left OP (AL error); acknowledge and return to OP pending.
    DriveNotOperational,
    /// Frames are not getting through (link down, bad-cycle budget spent).
    LinkLost,
}

/// Counters of the cyclic exchange.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleStats {
    /// Exchanges done.
    pub cycles: u64,
    /// Cycles without a valid reply or with a wrong working counter.
    pub bad_cycles: u64,
    /// Bad cycles ridden through on the last feedback.
    pub ridden_through: u64,
    /// Longest run of consecutive bad cycles.
    pub longest_bad_run: u32,
    /// AL errors acknowledged.
    pub al_acknowledged: u64,
    /// Re-initialisations done.
    pub reinits: u64,
}

/// Pause between start-up attempts: four frame timeouts, 200 ms to 1 s.
fn startup_retry_pause(config: &EthercatConfig) -> Duration {
    Duration::from_micros(4 * config.pdu_timeout_us)
        .clamp(Duration::from_millis(200), Duration::from_secs(1))
}

/// Cycles after the bus declared [`BusState::LinkLost`] in which each
/// exchange first probes whether frames flow again (one frame, at most a
/// frame timeout). Longer outages fall back to one attempt per 200 ms, so
/// that a dead segment does not cost the loop a frame timeout every cycle.
pub const PROBE_CYCLES: u32 = 20;

/// The EtherCAT backend: a [`DriveBus`] over 18 CiA 402 drives in CSP.
///
/// Start-up ([`open`](Self::open), [`in_process`](Self::in_process)):
/// INIT → check every configured drive is at its bus position with the
/// expected vendor/product and nothing else is on the segment → PRE-OP →
/// SM watchdog, PDO assignment and mapping (0x1C12/0x1C13, 0x1600/0x1A00),
/// mode 0x6060 = CSP and (with DC) 0x1C32 sync mode by SDO → FMMUs from the
/// mapping → DC SYNC0 at the cycle → SAFE-OP → OP. Any failure stops
/// start-up with an [`EthercatError`] naming the drive.
///
/// Each [`exchange`](DriveBus::exchange) sends one frame (LRW of the
/// process image plus an AL status read of every drive; with DC drift
/// compensation first an FRMW of the reference clock's system time, see
/// [`crate::dc`]) and checks it. After start-up it allocates nothing and
/// takes no lock shared with other threads; its only system calls are
/// waking the transport thread and waiting for the reply (see
/// `executor.rs`). With DC, [`cycle_correction_ns`](DriveBus::cycle_correction_ns)
/// then tells the loop how to move its next wake-up.
/// Reactions:
///
/// | event | reaction |
/// |---|---|
/// | no reply in `pdu_timeout_us`, or wrong working counter, for at most `bad_cycle_budget` cycles in a row | ride through: `Ok` with the last feedback, counted in [`CycleStats::ridden_through`]; [`feedback_fresh`](DriveBus::feedback_fresh) is false |
/// | the same, one cycle more | `Err(Timeout / WorkingCounter / LinkDown)`; state [`BusState::LinkLost`]: the controller's safety reaction (its own bad-cycle budget) |
/// | in `LinkLost`, the next [`PROBE_CYCLES`] cycles | each sends one probe exchange first: if every drive kept OP the bus resumes at once (a burst of lost frames costs only its own cycles; the drives stay enabled), otherwise `Err` |
/// | a drive not in OP (AL error, e.g. SM watchdog 0x001B) | `Err(DriveBusState)` at once, naming the axis, AL state and code; state [`BusState::DriveNotOperational`] |
/// | late or malformed reply | refused by the transport (counted), frame treated as lost |
/// | link back / frames flowing again | with `auto_reinit` (default), every 200 ms (and at once when a probe got an answer): continue if all drives kept OP, else acknowledge AL errors and request OP, else re-initialise the segment; drives come back with their power stage off: call [`enable`](Self::enable) |
/// | CiA 402 fault in a drive | bus `Ok`; status word and 0x603F tell the controller; [`enable`](Self::enable) resets it once the cause is gone, else fails naming the drive stuck in "fault" |
///
/// SDO calls ([`sdo_read_u32`](Self::sdo_read_u32)) run between cycles and
/// pause the cyclic exchange while they run: use them in set-up and
/// diagnostics, not at 1 kHz.
pub struct EthercatBus {
    config: EthercatConfig,
    maindevice: &'static MainDevice<'static>,
    transport: TransportKind,
    group: Option<RunningGroup>,
    layout: ImageLayout,
    interface: Arc<str>,
    state: BusState,
    last_feedback: BusFeedback,
    consecutive_bad: u32,
    /// Probes left in the current link loss (see [`PROBE_CYCLES`]).
    probes_left: u32,
    stats: CycleStats,
    expected_wkc: u16,
    last_recovery: Option<Instant>,
    bad_axis: Option<AxisId>,
    /// DC drift compensation state (used with a DC group and
    /// `dc_drift_compensation`).
    phase_lock: DcPhaseLock,
    /// DC system time read by the last exchange, not yet used by
    /// [`cycle_correction_ns`](DriveBus::cycle_correction_ns) (ns).
    pending_dc_time_ns: Option<u64>,
}

impl std::fmt::Debug for EthercatBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EthercatBus")
            .field("interface", &self.interface)
            .field("state", &self.state)
            .field("stats", &self.stats)
            .finish()
    }
}

fn bus_err(during: &str) -> impl Fn(ethercrab::error::Error) -> EthercatError + '_ {
    move |e| EthercatError::Bus {
        during: during.to_string(),
        message: e.to_string(),
    }
}

impl EthercatBus {
    /// Opens network interface `interface` and brings the segment up.
    pub fn open(
        config: EthercatConfig,
        desc: &octopus_robot::RobotDescription,
        interface: &str,
    ) -> Result<Self, EthercatError> {
        let link = RawSocketLink::open(interface).map_err(|source| EthercatError::Interface {
            interface: interface.to_string(),
            source,
        })?;
        Self::start(config, desc, Box::new(link))
    }

    /// Like [`open`](Self::open) but with ethercrab's bundled
    /// `tx_rx_task` moving the frames: only to compare the two transports
    /// in benchmarks. It does not survive link faults, and it needs the
    /// `ethercrab-task` feature (ethercrab's `std`), with which ethercrab's
    /// timers are async-io's and the loop allocates.
    #[cfg(feature = "ethercrab-task")]
    pub fn open_with_ethercrab_task(
        config: EthercatConfig,
        desc: &octopus_robot::RobotDescription,
        interface: &str,
    ) -> Result<Self, EthercatError> {
        let iface = interface.to_string();
        let prio = config.transport_rt_priority;
        Self::start_with(config, desc, interface.to_string(), move |tx, rx| {
            let task = ethercrab::std::tx_rx_task(&iface, tx, rx).map_err(|source| {
                EthercatError::Interface {
                    interface: iface.clone(),
                    source,
                }
            })?;
            let h = std::thread::Builder::new()
                .name("ethercrab-tx-rx".into())
                .spawn(move || {
                    // Same priority as our loop, for a fair comparison.
                    if prio > 0 {
                        crate::transport::set_fifo_priority(prio);
                    }
                    let _ = async_io::block_on(task);
                })
                .map_err(|source| EthercatError::Interface {
                    interface: iface.clone(),
                    source,
                })?;
            Ok(TransportKind::Ethercrab(h))
        })
    }

    /// Connects to an emulated `segment` in this process (frames pass
    /// through ethercrab's PduTx/PduRx, no network). `faults` injects link
    /// faults.
    pub fn in_process(
        config: EthercatConfig,
        desc: &octopus_robot::RobotDescription,
        segment: Arc<Mutex<Segment>>,
        faults: Arc<LinkFaults>,
    ) -> Result<Self, EthercatError> {
        Self::start(config, desc, Box::new(EmulatedLink::new(segment, faults)))
    }

    /// Brings the segment on `link` up to OP with the configured mapping.
    ///
    /// ethercrab needs its frame storage for the whole program: each
    /// started backend leaks about 20 KiB for it.
    pub fn start(
        config: EthercatConfig,
        desc: &octopus_robot::RobotDescription,
        link: Box<dyn Link>,
    ) -> Result<Self, EthercatError> {
        let interface = link.name();
        let name = interface.clone();
        let prio = config.transport_rt_priority;
        Self::start_with(config, desc, interface, move |tx, rx| {
            Transport::spawn(tx, rx, link, prio)
                .map(TransportKind::Own)
                .map_err(|source| EthercatError::Interface {
                    interface: name,
                    source,
                })
        })
    }

    fn start_with(
        config: EthercatConfig,
        desc: &octopus_robot::RobotDescription,
        interface: String,
        spawn: impl FnOnce(
            ethercrab::PduTx<'static>,
            ethercrab::PduRx<'static>,
        ) -> Result<TransportKind, EthercatError>,
    ) -> Result<Self, EthercatError> {
        config.validate("ethercat configuration")?;
        let storage: &'static Storage = Box::leak(Box::new(Storage::new()));
        let (tx, rx, pdu_loop) = storage.try_split().map_err(|()| EthercatError::Bus {
            during: "setup".into(),
            message: "frame storage already in use".into(),
        })?;
        let transport = spawn(tx, rx)?;
        let maindevice: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(
            pdu_loop,
            Timeouts {
                state_transition: Duration::from_secs_f64(config.state_transition_timeout_s),
                pdu: Duration::from_micros(config.pdu_timeout_us),
                mailbox_response: Duration::from_millis(config.mailbox_timeout_ms),
                mailbox_echo: Duration::from_millis(config.mailbox_timeout_ms),
                eeprom: Duration::from_millis(config.mailbox_timeout_ms),
                wait_loop_delay: Duration::from_micros(200),
            },
            MainDeviceConfig {
                dc_static_sync_iterations: config.dc_static_sync_iterations,
                retry_behaviour: RetryBehaviour::None,
            },
        )));
        let counts_per_m = config.counts_per_m.unwrap_or(desc.drive.counts_per_m);
        let layout = ImageLayout::new(&config, counts_per_m);
        let mut bus = EthercatBus {
            config,
            maindevice,
            transport,
            group: None,
            layout,
            interface: interface.into(),
            state: BusState::LinkLost,
            last_feedback: BusFeedback::default(),
            consecutive_bad: 0,
            stats: CycleStats::default(),
            expected_wkc: 3 * AXIS_COUNT as u16,
            last_recovery: None,
            probes_left: 0,
            bad_axis: None,
            phase_lock: DcPhaseLock::new(1, 0),
            pending_dc_time_ns: None,
        };
        bus.phase_lock = DcPhaseLock::new(
            (bus.config.cycle_period_s * 1e9).round() as u64,
            bus.config.dc_sync0_lead_us * 1000,
        );
        // A lost frame during start-up fails that attempt (no per-frame
        // retries: they would stall the cyclic exchange); start over from
        // INIT a few times before giving up.
        let mut attempt = 1;
        let mut first: Option<String> = None;
        loop {
            match bus.bring_up() {
                Ok(()) => return Ok(bus),
                Err(e) if attempt < bus.config.startup_attempts && e.is_timeout() => {
                    first.get_or_insert_with(|| e.to_string());
                    attempt += 1;
                    // Let replies still in flight arrive (and be refused)
                    // before the next attempt reuses the frame indices: a
                    // late reply must not be taken for a new request's.
                    std::thread::sleep(startup_retry_pause(&bus.config));
                }
                Err(e) => {
                    let mut e = bus.with_link_counts(e);
                    // Name the attempts, so a start-up that failed once and
                    // then differently is told from one that failed alike.
                    if let (EthercatError::Bus { message, .. }, Some(f)) = (&mut e, &first) {
                        message
                            .push_str(&format!("; attempt {attempt}, the first failed with: {f}"));
                    }
                    return Err(e);
                }
            }
        }
    }

    /// Appends the transport's frame counts to a bus error (helps tell a
    /// dead link from a silent drive).
    fn with_link_counts(&self, mut e: EthercatError) -> EthercatError {
        if let EthercatError::Bus { message, .. } | EthercatError::Sdo { message, .. } = &mut e {
            let c = self.transport.stats();
            message.push_str(&format!(
                " (link {}: {} frames sent, {} replies, {} refused, {} ignored, {} send errors, real-time loop: {})",
                self.interface, c.sent, c.received, c.rejected, c.ignored, c.send_errors, c.realtime
            ));
        }
        e
    }

    fn slot(&self, k: usize) -> (AxisId, u16) {
        let d = &self.config.drives[k];
        (d.axis(), d.position)
    }

    /// Init → PRE-OP (check map, map PDOs) → SAFE-OP → OP.
    fn bring_up(&mut self) -> Result<(), EthercatError> {
        self.group = None;
        // A new SYNC0 start time: the phase is measured afresh.
        self.phase_lock.reset();
        self.pending_dc_time_ns = None;
        let md = self.maindevice;
        let mut group: Group<PreOp, NoDc> =
            block_on(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercat_now))
                .map_err(bus_err("init (INIT -> PRE-OP)"))?;
        self.check_drive_map(&group)?;
        let use_dc = self.config.dc_sync0;
        let mut any_dc = false;
        if use_dc {
            for mut sd in group.iter_mut(md) {
                if sd.dc_support().any() {
                    sd.set_dc_sync(DcSync::Sync0);
                    any_dc = true;
                }
            }
        }
        for k in 0..AXIS_COUNT {
            self.configure_pdos(&group, k, any_dc)?;
        }
        let group =
            block_on(group.into_pre_op_pdi(md)).map_err(bus_err("process data configuration"))?;
        for k in 0..AXIS_COUNT {
            let (axis, position) = self.slot(k);
            let sd = group
                .subdevice(md, position as usize)
                .map_err(bus_err("drive lookup"))?;
            let (o, i) = (sd.outputs_raw().len(), sd.inputs_raw().len());
            for (direction, expected, got) in [
                ("output", self.layout.out_bytes, o),
                ("input", self.layout.in_bytes, i),
            ] {
                if expected != got {
                    return Err(EthercatError::ImageSize {
                        axis,
                        position,
                        direction,
                        expected,
                        got,
                    });
                }
            }
        }
        let period = Duration::from_secs_f64(self.config.cycle_period_s);
        let running = if any_dc {
            let g = block_on(group.configure_dc_sync(
                md,
                DcConfiguration {
                    start_delay: Duration::from_millis(100),
                    sync0_period: period,
                    sync0_shift: Duration::ZERO,
                },
            ))
            .map_err(bus_err("DC SYNC0 configuration"))?;
            let g = block_on(g.into_safe_op(md)).map_err(bus_err("PRE-OP -> SAFE-OP"))?;
            let g = block_on(g.request_into_op(md)).map_err(bus_err("SAFE-OP -> OP"))?;
            RunningGroup::Dc(g)
        } else {
            let g = block_on(group.into_safe_op(md)).map_err(bus_err("PRE-OP -> SAFE-OP"))?;
            let g = block_on(g.request_into_op(md)).map_err(bus_err("SAFE-OP -> OP"))?;
            RunningGroup::NoDc(g)
        };
        self.group = Some(running);
        self.wait_all_op()?;
        self.state = BusState::Running;
        self.consecutive_bad = 0;
        Ok(())
    }

    fn check_drive_map(&self, group: &Group<PreOp, NoDc>) -> Result<(), EthercatError> {
        let md = self.maindevice;
        let found = group.len();
        for d in &self.config.drives {
            if d.position as usize >= found {
                return Err(EthercatError::MissingDrive {
                    axis: d.axis(),
                    position: d.position,
                    found,
                });
            }
            let sd = group
                .subdevice(md, d.position as usize)
                .map_err(bus_err("drive lookup"))?;
            let id = sd.identity();
            if id.vendor_id != d.vendor_id || id.product_id != d.product_code {
                return Err(EthercatError::WrongIdentity {
                    axis: d.axis(),
                    position: d.position,
                    name: sd.name().to_string(),
                    vendor_id: id.vendor_id,
                    product_code: id.product_id,
                    expected_vendor_id: d.vendor_id,
                    expected_product_code: d.product_code,
                });
            }
        }
        for position in 0..found {
            if !self
                .config
                .drives
                .iter()
                .any(|d| d.position as usize == position)
            {
                let sd = group
                    .subdevice(md, position)
                    .map_err(bus_err("drive lookup"))?;
                let id = sd.identity();
                return Err(EthercatError::ExtraDevice {
                    position: position as u16,
                    name: sd.name().to_string(),
                    vendor_id: id.vendor_id,
                    product_code: id.product_id,
                });
            }
        }
        Ok(())
    }

    fn configure_pdos(
        &self,
        group: &Group<PreOp, NoDc>,
        k: usize,
        dc: bool,
    ) -> Result<(), EthercatError> {
        let md = self.maindevice;
        let (axis, position) = self.slot(k);
        let sd = group
            .subdevice(md, position as usize)
            .map_err(bus_err("drive lookup"))?;
        let sdo_err = |index: u16, sub: u8| {
            move |e: ethercrab::error::Error| EthercatError::Sdo {
                axis,
                position,
                action: "write",
                index,
                sub,
                message: e.to_string(),
            }
        };
        macro_rules! w {
            ($index:expr, $sub:expr, $v:expr) => {
                block_on(sd.sdo_write($index, $sub, $v)).map_err(sdo_err($index, $sub))?
            };
        }
        let map = |assign: u16, pdo: u16, entries: &[PdoEntry]| -> Result<(), EthercatError> {
            w!(assign, 0, 0u8);
            w!(pdo, 0, 0u8);
            for (i, e) in entries.iter().enumerate() {
                w!(pdo, i as u8 + 1, e.mapping_value());
            }
            w!(pdo, 0, entries.len() as u8);
            w!(assign, 1, pdo);
            w!(assign, 0, 1u8);
            Ok(())
        };
        // SM watchdog: divider 2498 gives 100 µs ticks (25 MHz / 2500).
        let reg = |r: u16, v: u16| {
            block_on(sd.register_write(r, v))
                .map(|_| ())
                .map_err(|e| EthercatError::Bus {
                    during: format!("{axis} (bus position {position}) watchdog set-up"),
                    message: e.to_string(),
                })
        };
        reg(0x0400, 2498)?;
        reg(0x0420, (self.config.sm_watchdog_ms * 10) as u16)?;
        map(0x1C12, 0x1600, &self.config.rx_pdo)?;
        map(0x1C13, 0x1A00, &self.config.tx_pdo)?;
        // CSP; set by SDO too so drives whose RxPDO lacks 0x6060 are in CSP.
        w!(0x6060, 0, OperationMode::CyclicSyncPosition as i8 as u8);
        if dc {
            // Sync mode 2: synchronised with SYNC0.
            w!(0x1C32, 1, 2u16);
            w!(0x1C32, 2, (self.config.cycle_period_s * 1e9).round() as u32);
        }
        Ok(())
    }

    /// One cyclic exchange: LRW of the process image plus an AL status
    /// read of every drive, and with DC drift compensation the FRMW of the
    /// reference clock's system time first (ethercrab `tx_rx_dc`).
    fn tx_rx(&self) -> Result<Response, ethercrab::error::Error> {
        let md = self.maindevice;
        let g = self
            .group
            .as_ref()
            .ok_or(ethercrab::error::Error::Internal)?;
        match g {
            RunningGroup::Dc(g) if self.config.dc_drift_compensation => {
                block_on(g.tx_rx_dc(md)).map(Response::Dc)
            }
            RunningGroup::Dc(g) => block_on(g.tx_rx(md)).map(Response::Plain),
            RunningGroup::NoDc(g) => block_on(g.tx_rx(md)).map(Response::Plain),
        }
    }

    /// Whether the cyclic exchange runs with per-cycle DC drift
    /// compensation (`dc_sync0` and `dc_drift_compensation` on, and the
    /// drives support DC).
    pub fn dc_compensating(&self) -> bool {
        self.config.dc_drift_compensation && matches!(self.group, Some(RunningGroup::Dc(_)))
    }

    /// The last cycle's DC measurement (frame lead before SYNC0, its error,
    /// the correction), with DC drift compensation.
    pub fn dc_cycle(&self) -> Option<DcCycle> {
        self.phase_lock.last()
    }

    fn wait_all_op(&mut self) -> Result<(), EthercatError> {
        let deadline =
            Instant::now() + Duration::from_secs_f64(self.config.state_transition_timeout_s);
        loop {
            match self.tx_rx() {
                Ok(r) if r.all_op() => return Ok(()),
                Ok(_) | Err(ethercrab::error::Error::Timeout(_)) => {}
                Err(e) => return Err(bus_err("SAFE-OP -> OP")(e)),
            }
            if Instant::now() > deadline {
                return Err(EthercatError::Bus {
                    during: "SAFE-OP -> OP".into(),
                    message: format!(
                        "not all drives in OP after {} s",
                        self.config.state_transition_timeout_s
                    ),
                });
            }
            std::thread::sleep(Duration::from_secs_f64(self.config.cycle_period_s));
        }
    }

    /// Where the backend is.
    pub fn state(&self) -> BusState {
        self.state
    }

    /// Cycle counters.
    pub fn stats(&self) -> CycleStats {
        self.stats
    }

    /// Transport counters (frames sent, received, refused).
    pub fn transport_stats(&self) -> TransportCounts {
        self.transport.stats()
    }

    /// The configuration in use.
    pub fn config(&self) -> &EthercatConfig {
        &self.config
    }

    /// Reads an object of one axis's drive by SDO (any state; mailbox
    /// traffic shares the bus with the cyclic frames).
    pub fn sdo_read_u32(&self, axis: AxisId, index: u16, sub: u8) -> Result<u32, EthercatError> {
        self.sdo(axis, index, sub, "read", None)
            .map(|v| v.unwrap_or(0))
    }

    /// Reads an `N`-byte object (e.g. a string) of one axis's drive by SDO;
    /// longer than 4 bytes travels as a normal (not expedited) upload.
    pub fn sdo_read_bytes<const N: usize>(
        &self,
        axis: AxisId,
        index: u16,
        sub: u8,
    ) -> Result<[u8; N], EthercatError> {
        let position = self.config.drives[axis.index()].position;
        let g = self.group.as_ref().ok_or_else(|| EthercatError::Bus {
            during: "SDO".into(),
            message: "bus not running".into(),
        })?;
        let md = self.maindevice;
        with_group!(g, g => {
            let sd = g.subdevice(md, position as usize).map_err(bus_err("drive lookup"))?;
            block_on(sd.sdo_read::<[u8; N]>(index, sub)).map_err(|e| EthercatError::Sdo {
                axis,
                position,
                action: "read",
                index,
                sub,
                message: e.to_string(),
            })
        })
    }

    /// Writes a u32 object of one axis's drive by SDO.
    pub fn sdo_write_u32(
        &self,
        axis: AxisId,
        index: u16,
        sub: u8,
        value: u32,
    ) -> Result<(), EthercatError> {
        self.sdo(axis, index, sub, "write", Some(value)).map(|_| ())
    }

    fn sdo(
        &self,
        axis: AxisId,
        index: u16,
        sub: u8,
        action: &'static str,
        value: Option<u32>,
    ) -> Result<Option<u32>, EthercatError> {
        let position = self.config.drives[axis.index()].position;
        let g = self.group.as_ref().ok_or_else(|| EthercatError::Bus {
            during: "SDO".into(),
            message: "bus not running".into(),
        })?;
        let md = self.maindevice;
        let err = |e: ethercrab::error::Error| EthercatError::Sdo {
            axis,
            position,
            action,
            index,
            sub,
            message: e.to_string(),
        };
        with_group!(g, g => {
            let sd = g.subdevice(md, position as usize).map_err(bus_err("drive lookup"))?;
            match value {
                Some(v) => block_on(sd.sdo_write(index, sub, v)).map(|_| None).map_err(err),
                None => block_on(sd.sdo_read::<u32>(index, sub)).map(Some).map_err(err),
            }
        })
    }

    /// Walks every drive to "operation enabled" with the CiA 402 enable
    /// sequence (fault reset included), holding each at its actual
    /// position, pacing at the cycle period. Errors name the drive and the
    /// state it is stuck in.
    pub fn enable(&mut self) -> Result<(), EthercatError> {
        let mut enablers = [Enabler::new(); AXIS_COUNT];
        let timeout_s = self.config.enable_timeout_s;
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s);
        let mut fb = self.last_feedback;
        // A fresh reading first, holding where the drives are: a drive
        // already in Operation Enabled (the bus resumed after lost frames
        // without re-initialising) stays enabled; any other is switched
        // off and brought up by its enabler.
        let first: [DriveCommand; AXIS_COUNT] = std::array::from_fn(|i| {
            let enabled = fb.axes[i].status_word.state() == Cia402State::OperationEnabled;
            DriveCommand {
                target_position_m: fb.axes[i].position_m,
                control_word: if enabled {
                    ControlWord::ENABLE_OPERATION
                } else {
                    ControlWord::DISABLE_VOLTAGE
                },
                mode: OperationMode::CyclicSyncPosition,
            }
        });
        self.exchange(&first, &mut fb)?;
        loop {
            let mut cmds = [DriveCommand::default(); AXIS_COUNT];
            let mut all = true;
            for i in 0..AXIS_COUNT {
                let s = enablers[i].step(fb.axes[i].status_word);
                all &= s.enabled;
                cmds[i] = DriveCommand {
                    target_position_m: fb.axes[i].position_m,
                    control_word: s.control_word,
                    mode: OperationMode::CyclicSyncPosition,
                };
            }
            if all {
                return Ok(());
            }
            if Instant::now() > deadline {
                let i = (0..AXIS_COUNT)
                    .find(|&i| fb.axes[i].status_word.state() != Cia402State::OperationEnabled)
                    .unwrap_or(0);
                return Err(EthercatError::EnableTimeout {
                    axis: AxisId::from_index(i).expect("index < 18"),
                    state: fb.axes[i].status_word.state(),
                    status_word: fb.axes[i].status_word.0,
                    error_code: fb.axes[i].error_code,
                    timeout_s,
                });
            }
            self.exchange(&cmds, &mut fb)?;
            std::thread::sleep(Duration::from_secs_f64(self.config.cycle_period_s));
        }
    }

    /// Commands every drive to hold its last position with control word `cw`.
    pub fn hold(&self, cw: ControlWord, fb: &BusFeedback) -> [DriveCommand; AXIS_COUNT] {
        std::array::from_fn(|i| DriveCommand {
            target_position_m: fb.axes[i].position_m,
            control_word: cw,
            mode: OperationMode::CyclicSyncPosition,
        })
    }

    /// Disables every drive (power stage off) within `cycles` cycles;
    /// errors name a drive still powered.
    pub fn disable(&mut self, cycles: u32) -> Result<(), EthercatError> {
        let mut fb = self.last_feedback;
        for _ in 0..cycles {
            let cmds = self.hold(ControlWord::DISABLE_VOLTAGE, &fb);
            self.exchange(&cmds, &mut fb)?;
            if fb
                .axes
                .iter()
                .all(|a| !a.status_word.state().power_stage_on())
            {
                return Ok(());
            }
            std::thread::sleep(Duration::from_secs_f64(self.config.cycle_period_s));
        }
        let i = fb
            .axes
            .iter()
            .position(|a| a.status_word.state().power_stage_on())
            .unwrap_or(0);
        Err(EthercatError::EnableTimeout {
            axis: AxisId::from_index(i).expect("index < 18"),
            state: fb.axes[i].status_word.state(),
            status_word: fb.axes[i].status_word.0,
            error_code: fb.axes[i].error_code,
            timeout_s: cycles as f64 * self.config.cycle_period_s,
        })
    }

    /// Tries to return to [`BusState::Running`]: acknowledges AL errors and
    /// requests OP again for drives that left it, or re-initialises the
    /// segment after a link loss. Drives come back disabled: the controller
    /// must run the enable sequence again before the robot moves.
    pub fn recover(&mut self) -> Result<(), EthercatError> {
        self.last_recovery = Some(Instant::now());
        match self.state {
            BusState::Running => Ok(()),
            BusState::DriveNotOperational => {
                if self.acknowledge_al_errors().is_err() {
                    self.stats.reinits += 1;
                    return self.bring_up();
                }
                self.wait_all_op()?;
                self.state = BusState::Running;
                self.consecutive_bad = 0;
                Ok(())
            }
            BusState::LinkLost => {
                if !self.transport.link_up() {
                    return Err(EthercatError::Exchange(BusError::LinkDown {
                        interface: self.interface.clone(),
                    }));
                }
                // Frames may flow again: if every drive kept OP, carry on;
                // if some dropped to SAFE-OP (watchdog), acknowledge; if
                // the segment does not answer or was reset, re-initialise.
                match self.tx_rx() {
                    Ok(r) if r.all_op() && r.working_counter() == self.expected_wkc => {
                        self.state = BusState::Running;
                        self.consecutive_bad = 0;
                        Ok(())
                    }
                    Ok(r)
                        if r.states()
                            .iter()
                            .all(|s| matches!(s, SubDeviceState::SafeOp | SubDeviceState::Op)) =>
                    {
                        self.state = BusState::DriveNotOperational;
                        self.recover()
                    }
                    _ => {
                        self.stats.reinits += 1;
                        let r = self.bring_up();
                        r.map_err(|e| self.with_link_counts(e))
                    }
                }
            }
        }
    }

    /// One exchange in [`BusState::LinkLost`]: back to Running if every
    /// drive answered in OP with the full working counter. Returns whether
    /// the segment answered at all.
    fn probe(&mut self) -> bool {
        match self.tx_rx() {
            Ok(r) if r.all_op() && r.working_counter() == self.expected_wkc => {
                self.state = BusState::Running;
                self.consecutive_bad = 0;
                true
            }
            Ok(_) => true,
            Err(_) => false,
        }
    }

    fn acknowledge_al_errors(&mut self) -> Result<(), EthercatError> {
        let md = self.maindevice;
        let g = self.group.as_ref().ok_or_else(|| EthercatError::Bus {
            during: "AL acknowledge".into(),
            message: "bus not running".into(),
        })?;
        let mut acked = 0;
        for d in &self.config.drives {
            with_group!(g, g => {
                let sd = g.subdevice(md, d.position as usize).map_err(bus_err("drive lookup"))?;
                let status: u16 = block_on(sd.register_read(0x0130u16)).map_err(bus_err("AL status read"))?;
                if status & 0x0F != OP_STATE || status & 0x10 != 0 {
                    // ethercrab's group transitions do not set the
                    // acknowledge bit: write it ourselves, then ask for OP.
                    let current = status & 0x0F;
                    block_on(sd.register_write(0x0120u16, current | 0x10)).map_err(bus_err("AL acknowledge"))?;
                    block_on(sd.register_write(0x0120u16, OP_STATE)).map_err(bus_err("AL request OP"))?;
                    acked += 1;
                }
            });
        }
        self.stats.al_acknowledged += acked;
        Ok(())
    }

    fn al_status(&self, position: u16) -> (u16, u16) {
        let md = self.maindevice;
        let Some(g) = self.group.as_ref() else {
            return (0, 0);
        };
        with_group!(g, g => {
            let Ok(sd) = g.subdevice(md, position as usize) else { return (0, 0) };
            let s: u16 = block_on(sd.register_read(0x0130u16)).unwrap_or(0);
            let c: u16 = block_on(sd.register_read(0x0134u16)).unwrap_or(0);
            (s, c)
        })
    }

    fn bad_cycle(&mut self, err: BusError, feedback: &mut BusFeedback) -> Result<(), BusError> {
        self.stats.bad_cycles += 1;
        self.consecutive_bad += 1;
        self.stats.longest_bad_run = self.stats.longest_bad_run.max(self.consecutive_bad);
        *feedback = self.last_feedback;
        if self.consecutive_bad <= self.config.bad_cycle_budget {
            self.stats.ridden_through += 1;
            return Ok(());
        }
        self.state = BusState::LinkLost;
        self.probes_left = PROBE_CYCLES;
        if !self.transport.link_up() {
            return Err(BusError::LinkDown {
                interface: self.interface.clone(),
            });
        }
        Err(err)
    }

    /// The AL state's name, with " + error" when the error flag is set
    /// (static: used on the real-time path).
    fn state_name(s: u16) -> &'static str {
        let error = s & 0x10 != 0;
        match (s & 0x0F, error) {
            (1, false) => "INIT",
            (1, true) => "INIT + error",
            (2, false) => "PRE-OP",
            (2, true) => "PRE-OP + error",
            (3, false) => "BOOT",
            (3, true) => "BOOT + error",
            (4, false) => "SAFE-OP",
            (4, true) => "SAFE-OP + error",
            (8, false) => "OP",
            (8, true) => "OP + error",
            (_, false) => "unknown",
            (_, true) => "unknown + error",
        }
    }
}

impl DriveBus for EthercatBus {
    fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError> {
        self.stats.cycles += 1;
        // Early in a link loss: one probe exchange; resumes if every drive
        // kept OP, tells whether the segment answers at all.
        let mut answered = false;
        let probed = self.config.auto_reinit
            && self.state == BusState::LinkLost
            && self.probes_left > 0
            && self.transport.link_up();
        if probed {
            self.probes_left -= 1;
            answered = self.probe();
        }
        if self.state != BusState::Running {
            let due = answered
                || self
                    .last_recovery
                    .is_none_or(|t| t.elapsed() > Duration::from_millis(200));
            // A silent segment early in the loss: keep probing, no re-init.
            let silent_probe = probed && !answered;
            if self.config.auto_reinit && due && !silent_probe && self.recover().is_ok() {
                // Back in OP; continue with this cycle.
            } else {
                *feedback = self.last_feedback;
                return Err(match (self.state, self.bad_axis) {
                    (BusState::DriveNotOperational, Some(axis)) => {
                        let (s, code) = self.al_status(self.config.drives[axis.index()].position);
                        BusError::DriveBusState {
                            axis,
                            state: Self::state_name(s),
                            al_status_code: code,
                        }
                    }
                    _ if !self.transport.link_up() => BusError::LinkDown {
                        interface: self.interface.clone(),
                    },
                    // The probe of this cycle got no reply.
                    _ if silent_probe => BusError::Timeout {
                        timeout_us: self.config.pdu_timeout_us,
                    },
                    _ => BusError::Backend(
                        "EtherCAT segment not running (re-initialisation pending)".into(),
                    ),
                });
            }
        }
        let md = self.maindevice;
        if let Some(g) = self.group.as_ref() {
            for (k, d) in self.config.drives.iter().enumerate() {
                with_group!(g, g => {
                    if let Ok(sd) = g.subdevice(md, d.position as usize) {
                        let mut out = sd.outputs_raw_mut();
                        self.layout.encode(&commands[k], self.config.position_offset_m[k], &mut out);
                    }
                });
            }
        }
        let resp = match self.tx_rx() {
            Ok(r) => {
                self.pending_dc_time_ns = r.dc_system_time_ns();
                r
            }
            Err(ethercrab::error::Error::Timeout(_)) => {
                return self.bad_cycle(
                    BusError::Timeout {
                        timeout_us: self.config.pdu_timeout_us,
                    },
                    feedback,
                );
            }
            Err(e) => {
                return self.bad_cycle(
                    BusError::Backend(format!("EtherCAT exchange: {e}").into()),
                    feedback,
                );
            }
        };
        // A drive that is not in OP does not follow its targets: report it
        // at once (no ride-through).
        for (k, d) in self.config.drives.iter().enumerate() {
            let st = resp.states().get(d.position as usize).copied();
            if st != Some(SubDeviceState::Op) {
                let axis = AxisId::from_index(k).expect("index < 18");
                self.state = BusState::DriveNotOperational;
                self.bad_axis = Some(axis);
                self.last_recovery = Some(Instant::now());
                let (s, code) = self.al_status(d.position);
                *feedback = self.last_feedback;
                return Err(BusError::DriveBusState {
                    axis,
                    state: Self::state_name(s),
                    al_status_code: code,
                });
            }
        }
        if resp.working_counter() != self.expected_wkc {
            return self.bad_cycle(
                BusError::WorkingCounter {
                    expected: self.expected_wkc,
                    got: resp.working_counter(),
                },
                feedback,
            );
        }
        if let Some(g) = self.group.as_ref() {
            for (k, d) in self.config.drives.iter().enumerate() {
                with_group!(g, g => {
                    if let Ok(sd) = g.subdevice(md, d.position as usize) {
                        let inp = sd.inputs_raw();
                        feedback.axes[k] = self.layout.decode(&inp, self.config.position_offset_m[k]);
                    }
                });
            }
        }
        self.last_feedback = *feedback;
        self.consecutive_bad = 0;
        Ok(())
    }

    fn cycle_period_s(&self) -> f64 {
        self.config.cycle_period_s
    }

    /// With DC drift compensation: the move of the next wake-up that keeps
    /// the frame `dc_sync0_lead_us` before SYNC0 (see [`crate::dc`]); the
    /// controller only advances when this is called, so exchanges outside
    /// the paced loop (enable, disable) do not wind it up.
    fn cycle_correction_ns(&mut self, wake_latency_ns: u64) -> i64 {
        match self.pending_dc_time_ns.take() {
            Some(t) => self.phase_lock.update(t, wake_latency_ns).correction_ns,
            None => 0,
        }
    }

    /// False after a ridden-through bad cycle (its feedback is the last
    /// good cycle's) until the next good exchange.
    fn feedback_fresh(&self) -> bool {
        self.consecutive_bad == 0
    }
}
