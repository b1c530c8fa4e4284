//! `make soak` (issue 12): rdbd against `rdb-sim --pty` for SOAK_MINUTES
//! (default 10) with each of rdb-sim's fault kinds injected in turn and then
//! mixed, rdb-log and rdb-mon killed with -9 and restarted at random, and
//! rdbd itself killed with -9 and restarted, beside a fault-free reference
//! segment of the same soak. Prints a markdown table, one row per fault
//! kind, and exits 1 if a target is missed: every run ends as its fault
//! should end it (no rdbd hangs or crashes), PWM is zero within 3 cycles of
//! every link fault, every recording rdb-log wrote is readable.
//!
//! How it works (docs/operating.md, "Soak", explains the columns):
//! - One shared-memory prefix for the whole soak. Each fault kind gets a
//!   *segment*, a share of the time, filled with *units* run back to back:
//!   a fresh `rdb-sim --pty --link` with the segment's faults, `rdbd --port
//!   <link> --traj 8mm_30dps` on it to its end (an rdbd killed with -9 is
//!   followed by a second one on the same board and prefix), then rdb-sim is
//!   stopped and its counters read from its `stopped` log line. The
//!   reference segment runs first and last, half its share each.
//! - A witness in this process subscribes to the states as rdb-log does and
//!   sees every cycle of every run, also while rdb-log is dead; the PWM-zero
//!   latency is taken from it and from every recording (`kit::linkfault`).
//! - Each segment records into its own directory. At its end rdb-log is
//!   stopped, `.part` files left are finished with `rdb-log recover`, and
//!   every file is read with `rdb_log::read::read_run` and, if python3 has
//!   the `mcap` package, with Python's reader.
//!
//! - Beside the segments, the endurance pair (soak/endurance.rs): one rdb-log
//!   recording 3-minute runs of rdbd on a board and prefix of their own, their
//!   memory and descriptors sampled every minute (no leak, flat count).
//!
//! SOAK_SEED replays the same plan (faults, their times, the kills); the
//! directory is removed after a soak that met every target, unless
//! SOAK_KEEP=1. Needs the release binaries (`make soak` builds them).

#[path = "soak/endurance.rs"]
mod endurance;

use ipc::{
    GapTracker, LinkErrorKind, Observation, ReadOutcome, ServicePrefix, State, SubscribeOptions,
};
use kit::linkfault::{LinkFault, LinkFaultTracker, MIN_FAULT_CYCLES};
use kit::process::{bin, interrupt, KillOnDrop, Lines};
use kit::rig::{logger_command, missed_beyond_machine, monitor_command, rdbd_port_command};
use serde_json::Value;
use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const TRAJ: &str = "8mm_30dps";
/// Longer than any run may take (one is about 15 s): beyond it, rdbd hung.
const RUN_LIMIT: Duration = Duration::from_secs(90);
/// How often the soak looks at its children (and churns the readers).
const POLL: Duration = Duration::from_millis(20);
const CORRUPT_RATE: f64 = 0.002;
const DROP_RATE: f64 = 0.05;
const STALL_MS: u64 = 150;
const STALL_EVERY_S: f64 = 2.0;
const SHORT_DISCONNECT_MS: u64 = 200;
const LONG_DISCONNECT_MS: u64 = 1500;
/// When a one-shot fault (disconnect, reset, rdbd kill) strikes, s after
/// the unit's start: inside playback (about 0.5 s to 13 s).
const ONE_SHOT_S: (f64, f64) = (3.0, 9.0);

/// splitmix64: a seed gives the same plan every time.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next() >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Days since 1970-01-01 of a civil date (H. Hinnant's algorithm).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = if y >= 0 { y } else { y - 399 } / 400;
    let yoe = y - era * 400;
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// `2026-12-15T18:19:47.122537Z` (tracing's JSON timestamp, UTC) as Unix s.
fn unix_seconds(ts: &str) -> Option<f64> {
    let (date, time) = ts.strip_suffix('Z')?.split_once('T')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let mut t = time.split(':');
    let h: f64 = t.next()?.parse().ok()?;
    let min: f64 = t.next()?.parse().ok()?;
    let s: f64 = t.next()?.parse().ok()?;
    Some(days_from_civil(y, m, day) as f64 * 86_400.0 + h * 3600.0 + min * 60.0 + s)
}

/// Polls `child` until it exits or `limit` passes (then kills it: `None`).
fn wait_until(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let until = Instant::now() + limit;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if Instant::now() >= until {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(POLL);
    }
}

// ---------------------------------------------------------------------------
// What is injected

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    Reference,
    Corruption,
    Drops,
    Stalls,
    Reconnect,
    Disconnect,
    Reset,
    RdbdKill,
    Readers,
    Mixed,
}

const KINDS: [Kind; 10] = [
    Kind::Reference,
    Kind::Corruption,
    Kind::Drops,
    Kind::Stalls,
    Kind::Reconnect,
    Kind::Disconnect,
    Kind::Reset,
    Kind::RdbdKill,
    Kind::Readers,
    Kind::Mixed,
];

impl Kind {
    fn label(self) -> &'static str {
        match self {
            Kind::Reference => "none (reference)",
            Kind::Corruption => "corruption, 0.2 % of bytes",
            Kind::Drops => "drops, 5 % of frames",
            Kind::Stalls => "stalls, 150 ms every 2 s",
            Kind::Reconnect => "disconnect 200 ms, reopen",
            Kind::Disconnect => "disconnect 1.5 s, reopen",
            Kind::Reset => "board reset",
            Kind::RdbdKill => "rdbd kill -9, restart",
            Kind::Readers => "rdb-log, rdb-mon kill -9",
            Kind::Mixed => "mixed",
        }
    }

    fn slug(self) -> &'static str {
        match self {
            Kind::Reference => "reference",
            Kind::Corruption => "corruption",
            Kind::Drops => "drops",
            Kind::Stalls => "stalls",
            Kind::Reconnect => "reconnect",
            Kind::Disconnect => "disconnect",
            Kind::Reset => "reset",
            Kind::RdbdKill => "rdbd-kill",
            Kind::Readers => "readers",
            Kind::Mixed => "mixed",
        }
    }

    /// Share of the soak's time. Units that end in a fault are short.
    fn weight(self) -> f64 {
        match self {
            Kind::Disconnect | Kind::Reset => 0.6,
            Kind::RdbdKill => 1.2,
            Kind::Mixed => 2.0,
            _ => 1.0,
        }
    }

    /// How long readers stay up between kills (s, uniform), if they are killed.
    fn churn(self) -> Option<(f64, f64)> {
        match self {
            Kind::Reference => None,
            Kind::Readers => Some((0.3, 1.5)),
            _ => Some((2.0, 6.0)),
        }
    }
}

/// The one-shot faults; the mixed segment deals those of `MIXED_SHOTS` out,
/// one per unit, from a shuffled deck, so a few units see each.
#[derive(Clone, Copy, Debug)]
enum OneShot {
    Nothing,
    Reconnect,
    Disconnect,
    Reset,
    Kill,
}

const MIXED_SHOTS: [OneShot; 4] = [
    OneShot::Reconnect,
    OneShot::Disconnect,
    OneShot::Reset,
    OneShot::Kill,
];

/// One unit's faults.
#[derive(Clone, Debug, Default)]
struct Plan {
    seed: u64,
    corrupt_rate: f64,
    drop_rate: f64,
    /// (ms, every s)
    stall: Option<(u64, f64)>,
    /// (after s, reopen after ms)
    disconnect: Option<(f64, u64)>,
    reset_after_s: Option<f64>,
    /// Kill the first rdbd this long after its start; a second follows
    /// after `restart_after_s` on the same board.
    kill_after_s: Option<f64>,
    restart_after_s: f64,
}

impl Plan {
    fn new(kind: Kind, rng: &mut Rng, deck: &mut Vec<OneShot>) -> Plan {
        let mut p = Plan {
            seed: rng.next() % 1_000_000,
            restart_after_s: rng.range(0.1, 0.6),
            ..Plan::default()
        };
        let at = rng.range(ONE_SHOT_S.0, ONE_SHOT_S.1);
        let shot = match kind {
            Kind::Reference | Kind::Readers => OneShot::Nothing,
            Kind::Corruption => {
                p.corrupt_rate = CORRUPT_RATE;
                OneShot::Nothing
            }
            Kind::Drops => {
                p.drop_rate = DROP_RATE;
                OneShot::Nothing
            }
            Kind::Stalls => {
                p.stall = Some((STALL_MS, STALL_EVERY_S));
                OneShot::Nothing
            }
            Kind::Reconnect => OneShot::Reconnect,
            Kind::Disconnect => OneShot::Disconnect,
            Kind::Reset => OneShot::Reset,
            Kind::RdbdKill => OneShot::Kill,
            Kind::Mixed => {
                p.corrupt_rate = CORRUPT_RATE / 2.0;
                p.drop_rate = DROP_RATE / 2.0;
                p.stall = Some((100, 3.0));
                if deck.is_empty() {
                    deck.extend(MIXED_SHOTS);
                    for i in (1..deck.len()).rev() {
                        deck.swap(i, rng.below(i + 1));
                    }
                }
                deck.pop().unwrap_or(OneShot::Nothing)
            }
        };
        match shot {
            OneShot::Nothing => {}
            OneShot::Reconnect => p.disconnect = Some((at, SHORT_DISCONNECT_MS)),
            OneShot::Disconnect => p.disconnect = Some((at, LONG_DISCONNECT_MS)),
            OneShot::Reset => p.reset_after_s = Some(at),
            OneShot::Kill => p.kill_after_s = Some(at),
        }
        p
    }

    /// The mixed segment's reset loses its one HELLO (as its drops may):
    /// rdbd must find the reset by asking the silent board.
    fn loses_reset_hello(&self) -> bool {
        self.drop_rate > 0.0
    }

    fn sim_args(&self, link: &Path) -> Vec<String> {
        let mut a = vec![
            "--pty".to_string(),
            "--link".into(),
            link.display().to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--log-format".into(),
            "json".into(),
            "--exit-on-stdin-eof".into(),
        ];
        if self.corrupt_rate > 0.0 {
            a.extend(["--corrupt-rate".into(), self.corrupt_rate.to_string()]);
        }
        if self.drop_rate > 0.0 {
            a.extend(["--drop-rate".into(), self.drop_rate.to_string()]);
        }
        if let Some((ms, every)) = self.stall {
            a.extend([
                "--stall-ms".into(),
                ms.to_string(),
                "--stall-every-s".into(),
                every.to_string(),
            ]);
        }
        if let Some((after, reopen)) = self.disconnect {
            a.extend([
                "--disconnect-after-s".into(),
                format!("{after:.3}"),
                "--reopen-after-ms".into(),
                reopen.to_string(),
            ]);
        }
        if let Some(after) = self.reset_after_s {
            a.extend(["--reset-after-s".into(), format!("{after:.3}")]);
            if self.loses_reset_hello() {
                a.push("--lose-reset-hello".into());
            }
        }
        a
    }

    fn describe(&self) -> String {
        let mut d = format!("seed {}", self.seed);
        if self.corrupt_rate > 0.0 {
            let _ = write!(d, ", corrupt {}", self.corrupt_rate);
        }
        if self.drop_rate > 0.0 {
            let _ = write!(d, ", drop {}", self.drop_rate);
        }
        if let Some((ms, every)) = self.stall {
            let _ = write!(d, ", stall {ms} ms every {every} s");
        }
        if let Some((after, ms)) = self.disconnect {
            let _ = write!(d, ", disconnect at {after:.1} s for {ms} ms");
        }
        if let Some(after) = self.reset_after_s {
            let _ = write!(d, ", reset at {after:.1} s");
            if self.loses_reset_hello() {
                d.push_str(" (its HELLO lost)");
            }
        }
        if let Some(after) = self.kill_after_s {
            let _ = write!(
                d,
                ", rdbd kill -9 at {after:.1} s, restart {:.1} s later",
                self.restart_after_s
            );
        }
        d
    }
}

// ---------------------------------------------------------------------------
// rdb-sim

/// One line of rdb-sim's JSON log.
struct LogLine {
    unix_s: Option<f64>,
    message: String,
    fields: Value,
}

impl LogLine {
    fn parse(line: &str) -> LogLine {
        match serde_json::from_str::<Value>(line) {
            Ok(v) => LogLine {
                unix_s: v["timestamp"].as_str().and_then(unix_seconds),
                message: v["fields"]["message"].as_str().unwrap_or("").to_string(),
                fields: v["fields"].clone(),
            },
            Err(_) => LogLine {
                unix_s: None,
                message: line.to_string(),
                fields: Value::Null,
            },
        }
    }
}

/// `rdb-sim --pty --link LINK` with a plan's faults. Its stdout is read to
/// the end (a reopened board prints another `PTY` line); its log is kept.
struct SimProc {
    child: Child,
    _stdin: ChildStdin,
    _stdout: Lines,
    log: Option<JoinHandle<Vec<LogLine>>>,
}

impl SimProc {
    fn start(plan: &Plan, link: &Path, dir: &Path) -> SimProc {
        let _ = fs::remove_file(link);
        let mut child = Command::new(bin("rdb-sim"))
            .args(plan.sim_args(link))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn rdb-sim");
        let stdin = child.stdin.take().expect("stdin");
        let mut stdout = Lines::read(child.stdout.take().expect("stdout"));
        let stderr = child.stderr.take().expect("stderr");
        let mut raw = File::create(dir.join("rdb-sim.log")).expect("rdb-sim.log");
        let log = std::thread::spawn(move || {
            let mut lines = Vec::new();
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = writeln!(raw, "{line}");
                lines.push(LogLine::parse(&line));
            }
            lines
        });
        stdout.wait_for("rdb-sim's PTY line", Duration::from_secs(20), |l| {
            l.starts_with("PTY ")
        });
        SimProc {
            child,
            _stdin: stdin,
            _stdout: stdout,
            log: Some(log),
        }
    }

    /// SIGINT, then its exit status (`None`: it did not stop within 10 s)
    /// and its whole log.
    fn stop(mut self) -> (Option<ExitStatus>, Vec<LogLine>) {
        interrupt(&self.child);
        let status = wait_until(&mut self.child, Duration::from_secs(10));
        let log = self
            .log
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        (status, log)
    }
}

impl Drop for SimProc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

// ---------------------------------------------------------------------------
// rdb-log and rdb-mon

struct Readers {
    prefix: ServicePrefix,
    logs: PathBuf,
    log_err: PathBuf,
    log: Option<KillOnDrop>,
    mon: Option<KillOnDrop>,
    churn: Option<(f64, f64)>,
    next: Instant,
    kills_log: u32,
    kills_mon: u32,
    /// A reader that exited by itself (not killed by the soak).
    failures: Vec<String>,
}

impl Readers {
    fn start(prefix: &ServicePrefix, dir: &Path, churn: Option<(f64, f64)>) -> Readers {
        let mut r = Readers {
            prefix: prefix.clone(),
            logs: dir.join("logs"),
            log_err: dir.join("rdb-log.log"),
            log: None,
            mon: None,
            churn,
            next: Instant::now() + secs(churn.map_or(0.0, |c| c.0)),
            kills_log: 0,
            kills_mon: 0,
            failures: Vec::new(),
        };
        r.log = Some(r.spawn_log());
        r.mon = Some(r.spawn_mon());
        r
    }

    fn spawn_log(&self) -> KillOnDrop {
        let err = File::options()
            .create(true)
            .append(true)
            .open(&self.log_err)
            .expect("rdb-log.log");
        KillOnDrop(
            logger_command(&self.logs, &self.prefix)
                .stderr(err)
                .spawn()
                .expect("spawn rdb-log"),
        )
    }

    fn spawn_mon(&self) -> KillOnDrop {
        KillOnDrop(
            monitor_command(&self.prefix)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("spawn rdb-mon"),
        )
    }

    /// Kills one or both readers with -9, or starts the dead ones again,
    /// when their time has come.
    fn tick(&mut self, rng: &mut Rng) {
        self.check_alive();
        let Some((lo, hi)) = self.churn else {
            return;
        };
        if Instant::now() < self.next {
            return;
        }
        if self.log.is_some() && self.mon.is_some() {
            let which = rng.below(3);
            if which != 1 {
                self.log = None; // KillOnDrop: kill -9 and reap
                self.kills_log += 1;
            }
            if which != 0 {
                self.mon = None;
                self.kills_mon += 1;
            }
            self.next = Instant::now() + secs(rng.range(0.1, 0.8));
        } else {
            if self.log.is_none() {
                self.log = Some(self.spawn_log());
            }
            if self.mon.is_none() {
                self.mon = Some(self.spawn_mon());
            }
            self.next = Instant::now() + secs(rng.range(lo, hi));
        }
    }

    /// A reader that exited by itself is a failure (with rdb-log's last
    /// error line); it is started again at the next churn.
    fn check_alive(&mut self) {
        if let Some(Ok(Some(status))) = self.log.as_mut().map(|l| l.try_wait()) {
            self.log = None;
            let why = fs::read_to_string(&self.log_err)
                .ok()
                .and_then(|t| {
                    t.lines()
                        .rev()
                        .find(|l| l.contains("ERROR"))
                        .map(str::to_string)
                })
                .unwrap_or_else(|| "no ERROR line in rdb-log.log".into());
            self.failures
                .push(format!("rdb-log exited by itself with {status}: {why}"));
        }
        if let Some(Ok(Some(status))) = self.mon.as_mut().map(|m| m.try_wait()) {
            self.mon = None;
            self.failures
                .push(format!("rdb-mon exited by itself with {status}"));
        }
    }

    /// Stops rdb-log in order (SIGINT: it finishes its file) and rdb-mon;
    /// every failure of the segment's readers.
    fn stop(mut self) -> Vec<String> {
        self.check_alive();
        self.mon = None;
        let mut failures = std::mem::take(&mut self.failures);
        if let Some(mut log) = self.log.take() {
            interrupt(&log);
            match wait_until(&mut log.0, Duration::from_secs(20)) {
                Some(s) if s.success() => {}
                Some(s) => failures.push(format!("rdb-log exited with {s} after SIGINT")),
                None => failures.push("rdb-log did not stop within 20 s of SIGINT".into()),
            }
        }
        failures
    }
}

// ---------------------------------------------------------------------------
// The witness: every state of every run

/// What the witness saw of one run.
#[derive(Default)]
struct WitnessRun {
    run_id: u64,
    faults: LinkFaultTracker,
    gaps: GapTracker,
    last: Option<State>,
    write_failures: u64,
    /// The newest fresh sample's `board_last_command_seq`, and rdbd's failed
    /// writes by then.
    last_fresh: (u32, u64),
    /// `last_fresh` when the link counters (board resets, reconnects) first
    /// changed: the last command the first board applied.
    before_switch: Option<(u32, u64)>,
    sampled: bool,
    /// The first failed read's kind since the newest sample: what rdbd
    /// names as the cause when it gives the link up (its `stall_cause`).
    silence_cause: Option<LinkErrorKind>,
}

impl WitnessRun {
    fn observe(&mut self, s: &State) {
        if self.gaps.observe(s.run_id, s.cycle) == Observation::Duplicate {
            return;
        }
        self.faults.observe(s);
        if let Some(prev) = &self.last {
            let switched = (s.link_board_resets, s.link_reconnects)
                != (prev.link_board_resets, prev.link_reconnects);
            if switched && self.before_switch.is_none() {
                self.before_switch = Some(self.last_fresh);
            }
        }
        if s.write_error != 0 {
            self.write_failures += 1;
        }
        if s.read_outcome == ReadOutcome::Fresh as u8 {
            self.last_fresh = (s.board_last_command_seq, self.write_failures);
            self.sampled = true;
            self.silence_cause = None;
        } else if s.read_outcome == ReadOutcome::Failed as u8
            && self.sampled
            && self.silence_cause.is_none()
        {
            self.silence_cause = LinkErrorKind::from_u8(s.read_error);
        }
        self.last = Some(*s);
    }

    /// Commands the first board of the run applied, by its last report:
    /// its last command's seq less the writes that had failed by then.
    fn first_board_applied(&self) -> u64 {
        let (seq, failed) = self.before_switch.unwrap_or(self.last_fresh);
        u64::from(seq).saturating_sub(failed)
    }
}

struct Witness {
    runs: Arc<Mutex<Vec<WitnessRun>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Witness {
    fn start(prefix: &ServicePrefix) -> Witness {
        let runs: Arc<Mutex<Vec<WitnessRun>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (ready, is_ready) = mpsc::channel();
        let thread = {
            let (runs, stop, prefix) = (runs.clone(), stop.clone(), prefix.clone());
            std::thread::spawn(move || {
                let attached = ipc::create_node("rdb-soak-witness").and_then(|(node, _)| {
                    let sub =
                        ipc::state_subscriber(&node, &prefix, SubscribeOptions::STATE_LOGGER)?;
                    Ok((node, sub))
                });
                let (_node, sub) = match attached {
                    Ok(a) => a,
                    Err(e) => {
                        let _ = ready.send(Err(e.to_string()));
                        return;
                    }
                };
                let _ = ready.send(Ok(()));
                let mut batch: Vec<State> = Vec::with_capacity(4096);
                while !stop.load(Ordering::Relaxed) {
                    batch.clear();
                    if let Err(e) = sub.drain(|s| batch.push(*s)) {
                        eprintln!("soak: the witness stopped: {e}");
                        return;
                    }
                    if !batch.is_empty() {
                        let mut runs = runs.lock().expect("witness lock");
                        for s in batch.iter().filter(|s| s.run_id != 0) {
                            let i = match runs.iter().rposition(|r| r.run_id == s.run_id) {
                                Some(i) => i,
                                None => {
                                    runs.push(WitnessRun {
                                        run_id: s.run_id,
                                        ..WitnessRun::default()
                                    });
                                    runs.len() - 1
                                }
                            };
                            runs[i].observe(s);
                        }
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            })
        };
        match is_ready.recv_timeout(Duration::from_secs(30)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => panic!("the witness cannot subscribe to the states: {e}"),
            Err(e) => panic!("the witness did not start: {e}"),
        }
        Witness {
            runs,
            stop,
            thread: Some(thread),
        }
    }

    /// The runs seen since the last call, their streams ended.
    fn take(&self) -> Vec<WitnessRun> {
        let mut runs = std::mem::take(&mut *self.runs.lock().expect("witness lock"));
        for r in &mut runs {
            r.faults.finish();
        }
        runs
    }
}

impl Drop for Witness {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

// ---------------------------------------------------------------------------
// Units

/// One rdbd process.
struct RdbdRun {
    /// `None`: it hung (still running at RUN_LIMIT, then killed).
    status: Option<ExitStatus>,
    /// When the soak killed it with -9 (Unix s).
    killed_at: Option<f64>,
    report: Option<Value>,
}

/// The JSON report rdbd wrote into `dir` (`rdbd-<run>-report.json`), if any.
fn report_in(dir: &Path) -> Option<Value> {
    let file = fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().ends_with("-report.json"))?;
    serde_json::from_str(&fs::read_to_string(file).ok()?).ok()
}

struct Unit {
    plan: Plan,
    runs: Vec<RdbdRun>,
    sim_status: Option<ExitStatus>,
    sim_log: Vec<LogLine>,
    witness: Vec<WitnessRun>,
}

/// What one unit gave, for the table.
#[derive(Default)]
struct UnitEval {
    failures: Vec<String>,
    /// Worth a word, not a failure.
    notes: Vec<String>,
    runs: u32,
    runs_ok: u32,
    ends: Vec<String>,
    samples_lost: u64,
    crc_errors: u64,
    frame_errors: u64,
    /// One COMMAND per executed cycle, every rdbd of the unit.
    commands_sent: u64,
    /// By the boards of the unit (rdb-sim's count; see `evaluate`).
    commands_applied: u64,
    /// The writes rdbd saw fail (the port closed): lost, and known to be.
    write_failures: u64,
    faults: Vec<LinkFault>,
    cut: u64,
    witness_lost: u64,
    missed_beyond: i64,
    periods: u64,
    longest_stall_ms: f64,
    stalls_injected: u64,
    disconnects: u64,
    resets: u64,
    kills: u64,
    watchdog_ms: Vec<f64>,
}

fn count(v: &Value) -> u64 {
    v.as_u64().unwrap_or(0)
}

/// Did the run end as its faults should end it? `shot`: the unit's plan,
/// when the run was the one its one-shot fault struck; `w`: what the
/// witness saw of it. Ok with a note when it ended right but worth a word.
fn check_run(
    run: &RdbdRun,
    shot: Option<&Plan>,
    w: Option<&WitnessRun>,
    link_fault_ms: f64,
) -> Result<Option<String>, String> {
    if run.killed_at.is_some() {
        return match run.status {
            Some(s) if s.signal() == Some(9) => Ok(None),
            other => Err(format!("ended before it was to be killed ({other:?})")),
        };
    }
    let Some(status) = run.status else {
        return Err(format!("hung: still running after {RUN_LIMIT:?}, killed"));
    };
    let code = status.code().ok_or_else(|| format!("crashed: {status}"))?;
    let r = run
        .report
        .as_ref()
        .ok_or_else(|| format!("exit {code} without a JSON report"))?;
    let end = r["end"].as_str().unwrap_or("");
    let link = &r["link"];
    let longest = link["longest_stall_ms"].as_f64().unwrap_or(0.0);
    if longest >= link_fault_ms {
        if !(code == 1 && end.contains("link lost")) {
            return Err(format!(
                "{end:?} (exit {code}) after {longest:.0} ms without a sample: expected Fault: link lost"
            ));
        }
    } else if !(code == 0 && end.starts_with("Completed")) {
        return Err(format!(
            "{end:?} (exit {code}), longest stall {longest:.0} ms: expected Completed"
        ));
    }
    let Some(p) = shot else {
        return Ok(None);
    };
    // rdbd names the kind of the silence's first failed read (docs/operating.md,
    // "The run report"): a reset or a disconnect that struck a silence begun
    // otherwise (a stall: its first failed read a timeout) is counted, not named.
    let lost = longest >= link_fault_ms;
    let began = w.and_then(|w| w.silence_cause);
    let began_as = |kind| began.is_none_or(|b| b == kind);
    let mut note = None;
    let unnamed = |what: &str| {
        format!(
            "the {what} came into a silence begun otherwise (its first failed read: {}), so {end:?} names no cause",
            began.map_or("?", |b| b.into())
        )
    };
    if p.reset_after_s.is_some() {
        if count(&link["board_resets"]) == 0 {
            // Also where drops or corruption took the reset's one HELLO:
            // rdbd asks a silent board (docs/protocol.md section 6).
            return Err(format!(
                "the board reset, but the report says 0 board resets ({end:?})"
            ));
        } else if lost && !end.contains("reset") {
            if began_as(LinkErrorKind::Protocol) {
                return Err(format!("{end:?} does not name the board reset"));
            }
            note = Some(unnamed("board reset"));
        }
    }
    if let Some((_, ms)) = p.disconnect {
        if count(&link["read_failures"]["disconnected"]) == 0 {
            return Err("the port was closed, but no read failed as disconnected".into());
        }
        if lost && !end.contains("disconnect") {
            if began_as(LinkErrorKind::Disconnected) {
                return Err(format!("{end:?} does not name the disconnect"));
            }
            note = Some(unnamed("disconnect"));
        }
        if longest < link_fault_ms && count(&link["reconnects"]) == 0 {
            return Err(format!(
                "completed after a {ms} ms disconnect without reconnecting"
            ));
        }
    }
    Ok(note)
}

fn evaluate(unit: &Unit, link_fault_ms: f64) -> UnitEval {
    let mut e = UnitEval::default();
    let stopped = unit.sim_log.iter().rev().find(|l| l.message == "stopped");
    match (unit.sim_status, stopped) {
        (Some(s), Some(_)) if s.success() => {}
        (status, _) => e.failures.push(format!(
            "rdb-sim did not stop cleanly ({status:?}; `stopped` line logged: {})",
            stopped.is_some()
        )),
    }
    let null = Value::Null;
    let sim = stopped.map_or(&null, |l| &l.fields);
    e.disconnects = unit
        .sim_log
        .iter()
        .filter(|l| l.message.starts_with("disconnected"))
        .count() as u64;
    e.resets = unit
        .sim_log
        .iter()
        .filter(|l| l.message.starts_with("board reset"))
        .count() as u64;
    if let Some((_, every)) = unit.plan.stall {
        e.stalls_injected = count(&sim["ticks"]) / (every * 1000.0).round() as u64;
    }

    // Which witness run is which rdbd: by run id, and the killed rdbd's is
    // the one no report names.
    let reported: Vec<u64> = unit
        .runs
        .iter()
        .filter_map(|r| r.report.as_ref()?["run_id"].as_u64())
        .collect();
    let witness_of = |run: &RdbdRun| -> Option<&WitnessRun> {
        match run.report.as_ref().and_then(|r| r["run_id"].as_u64()) {
            Some(id) => unit.witness.iter().find(|w| w.run_id == id),
            None => unit.witness.iter().find(|w| !reported.contains(&w.run_id)),
        }
    };

    for (i, run) in unit.runs.iter().enumerate() {
        e.runs += 1;
        let shot = (i == 0 && unit.plan.kill_after_s.is_none()).then_some(&unit.plan);
        let w = witness_of(run);
        match check_run(run, shot, w, link_fault_ms) {
            Ok(note) => {
                e.runs_ok += 1;
                e.notes
                    .extend(note.map(|n| format!("rdbd #{}: {n}", i + 1)));
            }
            Err(why) => e.failures.push(format!("rdbd #{}: {why}", i + 1)),
        }
        if w.is_none() && run.status.is_some() {
            e.failures.push(format!(
                "rdbd #{}: the witness saw none of its states",
                i + 1
            ));
        }
        if let Some(r) = &run.report {
            let link = &r["link"];
            e.samples_lost += count(&link["samples_lost"]);
            e.crc_errors += count(&link["crc_errors"]);
            e.frame_errors += count(&link["frame_errors"]);
            e.longest_stall_ms = e
                .longest_stall_ms
                .max(link["longest_stall_ms"].as_f64().unwrap_or(0.0));
            e.missed_beyond += missed_beyond_machine(r);
            e.periods += count(&r["cycles"]["elapsed_periods"]);
            e.commands_sent += count(&r["cycles"]["executed"]);
            e.write_failures += count(&link["write_failures"]);
            e.ends.push(r["end"].as_str().unwrap_or("?").to_string());
        } else if let Some(last) = w.and_then(|w| w.last.as_ref()) {
            // Killed: no report; its last published state has the totals.
            e.samples_lost += last.samples_lost;
            e.crc_errors += u64::from(last.link_crc_errors);
            e.frame_errors += u64::from(last.link_frame_errors);
            e.commands_sent += last.cycle + 1;
            e.write_failures += w.map_or(0, |w| w.write_failures);
            e.ends.push(if run.killed_at.is_some() {
                "killed".into()
            } else {
                "no report".into()
            });
        }
        if let Some(at) = run.killed_at {
            e.kills += 1;
            let trip = unit.sim_log.iter().find(|l| {
                l.message.starts_with("watchdog tripped") && l.unix_s.is_some_and(|t| t >= at)
            });
            match trip.and_then(|l| l.unix_s) {
                Some(t) => e.watchdog_ms.push((t - at) * 1000.0),
                None => e.failures.push(format!(
                    "rdbd #{} killed: rdb-sim logged no watchdog trip after it",
                    i + 1
                )),
            }
        }
    }

    // Commands: one per cycle from each rdbd; applied, by the board.
    // rdb-sim's `stopped` line counts those of the board it had then: a
    // board replaced before (reset, a fresh one on a reopened pty) took its
    // count with it, and the last command it reported applied stands for it
    // (a unit replaces at most one, and has one rdbd then).
    e.commands_applied = count(&sim["commands"]);
    let replaced = unit
        .sim_log
        .iter()
        .any(|l| l.message.starts_with("reopening") || l.message.starts_with("board reset"));
    if replaced {
        if let Some(w) = unit.runs.first().and_then(witness_of) {
            e.commands_applied += w.first_board_applied();
        }
    }
    // A killed rdbd's count is the cycles it published; the loop writes
    // before it publishes, so one command more may have reached the board.
    if e.commands_applied > e.commands_sent {
        e.commands_sent += e.kills.min(e.commands_applied - e.commands_sent);
    }
    for w in &unit.witness {
        e.faults.extend(w.faults.faults.iter().copied());
        e.cut += w.faults.cut;
        e.witness_lost += w.gaps.lost;
    }
    e
}

// ---------------------------------------------------------------------------
// Recordings

#[derive(Default)]
struct Recordings {
    files: u32,
    readable: u32,
    /// Finished from a `.part` (end_reason "recovered"): by the next rdb-log
    /// start after a kill, or by the soak's `rdb-log recover` at the end.
    recovered: u32,
    recovered_by_soak: u32,
    /// (readable, files) by Python's mcap; None: no python3 with mcap.
    python: Option<(u32, u32)>,
    faults: Vec<LinkFault>,
    failures: Vec<String>,
}

impl Recordings {
    fn absorb(&mut self, other: Recordings) {
        self.files += other.files;
        self.readable += other.readable;
        self.recovered += other.recovered;
        self.recovered_by_soak += other.recovered_by_soak;
        self.python = match (self.python, other.python) {
            (Some(a), Some(b)) => Some((a.0 + b.0, a.1 + b.1)),
            (a, b) => a.or(b),
        };
        self.faults.extend(other.faults);
        self.failures.extend(other.failures);
    }
}

const PYTHON_CHECK: &str = r#"
import sys
try:
    from mcap.reader import make_reader
except ImportError:
    print("NO-MCAP")
    sys.exit(0)
for path in sys.argv[1:]:
    try:
        with open(path, "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages())
        print("OK", n, path)
    except Exception as e:
        print("ERR", path, repr(e).replace("\n", " "))
"#;

fn check_recordings(logs: &Path) -> Recordings {
    let mut rec = Recordings::default();
    let list = |suffix: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = fs::read_dir(logs)
            .map(|d| {
                d.filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.to_string_lossy().ends_with(suffix))
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    };
    for part in list(".mcap.part") {
        let out = Command::new(bin("rdb-log"))
            .arg("recover")
            .arg(&part)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .expect("run rdb-log recover");
        if out.status.success() {
            rec.recovered_by_soak += 1;
        } else {
            rec.failures.push(format!(
                "rdb-log recover {}: {} {}",
                part.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
    }
    let files = list(".mcap");
    rec.files = files.len() as u32;
    for f in &files {
        match rdb_log::read::read_run(f) {
            Ok(run) => {
                rec.readable += 1;
                if run.metadata.get("end_reason").map(String::as_str) == Some("recovered") {
                    rec.recovered += 1;
                }
                let mut t = LinkFaultTracker::default();
                for s in &run.states {
                    t.observe(s);
                }
                t.finish();
                rec.faults.extend(t.faults);
            }
            Err(e) => rec.failures.push(format!("read_run: {e}")),
        }
    }
    if !files.is_empty() {
        rec.python = python_check(&files, &mut rec.failures);
    }
    rec
}

fn python_check(files: &[PathBuf], failures: &mut Vec<String>) -> Option<(u32, u32)> {
    let out = Command::new("python3")
        .arg("-c")
        .arg(PYTHON_CHECK)
        .args(files)
        .stderr(Stdio::inherit())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    if text.lines().any(|l| l == "NO-MCAP") {
        return None;
    }
    let ok = text.lines().filter(|l| l.starts_with("OK ")).count() as u32;
    for l in text.lines().filter(|l| l.starts_with("ERR ")) {
        failures.push(format!("Python's mcap: {}", &l[4..]));
    }
    if !out.status.success() {
        failures.push(format!("Python's mcap check exited with {}", out.status));
    }
    Some((ok, files.len() as u32))
}

// ---------------------------------------------------------------------------
// Segments and the soak

struct Segment {
    kind: Kind,
    units: Vec<UnitEval>,
    reader_kills: (u32, u32),
    recordings: Recordings,
    failures: Vec<String>,
}

impl Segment {
    /// Takes in another segment of the same kind (the reference's halves).
    fn absorb(&mut self, other: Segment) {
        self.units.extend(other.units);
        self.reader_kills.0 += other.reader_kills.0;
        self.reader_kills.1 += other.reader_kills.1;
        self.recordings.absorb(other.recordings);
        self.failures.extend(other.failures);
    }

    fn sum(&self, f: impl Fn(&UnitEval) -> u64) -> u64 {
        self.units.iter().map(f).sum()
    }

    /// Witness and recordings together.
    fn faults(&self) -> impl Iterator<Item = &LinkFault> {
        self.units
            .iter()
            .flat_map(|u| u.faults.iter())
            .chain(self.recordings.faults.iter())
    }

    fn missed_per_10k(&self) -> Option<f64> {
        let periods = self.sum(|u| u.periods);
        let beyond: i64 = self.units.iter().map(|u| u.missed_beyond).sum();
        (periods > 0).then(|| beyond as f64 * 10_000.0 / periods as f64)
    }

    fn late(&self) -> usize {
        self.faults().filter(|f| !f.zeroed_in_time()).count()
    }

    fn ok(&self) -> bool {
        self.failures.is_empty()
            && self.late() == 0
            && self.units.iter().all(|u| u.failures.is_empty())
            && self.recordings.failures.is_empty()
    }
}

struct Soak {
    rng: Rng,
    prefix: ServicePrefix,
    root: PathBuf,
    link: PathBuf,
    cache: PathBuf,
    link_fault_ms: f64,
    witness: Witness,
    started: Instant,
}

impl Soak {
    fn spawn_rdbd(&self, dir: &Path) -> KillOnDrop {
        fs::create_dir_all(dir).expect("rdbd dir");
        let err = File::create(dir.join("rdbd.log")).expect("rdbd.log");
        KillOnDrop(
            rdbd_port_command(&self.link, TRAJ, dir, &self.cache, &self.prefix)
                .stderr(err)
                .spawn()
                .expect("spawn rdbd"),
        )
    }

    /// Waits for rdbd to end (or kills it at `kill_at`), churning the readers.
    fn wait_rdbd(
        &mut self,
        mut rdbd: KillOnDrop,
        dir: &Path,
        kill_at: Option<Instant>,
        readers: &mut Readers,
    ) -> RdbdRun {
        let limit = Instant::now() + RUN_LIMIT;
        let mut killed_at = None;
        let status = loop {
            if let Ok(Some(status)) = rdbd.try_wait() {
                break Some(status);
            }
            let now = Instant::now();
            if kill_at.is_some_and(|t| now >= t) {
                killed_at = Some(unix_now());
                let _ = rdbd.kill();
                break rdbd.wait().ok();
            }
            if now >= limit {
                let _ = rdbd.kill();
                let _ = rdbd.wait();
                break None;
            }
            readers.tick(&mut self.rng);
            std::thread::sleep(POLL);
        };
        RdbdRun {
            status,
            killed_at,
            report: report_in(dir),
        }
    }

    fn sleep_churning(&mut self, d: Duration, readers: &mut Readers) {
        let until = Instant::now() + d;
        while Instant::now() < until {
            readers.tick(&mut self.rng);
            std::thread::sleep(POLL.min(until.saturating_duration_since(Instant::now())));
        }
    }

    fn run_unit(&mut self, plan: Plan, dir: &Path, readers: &mut Readers) -> Unit {
        fs::create_dir_all(dir).expect("unit dir");
        let sim = SimProc::start(&plan, &self.link, dir);
        let mut runs = Vec::new();
        let kill_at = plan.kill_after_s.map(|s| Instant::now() + secs(s));
        let first = self.spawn_rdbd(&dir.join("rdbd-1"));
        runs.push(self.wait_rdbd(first, &dir.join("rdbd-1"), kill_at, readers));
        if plan.kill_after_s.is_some() {
            // The next rdbd on the same prefix and the same (watchdog-tripped) board.
            self.sleep_churning(secs(plan.restart_after_s), readers);
            let second = self.spawn_rdbd(&dir.join("rdbd-2"));
            runs.push(self.wait_rdbd(second, &dir.join("rdbd-2"), None, readers));
        }
        // The witness polls every ms: let it take the last states.
        std::thread::sleep(Duration::from_millis(200));
        let (sim_status, sim_log) = sim.stop();
        Unit {
            plan,
            runs,
            sim_status,
            sim_log,
            witness: self.witness.take(),
        }
    }

    /// Runs units of `kind` for about `budget`, in the directory `name`.
    fn segment(&mut self, kind: Kind, name: &str, budget: Duration) -> Segment {
        let dir = self.root.join(name);
        fs::create_dir_all(&dir).expect("segment dir");
        let mut readers = Readers::start(&self.prefix, &dir, kind.churn());
        kit::wait::attached(
            &self.prefix,
            "the witness, rdb-log (state, events) and rdb-mon attached",
            Duration::from_secs(30),
            |a| a.state_subscribers >= 3 && a.event_subscribers >= 1,
        );
        let t0 = Instant::now();
        let mut units = Vec::new();
        let mut deck = Vec::new();
        loop {
            let plan = Plan::new(kind, &mut self.rng, &mut deck);
            let n = units.len() + 1;
            let describe = plan.describe();
            let unit = self.run_unit(plan, &dir.join(format!("unit{n}")), &mut readers);
            let e = evaluate(&unit, self.link_fault_ms);
            println!(
                "[{:>5.0} s] {} #{n} ({describe}): {}; link faults {} (PWM zero max {}), samples lost {}, commands lost {} ({} writes failed){}{}",
                self.started.elapsed().as_secs_f64(),
                name,
                e.ends.join(", then "),
                e.faults.len(),
                e.faults
                    .iter()
                    .filter_map(|f| f.zero_after)
                    .max()
                    .map_or("-".into(), |m| m.to_string()),
                e.samples_lost,
                e.commands_sent as i64 - e.commands_applied as i64,
                e.write_failures,
                e.notes
                    .iter()
                    .map(|n| format!("; note: {n}"))
                    .collect::<String>(),
                if e.failures.is_empty() {
                    String::new()
                } else {
                    format!("; FAILED: {}", e.failures.join("; "))
                }
            );
            units.push(e);
            let elapsed = t0.elapsed();
            let mean = elapsed / units.len() as u32;
            // The mixed segment deals its whole deck at least once.
            let dealt = kind != Kind::Mixed || units.len() >= MIXED_SHOTS.len();
            if dealt && elapsed + mean > budget.mul_f64(1.05) {
                break;
            }
        }
        let reader_kills = (readers.kills_log, readers.kills_mon);
        let failures = readers.stop();
        let recordings = check_recordings(&dir.join("logs"));
        let mut seg = Segment {
            kind,
            units,
            reader_kills,
            recordings,
            failures,
        };
        seg.failures.extend(evidence(&seg));
        seg
    }
}

/// A fault that never showed is a fault not tested.
fn evidence(seg: &Segment) -> Vec<String> {
    let mut v = Vec::new();
    match seg.kind {
        Kind::Corruption if seg.sum(|u| u.crc_errors + u.frame_errors) == 0 => {
            v.push("no CRC or frame error: the corruption never reached rdbd".into())
        }
        Kind::Drops if seg.sum(|u| u.samples_lost) == 0 => {
            v.push("no sample lost: the drops never reached rdbd".into())
        }
        Kind::Stalls
            if seg
                .units
                .iter()
                .all(|u| u.longest_stall_ms < 0.8 * STALL_MS as f64) =>
        {
            v.push("rdbd saw no stall of about 150 ms".into())
        }
        Kind::Readers if seg.reader_kills == (0, 0) => v.push("no reader was killed".into()),
        _ => {}
    }
    v
}

// ---------------------------------------------------------------------------
// The table

/// `1 run`, `2 runs`.
fn n_of(n: u64, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

fn injected(seg: &Segment) -> String {
    let runs = n_of(seg.units.len() as u64, "run");
    let s = |f: fn(&UnitEval) -> u64, what: &str| n_of(seg.sum(f), what);
    let mut cell = match seg.kind {
        Kind::Reference => "—".to_string(),
        Kind::Corruption => format!("{runs} at {CORRUPT_RATE}/byte"),
        Kind::Drops => format!("{runs} at {DROP_RATE}/frame"),
        Kind::Stalls => format!("{} of {STALL_MS} ms", s(|u| u.stalls_injected, "stall")),
        Kind::Reconnect => format!(
            "{} of {SHORT_DISCONNECT_MS} ms",
            s(|u| u.disconnects, "disconnect")
        ),
        Kind::Disconnect => format!(
            "{} of {LONG_DISCONNECT_MS} ms",
            s(|u| u.disconnects, "disconnect")
        ),
        Kind::Reset => s(|u| u.resets, "reset"),
        Kind::RdbdKill => s(|u| u.kills, "rdbd kill"),
        Kind::Readers => String::new(),
        Kind::Mixed => format!(
            "{runs}: {}, {}, {}, {}; corruption, drops throughout",
            s(|u| u.stalls_injected, "stall"),
            s(|u| u.disconnects, "disconnect"),
            s(|u| u.resets, "reset"),
            s(|u| u.kills, "rdbd kill")
        ),
    };
    let (log, mon) = seg.reader_kills;
    if log + mon > 0 {
        if !cell.is_empty() {
            cell.push_str("; ");
        }
        let _ = write!(cell, "kill -9: rdb-log {log}, rdb-mon {mon}");
    }
    cell
}

fn table(segments: &[Segment]) -> String {
    let reference = segments
        .iter()
        .find(|s| s.kind == Kind::Reference)
        .and_then(Segment::missed_per_10k);
    let fmt_missed = |m: Option<f64>| m.map_or("n/a".into(), |m| format!("{m:.1}"));
    let mut t = String::new();
    t.push_str("| fault kind | injected | survived | samples lost | commands lost | PWM zero, cycles (max) | missed − stolen per 10k periods (reference) | recordings readable |\n");
    t.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for seg in segments {
        let runs: u32 = seg.units.iter().map(|u| u.runs).sum();
        let runs_ok: u32 = seg.units.iter().map(|u| u.runs_ok).sum();
        let survived = if seg.ok() {
            format!("yes, {runs_ok}/{runs} runs")
        } else {
            format!("**NO**, {runs_ok}/{runs} runs")
        };
        let crc = seg.sum(|u| u.crc_errors);
        let frame = seg.sum(|u| u.frame_errors);
        let mut samples = seg.sum(|u| u.samples_lost).to_string();
        if crc + frame > 0 {
            let _ = write!(samples, " (CRC {crc}, frame {frame})");
        }
        let lost: i64 = seg
            .units
            .iter()
            .map(|u| u.commands_sent as i64 - u.commands_applied as i64)
            .sum();
        let mut lost = lost.to_string();
        let unwritten = seg.sum(|u| u.write_failures);
        if unwritten > 0 {
            let _ = write!(lost, " ({unwritten} writes failed)");
        }
        let faults: Vec<&LinkFault> = seg.units.iter().flat_map(|u| u.faults.iter()).collect();
        let max = seg.faults().map(|f| f.zero_after.unwrap_or(u64::MAX)).max();
        let mut pwm = match max {
            None => "— (no link fault)".to_string(),
            Some(u64::MAX) => format!("**never** ({} link faults)", faults.len()),
            Some(m) if m > MIN_FAULT_CYCLES => format!("**{m}** ({} link faults)", faults.len()),
            Some(m) => format!("{m} ({} link faults)", faults.len()),
        };
        let relapsed = seg.faults().filter(|f| f.relapsed).count();
        if relapsed > 0 {
            let _ = write!(pwm, "; **{relapsed} driven again** before a sample");
        }
        let watchdog = seg
            .units
            .iter()
            .flat_map(|u| u.watchdog_ms.iter().copied())
            .fold(None, |a: Option<f64>, x| Some(a.map_or(x, |a| a.max(x))));
        if let Some(ms) = watchdog {
            let _ = write!(pwm, "; board watchdog ≤ {ms:.0} ms after kill");
        }
        let missed = if seg.kind == Kind::Reference {
            fmt_missed(reference)
        } else {
            format!(
                "{} ({})",
                fmt_missed(seg.missed_per_10k()),
                fmt_missed(reference)
            )
        };
        let r = &seg.recordings;
        let mut rec = format!("{}/{}", r.readable, r.files);
        if r.recovered > 0 {
            let _ = write!(rec, " ({} recovered", r.recovered);
            if r.recovered_by_soak > 0 {
                let _ = write!(rec, ", {} by the soak", r.recovered_by_soak);
            }
            rec.push(')');
        }
        match r.python {
            Some((ok, n)) => {
                let _ = write!(rec, "; Python {ok}/{n}");
            }
            None if r.files > 0 => rec.push_str("; Python n/a"),
            None => {}
        }
        let _ = writeln!(
            t,
            "| {} | {} | {survived} | {samples} | {lost} | {pwm} | {missed} | {rec} |",
            seg.kind.label(),
            injected(seg),
        );
    }
    t
}

// ---------------------------------------------------------------------------

struct Settings {
    minutes: f64,
    seed: u64,
    keep: bool,
}

fn settings() -> Result<Settings, String> {
    let minutes = match std::env::var("SOAK_MINUTES") {
        Ok(s) => s
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|m| m.is_finite() && *m > 0.0)
            .ok_or_else(|| format!("SOAK_MINUTES={s:?}: expected a positive number of minutes"))?,
        Err(_) => 10.0,
    };
    let seed = match std::env::var("SOAK_SEED") {
        Ok(s) => s
            .trim()
            .parse::<u64>()
            .map_err(|_| format!("SOAK_SEED={s:?}: expected an unsigned integer"))?,
        Err(_) => SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64 % 1_000_000_000),
    };
    let keep = std::env::var("SOAK_KEEP").is_ok_and(|v| !v.is_empty() && v != "0");
    Ok(Settings {
        minutes,
        seed,
        keep,
    })
}

/// `safety.link_fault_ms` of the shipped configuration (`rdbd --print-config`).
fn link_fault_ms() -> Result<f64, String> {
    let out = Command::new(bin("rdbd"))
        .arg("--print-config")
        .output()
        .map_err(|e| format!("rdbd --print-config: {e}"))?;
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| {
            let v = l.trim().strip_prefix("link_fault_ms")?.trim_start();
            v.strip_prefix('=')?.split('#').next()?.trim().parse().ok()
        })
        .ok_or_else(|| "rdbd --print-config: no safety.link_fault_ms".into())
}

fn main() {
    let s = settings().unwrap_or_else(|e| {
        eprintln!("soak: {e}");
        std::process::exit(2)
    });
    let link_fault_ms = link_fault_ms().unwrap_or_else(|e| {
        eprintln!("soak: {e}");
        std::process::exit(2)
    });
    // Removed below when every target is met; kept otherwise (the exit
    // skips its drop) and after a panic (the kit keeps it).
    let dir = kit::dir::temp_dir("soak");
    let root = dir.path().to_owned();
    let prefix = ServicePrefix::unique("soak");
    println!(
        "soak: {} min, seed {} (SOAK_SEED={} replays the plan), rdbd --port (rdb-sim --pty) --traj {TRAJ}, link_fault_ms {link_fault_ms}, in {}",
        s.minutes,
        s.seed,
        s.seed,
        root.display()
    );
    let endurance = endurance::Endurance::start(&root.join("endurance"));
    let endurance_logs = endurance.logs.clone();
    let witness = Witness::start(&prefix);
    let mut soak = Soak {
        rng: Rng(s.seed),
        link: root.join("board"),
        cache: root.join("cache"),
        prefix,
        root: root.clone(),
        link_fault_ms,
        witness,
        started: Instant::now(),
    };
    let share = s.minutes * 60.0 / KINDS.iter().map(|k| k.weight()).sum::<f64>();
    // The reference runs first and last, half its share each: the machine's
    // load (other builds on it) changes over a soak, and the reference then
    // sees both ends of it.
    let half = secs(share * Kind::Reference.weight() / 2.0);
    let mut segments = vec![soak.segment(Kind::Reference, "reference-1", half)];
    for &k in KINDS.iter().filter(|&&k| k != Kind::Reference) {
        segments.push(soak.segment(k, k.slug(), secs(share * k.weight())));
    }
    let last = soak.segment(Kind::Reference, "reference-2", half);
    segments[0].absorb(last);
    let elapsed = soak.started.elapsed();
    drop(soak);
    let endured = endurance.stop();
    let endured_recordings = check_recordings(&endurance_logs);

    println!();
    println!(
        "soak: {:.1} min, seed {}, {} runs of rdbd",
        elapsed.as_secs_f64() / 60.0,
        s.seed,
        segments
            .iter()
            .flat_map(|s| s.units.iter())
            .map(|u| u.runs)
            .sum::<u32>()
    );
    println!();
    print!("{}", table(&segments));
    println!();
    let lost: u64 = segments
        .iter()
        .flat_map(|s| s.units.iter())
        .map(|u| u.witness_lost)
        .sum();
    let cut: u64 = segments
        .iter()
        .flat_map(|s| s.units.iter())
        .map(|u| u.cut)
        .sum();
    println!(
        "(link fault: {MIN_FAULT_CYCLES}+ cycles without a fresh sample while the servo drove; PWM zero: cycles from the last sample to the first zero COMMAND, over the witness's view of every run and every recording; the witness lost {lost} states, and {cut} stretches without a sample were cut short by a gap or a run's end before they were {MIN_FAULT_CYCLES} cycles long)"
    );
    println!();
    println!(
        "Endurance: one rdb-log for the whole soak recording {} runs of rdbd --traj {} --revolutions {} back to back on a fault-free board of their own, sampled every minute (VmRSS, open descriptors):",
        endured.rdbd_runs,
        endurance::TRAJ,
        endurance::REVOLUTIONS
    );
    println!();
    print!("{}", endurance::table(&endured));
    println!(
        "(recordings: {} of {} read back{})",
        endured_recordings.readable,
        endured_recordings.files,
        endured_recordings
            .python
            .map_or(String::new(), |(ok, n)| format!(
                ", {ok} of {n} by Python's mcap"
            ))
    );
    for seg in &segments {
        for (i, u) in seg.units.iter().enumerate() {
            for n in &u.notes {
                println!("note: {} unit {}: {n}", seg.kind.slug(), i + 1);
            }
        }
    }
    let mut ok = true;
    for seg in &segments {
        let mut lines: Vec<String> = seg.failures.clone();
        for (i, u) in seg.units.iter().enumerate() {
            lines.extend(u.failures.iter().map(|f| format!("unit {}: {f}", i + 1)));
        }
        lines.extend(seg.recordings.failures.iter().cloned());
        for f in seg.faults().filter(|f| !f.zeroed_in_time()) {
            lines.push(format!(
                "run {} cycle {}: {} cycles without a sample, PWM zero after {}{}",
                f.run_id,
                f.last_fresh,
                f.stale_cycles,
                f.zero_after
                    .map_or("never".to_string(), |z| format!("{z} cycles")),
                if f.relapsed {
                    ", then driven again before a sample came"
                } else {
                    ""
                }
            ));
        }
        if !lines.is_empty() {
            ok = false;
            println!("{} FAILED:", seg.kind.label());
            for l in lines {
                println!("  - {l}");
            }
        }
    }
    let mut endurance_failures = endured.failures.clone();
    endurance_failures.extend(endured_recordings.failures.iter().cloned());
    for f in endured_recordings
        .faults
        .iter()
        .filter(|f| !f.zeroed_in_time())
    {
        endurance_failures.push(format!(
            "run {} cycle {}: a link fault on the fault-free board, PWM zero after {:?} cycles",
            f.run_id, f.last_fresh, f.zero_after
        ));
    }
    if !endurance_failures.is_empty() {
        ok = false;
        println!("Endurance FAILED:");
        for l in endurance_failures {
            println!("  - {l}");
        }
    }
    if ok && !s.keep {
        drop(dir);
        println!("soak: every target met");
    } else {
        println!(
            "soak: {}; kept {}",
            if ok {
                "every target met"
            } else {
                "TARGETS MISSED"
            },
            root.display()
        );
    }
    std::process::exit(if ok { 0 } else { 1 });
}
