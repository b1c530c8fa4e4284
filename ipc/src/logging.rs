//! How every rdb process logs: through `tracing`, to stderr, filtered by
//! `RUST_LOG` (default `info`), as text (coloured on a terminal) or as one
//! JSON object per line (`--log-format json`, for journald and scripts).
//! iceoryx2's own messages are routed into the same subscriber (target
//! `iceoryx2`).
//!
//! rdbd's loop thread never logs: its bus thread turns the loop's counters
//! and events into log lines.

use std::io::IsTerminal;
use std::str::FromStr;

use tracing_subscriber::EnvFilter;

/// The output format of the log (`--log-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LogFormat {
    /// Human-readable lines, coloured when stderr is a terminal.
    #[default]
    Text,
    /// One JSON object per line: timestamp, level, target, fields.
    Json,
}

impl FromStr for LogFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "text" => Ok(LogFormat::Text),
            "json" => Ok(LogFormat::Json),
            other => Err(format!("{other:?}: expected text or json")),
        }
    }
}

impl std::fmt::Display for LogFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LogFormat::Text => "text",
            LogFormat::Json => "json",
        })
    }
}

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

/// Installs the process's log subscriber (call first thing in `main`). A
/// second call, or a subscriber installed before, is left as it is.
///
/// iceoryx2 logs below `Error` only when `IOX2_LOG_LEVEL` asks (it otherwise
/// warns at every start that no config file exists).
pub fn init(format: LogFormat) {
    static TO_TRACING: IceoryxToTracing = IceoryxToTracing;
    iceoryx2_log::set_logger(&TO_TRACING);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_parse_and_print_as_the_flag_spells_them() {
        for f in [LogFormat::Text, LogFormat::Json] {
            assert_eq!(f.to_string().parse::<LogFormat>(), Ok(f));
        }
        let e = "xml".parse::<LogFormat>().unwrap_err();
        assert!(e.contains("xml") && e.contains("text or json"), "{e}");
    }
}
