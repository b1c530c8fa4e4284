//! rdb-mon: a reader of rdbd's shared memory that never disturbs it.
//!
//! * [`model::Model`]: newest state, plot histories, own losses, staleness.
//! * [`print`]: the stable `--print` line.
//! * [`app::Keys`]: keys to control requests (E-stop asks y/n).
//! * [`ui`]: ratatui drawing.

#![warn(missing_docs)]

pub mod app;
pub mod model;
pub mod print;
pub mod ui;
