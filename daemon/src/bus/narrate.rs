//! The run, told as log lines: the bus thread shows every state and event
//! that passes through it to a [`Narrator`], which says what a person
//! watching the log should learn (mode changes, faults, requests, a stale
//! link, late wake-ups). The loop thread itself never logs.

use ipc::{ControlKind, Event, EventKind, Mode, RejectReason, ResponseStatus, State};

/// How loud a note is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warn,
    Error,
}

/// One log line, with the cycle it is about.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    pub level: Level,
    pub cycle: u64,
    pub text: String,
}

impl Note {
    fn new(level: Level, cycle: u64, text: impl Into<String>) -> Note {
        Note {
            level,
            cycle,
            text: text.into(),
        }
    }

    /// Writes it through tracing (target `rdbd::run`).
    pub fn emit(&self) {
        let (cycle, text) = (self.cycle, self.text.as_str());
        match self.level {
            Level::Debug => tracing::debug!(target: "rdbd::run", cycle, "{text}"),
            Level::Info => tracing::info!(target: "rdbd::run", cycle, "{text}"),
            Level::Warn => tracing::warn!(target: "rdbd::run", cycle, "{text}"),
            Level::Error => tracing::error!(target: "rdbd::run", cycle, "{text}"),
        }
    }
}

/// A wake-up this late is a pause of the whole machine (the hypervisor),
/// worth a warning; shorter overruns are debug lines.
const PAUSE_PERIODS: u64 = 10;

/// No sample for this long is a lost link (docs/protocol.md's 20 ms rule)
/// and a warning; shorter gaps (a pty's jitter) are debug lines.
const LOST_LINK_NS: u64 = 20_000_000;

/// Remembers what the log has said, so that it reports changes, not states.
#[derive(Debug, Default)]
pub struct Narrator {
    stale: bool,
    /// Run time (`t_run_ns`, on the deadline grid) the stale stretch began at.
    stale_since_ns: u64,
    /// The current stale stretch was long enough to be told as lost.
    stale_told: bool,
    missed: u64,
    samples_lost: u64,
    /// The read error kind of the previous cycle (0: none).
    read_error: u8,
    resets: u32,
    reconnects: u32,
    /// CRC and frame errors told so far, and the cycle of the last line
    /// about them (they can come every cycle on a noisy line).
    errors_told: (u32, u32),
    errors_told_at: Option<u64>,
}

/// At most one line about CRC and frame errors per this many cycles.
const ERROR_LINE_EVERY: u64 = 1000;

impl Narrator {
    /// What one cycle's state adds to the log (most add nothing).
    pub fn on_state(&mut self, s: &State) -> Vec<Note> {
        let mut notes = Vec::new();
        let stale = s.fault_flags & ipc::fault::LINK_LOST != 0;
        if stale && !self.stale {
            self.stale_since_ns = s.t_run_ns;
            self.stale_told = false;
        }
        // Run time, not cycles: a stretch the loop slept through counts too.
        let stale_for_ns = s.t_run_ns.saturating_sub(self.stale_since_ns);
        let stale_for = stale_for_ns / 1_000_000;
        if stale && !self.stale_told && stale_for_ns >= LOST_LINK_NS {
            self.stale_told = true;
            notes.push(Note::new(
                Level::Warn,
                s.cycle,
                format!("link lost: no sample from the board for {stale_for} ms; PWM held at zero"),
            ));
        } else if !stale && self.stale {
            let (level, what) = if self.stale_told {
                (Level::Info, "link back")
            } else {
                (Level::Debug, "link: samples late")
            };
            notes.push(Note::new(
                level,
                s.cycle,
                format!("{what}: no sample for {stale_for} ms"),
            ));
        }
        self.stale = stale;
        if s.missed_ticks > self.missed {
            let n = s.missed_ticks - self.missed;
            let level = if n >= PAUSE_PERIODS {
                Level::Warn
            } else {
                Level::Debug
            };
            notes.push(Note::new(
                level,
                s.cycle,
                format!(
                    "loop woke {:.1} ms late: {n} periods missed ({} in the run)",
                    s.timing.wake_latency_ns as f64 / 1e6,
                    s.missed_ticks
                ),
            ));
        }
        self.missed = s.missed_ticks;
        if s.samples_lost > self.samples_lost {
            notes.push(Note::new(
                Level::Debug,
                s.cycle,
                format!(
                    "link: {} samples lost ({} in the run)",
                    s.samples_lost - self.samples_lost,
                    s.samples_lost
                ),
            ));
        }
        self.samples_lost = s.samples_lost;
        self.link_notes(s, &mut notes);
        notes
    }

    /// Board resets, reconnects, read failures by kind, CRC and frame errors.
    fn link_notes(&mut self, s: &State, notes: &mut Vec<Note>) {
        if s.link_board_resets > self.resets {
            notes.push(Note::new(
                Level::Warn,
                s.cycle,
                format!(
                    "board reset (its outputs are off; {} in the run)",
                    s.link_board_resets
                ),
            ));
        }
        self.resets = s.link_board_resets;
        if s.link_reconnects > self.reconnects {
            notes.push(Note::new(
                Level::Info,
                s.cycle,
                format!(
                    "link: reconnected, handshake done ({} in the run)",
                    s.link_reconnects
                ),
            ));
        }
        self.reconnects = s.link_reconnects;
        if s.read_error != self.read_error && s.read_error != 0 {
            let kind = ipc::LinkErrorKind::from_u8(s.read_error).map_or_else(
                || format!("kind {}", s.read_error),
                |k| k.name().to_string(),
            );
            notes.push(Note::new(
                Level::Warn,
                s.cycle,
                format!("board read failed: {kind}"),
            ));
        }
        self.read_error = s.read_error;
        let errors = (s.link_crc_errors, s.link_frame_errors);
        let due = self
            .errors_told_at
            .is_none_or(|at| s.cycle >= at + ERROR_LINE_EVERY);
        if errors != self.errors_told && due {
            notes.push(Note::new(
                Level::Warn,
                s.cycle,
                format!(
                    "link: {} CRC errors and {} frame errors from the board so far",
                    errors.0, errors.1
                ),
            ));
            self.errors_told = errors;
            self.errors_told_at = Some(s.cycle);
        }
    }

    /// What an event adds to the log.
    pub fn on_event(&mut self, e: &Event) -> Option<Note> {
        let mode = |b: u8| Mode::from_u8(b).map_or("Unknown", Mode::name);
        let (level, text) = match e.kind()? {
            EventKind::RunStart => (
                Level::Info,
                format!("run {} starts: {}", e.run_id, e.text()),
            ),
            EventKind::RunEnd => (
                Level::Info,
                format!(
                    "run {} ends ({:?}) after {:.3} s",
                    e.run_id,
                    ipc::RunEndReason::from_u32(e.code),
                    e.values[3]
                ),
            ),
            EventKind::ModeChange => (
                Level::Info,
                format!("mode {} -> {}", mode(e.code as u8), mode(e.key)),
            ),
            EventKind::Fault => (Level::Error, format!("fault: {}", e.text())),
            EventKind::ControlAck => ack_note(e),
            EventKind::Message => (
                match ipc::MessageLevel::from_u8(e.key) {
                    Some(ipc::MessageLevel::Info) => Level::Info,
                    Some(ipc::MessageLevel::Warning) => Level::Warn,
                    _ => Level::Error,
                },
                e.text().to_string(),
            ),
            EventKind::RunInfo | EventKind::Gap => return None,
        };
        Some(Note::new(level, e.cycle, text))
    }
}

fn ack_note(e: &Event) -> (Level, String) {
    let kind = ControlKind::from_u8(e.code as u8)
        .map_or_else(|| format!("kind {}", e.code), |k| format!("{k:?}"));
    let what = match ControlKind::from_u8(e.code as u8) {
        Some(ControlKind::SetKp) => {
            let joint = match e.values[1] as u8 {
                ipc::JOINT_ALL => "all joints".to_string(),
                j => format!("joint {}", j + 1),
            };
            format!("{kind} {} for {joint}", e.values[0])
        }
        _ => kind,
    };
    let source = e.text();
    if e.key == ResponseStatus::Accepted as u8 {
        (Level::Info, format!("request {what} ({source}) accepted"))
    } else {
        let why = RejectReason::from_u8(e.values[2] as u8)
            .map_or_else(|| format!("reason {}", e.values[2]), |r| format!("{r:?}"));
        (
            Level::Warn,
            format!("request {what} ({source}) rejected: {why}"),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc::{ControlRequest, ControlResponse};

    /// Cycle `cycle` of a run that missed no period.
    fn state(cycle: u64) -> State {
        State {
            cycle,
            t_run_ns: cycle * 1_000_000,
            ..State::default()
        }
    }

    #[test]
    fn a_lost_link_warns_once_and_its_return_is_told_a_short_gap_is_a_debug_line() {
        let mut n = Narrator::default();
        assert!(n.on_state(&state(1)).is_empty());
        let stale = |c| State {
            fault_flags: ipc::fault::LINK_LOST,
            ..state(c)
        };
        // Two cycles without a sample: a pty's jitter.
        assert!(n.on_state(&stale(2)).is_empty());
        let back = n.on_state(&state(4));
        assert_eq!(back[0].level, Level::Debug);
        // Twenty: a lost link, told once.
        let told: Vec<Note> = (10..40).flat_map(|c| n.on_state(&stale(c))).collect();
        assert_eq!(told.len(), 1, "{told:?}");
        assert_eq!((told[0].level, told[0].cycle), (Level::Warn, 30));
        assert!(told[0].text.contains("for 20 ms"), "{}", told[0].text);
        let end = n.on_state(&state(60));
        assert_eq!(end[0].level, Level::Info);
        assert!(
            end[0].text.contains("link back: no sample for 50 ms"),
            "{}",
            end[0].text
        );
    }

    /// The loop's cycles are not its run time: a stale stretch the loop
    /// slept through (missed periods) is told in ms of run time.
    #[test]
    fn a_lost_link_is_timed_on_the_deadline_grid_not_by_cycles() {
        let mut n = Narrator::default();
        let stale = |cycle, ms: u64| State {
            fault_flags: ipc::fault::LINK_LOST,
            t_run_ns: ms * 1_000_000,
            ..state(cycle)
        };
        assert!(n.on_state(&stale(100, 100)).is_empty());
        // Three cycles later, 150 ms later: a lost link.
        let told = n.on_state(&stale(103, 250));
        assert_eq!(told.len(), 1, "{told:?}");
        assert!(told[0].text.contains("for 150 ms"), "{}", told[0].text);
        let back = n.on_state(&State {
            t_run_ns: 400_000_000,
            ..state(104)
        });
        assert!(
            back[0].text.contains("link back: no sample for 300 ms"),
            "{}",
            back[0].text
        );
    }

    #[test]
    fn a_machine_pause_warns_and_a_short_overrun_is_a_debug_line() {
        let mut n = Narrator::default();
        let late = |c, missed, latency_ms: u64| {
            let mut s = state(c);
            s.missed_ticks = missed;
            s.timing.wake_latency_ns = latency_ms * 1_000_000;
            s
        };
        let short = n.on_state(&late(10, 2, 2));
        assert_eq!(short[0].level, Level::Debug);
        let pause = n.on_state(&late(11, 189, 187));
        assert_eq!(pause[0].level, Level::Warn);
        assert!(pause[0]
            .text
            .contains("187 periods missed (189 in the run)"));
        assert!(n.on_state(&late(12, 189, 0)).is_empty());
    }

    #[test]
    fn resets_reconnects_and_read_failures_are_told_and_line_errors_at_most_once_a_second() {
        let mut n = Narrator::default();
        let reset = State {
            link_board_resets: 1,
            read_outcome: ipc::ReadOutcome::Failed as u8,
            read_error: ipc::LinkErrorKind::Protocol as u8,
            ..state(5)
        };
        let notes = n.on_state(&reset);
        let texts: Vec<&str> = notes.iter().map(|n| n.text.as_str()).collect();
        assert!(
            texts.iter().any(|t| t.starts_with("board reset")),
            "{texts:?}"
        );
        assert!(texts.contains(&"board read failed: Protocol"), "{texts:?}");
        let back = State {
            link_board_resets: 1,
            link_reconnects: 1,
            ..state(6)
        };
        let notes = n.on_state(&back);
        assert_eq!(notes.len(), 1);
        assert!(notes[0].text.starts_with("link: reconnected"));
        let noisy = |c, crc| State {
            link_board_resets: 1,
            link_reconnects: 1,
            link_crc_errors: crc,
            ..state(c)
        };
        let told: Vec<Note> = (10..2100)
            .flat_map(|c| n.on_state(&noisy(c, c as u32)))
            .collect();
        assert_eq!(told.len(), 3, "one line per 1000 cycles: {told:?}");
        assert!(told[0].text.contains("10 CRC errors"));
    }

    #[test]
    fn requests_say_what_was_asked_from_where_and_why_a_rejection() {
        let mut n = Narrator::default();
        let ack = crate::run::requests::Ack {
            request: ControlRequest::set_kp(7, 1, 0.25),
            response: ControlResponse::rejected(
                7,
                RejectReason::OutOfRange,
                Mode::Running,
                [0.1; 3],
            ),
            source: crate::run::requests::RequestSource::Control,
        };
        let note = n.on_event(&ack.event(1, 500, 0)).unwrap();
        assert_eq!(note.level, Level::Warn);
        assert_eq!(
            note.text,
            "request SetKp 0.25 for joint 2 (control) rejected: OutOfRange"
        );
        assert_eq!(note.cycle, 500);
        let stop = crate::run::requests::Ack {
            request: ControlRequest::new(0, ControlKind::Stop),
            response: ControlResponse::accepted(0, Mode::Done, [0.1; 3]),
            source: crate::run::requests::RequestSource::Signal,
        };
        let note = n.on_event(&stop.event(1, 900, 0)).unwrap();
        assert_eq!(
            (note.level, note.text.as_str()),
            (Level::Info, "request Stop (signal) accepted")
        );
    }

    #[test]
    fn mode_changes_and_faults_are_told_and_run_documents_are_not() {
        let mut n = Narrator::default();
        let mut e = Event::new(EventKind::ModeChange, 1, 30, 0);
        e.key = Mode::Running as u8;
        e.code = Mode::Approach as u32;
        assert_eq!(n.on_event(&e).unwrap().text, "mode Approach -> Running");
        let f = Event::new(EventKind::Fault, 1, 31, 0).with_text("joint 2 outside its limits");
        let note = n.on_event(&f).unwrap();
        assert_eq!(note.level, Level::Error);
        assert!(note.text.contains("joint 2"));
        let info = Event::new(EventKind::RunInfo, 1, 0, 0);
        assert_eq!(n.on_event(&info), None);
    }
}
