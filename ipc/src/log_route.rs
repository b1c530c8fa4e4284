//! iceoryx2's own log, routed into `tracing` (target `iceoryx2`), so that it
//! reaches the subscriber `logging::init` installs (rdb-logging) with the
//! same filter and format as every other line of the process.

/// Forwards iceoryx2's log into tracing.
struct IceoryxToTracing;

impl iceoryx2_log::Log for IceoryxToTracing {
    fn log(
        &self,
        level: iceoryx2_log::LogLevel,
        origin: std::fmt::Arguments,
        message: std::fmt::Arguments,
    ) {
        use iceoryx2_log::LogLevel as L;
        match level {
            L::Trace => tracing::trace!(target: "iceoryx2", origin = %origin, "{message}"),
            L::Debug => tracing::debug!(target: "iceoryx2", origin = %origin, "{message}"),
            L::Info => tracing::info!(target: "iceoryx2", origin = %origin, "{message}"),
            L::Warn => tracing::warn!(target: "iceoryx2", origin = %origin, "{message}"),
            L::Error | L::Fatal => {
                tracing::error!(target: "iceoryx2", origin = %origin, "{message}")
            }
        }
    }
}

/// Sends iceoryx2's log into `tracing`: every process that opens shared
/// memory calls it right after `logging::init`.
///
/// iceoryx2 logs below `Error` only when `IOX2_LOG_LEVEL` asks (it otherwise
/// warns at every start that no config file exists).
pub fn route_iceoryx2_log() {
    static TO_TRACING: IceoryxToTracing = IceoryxToTracing;
    iceoryx2_log::set_logger(&TO_TRACING);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}
