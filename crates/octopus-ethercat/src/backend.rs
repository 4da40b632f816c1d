//! The EtherCAT drive bus: start-up (drive map and identity check, PDO
//! mapping by SDO in PRE-OP per drive model, DC SYNC0 or its fallback,
//! SAFE-OP, OP), the 1 kHz cyclic exchange with working-counter and
//! AL-state checks, per-cycle DC drift compensation and the plausibility
//! check of the feedback, the bad-cycle budget, and recovery (AL error
//! acknowledge, re-initialisation) on a thread of its own.

use crate::config::{DriveProfile, EthercatConfig, PdoEntry, SyncPolicy};
use crate::dc::{DcCycle, DcPhaseLock};
use crate::error::{EthercatError, fault_kind};
use crate::executor::{block_on, block_on_within};
use crate::handoff::Handoff;
use crate::image::ImageLayout;
use crate::links::{EmulatedLink, LinkFaults, RawSocketLink};
use crate::transport::{Link, Transport, TransportCounts};
use ethercrab::subdevice_group::{DcConfiguration, HasDc, NoDc, Op, PreOp};
use ethercrab::{
    DcSync, MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, SubDeviceGroup,
    SubDeviceState, Timeouts,
};
use octopus_bus::cia402::{Cia402State, ControlWord, Enabler};
use octopus_bus::plausibility::{FeedbackCheck, PlausibilityLimits};
use octopus_bus::{
    AXIS_COUNT, AxisId, BusError, BusFault, BusFeedback, BusLinkState, BusStatus, DriveBus,
    DriveCommand, FaultKind, OperationMode, StartupStep,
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

/// AL state bits (0x0130 & 0x0F) of a SubDevice state.
fn state_bits(s: SubDeviceState) -> u8 {
    match s {
        SubDeviceState::Init => 1,
        SubDeviceState::PreOp => 2,
        SubDeviceState::Bootstrap => 3,
        SubDeviceState::SafeOp => 4,
        SubDeviceState::Op => 8,
        _ => 0,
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
    /// Re-initialisations completed (segment back in OP).
    pub reinits: u64,
    /// Recovery attempts (acknowledge or re-initialisation) that failed.
    pub failed_recoveries: u64,
    /// Cycles the control loop spent outside OP (outages), each answered
    /// at once with the outage's cause.
    pub outage_cycles: u64,
    /// Most frames one exchange sent (1; 2 with a probe in a link loss):
    /// the control thread never runs start-up or recovery itself.
    pub max_frames_per_exchange: u32,
}

/// Pause between start-up attempts: four start-up frame timeouts, 200 ms
/// to 1 s.
fn startup_retry_pause(config: &EthercatConfig) -> Duration {
    Duration::from_micros(4 * config.startup_pdu_timeout_us)
        .clamp(Duration::from_millis(200), Duration::from_secs(1))
}

/// Cycles after the bus declared [`BusState::LinkLost`] in which each
/// exchange first probes whether frames flow again (one frame, at most a
/// cyclic frame timeout). After them recovery goes to the recovery thread.
pub const PROBE_CYCLES: u32 = 20;

/// Least time between two recovery attempts.
const RECOVERY_PAUSE: Duration = Duration::from_millis(200);

/// SDO abort codes that say "this drive does not support that", on which
/// an optional object is skipped with its documented fallback: unsupported
/// access, read-only, no such object, no such sub-index, value range.
const NOT_SUPPORTED: [u32; 5] = [
    0x0601_0000,
    0x0601_0002,
    0x0602_0000,
    0x0609_0011,
    0x0609_0030,
];

fn abort_code(e: &ethercrab::error::Error) -> Option<u32> {
    match e {
        ethercrab::error::Error::Mailbox(ethercrab::error::MailboxError::Aborted {
            code, ..
        }) => Some(u32::from(*code)),
        _ => None,
    }
}

/// What start-up and recovery need; shared by the control thread (first
/// start-up) and the recovery thread (later ones).
struct Starter {
    config: EthercatConfig,
    profiles: Vec<DriveProfile>,
    layouts: [ImageLayout; AXIS_COUNT],
    maindevice: &'static MainDevice<'static>,
    expected_wkc: u16,
    interface: Arc<str>,
    /// Warnings of the last successful start-up (fallbacks taken).
    warnings: Mutex<Vec<String>>,
    /// The full text of the last failed recovery attempt (for the log).
    last_error: Mutex<Option<String>>,
}

fn bus_err(
    step: StartupStep,
    timeout_us: u64,
) -> impl Fn(ethercrab::error::Error) -> EthercatError {
    move |e| EthercatError::Bus {
        during: step.name().to_string(),
        step: Some(step),
        kind: fault_kind(&e, timeout_us),
        position: None,
        message: e.to_string(),
    }
}

impl Starter {
    fn slot(&self, k: usize) -> (AxisId, u16) {
        let d = &self.config.drives[k];
        (d.axis(), d.position)
    }

    fn err(&self, step: StartupStep) -> impl Fn(ethercrab::error::Error) -> EthercatError {
        bus_err(step, self.config.startup_pdu_timeout_us)
    }

    /// One exchange with ethercrab's start-up frame timeout and retries.
    fn tx_rx_startup(&self, g: &RunningGroup) -> Result<Response, ethercrab::error::Error> {
        let md = self.maindevice;
        match g {
            RunningGroup::Dc(g) => block_on(g.tx_rx(md)).map(Response::Plain),
            RunningGroup::NoDc(g) => block_on(g.tx_rx(md)).map(Response::Plain),
        }
    }

    /// INIT → PRE-OP (check map, map PDOs per drive model, sync mode) →
    /// SAFE-OP → OP; the warnings name each fallback taken.
    fn bring_up(&self) -> Result<(RunningGroup, Vec<String>), EthercatError> {
        let md = self.maindevice;
        let mut warnings = Vec::new();
        let mut group: Group<PreOp, NoDc> =
            block_on(md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercat_now))
                .map_err(self.err(StartupStep::Init))?;
        self.check_drive_map(&group)?;
        let mut sync0 = [false; MAX_SUBDEVICES];
        for k in 0..AXIS_COUNT {
            let (_, position) = self.slot(k);
            let dc_capable = self.config.dc_sync0
                && group
                    .subdevice(md, position as usize)
                    .map_err(self.err(StartupStep::DriveMap))?
                    .dc_support()
                    .any();
            sync0[position as usize] =
                self.configure_drive(&group, k, dc_capable, &mut warnings)?;
        }
        let mut any_dc = false;
        for (position, mut sd) in group.iter_mut(md).enumerate() {
            if sync0.get(position).copied().unwrap_or(false) {
                sd.set_dc_sync(DcSync::Sync0);
                any_dc = true;
            }
        }
        let group =
            block_on(group.into_pre_op_pdi(md)).map_err(self.err(StartupStep::ProcessData))?;
        for k in 0..AXIS_COUNT {
            let (axis, position) = self.slot(k);
            let sd = group
                .subdevice(md, position as usize)
                .map_err(self.err(StartupStep::ProcessData))?;
            let (o, i) = (sd.outputs_raw().len(), sd.inputs_raw().len());
            let layout = &self.layouts[k];
            for (direction, expected, got) in [
                ("output", layout.out_bytes, o),
                ("input", layout.in_bytes, i),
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
            .map_err(self.err(StartupStep::DcSync))?;
            let g = block_on(g.into_safe_op(md)).map_err(self.err(StartupStep::SafeOp))?;
            let g = block_on(g.request_into_op(md)).map_err(self.err(StartupStep::Op))?;
            RunningGroup::Dc(g)
        } else {
            let g = block_on(group.into_safe_op(md)).map_err(self.err(StartupStep::SafeOp))?;
            let g = block_on(g.request_into_op(md)).map_err(self.err(StartupStep::Op))?;
            RunningGroup::NoDc(g)
        };
        self.wait_all_op(&running)?;
        Ok((running, warnings))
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
                .map_err(self.err(StartupStep::DriveMap))?;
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
                    .map_err(self.err(StartupStep::DriveMap))?;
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

    /// Watchdog, PDO mapping, mode of operation and sync mode of axis
    /// index `k`'s drive; returns whether it runs on SYNC0.
    fn configure_drive(
        &self,
        group: &Group<PreOp, NoDc>,
        k: usize,
        dc_capable: bool,
        warnings: &mut Vec<String>,
    ) -> Result<bool, EthercatError> {
        let md = self.maindevice;
        let (axis, position) = self.slot(k);
        let profile = &self.profiles[k];
        let sd = group
            .subdevice(md, position as usize)
            .map_err(self.err(StartupStep::DriveMap))?;
        let sdo_err = |index: u16, sub: u8, step: StartupStep, action: &'static str| {
            move |e: ethercrab::error::Error| EthercatError::Sdo {
                axis,
                position,
                action,
                index,
                sub,
                step,
                code: abort_code(&e),
                message: e.to_string(),
            }
        };
        macro_rules! w {
            ($index:expr, $sub:expr, $v:expr, $step:expr) => {
                block_on(sd.sdo_write($index, $sub, $v))
                    .map_err(sdo_err($index, $sub, $step, "write"))?
            };
        }
        let map = |assign: u16, pdo: u16, entries: &[PdoEntry]| -> Result<(), EthercatError> {
            let st = StartupStep::PdoMapping;
            w!(assign, 0, 0u8, st);
            w!(pdo, 0, 0u8, st);
            for (i, e) in entries.iter().enumerate() {
                w!(pdo, i as u8 + 1, e.mapping_value(), st);
            }
            w!(pdo, 0, entries.len() as u8, st);
            w!(assign, 1, pdo, st);
            w!(assign, 0, 1u8, st);
            Ok(())
        };
        // SM watchdog: divider 2498 gives 100 µs ticks (25 MHz / 2500).
        let reg = |r: u16, v: u16| {
            block_on(sd.register_write(r, v))
                .map(|_| ())
                .map_err(|e| EthercatError::Bus {
                    during: format!("{axis} (bus position {position}) watchdog set-up"),
                    step: Some(StartupStep::Watchdog),
                    kind: fault_kind(&e, self.config.startup_pdu_timeout_us),
                    position: Some(position),
                    message: e.to_string(),
                })
        };
        reg(0x0400, 2498)?;
        reg(0x0420, (self.config.sm_watchdog_ms * 10) as u16)?;
        if !profile.fixed_pdo_mapping {
            map(0x1C12, 0x1600, &profile.rx_pdo)?;
            map(0x1C13, 0x1A00, &profile.tx_pdo)?;
        }
        // CSP; set by SDO too so drives whose RxPDO lacks 0x6060 are in CSP.
        w!(
            0x6060,
            0,
            OperationMode::CyclicSyncPosition as i8 as u8,
            StartupStep::OperationMode
        );
        if !dc_capable {
            return Ok(false);
        }
        let cycle_ns = (self.config.cycle_period_s * 1e9).round() as u32;
        let st = StartupStep::SyncMode;
        let write_sync = || -> Result<(), ethercrab::error::Error> {
            // Sync mode 2: synchronised with SYNC0; then the cycle time.
            block_on(sd.sdo_write(0x1C32, 1, 2u16))?;
            block_on(sd.sdo_write(0x1C32, 2, cycle_ns))
        };
        match profile.sync {
            SyncPolicy::FreeRun => Ok(false),
            SyncPolicy::DriveOwn => Ok(true),
            SyncPolicy::Write => {
                write_sync().map_err(sdo_err(0x1C32, 1, st, "write"))?;
                Ok(true)
            }
            SyncPolicy::Auto => match write_sync() {
                Ok(()) => Ok(true),
                Err(e) if abort_code(&e).is_some_and(|c| NOT_SUPPORTED.contains(&c)) => {
                    let code = abort_code(&e).unwrap_or(0);
                    let own = block_on(sd.sdo_read::<u32>(0x1C32, 2));
                    let (keep, what) = match own {
                        Ok(c) if c == 0 || c == cycle_ns => (
                            true,
                            format!(
                                "SYNC0 kept with the drive's own cycle parameters (0x1C32:02 reads {c} ns)"
                            ),
                        ),
                        Ok(c) => (
                            false,
                            format!(
                                "its own cycle time 0x1C32:02 = {c} ns differs from the bus cycle {cycle_ns} ns: free run for this drive"
                            ),
                        ),
                        Err(_) => (
                            false,
                            "its cycle time cannot be read either: free run for this drive"
                                .to_string(),
                        ),
                    };
                    warnings.push(format!(
                        "{axis} (bus position {position}, model {}): sync mode 0x1C32 not writable (abort {code:#010x}: {}); {what}",
                        profile.model,
                        octopus_bus::fault::sdo_abort_name(code)
                    ));
                    Ok(keep)
                }
                Err(e) => Err(sdo_err(0x1C32, 1, st, "write")(e)),
            },
        }
    }

    fn wait_all_op(&self, g: &RunningGroup) -> Result<(), EthercatError> {
        let deadline =
            Instant::now() + Duration::from_secs_f64(self.config.state_transition_timeout_s);
        loop {
            match self.tx_rx_startup(g) {
                Ok(r) if r.all_op() => return Ok(()),
                Ok(_) | Err(ethercrab::error::Error::Timeout(_)) => {}
                Err(e) => return Err(self.err(StartupStep::Op)(e)),
            }
            if Instant::now() > deadline {
                let (position, s, code) = self.first_not_op(g);
                return Err(EthercatError::Bus {
                    during: StartupStep::Op.name().into(),
                    step: Some(StartupStep::Op),
                    kind: FaultKind::AlState {
                        state: (s & 0x0F) as u8,
                        error: s & 0x10 != 0,
                        al_status_code: Some(code),
                    },
                    position,
                    message: format!(
                        "not all drives in OP after {} s",
                        self.config.state_transition_timeout_s
                    ),
                });
            }
            std::thread::sleep(Duration::from_secs_f64(self.config.cycle_period_s));
        }
    }

    /// AL status (0x0130) and code (0x0134) of the drive at `position`.
    fn al_status(&self, g: &RunningGroup, position: u16) -> Option<(u16, u16)> {
        let md = self.maindevice;
        with_group!(g, g => {
            let sd = g.subdevice(md, position as usize).ok()?;
            let s: u16 = block_on(sd.register_read(0x0130u16)).ok()?;
            let c: u16 = block_on(sd.register_read(0x0134u16)).ok()?;
            Some((s, c))
        })
    }

    /// The first configured drive not in OP (or with its error flag).
    fn first_not_op(&self, g: &RunningGroup) -> (Option<u16>, u16, u16) {
        for d in &self.config.drives {
            if let Some((s, c)) = self.al_status(g, d.position) {
                if s & 0x0F != OP_STATE || s & 0x10 != 0 {
                    return (Some(d.position), s, c);
                }
            }
        }
        (None, 0, 0)
    }

    /// Acknowledges AL errors and requests OP again for every drive that
    /// left it; returns how many and the first one's state and code.
    fn acknowledge_al_errors(
        &self,
        g: &RunningGroup,
    ) -> Result<(u64, Option<BusFault>), EthercatError> {
        let md = self.maindevice;
        let mut acked = 0;
        let mut first = None;
        for (k, d) in self.config.drives.iter().enumerate() {
            with_group!(g, g => {
                let sd = g.subdevice(md, d.position as usize).map_err(self.err(StartupStep::AlAcknowledge))?;
                let status: u16 = block_on(sd.register_read(0x0130u16)).map_err(self.err(StartupStep::AlAcknowledge))?;
                if status & 0x0F != OP_STATE || status & 0x10 != 0 {
                    let code: u16 = block_on(sd.register_read(0x0134u16)).unwrap_or(0);
                    first.get_or_insert(BusFault {
                        kind: FaultKind::AlState {
                            state: (status & 0x0F) as u8,
                            error: status & 0x10 != 0,
                            al_status_code: Some(code),
                        },
                        axis: AxisId::from_index(k),
                        position: Some(d.position),
                        step: None,
                    });
                    // ethercrab's group transitions do not set the
                    // acknowledge bit: write it ourselves, then ask for OP.
                    let current = status & 0x0F;
                    block_on(sd.register_write(0x0120u16, current | 0x10)).map_err(self.err(StartupStep::AlAcknowledge))?;
                    block_on(sd.register_write(0x0120u16, OP_STATE)).map_err(self.err(StartupStep::AlAcknowledge))?;
                    acked += 1;
                }
            });
        }
        Ok((acked, first))
    }

    /// The recovery thread's work on one job: resume if every drive kept
    /// OP, else acknowledge AL errors, else re-initialise.
    fn recover(&self, job: Job) -> JobResult {
        let mut diagnosis = None;
        if let Some(g) = job.group {
            match self.tx_rx_startup(&g) {
                Ok(r) if r.all_op() && r.working_counter() == self.expected_wkc => {
                    return JobResult {
                        group: Some(g),
                        outcome: Ok(Recovered::Resumed),
                        diagnosis,
                    };
                }
                Ok(r)
                    if r.working_counter() == self.expected_wkc
                        && r.states()
                            .iter()
                            .all(|s| matches!(s, SubDeviceState::SafeOp | SubDeviceState::Op)) =>
                {
                    if let Ok((n, first)) = self.acknowledge_al_errors(&g) {
                        diagnosis = first;
                        if self.wait_all_op(&g).is_ok() {
                            return JobResult {
                                group: Some(g),
                                outcome: Ok(Recovered::Acknowledged(n)),
                                diagnosis,
                            };
                        }
                    }
                }
                Ok(_) => {
                    let (position, s, code) = self.first_not_op(&g);
                    if position.is_some() {
                        let k = self
                            .config
                            .drives
                            .iter()
                            .position(|d| Some(d.position) == position);
                        diagnosis = Some(BusFault {
                            kind: FaultKind::AlState {
                                state: (s & 0x0F) as u8,
                                error: s & 0x10 != 0,
                                al_status_code: Some(code),
                            },
                            axis: k.and_then(AxisId::from_index),
                            position,
                            step: None,
                        });
                    }
                }
                Err(_) => {}
            }
            // The old group is dropped here, off the real-time thread.
        }
        match self.bring_up() {
            Ok((g, warnings)) => {
                for w in &warnings {
                    eprintln!(
                        "octopus-ethercat: {}: re-initialisation: warning: {w}",
                        self.interface
                    );
                }
                *self.warnings.lock().unwrap_or_else(|e| e.into_inner()) = warnings;
                JobResult {
                    group: Some(g),
                    outcome: Ok(Recovered::Reinitialised),
                    diagnosis,
                }
            }
            Err(e) => {
                let text = e.to_string();
                eprintln!(
                    "octopus-ethercat: {}: re-initialisation failed: {text}",
                    self.interface
                );
                *self.last_error.lock().unwrap_or_else(|e| e.into_inner()) = Some(text);
                JobResult {
                    group: None,
                    outcome: Err(e.cause()),
                    diagnosis,
                }
            }
        }
    }
}

/// Work for the recovery thread: the group (if the control thread still
/// had one) to check, acknowledge or replace.
struct Job {
    group: Option<RunningGroup>,
}

enum Recovered {
    /// Every drive had kept OP.
    Resumed,
    /// AL errors acknowledged (how many drives), all back in OP.
    Acknowledged(u64),
    /// The segment was initialised from scratch.
    Reinitialised,
}

struct JobResult {
    group: Option<RunningGroup>,
    outcome: Result<Recovered, BusFault>,
    /// What the recovery thread read about the fault (AL codes).
    diagnosis: Option<BusFault>,
}

/// The recovery thread: waits for jobs until the bus is dropped.
fn recovery_thread(starter: Arc<Starter>, handoff: Arc<Handoff<Job, JobResult>>) {
    handoff.register_worker();
    while !handoff.stopped() {
        if let Some(job) = handoff.wait_job(Duration::from_millis(100)) {
            let r = starter.recover(job);
            handoff.finish(r);
        }
    }
}

/// The EtherCAT backend: a [`DriveBus`] over 18 CiA 402 drives in CSP.
///
/// Start-up ([`open`](Self::open), [`in_process`](Self::in_process)):
/// INIT → check every configured drive is at its bus position with the
/// expected vendor/product and nothing else is on the segment → PRE-OP →
/// per drive, with its [drive model](crate::config::DriveModel): SM
/// watchdog, PDO assignment and mapping (0x1C12/0x1C13, 0x1600/0x1A00),
/// mode 0x6060 = CSP and (with DC) the sync mode 0x1C32 by SDO, with the
/// model's fallback where the drive refuses it → FMMUs from the mapping →
/// DC SYNC0 at the cycle → SAFE-OP → OP. Start-up frames have their own
/// timeout (`startup_pdu_timeout_us`) and are retried
/// (`startup_frame_retries`); a failed attempt starts over from INIT
/// (`startup_attempts`). Any failure stops start-up with an
/// [`EthercatError`] naming the drive and step.
///
/// Each [`exchange`](DriveBus::exchange) sends one frame (LRW of the
/// process image plus an AL status read of every drive; with DC drift
/// compensation first an FRMW of the reference clock's system time, see
/// [`crate::dc`]) with the cyclic timeout `pdu_timeout_us` and no retry,
/// and checks it. It allocates nothing, takes no lock shared with other
/// threads, and its only system calls are waking the transport thread and
/// waiting for the reply (see `executor.rs`) and, in an outage, waking the
/// recovery thread. Reactions:
///
/// | event | reaction |
/// |---|---|
/// | no reply in `pdu_timeout_us`, or wrong working counter, for at most `bad_cycle_budget` cycles in a row | ride through: `Ok` with the last feedback, counted in [`CycleStats::ridden_through`]; [`feedback_fresh`](DriveBus::feedback_fresh) is false |
/// | the same, one cycle more | `Err(Timeout / WorkingCounter / LinkDown)`; state [`BusState::LinkLost`] |
/// | in `LinkLost`, the next [`PROBE_CYCLES`] cycles | each sends one probe exchange first: if every drive kept OP the bus resumes at once (a burst of lost frames costs only its own cycles; the drives stay enabled) |
/// | a drive not in OP | `Err(Fault(AlState))` at once, naming the axis and its AL state; state [`BusState::DriveNotOperational`]; the recovery thread reads its AL status code |
/// | late or malformed reply | refused by the transport (counted), frame treated as lost |
/// | outage past the probes, or a drive not in OP | with `auto_reinit` (default) the **recovery thread** (not the control thread) continues if all drives kept OP, else acknowledges AL errors and requests OP, else re-initialises the segment, every 200 ms until it succeeds; meanwhile every exchange returns at once with the cause (`Err(LinkDown)` or `Err(Fault(..))`: drive, step, AL status code, working counter or timeout) and the last feedback. Drives come back with their power stage off: enable again |
/// | feedback implausible after enabling (see [`octopus_bus::plausibility`]) | `Err(Fault(Implausible))` naming the drive, every cycle until every drive's power stage is off |
/// | CiA 402 fault in a drive | bus `Ok`; status word and 0x603F tell the controller; [`enable`](Self::enable) resets it once the cause is gone, else fails naming the drive stuck in "fault" |
///
/// SDO calls ([`sdo_read_u32`](Self::sdo_read_u32)) run between cycles and
/// pause the cyclic exchange while they run: use them in set-up and
/// diagnostics, not at 1 kHz.
pub struct EthercatBus {
    starter: Arc<Starter>,
    handoff: Arc<Handoff<Job, JobResult>>,
    worker: Option<std::thread::JoinHandle<()>>,
    transport: TransportKind,
    group: Option<RunningGroup>,
    interface: Arc<str>,
    state: BusState,
    last_feedback: BusFeedback,
    consecutive_bad: u32,
    /// Probes left in the current link loss (see [`PROBE_CYCLES`]).
    probes_left: u32,
    stats: CycleStats,
    /// When the last recovery attempt ended (paces the next).
    last_recovery: Option<Instant>,
    /// DC drift compensation state (used with a DC group and
    /// `dc_drift_compensation`).
    phase_lock: DcPhaseLock,
    /// DC system time read by the last exchange, not yet used by
    /// [`cycle_correction_ns`](DriveBus::cycle_correction_ns) (ns).
    pending_dc_time_ns: Option<u64>,
    /// The cause of the current outage (latest known).
    outage_fault: Option<BusFault>,
    /// The cause of the last outage or refusal, kept after recovery.
    last_fault: Option<BusFault>,
    /// Replies the transport had matched when the outage began.
    outage_received: u64,
    /// When the segment answered again in the current outage.
    answered_at: Option<Instant>,
    /// Segment answering again → all drives in OP, last recovery (ms).
    last_recovery_ms: Option<u32>,
    /// AL state bits per axis from the last cyclic frame.
    al_state: [u8; AXIS_COUNT],
    check: FeedbackCheck,
    implausible: Option<BusFault>,
    /// Cyclic frames sent by the current exchange.
    frames_this_cycle: u32,
    /// An outage began and no recovery was posted for it yet.
    fresh_outage: bool,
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

impl Drop for EthercatBus {
    fn drop(&mut self) {
        self.handoff.stop();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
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
            step: None,
            kind: FaultKind::Other("frame storage already in use"),
            position: None,
            message: "frame storage already in use".into(),
        })?;
        let transport = spawn(tx, rx)?;
        // ethercrab's timeouts are the start-up ones (with retries); the
        // cyclic exchange applies its own shorter deadline.
        let maindevice: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(
            pdu_loop,
            Timeouts {
                state_transition: Duration::from_secs_f64(config.state_transition_timeout_s),
                pdu: Duration::from_micros(config.startup_pdu_timeout_us),
                mailbox_response: Duration::from_millis(config.mailbox_timeout_ms),
                mailbox_echo: Duration::from_millis(config.mailbox_timeout_ms),
                eeprom: Duration::from_millis(config.mailbox_timeout_ms),
                wait_loop_delay: Duration::from_micros(200),
            },
            MainDeviceConfig {
                dc_static_sync_iterations: config.dc_static_sync_iterations,
                retry_behaviour: if config.startup_frame_retries == 0 {
                    RetryBehaviour::None
                } else {
                    RetryBehaviour::Count(config.startup_frame_retries as usize)
                },
            },
        )));
        let profiles: Vec<DriveProfile> = (0..AXIS_COUNT).map(|k| config.profile(k)).collect();
        let layouts: [ImageLayout; AXIS_COUNT] = std::array::from_fn(|k| {
            ImageLayout::for_profile(&profiles[k], desc.drive.counts_per_m)
        });
        let interface: Arc<str> = interface.into();
        let (min_m, max_m) = desc
            .legs
            .iter()
            .flat_map(|l| l.geometry.strokes().iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.min_m), hi.max(s.max_m))
            });
        let limits = PlausibilityLimits::for_actuators(min_m, max_m, desc.drive.peak_current_a);
        let period_ns = (config.cycle_period_s * 1e9).round() as u64;
        let lead_ns = config.dc_sync0_lead_us * 1000;
        let starter = Arc::new(Starter {
            config,
            profiles,
            layouts,
            maindevice,
            expected_wkc: 3 * AXIS_COUNT as u16,
            interface: interface.clone(),
            warnings: Mutex::new(Vec::new()),
            last_error: Mutex::new(None),
        });
        let handoff = Arc::new(Handoff::new());
        let mut bus = EthercatBus {
            starter: starter.clone(),
            handoff: handoff.clone(),
            worker: None,
            transport,
            group: None,
            interface: interface.clone(),
            state: BusState::LinkLost,
            last_feedback: BusFeedback::default(),
            consecutive_bad: 0,
            stats: CycleStats::default(),
            last_recovery: None,
            probes_left: 0,
            phase_lock: DcPhaseLock::new(period_ns, lead_ns),
            pending_dc_time_ns: None,
            outage_fault: None,
            last_fault: None,
            outage_received: 0,
            answered_at: None,
            last_recovery_ms: None,
            al_state: [0; AXIS_COUNT],
            check: FeedbackCheck::new(limits),
            implausible: None,
            frames_this_cycle: 0,
            fresh_outage: false,
        };
        // A lost frame is retried by ethercrab; a start-up that still
        // fails on a timeout starts over from INIT a few times.
        let mut attempt = 1;
        let mut first: Option<String> = None;
        loop {
            match starter.bring_up() {
                Ok((g, warnings)) => {
                    bus.group = Some(g);
                    bus.state = BusState::Running;
                    *starter.warnings.lock().unwrap_or_else(|e| e.into_inner()) = warnings;
                    break;
                }
                Err(e) if attempt < starter.config.startup_attempts && e.is_timeout() => {
                    first.get_or_insert_with(|| e.to_string());
                    attempt += 1;
                    // Let replies still in flight arrive (and be refused)
                    // before the next attempt reuses the frame indices: a
                    // late reply must not be taken for a new request's.
                    std::thread::sleep(startup_retry_pause(&starter.config));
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
        let (s, h) = (starter, handoff);
        bus.worker = Some(
            std::thread::Builder::new()
                .name(format!("ecat-recovery-{interface}"))
                .spawn(move || recovery_thread(s, h))
                .map_err(|source| EthercatError::Interface {
                    interface: interface.to_string(),
                    source,
                })?,
        );
        Ok(bus)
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

    /// The fallbacks the last successful start-up took (e.g. a drive whose
    /// sync mode object is read-only), one line each, naming the drive.
    pub fn startup_warnings(&self) -> Vec<String> {
        self.starter
            .warnings
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// The full text of the last failed recovery attempt (not for the
    /// real-time path: it copies a string).
    pub fn last_recovery_error(&self) -> Option<String> {
        self.starter
            .last_error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Each drive's settings in use (its drive model's or the default).
    pub fn profiles(&self) -> &[DriveProfile] {
        &self.starter.profiles
    }

    /// One cyclic exchange with the cyclic deadline: LRW of the process
    /// image plus an AL status read of every drive, and with DC drift
    /// compensation the FRMW of the reference clock's system time first
    /// (ethercrab `tx_rx_dc`).
    fn tx_rx(&self) -> Result<Response, ethercrab::error::Error> {
        let md = self.starter.maindevice;
        let g = self
            .group
            .as_ref()
            .ok_or(ethercrab::error::Error::Internal)?;
        let within = Duration::from_micros(self.starter.config.pdu_timeout_us);
        let late = ethercrab::error::Error::Timeout(ethercrab::error::TimeoutError::Pdu);
        match g {
            RunningGroup::Dc(g) if self.starter.config.dc_drift_compensation => {
                block_on_within(g.tx_rx_dc(md), within)
                    .unwrap_or(Err(late))
                    .map(Response::Dc)
            }
            RunningGroup::Dc(g) => block_on_within(g.tx_rx(md), within)
                .unwrap_or(Err(late))
                .map(Response::Plain),
            RunningGroup::NoDc(g) => block_on_within(g.tx_rx(md), within)
                .unwrap_or(Err(late))
                .map(Response::Plain),
        }
    }

    /// Whether the cyclic exchange runs with per-cycle DC drift
    /// compensation (`dc_sync0` and `dc_drift_compensation` on, and the
    /// drives support DC).
    pub fn dc_compensating(&self) -> bool {
        self.starter.config.dc_drift_compensation && matches!(self.group, Some(RunningGroup::Dc(_)))
    }

    /// The last cycle's DC measurement (frame lead before SYNC0, its error,
    /// the correction), with DC drift compensation.
    pub fn dc_cycle(&self) -> Option<DcCycle> {
        self.phase_lock.last()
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
        &self.starter.config
    }

    /// The cause of the last outage or refusal (kept after recovery).
    pub fn last_fault(&self) -> Option<BusFault> {
        self.last_fault
    }

    /// Time from the segment answering again to every drive in OP at the
    /// last recovery (ms).
    pub fn last_recovery_ms(&self) -> Option<u32> {
        self.last_recovery_ms
    }

    /// Reads an object of one axis's drive by SDO (any state; mailbox
    /// traffic shares the bus with the cyclic frames).
    pub fn sdo_read_u32(&self, axis: AxisId, index: u16, sub: u8) -> Result<u32, EthercatError> {
        self.sdo(axis, index, sub, "read", None)
            .map(|v| v.unwrap_or(0))
    }

    fn not_running(&self, what: &str) -> EthercatError {
        EthercatError::Bus {
            during: what.into(),
            step: None,
            kind: FaultKind::Other("bus not running"),
            position: None,
            message: "bus not running (recovery under way)".into(),
        }
    }

    fn sdo_error(
        axis: AxisId,
        position: u16,
        action: &'static str,
        index: u16,
        sub: u8,
    ) -> impl Fn(ethercrab::error::Error) -> EthercatError {
        move |e| EthercatError::Sdo {
            axis,
            position,
            action,
            index,
            sub,
            step: StartupStep::PdoMapping,
            code: abort_code(&e),
            message: e.to_string(),
        }
    }

    /// Reads an `N`-byte object (e.g. a string) of one axis's drive by SDO;
    /// longer than 4 bytes travels as a normal (not expedited) upload.
    pub fn sdo_read_bytes<const N: usize>(
        &self,
        axis: AxisId,
        index: u16,
        sub: u8,
    ) -> Result<[u8; N], EthercatError> {
        let position = self.starter.config.drives[axis.index()].position;
        let g = self.group.as_ref().ok_or_else(|| self.not_running("SDO"))?;
        let md = self.starter.maindevice;
        with_group!(g, g => {
            let sd = g.subdevice(md, position as usize).map_err(bus_err(StartupStep::DriveMap, 0))?;
            block_on(sd.sdo_read::<[u8; N]>(index, sub)).map_err(Self::sdo_error(axis, position, "read", index, sub))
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
        let position = self.starter.config.drives[axis.index()].position;
        let g = self.group.as_ref().ok_or_else(|| self.not_running("SDO"))?;
        let md = self.starter.maindevice;
        let err = Self::sdo_error(axis, position, action, index, sub);
        with_group!(g, g => {
            let sd = g.subdevice(md, position as usize).map_err(bus_err(StartupStep::DriveMap, 0))?;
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
        let timeout_s = self.starter.config.enable_timeout_s;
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
            std::thread::sleep(Duration::from_secs_f64(self.starter.config.cycle_period_s));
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
            std::thread::sleep(Duration::from_secs_f64(self.starter.config.cycle_period_s));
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
            timeout_s: cycles as f64 * self.starter.config.cycle_period_s,
        })
    }

    /// Takes the recovery thread's result, if one is waiting.
    fn collect_recovery(&mut self) {
        let Some(r) = self.handoff.take_result() else {
            return;
        };
        let now = Instant::now();
        self.last_recovery = Some(now);
        if let Some(d) = r.diagnosis {
            self.outage_fault = Some(d);
            self.last_fault = Some(d);
        }
        self.group = r.group;
        match r.outcome {
            Ok(how) => {
                match how {
                    Recovered::Resumed => {}
                    Recovered::Acknowledged(n) => self.stats.al_acknowledged += n,
                    Recovered::Reinitialised => {
                        self.stats.reinits += 1;
                        // A new SYNC0 start time: the phase is measured afresh.
                        self.phase_lock.reset();
                        self.pending_dc_time_ns = None;
                        self.check.reset();
                    }
                }
                self.state = BusState::Running;
                self.consecutive_bad = 0;
                self.probes_left = 0;
                let since = self.answered_at.take().unwrap_or(now);
                let ms = now.duration_since(since).as_millis().min(u32::MAX as u128) as u32;
                self.last_recovery_ms = Some(ms);
                self.outage_fault = None;
            }
            Err(f) => {
                self.stats.failed_recoveries += 1;
                self.outage_fault = Some(f);
                self.last_fault = Some(f);
            }
        }
    }

    /// Marks when the segment first answered again in this outage.
    fn note_answers(&mut self) {
        if self.answered_at.is_none()
            && self.transport.link_up()
            && self.transport.stats().received > self.outage_received
        {
            self.answered_at = Some(Instant::now());
        }
    }

    /// Enters an outage (or a drive-not-operational state) with `cause`.
    fn begin_outage(&mut self, state: BusState, cause: BusFault) {
        if self.state == BusState::Running {
            self.outage_received = self.transport.stats().received;
            self.answered_at = None;
            self.fresh_outage = true;
        }
        self.state = state;
        self.outage_fault = Some(cause);
        self.last_fault = Some(cause);
    }

    /// One exchange in [`BusState::LinkLost`]: back to Running if every
    /// drive answered in OP with the full working counter. Returns whether
    /// the segment answered at all.
    fn probe(&mut self) -> bool {
        self.frames_this_cycle += 1;
        match self.tx_rx() {
            Ok(r) if r.all_op() && r.working_counter() == self.starter.expected_wkc => {
                self.state = BusState::Running;
                self.consecutive_bad = 0;
                self.outage_fault = None;
                true
            }
            Ok(_) => true,
            Err(_) => false,
        }
    }

    fn bad_cycle(&mut self, err: BusError, feedback: &mut BusFeedback) -> Result<(), BusError> {
        self.stats.bad_cycles += 1;
        self.consecutive_bad += 1;
        self.stats.longest_bad_run = self.stats.longest_bad_run.max(self.consecutive_bad);
        *feedback = self.last_feedback;
        if self.consecutive_bad <= self.starter.config.bad_cycle_budget {
            self.stats.ridden_through += 1;
            return Ok(());
        }
        let link_up = self.transport.link_up();
        let cause = if link_up {
            err.cause()
        } else {
            BusFault::cyclic(FaultKind::LinkDown)
        };
        self.begin_outage(BusState::LinkLost, cause);
        self.probes_left = PROBE_CYCLES;
        if !link_up {
            return Err(BusError::LinkDown {
                interface: self.interface.clone(),
            });
        }
        Err(err)
    }

    /// The error of a cycle in an outage: link down, the probe's timeout,
    /// or the outage's cause as the recovery thread last saw it.
    fn outage_error(&self, silent_probe: bool) -> BusError {
        if !self.transport.link_up() {
            return BusError::LinkDown {
                interface: self.interface.clone(),
            };
        }
        if silent_probe {
            return BusError::Timeout {
                timeout_us: self.starter.config.pdu_timeout_us,
            };
        }
        BusError::Fault(
            self.outage_fault
                .unwrap_or(BusFault::cyclic(FaultKind::Other(
                    "EtherCAT segment not running (recovery under way)",
                ))),
        )
    }
}

impl DriveBus for EthercatBus {
    fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError> {
        self.stats.cycles += 1;
        self.frames_this_cycle = 0;
        self.collect_recovery();
        let auto = self.starter.config.auto_reinit;
        if self.state != BusState::Running {
            // Early in a link loss, with the group still here: one probe
            // exchange; resumes if every drive kept OP, tells whether the
            // segment answers at all.
            let probed = auto
                && self.state == BusState::LinkLost
                && self.probes_left > 0
                && self.group.is_some()
                && self.handoff.idle()
                && self.transport.link_up();
            let mut answered = false;
            if probed {
                self.probes_left -= 1;
                answered = self.probe();
            }
            if self.state != BusState::Running {
                self.stats.outage_cycles += 1;
                self.stats.max_frames_per_exchange = self
                    .stats
                    .max_frames_per_exchange
                    .max(self.frames_this_cycle);
                self.note_answers();
                let silent_probe = probed && !answered;
                // At once for a new outage or a segment that answers
                // again, else one attempt per RECOVERY_PAUSE.
                let due = answered
                    || self.fresh_outage
                    || self
                        .last_recovery
                        .is_none_or(|t| t.elapsed() > RECOVERY_PAUSE);
                if auto && due && !silent_probe && self.handoff.idle() && self.transport.link_up() {
                    // The recovery thread takes the group (if any) and
                    // gives one back when it is done.
                    let job = Job {
                        group: self.group.take(),
                    };
                    match self.handoff.post(job) {
                        Ok(()) => self.fresh_outage = false,
                        Err(job) => self.group = job.group,
                    }
                }
                *feedback = self.last_feedback;
                return Err(self.outage_error(silent_probe));
            }
        }
        let md = self.starter.maindevice;
        if let Some(g) = self.group.as_ref() {
            for (k, d) in self.starter.config.drives.iter().enumerate() {
                with_group!(g, g => {
                    if let Ok(sd) = g.subdevice(md, d.position as usize) {
                        let mut out = sd.outputs_raw_mut();
                        self.starter.layouts[k].encode(&commands[k], self.starter.config.position_offset_m[k], &mut out);
                    }
                });
            }
        }
        self.frames_this_cycle += 1;
        self.stats.max_frames_per_exchange = self
            .stats
            .max_frames_per_exchange
            .max(self.frames_this_cycle);
        let resp = match self.tx_rx() {
            Ok(r) => {
                self.pending_dc_time_ns = r.dc_system_time_ns();
                r
            }
            Err(ethercrab::error::Error::Timeout(_)) => {
                return self.bad_cycle(
                    BusError::Timeout {
                        timeout_us: self.starter.config.pdu_timeout_us,
                    },
                    feedback,
                );
            }
            Err(_) => {
                return self.bad_cycle(
                    BusError::Backend(std::borrow::Cow::Borrowed(
                        "EtherCAT exchange failed (frame refused by the bus library)",
                    )),
                    feedback,
                );
            }
        };
        for (k, d) in self.starter.config.drives.iter().enumerate() {
            self.al_state[k] = resp
                .states()
                .get(d.position as usize)
                .map_or(0, |s| state_bits(*s));
        }
        // A drive that is not in OP does not follow its targets: report it
        // at once (no ride-through); the recovery thread reads its AL code.
        for (k, d) in self.starter.config.drives.iter().enumerate() {
            let st = resp.states().get(d.position as usize).copied();
            if st != Some(SubDeviceState::Op) {
                let cause = BusFault {
                    kind: FaultKind::AlState {
                        state: st.map_or(0, state_bits),
                        error: false,
                        al_status_code: None,
                    },
                    axis: AxisId::from_index(k),
                    position: Some(d.position),
                    step: None,
                };
                self.begin_outage(BusState::DriveNotOperational, cause);
                *feedback = self.last_feedback;
                return Err(BusError::Fault(cause));
            }
        }
        if resp.working_counter() != self.starter.expected_wkc {
            return self.bad_cycle(
                BusError::WorkingCounter {
                    expected: self.starter.expected_wkc,
                    got: resp.working_counter(),
                },
                feedback,
            );
        }
        if let Some(g) = self.group.as_ref() {
            for (k, d) in self.starter.config.drives.iter().enumerate() {
                with_group!(g, g => {
                    if let Ok(sd) = g.subdevice(md, d.position as usize) {
                        let inp = sd.inputs_raw();
                        feedback.axes[k] = self.starter.layouts[k].decode(&inp, self.starter.config.position_offset_m[k]);
                    }
                });
            }
        }
        self.last_feedback = *feedback;
        self.consecutive_bad = 0;
        if self.starter.config.plausibility_check {
            if let Some(f) = self.implausible {
                // Held until every power stage is off: then judged afresh.
                if feedback
                    .axes
                    .iter()
                    .all(|a| !a.status_word.state().power_stage_on())
                {
                    self.implausible = None;
                    self.check.reset();
                } else {
                    return Err(BusError::Fault(f));
                }
            }
            if let Err((axis, why)) = self.check.observe(commands, feedback) {
                let f = BusFault {
                    kind: FaultKind::Implausible(why),
                    axis: Some(axis),
                    position: Some(self.starter.config.drives[axis.index()].position),
                    step: None,
                };
                self.implausible = Some(f);
                self.last_fault = Some(f);
                return Err(BusError::Fault(f));
            }
        }
        Ok(())
    }

    fn cycle_period_s(&self) -> f64 {
        self.starter.config.cycle_period_s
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

    fn bus_status(&self) -> Option<BusStatus> {
        let state = match self.state {
            BusState::Running if self.consecutive_bad > 0 => BusLinkState::RidingThrough,
            BusState::Running => BusLinkState::Running,
            _ if self.starter.config.auto_reinit => BusLinkState::Recovering,
            _ => BusLinkState::Down,
        };
        Some(BusStatus {
            state,
            cycles: self.stats.cycles,
            bad_cycles: self.stats.bad_cycles,
            reinits: self.stats.reinits,
            failed_recoveries: self.stats.failed_recoveries,
            late_replies: self.transport.stats().rejected,
            last_fault: self.last_fault,
            last_recovery_ms: self.last_recovery_ms,
            al_state: self.al_state,
        })
    }
}
