//! The simulated Octopus III: 18 servo drives in cyclic synchronous position
//! mode, the six UP-2UPS leg linkages, the 6-DoF body and a compliant terrain
//! with bricks, behind the [`octopus_bus::DriveBus`] trait.
//!
//! It is the referee for every later test, so its physics is its own: the
//! leg's forward map (a Newton solve of the joint distance equations) and the
//! actuator loads (virtual work on that model, thigh gravity and inertia
//! included) never call the controller's `octopus_kinematics` formulas; only
//! the joint points, masses and drive constants come from the robot
//! description.
//!
//! ```no_run
//! use octopus_bus::{BusFeedback, DriveBus, DriveCommand};
//! use octopus_robot::RobotDescription;
//! use octopus_sim::{Scenario, SimRobot};
//!
//! let desc = RobotDescription::octopus3();
//! let scenario = Scenario::builtin("flat").unwrap();
//! let mut sim = SimRobot::new(&desc, &scenario).unwrap();
//! let mut fb = BusFeedback::default();
//! sim.exchange(&[DriveCommand::default(); 18], &mut fb).unwrap();
//! println!("{:?}", sim.ground_truth().feet[0].contact_force_world_n);
//! ```
//!
//! Start-up: the plant settles for `initial.settle_s` (default 0.5 s) with
//! the brakes applied before t = 0, so the robot starts at rest on its feet;
//! the drives are in "switch on disabled" and hold their brakes until the
//! controller enables them (CiA 402 shutdown → switch on → enable operation).
//!
//! Faults: a scenario's `[[faults]]` (drive fault, current spike, stuck
//! encoder, frame-loss burst) fire at a time or, with `when = "swing"` /
//! `"stance"`, on the first cycle from then on in which the leg is in that
//! phase by the simulator's own ground truth ([`FaultWhen`]), so a test can
//! hit a gait phase whatever the controller's timing. When each fired is in
//! [`GroundTruth::fault_firings`].
#![deny(missing_docs)]

pub mod drive;
mod linkage;
mod robot;
pub mod scenario;
pub mod terrain;
mod truth;

pub use drive::{DriveConfig, InjectedFault, PowerOffBehaviour};
pub use linkage::{LinkagePoints, LinkageState};
pub use robot::{
    CYCLE_PERIOD_S, GRAVITY_M_S2, STANDING_FEET_BODY_M, SimError, SimRobot, UJOINT_LIMIT_RAD,
};
pub use scenario::{
    BUILTIN_SCENARIOS, BodyForceEvent, ExternalForceEvent, FaultEvent, FaultWhen, InitialPose,
    InitialState, MAX_FRAME_LOSS_CYCLES, MAX_HEIGHT_MAP_SIDE, MAX_TERRAIN_ITEMS, Scenario,
    ScenarioError, ScenarioFault,
};
pub use terrain::{
    ContactParameters, FrictionRegion, HeightMap, RotatedBox, SlopePatch, Surface, Terrain,
    TerrainBox,
};
pub use truth::{FaultFiring, FootTruth, GroundTruth, STANCE_LOAD_N, SWING_CLEARANCE_M};
