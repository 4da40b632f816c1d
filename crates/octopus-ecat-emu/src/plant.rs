//! A simple plant for tests and demos: 18 ideal first-order position
//! followers behind CiA 402 state machines. The simulated robot (crate
//! `octopus-sim`) replaces it for real scenarios.

use octopus_bus::cia402::{Cia402Device, Cia402State, StatusWord};
use octopus_bus::{AXIS_COUNT, BusError, BusFeedback, DriveBus, DriveCommand, OperationMode};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

/// CiA 402 error code the follower reports for an injected fault
/// (0x8611: following error).
pub const FOLLOWING_ERROR_CODE: u16 = 0x8611;

/// A handle to raise faults in a running [`FollowerPlant`] from another
/// thread (bit `k` = axis `k`).
#[derive(Debug, Clone, Default)]
pub struct FaultSwitch(Arc<AtomicU32>);

impl FaultSwitch {
    /// Makes axis `index` fault (its cause stays until cleared).
    pub fn set(&self, index: usize) {
        self.0.fetch_or(1 << index, Ordering::SeqCst);
    }

    /// Removes the cause of axis `index`'s fault.
    pub fn clear(&self, index: usize) {
        self.0.fetch_and(!(1 << index), Ordering::SeqCst);
    }

    fn get(&self, index: usize) -> bool {
        self.0.load(Ordering::SeqCst) & (1 << index) != 0
    }
}

/// 18 axes that follow their CSP target with time constant `tau_s`,
/// starting at `initial_m`; current from F = m·a + c·v (reflected
/// inertia and viscous friction of the description) over N per amp.
#[derive(Debug, Clone)]
pub struct FollowerPlant {
    devices: [Cia402Device; AXIS_COUNT],
    position_m: [f64; AXIS_COUNT],
    velocity_m_s: [f64; AXIS_COUNT],
    period_s: f64,
    tau_s: f64,
    inertia_kg: f64,
    viscous_n_s_per_m: f64,
    force_per_amp_n: f64,
    faults: FaultSwitch,
}

impl FollowerPlant {
    /// Followers at `initial_m` with the description's drive data.
    pub fn new(desc: &octopus_robot::RobotDescription, initial_m: f64, tau_s: f64) -> Self {
        FollowerPlant {
            devices: [Cia402Device::new(); AXIS_COUNT],
            position_m: [initial_m; AXIS_COUNT],
            velocity_m_s: [0.0; AXIS_COUNT],
            period_s: 0.001,
            tau_s,
            inertia_kg: desc.drive.reflected_inertia_kg,
            viscous_n_s_per_m: desc.drive.viscous_friction_n_s_per_m,
            force_per_amp_n: desc.drive.screw_force_per_amp_n(),
            faults: FaultSwitch::default(),
        }
    }

    /// The switch that injects faults.
    pub fn faults(&self) -> FaultSwitch {
        self.faults.clone()
    }
}

impl DriveBus for FollowerPlant {
    fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError> {
        let dt = self.period_s;
        let alpha = (dt / self.tau_s).min(1.0);
        for (i, c) in commands.iter().enumerate() {
            let fault = self.faults.get(i);
            let dev = &mut self.devices[i];
            if fault {
                dev.raise_fault();
            }
            let state = dev.step(c.control_word, fault);
            if state == Cia402State::FaultReactionActive {
                dev.fault_reaction_done();
            }
            let v_old = self.velocity_m_s[i];
            let driving = dev.state() == Cia402State::OperationEnabled
                && c.mode == OperationMode::CyclicSyncPosition;
            let step = if driving {
                (c.target_position_m - self.position_m[i]) * alpha
            } else {
                0.0
            };
            self.position_m[i] += step;
            self.velocity_m_s[i] = step / dt;
            let accel = (self.velocity_m_s[i] - v_old) / dt;
            let force = self.inertia_kg * accel + self.viscous_n_s_per_m * self.velocity_m_s[i];
            let mut sw = dev.status_bits();
            if driving {
                sw |= StatusWord::FOLLOWS_TARGET;
                if (c.target_position_m - self.position_m[i]).abs() < 1e-5 {
                    sw |= StatusWord::TARGET_REACHED;
                }
            }
            let f = &mut feedback.axes[i];
            f.position_m = self.position_m[i];
            f.velocity_m_s = self.velocity_m_s[i];
            f.current_a = if dev.state().power_stage_on() {
                force / self.force_per_amp_n
            } else {
                0.0
            };
            f.status_word = StatusWord(sw);
            f.error_code = if matches!(
                dev.state(),
                Cia402State::Fault | Cia402State::FaultReactionActive
            ) {
                FOLLOWING_ERROR_CODE
            } else {
                0
            };
        }
        Ok(())
    }

    fn cycle_period_s(&self) -> f64 {
        self.period_s
    }
}
