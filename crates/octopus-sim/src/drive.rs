//! One simulated servo drive in cyclic synchronous position (CSP) mode:
//! CiA 402 state machine, position loop, PI velocity loop, ideal current
//! loop with saturation at peak current, brake, following-error fault and
//! injected faults.
//!
//! Motor force at the screw from current follows the paper's Eq. 18–19,
//! F = η·Kt·I·2π/S (S = lead/gear), in both directions.

use octopus_bus::cia402::{Cia402Device, Cia402State, StatusWord};
use octopus_bus::{DriveCommand, DriveFeedback, OperationMode};

/// CiA 402 error code for a following error (0x8611).
pub const ERROR_FOLLOWING: u16 = 0x8611;
/// Error code an injected drive fault reports unless the scenario gives one
/// (0xFF00: manufacturer specific).
pub const ERROR_INJECTED_DEFAULT: u16 = 0xFF00;

/// What a drive does with its actuator while its power stage is off
/// (switch-on disabled, ready, switched on, fault reaction and fault).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PowerOffBehaviour {
    /// The holding brake grips the screw: the actuator stays where it is as
    /// long as the load is below the brake's holding force. Default: the real
    /// robot has brakes, so it stands before the drives are enabled.
    Brake,
    /// No brake: the actuator is back-driven by its load against friction
    /// and its own inertia (the robot sinks onto its end stops).
    FreeWheel,
}

/// Servo tuning and limits of the simulated drives (same for all 18).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveConfig {
    /// Position-loop bandwidth (Hz): Kp = 2π·f (1/s).
    pub position_bandwidth_hz: f64,
    /// Velocity-loop bandwidth (Hz): Kv = m_r·2π·f, Ki = Kv·2π·f/4.
    pub velocity_bandwidth_hz: f64,
    /// Following-error window (m).
    pub following_error_window_m: f64,
    /// How long the error may stay outside the window before the drive faults (s).
    pub following_error_timeout_s: f64,
    /// Standard deviation of the measurement noise on the reported current (A).
    pub current_noise_a: f64,
    /// Resolution of the reported current (A); 0 disables quantisation.
    pub current_quantum_a: f64,
    /// Brake or free-wheel while the power stage is off.
    pub power_off: PowerOffBehaviour,
    /// Largest load the brake holds before it slips (N).
    pub brake_holding_force_n: f64,
    /// Stiffness of the mechanical end stops at the stroke limits (N/m).
    pub end_stop_stiffness_n_per_m: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            position_bandwidth_hz: 15.0,
            velocity_bandwidth_hz: 60.0,
            following_error_window_m: 0.02,
            following_error_timeout_s: 0.02,
            current_noise_a: 0.01,
            current_quantum_a: 0.001,
            power_off: PowerOffBehaviour::Brake,
            brake_holding_force_n: 20_000.0,
            end_stop_stiffness_n_per_m: 1.0e7,
        }
    }
}

/// Constants of one axis, from the robot description.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisConstants {
    /// Screw force per ampere (N/A), η·Kt·2π/S.
    pub force_per_amp_n: f64,
    /// Peak current (A).
    pub peak_current_a: f64,
    /// Maximum actuator speed (m/s).
    pub max_speed_m_s: f64,
    /// Reflected inertia at the screw (kg).
    pub reflected_inertia_kg: f64,
    /// Encoder counts per metre.
    pub counts_per_m: f64,
}

/// A fault injected into a drive, active from `at_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectedFault {
    /// The drive faults with this error code (the cause clears at once, so a
    /// fault reset recovers it).
    DriveFault {
        /// Error code reported in 0x603F.
        error_code: u16,
    },
    /// The reported current jumps by `amplitude_a` for `duration_s` (a
    /// measurement glitch; the motor force is unaffected).
    CurrentSpike {
        /// Added current (A).
        amplitude_a: f64,
        /// How long (s).
        duration_s: f64,
    },
    /// The encoder freezes for `duration_s` (infinite: for good): the drive's
    /// own loops and its feedback see the frozen position and zero velocity.
    StuckEncoder {
        /// How long (s).
        duration_s: f64,
    },
}

/// What the drive does to its actuator during one physics sub-step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// Motor force at the screw, positive outward (N).
    pub motor_force_n: f64,
    /// The brake grips the screw.
    pub braked: bool,
}

/// One simulated drive.
#[derive(Debug, Clone, PartialEq)]
pub struct SimDrive {
    device: Cia402Device,
    mode: OperationMode,
    /// Target interpolation over the cycle: from `from_m` to `to_m`.
    from_m: f64,
    to_m: f64,
    /// Velocity feed-forward from the target's change (m/s).
    feed_forward_m_s: f64,
    /// Position reference while enabled but not following (quick stop, other mode).
    hold_m: f64,
    integrator_n: f64,
    following_time_s: f64,
    following_error: bool,
    error_code: u16,
    current_a: f64,
    /// Sum and count of this cycle's sub-step currents: the feedback reports
    /// their mean, as a drive reports its current filtered over the period.
    current_sum_a: f64,
    current_samples: u32,
    /// Sum of this cycle's sub-step velocities: the reported velocity is their
    /// mean too, so current and velocity describe the same interval.
    velocity_sum_m_s: f64,
    saturated: bool,
    stuck_at_m: Option<f64>,
    stuck_until_s: f64,
    spike_a: f64,
    spike_until_s: f64,
    /// The status word has shown "fault reaction active" once: the reaction
    /// (power stage off) completes at the start of the next cycle.
    reaction_reported: bool,
}

impl Default for SimDrive {
    fn default() -> Self {
        Self::new()
    }
}

impl SimDrive {
    /// A drive just powered up (not ready to switch on; brake applied).
    pub fn new() -> Self {
        SimDrive {
            device: Cia402Device::new(),
            mode: OperationMode::None,
            from_m: 0.0,
            to_m: 0.0,
            feed_forward_m_s: 0.0,
            hold_m: 0.0,
            integrator_n: 0.0,
            following_time_s: 0.0,
            following_error: false,
            error_code: 0,
            current_a: 0.0,
            current_sum_a: 0.0,
            current_samples: 0,
            velocity_sum_m_s: 0.0,
            saturated: false,
            stuck_at_m: None,
            stuck_until_s: 0.0,
            spike_a: 0.0,
            spike_until_s: 0.0,
            reaction_reported: false,
        }
    }

    /// The CiA 402 state.
    pub fn state(&self) -> Cia402State {
        self.device.state()
    }

    /// The actual motor current (A), positive outward, before measurement noise.
    pub fn current_a(&self) -> f64 {
        self.current_a
    }

    /// What the encoder reads for a true length `x_m`.
    fn encoder(&self, x_m: f64, c: &AxisConstants) -> f64 {
        let x = self.stuck_at_m.unwrap_or(x_m);
        (x * c.counts_per_m).round() / c.counts_per_m
    }

    fn following(&self) -> bool {
        self.device.state() == Cia402State::OperationEnabled
            && self.mode == OperationMode::CyclicSyncPosition
    }

    /// Applies an injected fault at time `t_s`; `x_m` is the true length.
    pub fn inject(&mut self, fault: &InjectedFault, t_s: f64, x_m: f64) {
        match *fault {
            InjectedFault::DriveFault { error_code } => self.fault(error_code),
            InjectedFault::CurrentSpike {
                amplitude_a,
                duration_s,
            } => {
                self.spike_a = amplitude_a;
                self.spike_until_s = t_s + duration_s;
            }
            InjectedFault::StuckEncoder { duration_s } => {
                self.stuck_at_m = Some(x_m);
                self.stuck_until_s = t_s + duration_s;
            }
        }
    }

    fn fault(&mut self, code: u16) {
        if !matches!(
            self.device.state(),
            Cia402State::Fault | Cia402State::FaultReactionActive
        ) {
            self.error_code = code;
        }
        self.device.raise_fault();
    }

    /// Start of a control cycle at time `t_s`: takes the command, steps the
    /// state machine. `x_m` is the true actuator length, `period_s` the cycle.
    pub fn begin_cycle(
        &mut self,
        cmd: &DriveCommand,
        t_s: f64,
        x_m: f64,
        period_s: f64,
        c: &AxisConstants,
    ) {
        if self.stuck_at_m.is_some() && t_s >= self.stuck_until_s {
            self.stuck_at_m = None;
        }
        self.current_sum_a = 0.0;
        self.current_samples = 0;
        self.velocity_sum_m_s = 0.0;
        // The fault reaction (power stage off, brake per config) is reported
        // for one cycle, then the drive is in fault.
        if self.reaction_reported {
            self.device.fault_reaction_done();
            self.reaction_reported = false;
        }
        let before = self.device.state();
        let was_following = self.following();
        let after = self.device.step(cmd.control_word, false);
        if after == Cia402State::SwitchOnDisabled && before == Cia402State::Fault {
            self.error_code = 0;
            self.following_error = false;
        }
        let measured = self.encoder(x_m, c);
        if after == Cia402State::OperationEnabled && before != Cia402State::OperationEnabled {
            // Enabling: the loops start from where the actuator is.
            self.integrator_n = 0.0;
            self.hold_m = measured;
            self.to_m = measured;
            self.following_time_s = 0.0;
        }
        self.mode = cmd.mode;
        if self.following() {
            self.from_m = if was_following {
                self.to_m
            } else {
                self.hold_m
            };
            self.to_m = cmd.target_position_m;
            self.feed_forward_m_s = (self.to_m - self.from_m) / period_s;
        } else if was_following {
            // Quick stop or mode change: hold where the reference was.
            self.hold_m = self.to_m;
        }
        if !self.device.state().power_stage_on() {
            self.integrator_n = 0.0;
        }
    }

    /// One physics sub-step: `frac` ∈ (0, 1] is how far through the cycle the
    /// sub-step ends, `x_m`, `v_m_s` the true actuator state.
    pub fn substep(
        &mut self,
        cfg: &DriveConfig,
        c: &AxisConstants,
        frac: f64,
        dt_s: f64,
        x_m: f64,
        v_m_s: f64,
    ) -> DriveOutput {
        self.velocity_sum_m_s += v_m_s;
        let state = self.device.state();
        let powered = matches!(
            state,
            Cia402State::OperationEnabled | Cia402State::QuickStopActive
        );
        if !powered {
            self.current_a = 0.0;
            self.current_samples += 1;
            self.saturated = false;
            return DriveOutput {
                motor_force_n: 0.0,
                braked: cfg.power_off == PowerOffBehaviour::Brake,
            };
        }
        let (reference, ff) = if self.following() {
            (
                self.from_m + (self.to_m - self.from_m) * frac,
                self.feed_forward_m_s,
            )
        } else {
            (self.hold_m, 0.0)
        };
        let x = self.encoder(x_m, c);
        let v = if self.stuck_at_m.is_some() {
            0.0
        } else {
            v_m_s
        };
        let wp = std::f64::consts::TAU * cfg.position_bandwidth_hz;
        let wv = std::f64::consts::TAU * cfg.velocity_bandwidth_hz;
        let kv = c.reflected_inertia_kg * wv;
        let ki = kv * wv / 4.0;
        let v_cmd = (wp * (reference - x) + ff).clamp(-c.max_speed_m_s, c.max_speed_m_s);
        let ev = v_cmd - v;
        let f_peak = c.peak_current_a * c.force_per_amp_n;
        let f_unsat = kv * ev + self.integrator_n + ki * ev * dt_s;
        // Anti-windup: integrate only while the output is not saturated.
        if f_unsat.abs() < f_peak {
            self.integrator_n += ki * ev * dt_s;
        }
        let f_cmd = kv * ev + self.integrator_n;
        let mut i_cmd = f_cmd / c.force_per_amp_n;
        // Voltage limit: near top speed the back-EMF leaves no headroom, so the
        // force in the direction of motion fades to zero at 1.1 x max speed.
        if i_cmd * v_m_s > 0.0 && v_m_s.abs() > c.max_speed_m_s {
            let fade = (1.0 - (v_m_s.abs() - c.max_speed_m_s) / (0.1 * c.max_speed_m_s)).max(0.0);
            i_cmd *= fade;
        }
        self.saturated = i_cmd.abs() > c.peak_current_a;
        self.current_a = i_cmd.clamp(-c.peak_current_a, c.peak_current_a);
        self.current_sum_a += self.current_a;
        self.current_samples += 1;
        DriveOutput {
            motor_force_n: self.current_a * c.force_per_amp_n,
            braked: false,
        }
    }

    /// End of a control cycle: following-error supervision and the feedback.
    /// `noise_a` is this cycle's current-noise sample (already scaled).
    #[allow(clippy::too_many_arguments)]
    pub fn end_cycle(
        &mut self,
        cfg: &DriveConfig,
        c: &AxisConstants,
        t_s: f64,
        period_s: f64,
        x_m: f64,
        v_m_s: f64,
        noise_a: f64,
    ) -> DriveFeedback {
        let measured = self.encoder(x_m, c);
        let following = self.following();
        let err = if following { self.to_m - measured } else { 0.0 };
        self.following_error = following && err.abs() > cfg.following_error_window_m;
        if self.following_error {
            self.following_time_s += period_s;
            if self.following_time_s > cfg.following_error_timeout_s {
                self.fault(ERROR_FOLLOWING);
            }
        } else {
            self.following_time_s = 0.0;
        }
        let mut bits = self.device.status_bits();
        if self.device.state() == Cia402State::FaultReactionActive {
            self.reaction_reported = true;
        }
        if following {
            bits |= StatusWord::FOLLOWS_TARGET;
            if err.abs() < 1e-4 {
                bits |= StatusWord::TARGET_REACHED;
            }
        }
        if self.following_error {
            bits |= StatusWord::FOLLOWING_ERROR;
        }
        if self.saturated {
            bits |= StatusWord::INTERNAL_LIMIT;
        }
        let spike = if t_s < self.spike_until_s {
            self.spike_a
        } else {
            0.0
        };
        let mean_a = if self.current_samples > 0 {
            self.current_sum_a / self.current_samples as f64
        } else {
            self.current_a
        };
        let mut i = mean_a + noise_a + spike;
        if cfg.current_quantum_a > 0.0 {
            i = (i / cfg.current_quantum_a).round() * cfg.current_quantum_a;
        }
        DriveFeedback {
            position_m: measured,
            velocity_m_s: if self.stuck_at_m.is_some() {
                0.0
            } else if self.current_samples > 0 {
                self.velocity_sum_m_s / self.current_samples as f64
            } else {
                v_m_s
            },
            current_a: i,
            status_word: StatusWord(bits),
            error_code: self.error_code,
        }
    }

    /// Whether the drive follows CSP targets now (operation enabled, CSP mode).
    pub fn follows_target(&self) -> bool {
        self.following()
    }

    /// Whether the drive is in fault or fault reaction.
    pub fn is_faulted(&self) -> bool {
        matches!(
            self.device.state(),
            Cia402State::Fault | Cia402State::FaultReactionActive
        )
    }
}
