//! SIGUSR1 e-stops the runs under way (issue 18 item 1), in its own test
//! process: the signal reaches every stop signal of the process.

use daemon::run::requests::{install_estop_signal, StopLevel, StopSignal};

#[test]
fn an_estop_signal_raises_the_stop_signals_made_before_it_not_after() {
    install_estop_signal().unwrap();
    let before = StopSignal::new();
    assert_eq!(before.level(), StopLevel::None);
    nix::sys::signal::raise(ipc::ESTOP_SIGNAL).unwrap();
    assert_eq!(before.level(), StopLevel::Now);
    assert_eq!(
        StopSignal::new().level(),
        StopLevel::None,
        "a later run's signal"
    );
}
