//! rdb-mon: a reader of rdbd's shared memory that never disturbs it.
//!
//! * [`model::Model`]: newest state, plot histories, own losses, staleness,
//!   the run's robot description.
//! * [`print`]: the stable `--print` line.
//! * [`app::Keys`]: keys to control requests (E-stop asks y/n).
//! * [`ui`]: ratatui drawing: the plots (angles in degrees) and the robot
//!   panel (`model::scene`, measured and reference).

#![warn(missing_docs)]

pub mod app;
pub mod model;
pub mod print;
pub mod ui;
