//! The built-in estimator and gait configurations (`config/*.toml`, compiled
//! in) and the controller built from them.

use std::path::Path;

use octopus_estimation::EstimationConfig;
use octopus_gait::GaitConfig;
use octopus_robot::RobotDescription;

use crate::controller::{Controller, ControllerError};

/// The estimator defaults (`config/estimation.toml`, built in): the paper's
/// values except where the simulated robot showed they cannot work (see the
/// file's comments and docs/gait-results.md).
pub const DEFAULT_ESTIMATION_TOML: &str = include_str!("../../../config/estimation.toml");
/// The gait defaults (`config/gait.toml`, built in).
pub const DEFAULT_GAIT_TOML: &str = include_str!("../../../config/gait.toml");

/// The built-in estimator configuration.
pub fn estimation() -> Result<EstimationConfig, ControllerError> {
    Ok(EstimationConfig::from_toml_str(
        DEFAULT_ESTIMATION_TOML,
        Path::new("<built-in config/estimation.toml>"),
    )?)
}

/// The built-in gait configuration.
pub fn gait() -> Result<GaitConfig, ControllerError> {
    Ok(GaitConfig::from_toml_str(DEFAULT_GAIT_TOML)?)
}

/// The controller with the built-in estimator and gait configurations and
/// the robot-derived safety limits for a bus of period `dt_s`: what tests,
/// benchmarks and offline simulator runs drive cycle by cycle.
pub fn controller(robot: &RobotDescription, dt_s: f64) -> Result<Controller, ControllerError> {
    Controller::new(robot, &estimation()?, gait()?, dt_s)
}
