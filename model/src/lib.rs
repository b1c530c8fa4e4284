//! The RDB model: robot description, kinematics (paper eqs 1-3 and 8-10),
//! joint-path generation (eqs 4-10), trajectories and gaits.
//!
//! Pure: no I/O, no clock, so everything here is unit- and property-testable
//! and the daemon's controller can call it without surprises.

// Index loops over joints 0..3 read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod check;
pub mod format;
pub mod gait;
pub mod kinematics;
pub mod pathgen;
pub mod robot;
pub mod scene;
pub mod summary;
pub mod trajectory;

pub use check::{PathProblem, ProblemKind};
pub use gait::{Gait, GaitKind, GaitParams, GaitStep};
pub use kinematics::{
    grounded_link, rim_candidates, rim_span, CgOffset, Kinematics, RimArc, RimContact,
};
/// The 2-vector type of the kinematics (ᶜr, rim points), for callers without nalgebra.
pub use nalgebra::Vector2;
pub use pathgen::{generate, Active, Generator, JointPath, Objective, PathSample, PathSpec};
pub use robot::{Robot, RobotError};
pub use summary::PathSummary;
pub use trajectory::{RollingPlayback, Setpoint, Trajectory, TrajectoryName};
