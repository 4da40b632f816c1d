//! Indirect foot-force estimation for Octopus III (paper sections 3.3 and
//! 4.1): the three motor currents of each leg, minus the actuator and thigh
//! model terms that are not contact, mapped through the leg's force Jacobian
//! to the force the environment applies to the foot; and contact detection
//! (touchdown, obstacle) on that force.
//!
//! Pure: no clock, no I/O, no allocation per cycle. Build a
//! [`ContactEstimation`] (or a [`ForceEstimator`] and a [`ContactDetector`])
//! from the robot description and an [`EstimationConfig`], then call
//! `update` once per control cycle.
//!
//! ```
//! use octopus_bus::BusFeedback;
//! use octopus_estimation::{ContactEstimation, EstimationConfig, EstimatorInput};
//! use octopus_robot::RobotDescription;
//!
//! let robot = RobotDescription::octopus3();
//! let config = EstimationConfig::from_toml_str(
//!     "[filter]\nkind = \"butterworth\"\n",
//!     std::path::Path::new("estimation.toml"),
//! )?;
//! let mut sensing = ContactEstimation::new(&robot, &config)?;
//!
//! // Every cycle, after the bus exchange (here: all actuators mid-stroke).
//! let mut feedback = BusFeedback::default();
//! for axis in feedback.axes.iter_mut() {
//!     axis.position_m = 0.85;
//! }
//! let input = EstimatorInput::from_bus(&feedback);
//! let (estimate, events) = sensing.update(&input)?;
//! let rm = &estimate.legs[4];
//! println!("RM foot force in the body frame: {} N", rm.force_body_n);
//! for e in events.iter() {
//!     println!("{e}");
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod attitude;
mod calibration;
mod config;
mod contact;
mod estimator;
pub mod filter;
#[cfg(feature = "report")]
pub mod report;

pub use attitude::{Attitude, AttitudeConfig, AttitudeEstimate, AttitudeEstimator};
pub use calibration::{Calibration, CalibrationError, config_id};
pub use config::{
    CalibrationConfig, CompensationConfig, ConfigError, ContactConfig, EstimationConfig,
    FilterConfig, FilterKind, MAX_DEBOUNCE_CYCLES, MAX_FIR_TAPS,
};
pub use contact::{
    ContactDetector, ContactError, ContactEvent, ContactEventKind, ContactEvents, LegContact,
    MAX_EVENTS_PER_CYCLE,
};
pub use estimator::{
    CalibrationStatus, EstimateError, EstimatorInput, ForceEstimate, ForceEstimator, LegEstimate,
    ModelTerms,
};

use octopus_robot::RobotDescription;

/// The estimator and the detector run together: the usual per-cycle entry point.
#[derive(Debug, Clone)]
pub struct ContactEstimation {
    /// The force estimator.
    pub estimator: ForceEstimator,
    /// The contact detector fed with its body-frame forces.
    pub detector: ContactDetector,
}

impl ContactEstimation {
    /// Both, for a robot and a config (validated here).
    pub fn new(desc: &RobotDescription, config: &EstimationConfig) -> Result<Self, ConfigError> {
        Ok(ContactEstimation {
            estimator: ForceEstimator::new(desc, config)?,
            detector: ContactDetector::new(&config.contact),
        })
    }

    /// One cycle: estimate, then detect on the body-frame forces (with the
    /// estimate's cycle index). On an error the detector is not fed and keeps
    /// its state.
    pub fn update(
        &mut self,
        input: &EstimatorInput,
    ) -> Result<(&ForceEstimate, &ContactEvents), EstimateError> {
        let est = self.estimator.update(input)?;
        let events = self.detector.update(est.cycle, &est.forces_body_n());
        Ok((est, events))
    }
}
