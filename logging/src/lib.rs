//! rdb-logging: how every rdb process logs: through `tracing`, to stderr,
//! filtered by `RUST_LOG` (default `info`), as text (coloured on a terminal)
//! or as one JSON object per line (`--log-format json`, for journald and
//! scripts).
//!
//! It may depend on tracing-subscriber and nothing of the workspace, above
//! all not on iceoryx2: rdb-sim and rdb-traj log through it without linking
//! shared memory. The processes that use iceoryx2 also call
//! `ipc::route_iceoryx2_log`, which sends iceoryx2's own messages into the
//! subscriber installed here (target `iceoryx2`).
//!
//! rdbd's loop thread never logs: its bus thread turns the loop's counters
//! and events into log lines.

#![warn(missing_docs)]

use std::io::{IsTerminal, Write};
use std::str::FromStr;

use tracing_subscriber::fmt::MakeWriter;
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

/// Installs the process's log subscriber (call first thing in `main`). A
/// second call, or a subscriber installed before, is left as it is.
pub fn init(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(QuietStderr);
    let _ = match format {
        LogFormat::Text => builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// stderr that never fails: a log line that cannot be written (stderr a
/// closed pipe, as in `rdbd 2>&1 | head`, or a full disk) is dropped.
/// tracing-subscriber reports a failed write by printing to stderr, which
/// panics when stderr is gone, and a panic on the thread that logged it
/// (rdbd's bus thread, the main thread before the report) would cost the
/// run its report.
#[derive(Debug, Clone, Copy, Default)]
pub struct QuietStderr;

impl Write for QuietStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let _ = std::io::stderr().write_all(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let _ = std::io::stderr().flush();
        Ok(())
    }
}

impl<'a> MakeWriter<'a> for QuietStderr {
    type Writer = QuietStderr;
    fn make_writer(&'a self) -> Self::Writer {
        QuietStderr
    }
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
