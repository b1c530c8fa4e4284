//! SerialBoard (in progress).
/// Placeholder.
#[derive(Debug)]
pub struct SerialBoard;
/// Placeholder.
#[derive(Debug)]
pub struct SerialConfig;
