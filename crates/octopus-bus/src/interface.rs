//! The per-cycle exchange between the controller and a drive backend.

use crate::cia402::{ControlWord, StatusWord};
use octopus_robot::{AXIS_COUNT, AxisId};

/// CiA 402 modes of operation (object 0x6060). Only the ones octopus uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(i8)]
pub enum OperationMode {
    /// No mode selected (drives power up like this).
    #[default]
    None = 0,
    /// Cyclic synchronous position: a new target every cycle.
    CyclicSyncPosition = 8,
}

/// What the controller sends one drive each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveCommand {
    /// Target actuator length (m), object 0x607A after scaling.
    pub target_position_m: f64,
    /// CiA 402 control word (0x6040).
    pub control_word: ControlWord,
    /// Mode of operation (0x6060).
    pub mode: OperationMode,
}

/// What one drive reports each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveFeedback {
    /// Actual actuator length (m), 0x6064 after scaling.
    pub position_m: f64,
    /// Actual actuator velocity (m/s), 0x606C after scaling.
    pub velocity_m_s: f64,
    /// Motor current (A), signed: positive drives the actuator outward.
    pub current_a: f64,
    /// CiA 402 status word (0x6041).
    pub status_word: StatusWord,
    /// Error code (0x603F), 0 when no error.
    pub error_code: u16,
}

/// The feedback of all 18 drives for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusFeedback {
    /// Per axis, in [`AxisId`] index order.
    pub axes: [DriveFeedback; AXIS_COUNT],
}

impl Default for BusFeedback {
    fn default() -> Self {
        BusFeedback {
            axes: [DriveFeedback::default(); AXIS_COUNT],
        }
    }
}

/// Why a cycle's exchange failed. Each names what went wrong and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BusError {
    /// No (valid) reply arrived in time.
    #[error("bus cycle timed out: no valid reply within {timeout_us} us")]
    Timeout {
        /// The budget that ran out (µs).
        timeout_us: u64,
    },
    /// The working counter says not every drive took part.
    #[error("working counter {got}, expected {expected}: some drives did not exchange data")]
    WorkingCounter {
        /// What a full exchange gives.
        expected: u16,
        /// What came back.
        got: u16,
    },
    /// The link (network interface) is down.
    #[error("link down on {interface}")]
    LinkDown {
        /// The interface name (shared: building the error must not
        /// allocate on the real-time path).
        interface: std::sync::Arc<str>,
    },
    /// A drive left its operational bus state (e.g. EtherCAT OP → SAFE-OP).
    #[error("{axis}: bus state {state} (AL status code {al_status_code:#06x})")]
    DriveBusState {
        /// The drive.
        axis: AxisId,
        /// The state it is in now (e.g. "SAFE-OP + error").
        state: &'static str,
        /// The AL status code it reports.
        al_status_code: u16,
    },
    /// The backend rode through a bad cycle itself (see
    /// [`DriveBus::feedback_fresh`]): the feedback is the last good one
    /// again. The daemon hands such a cycle to the controller as this error.
    #[error("bad cycle ridden through by the backend: feedback repeated from the last good cycle")]
    RiddenThrough,
    /// Anything else the backend reports, with its own message (static
    /// where it can be, so that reporting it does not allocate).
    #[error("{0}")]
    Backend(std::borrow::Cow<'static, str>),
    /// A bus fault with its full cause (drive, step, AL status code,
    /// working counter, timeout), e.g. while the bus recovers.
    #[error("{0}")]
    Fault(crate::fault::BusFault),
}

impl BusError {
    /// The cause as a `Copy` value for status, events and telemetry
    /// (allocation-free).
    pub fn cause(&self) -> crate::fault::BusFault {
        use crate::fault::{BusFault, FaultKind};
        match self {
            BusError::Timeout { timeout_us } => BusFault::cyclic(FaultKind::Timeout {
                timeout_us: *timeout_us,
            }),
            BusError::WorkingCounter { expected, got } => {
                BusFault::cyclic(FaultKind::WorkingCounter {
                    expected: *expected,
                    got: *got,
                })
            }
            BusError::LinkDown { .. } => BusFault::cyclic(FaultKind::LinkDown),
            BusError::DriveBusState {
                axis,
                state,
                al_status_code,
            } => {
                let bits = match state.split(' ').next().unwrap_or("") {
                    "INIT" => 1,
                    "PRE-OP" => 2,
                    "BOOT" => 3,
                    "SAFE-OP" => 4,
                    "OP" => 8,
                    _ => 0,
                };
                BusFault {
                    axis: Some(*axis),
                    ..BusFault::cyclic(FaultKind::AlState {
                        state: bits,
                        error: state.ends_with("error"),
                        al_status_code: Some(*al_status_code),
                    })
                }
            }
            BusError::RiddenThrough => {
                BusFault::cyclic(FaultKind::Other("bad cycle ridden through by the backend"))
            }
            BusError::Backend(std::borrow::Cow::Borrowed(s)) => {
                BusFault::cyclic(FaultKind::Other(s))
            }
            BusError::Backend(std::borrow::Cow::Owned(_)) => {
                BusFault::cyclic(FaultKind::Other("backend error (see the log)"))
            }
            BusError::Fault(f) => *f,
        }
    }
}

/// A drive backend: simulated robot, EtherCAT segment, …
///
/// `exchange` is called once per control cycle from the real-time thread; it
/// must not allocate, lock or block beyond the bus I/O itself.
pub trait DriveBus {
    /// Sends `commands` and fills `feedback` with the drives' latest state.
    ///
    /// On error `feedback` holds the last known values and the controller
    /// decides (ride through or safe stop) from the error.
    fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError>;

    /// The control period this backend runs at (s); 0.001 for 1 kHz.
    fn cycle_period_s(&self) -> f64;

    /// How far the control loop should move its next wake-up (ns;
    /// positive: later), to keep its cycle aligned with a clock the bus
    /// runs on (EtherCAT distributed clocks: the frame at a fixed lead
    /// before SYNC0). Call once per cycle, after [`exchange`](Self::exchange),
    /// with how late this cycle's wake-up was (`wake_latency_ns`, 0 if
    /// unknown): the bus discounts it, so a thread that woke late does not
    /// move the schedule, which was right. Returns the correction derived
    /// from that exchange, then 0 until the next one. The default (buses
    /// paced by the host's clock alone) is 0. Must not allocate: it runs on
    /// the real-time path.
    fn cycle_correction_ns(&mut self, wake_latency_ns: u64) -> i64 {
        let _ = wake_latency_ns;
        0
    }

    /// Whether the last [`exchange`](Self::exchange) read new feedback. A
    /// backend that rides through a bad cycle itself (returns `Ok` with the
    /// previous feedback, as EtherCAT does within its bad-cycle budget)
    /// returns false for that cycle, so that the controller treats the
    /// repeated reading as stale, not as axes that stopped moving (the
    /// frozen-feedback rule), and counts the cycle against its own bus
    /// fault budget. The default (backends that report every bad cycle as
    /// an error) is true.
    fn feedback_fresh(&self) -> bool {
        true
    }

    /// The bus's state, counters and last fault for `status` (None:
    /// backends without a bus of their own, e.g. the simulated robot).
    /// Must not allocate: called on the real-time path.
    fn bus_status(&self) -> Option<crate::fault::BusStatus> {
        None
    }
}
