//! Key handling and control requests, independent of the terminal.

use ipc::{ControlKind, ControlRequest, ControlResponse, Mode, RejectReason, JOINT_ALL};

/// What a key asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing.
    None,
    /// Send these requests (label shown in the status line).
    Send(&'static str, Vec<ControlRequest>),
    /// Leave the monitor.
    Quit,
}

/// Key state: E-stop confirmation, joint selection, Kp step.
#[derive(Debug, Clone)]
pub struct Keys {
    /// Waiting for y/n after `e`.
    pub confirm_estop: bool,
    /// Joint that +/- change; `None`: all three.
    pub joint: Option<usize>,
    /// Multiplicative Kp step (+: ×(1+step), −: ÷(1+step)).
    pub kp_step: f32,
    next_id: u64,
}

impl Keys {
    /// Kp step 10 %, all joints.
    pub fn new(kp_step: f32) -> Keys {
        Keys {
            confirm_estop: false,
            joint: None,
            kp_step,
            next_id: 0,
        }
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    fn one(&mut self, label: &'static str, kind: ControlKind) -> Action {
        let id = self.id();
        Action::Send(label, vec![ControlRequest::new(id, kind)])
    }

    /// A key press; `kp` is the gain in the newest state (for +/-).
    pub fn on_key(&mut self, c: char, kp: Option<[f32; 3]>) -> Action {
        if self.confirm_estop {
            self.confirm_estop = false;
            return match c {
                'y' | 'Y' => self.one("E-STOP", ControlKind::EStop),
                _ => Action::None,
            };
        }
        match c {
            'q' => Action::Quit,
            'p' => self.one("pause", ControlKind::Pause),
            'r' => self.one("resume", ControlKind::Resume),
            's' => self.one("stop", ControlKind::Stop),
            'e' | 'E' => {
                self.confirm_estop = true;
                Action::None
            }
            '1' | '2' | '3' => {
                self.joint = Some(c as usize - '1' as usize);
                Action::None
            }
            'a' => {
                self.joint = None;
                Action::None
            }
            '+' | '=' | '-' | '_' => {
                let Some(kp) = kp else {
                    return Action::None;
                };
                let f = if c == '+' || c == '=' {
                    1.0 + self.kp_step
                } else {
                    1.0 / (1.0 + self.kp_step)
                };
                let label = if f > 1.0 { "Kp up" } else { "Kp down" };
                let joints: Vec<usize> = match self.joint {
                    Some(j) => vec![j],
                    None => vec![0, 1, 2],
                };
                let reqs = joints
                    .into_iter()
                    .map(|j| {
                        let id = self.id();
                        ControlRequest::set_kp(id, j as u8, kp[j] * f)
                    })
                    .collect();
                Action::Send(label, reqs)
            }
            _ => Action::None,
        }
    }
}

/// Whether a key's requests may all go now, beside `unanswered` ones: a
/// client has at most `MAX_ACTIVE_REQUESTS_PER_CLIENT` unanswered, and a
/// key's requests go all or none (+/- on all joints is three: sent in
/// part, they left the joints at different gains). An e-stop is always
/// tried.
pub fn all_fit(unanswered: usize, reqs: &[ControlRequest]) -> bool {
    reqs.iter().any(|r| r.kind() == Some(ControlKind::EStop))
        || unanswered + reqs.len() <= ipc::control_qos::MAX_ACTIVE_REQUESTS_PER_CLIENT
}

/// Status text of a response.
pub fn describe(label: &str, r: &ControlResponse) -> String {
    let mode = Mode::from_u8(r.mode).map(Mode::name).unwrap_or("?");
    if r.is_accepted() {
        format!(
            "{label}: accepted (mode {mode}, Kp {:.3}/{:.3}/{:.3})",
            r.kp[0], r.kp[1], r.kp[2]
        )
    } else {
        let why = RejectReason::from_u8(r.reason)
            .map(|x| x.name().to_owned())
            .unwrap_or_else(|| format!("reason {}", r.reason));
        format!("{label}: REJECTED ({why}, mode {mode})")
    }
}

/// Why a monitor has no client of `control` (the service's name), from the
/// error that refused it: the status line and the log say so, and that the
/// e-stop still works (it goes to rdbd as SIGUSR1 then).
pub fn control_unavailable(control: &str, error: &str) -> String {
    let why = if error.contains("ExceedsMaxSupportedClients") {
        format!(
            "control is full: {control} already has its {} clients (monitors, tools); pause, \
             resume, stop and Kp need one of them closed",
            ipc::control_qos::MAX_CLIENTS
        )
    } else {
        format!("control is unavailable ({error})")
    };
    format!("{why}; the e-stop still works (sent to rdbd as SIGUSR1)")
}

/// Why a monitor has no reader of `state` (the service's name), from the
/// error that refused it, when the reason is that the service is full: then
/// the UI still starts, e-stop only ([`estop_only_lines`]). `None`: another
/// error, which ends the monitor.
pub fn state_full(state: &str, error: &str) -> Option<String> {
    error.contains("ExceedsMaxSupportedSubscribers").then(|| {
        format!(
            "{state} is full: it already has its {} readers (rdb-log, monitors, the bridge), so \
             this monitor cannot show the run; close one of them to watch",
            ipc::state_qos::MAX_SUBSCRIBERS
        )
    })
}

/// The screen of a monitor that cannot read the state (`state_full`'s text):
/// that, what control allows (`control`: the [`control_unavailable`] text
/// when there is no client), and that its e-stop key still works.
pub fn estop_only_lines(state_full: &str, control: Result<(), &str>) -> Vec<String> {
    let control = match control {
        Ok(()) => "control is available: e sends the e-stop through control (as SIGUSR1 if \
                   control refuses it); p, r and s work too, unseen here"
            .to_owned(),
        Err(why) => why.to_owned(),
    };
    vec![
        "E-STOP ONLY".to_owned(),
        state_full.to_owned(),
        control,
        "Press e, then y, to e-stop the run (the same key as always); q quits.".to_owned(),
    ]
}

/// `JOINT_ALL` re-exported for callers building requests by hand.
pub const ALL_JOINTS: u8 = JOINT_ALL;

#[cfg(test)]
mod tests {
    use super::*;

    /// Review (2026-12-25): 60 presses of `+` 2 ms apart left Kp at
    /// 0.673/0.505/0.161: three requests a press, four unanswered at most,
    /// and the ones that did not fit were dropped one by one.
    #[test]
    fn a_keys_requests_go_all_or_none_and_an_estop_always() {
        let mut keys = Keys::new(0.1);
        let Action::Send(_, all) = keys.on_key('+', Some([0.1; 3])) else {
            panic!("+ on all joints sends");
        };
        assert_eq!(all.len(), 3);
        let max = ipc::control_qos::MAX_ACTIVE_REQUESTS_PER_CLIENT;
        assert!(all_fit(max - 3, &all));
        for unanswered in max - 2..=max + 1 {
            assert!(!all_fit(unanswered, &all), "{unanswered}");
        }
        let Action::Send(_, one) = keys.on_key('p', None) else {
            panic!("p sends");
        };
        assert!(all_fit(max - 1, &one) && !all_fit(max, &one));
        keys.on_key('e', None);
        let Action::Send(_, estop) = keys.on_key('y', None) else {
            panic!("a confirmed e-stop sends");
        };
        assert!(all_fit(max + 10, &estop));
    }

    #[test]
    fn a_full_control_service_is_named_and_the_estop_said_to_work() {
        let full = control_unavailable(
            "rdb/control",
            "creating a client on \"rdb/control\" failed: ExceedsMaxSupportedClients",
        );
        assert!(
            full.starts_with("control is full: rdb/control already has its 8 clients"),
            "{full}"
        );
        assert!(full.ends_with("the e-stop still works (sent to rdbd as SIGUSR1)"));
        let other = control_unavailable("rdb/control", "no such service");
        assert!(other.starts_with("control is unavailable (no such service)"));
    }

    #[test]
    fn a_full_state_service_means_estop_only_and_other_errors_do_not() {
        let full = state_full(
            "rdb/state",
            "creating a subscriber on \"rdb/state\" failed: ExceedsMaxSupportedSubscribers",
        )
        .expect("full is e-stop only");
        assert!(
            full.starts_with("rdb/state is full: it already has its 8 readers"),
            "{full}"
        );
        assert!(full.contains("cannot show the run"), "{full}");
        assert_eq!(
            state_full("rdb/state", "opening \"rdb/state\": shm gone"),
            None
        );

        let with_client = estop_only_lines(&full, Ok(()));
        assert_eq!(with_client[0], "E-STOP ONLY");
        assert_eq!(with_client[1], full);
        assert!(with_client[2].starts_with("control is available"));
        assert!(with_client[3].contains("Press e, then y"));
        let why = control_unavailable("rdb/control", "ExceedsMaxSupportedClients");
        let without = estop_only_lines(&full, Err(&why));
        assert!(without[2].starts_with("control is full"), "{}", without[2]);
        assert!(without[2].ends_with("(sent to rdbd as SIGUSR1)"));
    }

    #[test]
    fn estop_needs_confirmation() {
        let mut k = Keys::new(0.1);
        assert_eq!(k.on_key('e', None), Action::None);
        assert!(k.confirm_estop);
        assert_eq!(k.on_key('n', None), Action::None);
        assert!(!k.confirm_estop);
        k.on_key('e', None);
        match k.on_key('y', None) {
            Action::Send(_, r) => assert_eq!(r[0].kind(), Some(ControlKind::EStop)),
            a => panic!("{a:?}"),
        }
    }

    #[test]
    fn kp_steps_per_joint_or_all() {
        let mut k = Keys::new(0.1);
        assert_eq!(k.on_key('+', None), Action::None, "no state yet");
        match k.on_key('+', Some([1.0, 2.0, 4.0])) {
            Action::Send(_, r) => {
                assert_eq!(r.len(), 3);
                assert!((r[2].value - 4.4).abs() < 1e-6);
                assert_eq!(r[2].joint, 2);
            }
            a => panic!("{a:?}"),
        }
        k.on_key('2', None);
        match k.on_key('-', Some([1.0, 2.2, 4.0])) {
            Action::Send(_, r) => {
                assert_eq!(r.len(), 1);
                assert_eq!(r[0].joint, 1);
                assert!((r[0].value - 2.0).abs() < 1e-6);
            }
            a => panic!("{a:?}"),
        }
        assert_eq!(k.on_key('q', None), Action::Quit);
    }
}
