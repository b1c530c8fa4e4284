//! PTY helpers.
