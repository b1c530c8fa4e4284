//! Loading a recording so that Ctrl-C and SIGTERM still work: a long run's
//! file takes seconds to a minute to read and decode (a 14 s run takes
//! 0.1 s; the largest file a replay accepts, [`files::RECORDING`], is
//! hours of run), and rdbd's handler only raises a flag, which the load
//! itself never looks at.

use super::recording::{Recording, RecordingError};
use daemon::run::requests::{StopLevel, StopSignal};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

/// How often the wait for a load looks at the stop signal: well inside the
/// second a user waits for Ctrl-C to act.
const STOP_POLL: Duration = Duration::from_millis(20);

/// Why a recording did not load.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{}: stopped while loading (Ctrl-C or SIGTERM): nothing was replayed", path.display())]
    Stopped { path: PathBuf },
    #[error("{}: cannot start the thread that loads it: {source}", path.display())]
    Thread {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// [`Recording::load`], given up as soon as `stop` rises. The load runs on a
/// thread of its own, which is left to finish or die with the process: the
/// caller is about to end.
pub fn load_unless_stopped(file: &Path, stop: &StopSignal) -> Result<Recording, LoadError> {
    let path = file.to_owned();
    let loading = path.clone();
    match unless_stopped(stop, move || Recording::load(&loading)) {
        Ok(Some(recording)) => Ok(recording?),
        Ok(None) => Err(LoadError::Stopped { path }),
        Err(source) => Err(LoadError::Thread { path, source }),
    }
}

/// `work()` on another thread, waited for until `stop` rises (`None`). A
/// panic in `work` is this thread's.
fn unless_stopped<T: Send + 'static>(
    stop: &StopSignal,
    work: impl FnOnce() -> T + Send + 'static,
) -> std::io::Result<Option<T>> {
    let (done, result) = mpsc::sync_channel(1);
    let worker = std::thread::Builder::new()
        .name("rdbd-load".into())
        .spawn(move || {
            let _ = done.send(work());
        })?;
    loop {
        match result.recv_timeout(STOP_POLL) {
            Ok(value) => return Ok(Some(value)),
            Err(RecvTimeoutError::Timeout) if stop.level() == StopLevel::None => {}
            Err(RecvTimeoutError::Timeout) => return Ok(None),
            Err(RecvTimeoutError::Disconnected) => match worker.join() {
                Err(panic) => std::panic::resume_unwind(panic),
                Ok(()) => unreachable!("the worker sends before it ends"),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_finished_load_is_returned() {
        let stop = StopSignal::new();
        assert_eq!(unless_stopped(&stop, || 7).unwrap(), Some(7));
    }

    /// The load of a long run, as a load that never ends: a stop (raised
    /// before or during it) ends the wait within a poll.
    #[test]
    fn a_stop_ends_the_wait_for_a_load_that_goes_on() {
        let stop = StopSignal::new();
        stop.raise(StopLevel::Orderly);
        let (_never, forever) = mpsc::channel::<()>();
        let started = Instant::now();
        let got = unless_stopped(&stop, move || forever.recv()).unwrap();
        assert!(got.is_none());
        assert!(
            started.elapsed() < Duration::from_secs(1),
            "{:?}",
            started.elapsed()
        );
    }

    #[test]
    fn a_panic_in_the_load_is_the_callers() {
        let stop = StopSignal::new();
        let e =
            std::panic::catch_unwind(|| unless_stopped(&stop, || panic!("bad file"))).unwrap_err();
        assert_eq!(e.downcast_ref::<&str>(), Some(&"bad file"));
    }
}
