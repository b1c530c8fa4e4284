//! The run report: printed at the end of every run and written as JSON. The
//! quantities are the paper's (Tables 2-5): energy per metre with one
//! revolution counted as 2πR of travel, rolling angle error RMS and success
//! (max φ > 330°) where φ is known (simulation); for a walking gait, the
//! steps completed and the distance walked instead.

use crate::bus::BusSummary;
use crate::rt::RtStatus;
use crate::stats::RunStats;
use drivers::LinkHealth;
use serde::Serialize;
use std::fmt;

#[derive(Debug, Clone, Serialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl Percentiles {
    fn of(h: &crate::timing::Histogram) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Percentiles {
            p50_us: us(h.percentile_ns(0.5)),
            p99_us: us(h.percentile_ns(0.99)),
            max_us: us(h.max_ns()),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Energy {
    pub motor_j: f64,
    pub magnet_j: f64,
    pub total_j: f64,
    pub motor_j_per_m: Option<f64>,
    pub magnet_j_per_m: Option<f64>,
    pub total_j_per_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Cycles {
    pub executed: u64,
    pub missed: u64,
    /// executed + missed: the run's length in 1 ms periods.
    pub elapsed_periods: u64,
    /// The loop's length measured on the clock, in periods (rounded down):
    /// equals `elapsed_periods` when no period is lost or counted twice.
    pub wall_periods: u64,
    /// Wake-ups 10 ms or more late (whole-machine pauses: the hypervisor),
    /// and how many of the missed periods they account for.
    pub pauses: u64,
    pub missed_in_pauses: u64,
    /// Time the hypervisor took from the loop's CPU during the run ("steal"
    /// in /proc/stat, 10 ms resolution), ms: 0 on bare metal; in a VM it
    /// accounts for most missed periods. `None` where the kernel does not say.
    pub stolen_ms: Option<f64>,
    /// Missed periods that the stolen time does not account for (floored at
    /// 0; an estimate, low rather than high, since not every stolen ms costs
    /// a period): the ones to look into (a slow board, other work on the
    /// loop's CPU).
    pub missed_beyond_stolen: Option<u64>,
    /// Operator requests answered and applied but missing from the events
    /// (more in one cycle than the loop's fixed record holds): 0 in a live
    /// run, whose control ring is smaller than that record.
    pub acks_unrecorded: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub wake_latency: Percentiles,
    /// The wake-latency distribution: [lower edge µs, count] of every
    /// non-empty 1 µs bucket; [10000, n] counts the wake-ups 10 ms or more late.
    pub wake_latency_histogram_us: Vec<[u64; 2]>,
    /// read + update + write + publish.
    pub work: Percentiles,
    pub read: Percentiles,
    pub update: Percentiles,
    pub write: Percentiles,
    pub publish: Percentiles,
}

/// What the link did, each kind of trouble by name.
#[derive(Debug, Clone, Serialize)]
pub struct Link {
    pub samples_received: u64,
    pub samples_lost: u64,
    /// SAMPLEs that repeated the one before (same seq): counted, not taken
    /// as new readings.
    pub samples_repeated: u64,
    /// The board reset (seq went backwards, or an unsolicited HELLO): its
    /// outputs went off, its magnets released.
    pub board_resets: u64,
    /// Frames from the board that failed their CRC.
    pub crc_errors: u64,
    /// Other receive errors (COBS, length, type).
    pub frame_errors: u64,
    /// Re-handshakes after a lost link.
    pub reconnects: u64,
    /// Stretches without a sample long enough for the loop to zero PWM
    /// (`safety.link_stale_ticks`), and the longest, ms.
    pub stalls: u64,
    pub longest_stall_ms: f64,
    /// Times the board's watchdog tripped (it zeroed PWM because commands
    /// stopped: the host stalled or the link broke).
    pub watchdog_trips: u64,
    /// Times rdbd left the path after a stall (`safety.stall_periods`) and
    /// approached it again from the measured pose.
    pub reapproaches: u64,
    pub read_failures: ReadFailures,
    pub write_failures: u64,
}

/// The control latency's distribution: per command measured, board periods
/// from the SAMPLE it was computed from to the first SAMPLE reporting it
/// applied, and (protocol 1.1 boards) µs on the board's clock from that
/// SAMPLE's ADC sampling to the command's application; and the board clock
/// against the host's.
#[derive(Debug, Clone, Serialize)]
pub struct ControlLatencyReport {
    /// Cycles that brought a new figure (about one per cycle when the link
    /// is healthy; 0 on a board that does not echo commands).
    pub commands_measured: u64,
    pub periods_p50: u32,
    pub periods_p99: u32,
    pub periods_max: u32,
    /// [periods, count] of every non-empty bucket; the last, 31, counts 31
    /// periods or more (an FTDI adapter's 16 ms latency timer fits below).
    pub periods_histogram: Vec<[u64; 2]>,
    /// `None` from a protocol 1.0 board (periods only).
    pub us: Option<Percentiles>,
    /// [lower edge µs, count] of every non-empty 1 µs bucket (3 significant
    /// digits); [10000, n] counts 10 ms or more.
    pub us_histogram_us: Vec<[u64; 2]>,
    /// Host clock minus board clock at the run's end, µs (the link's least
    /// delay included), and the board clock's gain on the host's, ppm.
    pub board_clock_offset_us: Option<f64>,
    pub board_clock_drift_ppm: Option<f64>,
}

impl ControlLatencyReport {
    fn of(l: &crate::stats::LatencyStats) -> ControlLatencyReport {
        let last = l
            .periods
            .iter()
            .rposition(|&n| n > 0)
            .map_or(0, |p| p as u32);
        let known = |x: f64| x.is_finite().then_some(x);
        ControlLatencyReport {
            commands_measured: l.measured,
            periods_p50: l.periods_at(0.5),
            periods_p99: l.periods_at(0.99),
            periods_max: last,
            periods_histogram: l
                .periods
                .iter()
                .enumerate()
                .filter(|(_, &n)| n > 0)
                .map(|(p, &n)| [p as u64, n])
                .collect(),
            us: (l.us.count() > 0).then(|| Percentiles::of(&l.us)),
            us_histogram_us: l
                .us
                .buckets_us()
                .into_iter()
                .map(|(us, n)| [us, n])
                .collect(),
            board_clock_offset_us: known(l.clock_offset_us),
            board_clock_drift_ppm: known(l.clock_drift_ppm),
        }
    }
}

/// Cycles whose `board.read()` failed, by kind.
#[derive(Debug, Clone, Serialize)]
pub struct ReadFailures {
    /// No sample for the driver's lost-link timeout (20 ms).
    pub timeout: u64,
    /// The port is gone.
    pub disconnected: u64,
    /// The board reset or broke the protocol.
    pub protocol: u64,
    pub other: u64,
}

/// How far a walking gait got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Walking {
    /// Steps in the gait.
    pub steps: u32,
    /// Steps whose grip at the end (the last keyframe of the step) was
    /// played.
    pub steps_completed: u32,
}

/// Steps of a gait of `steps` steps and `full_duration_s` played by
/// `playback_s`. Every step of both gaits lasts the same (release, move,
/// grip; the move is between the same two poses either way), after the
/// first keyframe's magnet settle (`model::gait::MAGNET_SETTLE`); a test
/// holds this against `model::Gait`'s keyframes.
pub fn gait_steps_completed(steps: u32, playback_s: f64, full_duration_s: f64) -> u32 {
    let lead = model::gait::MAGNET_SETTLE;
    if steps == 0 || full_duration_s <= lead {
        return 0;
    }
    let step_s = (full_duration_s - lead) / f64::from(steps);
    // A hair of slack: the last step ends exactly at the full duration.
    let done = ((playback_s - lead) / step_s + 1e-9).floor();
    done.clamp(0.0, f64::from(steps)) as u32
}

/// The energy drawn while the trajectory played (mode Running), without
/// rdbd's approach to the first pose and its final hold: what the paper's
/// tables count ("the longer the motors are run", over the trajectory).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlaybackEnergy {
    pub motor_j: f64,
    pub magnet_j: f64,
    pub total_j: f64,
    pub motor_j_per_m: Option<f64>,
    pub magnet_j_per_m: Option<f64>,
    pub total_j_per_m: Option<f64>,
}

/// The rolling angle error as the paper measured it (Section IV.A: "still
/// frame analysis", 12 frames per revolution): at the first cycle of
/// playback where φ_ref reaches 30°, 60°, …, 330°, and its last cycle for
/// 360° (where playback ends, one step short), the true φ − φ₀ against
/// φ_ref. Only where the loop's bus saw the true rolling angle (`rdbd
/// experiment` on the simulator).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StillFrames {
    /// Over `frames`, degrees; `None` when playback reached no frame.
    pub error_rms_deg: Option<f64>,
    pub frames: Vec<StillFrame>,
}

/// One still frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StillFrame {
    /// 1 at φ_ref = 30°, 12 at 360°.
    pub frame: u32,
    /// Since playback started, s.
    pub t_s: f64,
    pub phi_ref_deg: f64,
    /// True φ − φ₀.
    pub phi_deg: f64,
}

impl StillFrame {
    pub fn error_deg(&self) -> f64 {
        self.phi_deg - self.phi_ref_deg
    }
}

/// The still frames' RMS error, degrees; `None` for no frame.
pub fn still_frame_rms_deg(frames: &[StillFrame]) -> Option<f64> {
    (!frames.is_empty()).then(|| {
        let sq: f64 = frames.iter().map(|f| f.error_deg().powi(2)).sum();
        (sq / frames.len() as f64).sqrt()
    })
}

/// The whole trajectory's distance by the paper's convention, m: one
/// revolution = 2πR of travel; a gait's steps.
pub fn paper_distance_m(trajectory: &model::Trajectory, robot: &model::Robot) -> f64 {
    match trajectory {
        model::Trajectory::Rolling(r) => {
            f64::from(r.revolutions()) * std::f64::consts::TAU * robot.rolling_radius() / 1000.0
        }
        model::Trajectory::Gait(g) => g.distance() / 1000.0,
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub rdbd_version: &'static str,
    pub trajectory: String,
    pub board: String,
    pub run_id: u64,
    /// Completed, Stopped, or Fault: what.
    pub end: String,
    pub final_mode: String,
    /// Wall time of the loop, s.
    pub duration_s: f64,
    /// Time spent playing the trajectory, s.
    pub playback_s: f64,
    /// Distance by the paper's convention: one revolution = 2πR (rolling), or
    /// the gait's steps (walking), scaled by the share of the trajectory played.
    pub distance_m: f64,
    /// Distance the simulated robot really travelled.
    pub distance_true_m: Option<f64>,
    pub energy: Energy,
    /// The energy drawn while the trajectory played, where the loop's bus
    /// measured it (`rdbd experiment` on the simulator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub playback_energy: Option<PlaybackEnergy>,
    pub average_speed_m_s: Option<f64>,
    pub joint_error_rms_deg: [f64; 3],
    /// Over every cycle of playback.
    pub rolling_angle_error_rms_deg: Option<f64>,
    /// At the paper's still frames, where the bus measured them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub still_frames: Option<StillFrames>,
    pub max_rolling_angle_deg: Option<f64>,
    pub final_rolling_angle_deg: Option<f64>,
    /// max φ > 330° (Table 3's criterion), where φ is known; `None` for a
    /// walking gait, which does not roll.
    pub success: Option<bool>,
    /// A walking gait's steps (`None` for a rolling path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub walking: Option<Walking>,
    pub cycles: Cycles,
    pub timing: Timing,
    pub link: Link,
    /// How late commands land (docs/operating.md, "Control latency").
    pub control_latency: ControlLatencyReport,
    /// What the bus thread did and lost (a run with shared memory).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bus: Option<BusSummary>,
    pub realtime: RtStatus,
    /// Peak resident memory of the rdbd process (VmHWM), MiB.
    pub peak_rss_mib: Option<f64>,
    /// A replay's own findings (`rdbd --replay`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplaySummary>,
}

/// VmHWM of this process from /proc/self/status, MiB.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// A report's `end` when the run played its whole trajectory.
pub const COMPLETED: &str = "Completed";

/// How a run ended, for people: "Completed", "Stopped", "Fault: <what>".
pub fn end_text(fault: crate::controller::Fault, stopped: bool) -> String {
    use crate::controller::Fault;
    match (fault, stopped) {
        (Fault::None, false) => COMPLETED.to_string(),
        (Fault::None, true) => "Stopped".to_string(),
        (f, _) => format!("Fault: {}", f.describe()),
    }
}

/// What the report needs besides the statistics.
pub struct ReportContext<'a> {
    pub trajectory: &'a str,
    pub board: String,
    pub run_id: u64,
    pub end: String,
    /// Distance of the whole trajectory by the paper's convention, m.
    pub full_distance_m: f64,
    /// The trajectory's playback duration, s.
    pub full_duration_s: f64,
    pub health: LinkHealth,
    pub realtime: RtStatus,
}

impl RunReport {
    /// Adds the energy drawn during playback (J, motors and magnets), per
    /// metre of this report's distance.
    pub fn with_playback_energy(mut self, motor_j: f64, magnet_j: f64) -> RunReport {
        let d = self.distance_m;
        let per_m = |j: f64| (d > 0.0).then(|| j / d);
        self.playback_energy = Some(PlaybackEnergy {
            motor_j,
            magnet_j,
            total_j: motor_j + magnet_j,
            motor_j_per_m: per_m(motor_j),
            magnet_j_per_m: per_m(magnet_j),
            total_j_per_m: per_m(motor_j + magnet_j),
        });
        self
    }

    /// Adds what the bus did (`None`: the run had no shared memory).
    pub fn with_bus(mut self, bus: Option<BusSummary>) -> RunReport {
        self.bus = bus;
        self
    }

    /// Adds the paper's still frames of the rolling angle (a rolling run only).
    pub fn with_still_frames(mut self, frames: Vec<StillFrame>) -> RunReport {
        self.still_frames = Some(StillFrames {
            error_rms_deg: still_frame_rms_deg(&frames),
            frames,
        });
        self
    }

    pub fn new(stats: &RunStats, ctx: ReportContext<'_>) -> RunReport {
        let period_s = stats.period_ns as f64 * 1e-9;
        let playback_s = stats
            .final_output
            .map_or(0.0, |o| o.playback_s)
            .min(ctx.full_duration_s);
        let share = if ctx.full_duration_s > 0.0 {
            playback_s / ctx.full_duration_s
        } else {
            0.0
        };
        let distance_m = ctx.full_distance_m * share;
        let per_m = |j: f64| (distance_m > 0.0).then(|| j / distance_m);
        let total = stats.motor_energy_j + stats.magnet_energy_j;
        let deg = f64::to_degrees;
        let link = &stats.link;
        let walking = match model::TrajectoryName::parse(ctx.trajectory) {
            Ok(model::TrajectoryName::Gait { steps, .. }) => Some(Walking {
                steps,
                steps_completed: gait_steps_completed(steps, playback_s, ctx.full_duration_s),
            }),
            _ => None,
        };
        // φ is frozen while walking: a rolling angle says nothing about a gait.
        let rolling = stats.phi_start.filter(|_| walking.is_none());
        RunReport {
            rdbd_version: env!("CARGO_PKG_VERSION"),
            trajectory: ctx.trajectory.to_string(),
            board: ctx.board,
            run_id: ctx.run_id,
            end: with_cause(ctx.end, stats),
            final_mode: stats.final_mode.map_or("Idle", |m| m.name()).to_string(),
            duration_s: (stats.executed + stats.missed) as f64 * period_s,
            playback_s,
            distance_m,
            distance_true_m: stats.truth_distance_mm.map(|d| d / 1000.0),
            energy: Energy {
                motor_j: stats.motor_energy_j,
                magnet_j: stats.magnet_energy_j,
                total_j: total,
                motor_j_per_m: per_m(stats.motor_energy_j),
                magnet_j_per_m: per_m(stats.magnet_energy_j),
                total_j_per_m: per_m(total),
            },
            playback_energy: None,
            average_speed_m_s: (playback_s > 0.0).then(|| distance_m / playback_s),
            joint_error_rms_deg: stats.joint_error_rms().map(deg),
            rolling_angle_error_rms_deg: stats.phi_error_rms().map(deg),
            still_frames: None,
            max_rolling_angle_deg: rolling.map(|_| deg(stats.phi_max)),
            final_rolling_angle_deg: rolling.map(|_| deg(stats.phi_final)),
            success: rolling.map(|_| deg(stats.phi_max) > 330.0),
            walking,
            cycles: Cycles {
                executed: stats.executed,
                missed: stats.missed,
                elapsed_periods: stats.executed + stats.missed,
                wall_periods: stats.wall_ns / stats.period_ns.max(1),
                pauses: stats.pauses,
                missed_in_pauses: stats.missed_in_pauses,
                stolen_ms: stats.stolen_ns.map(|ns| ns as f64 / 1e6),
                missed_beyond_stolen: stats
                    .stolen_ns
                    .map(|ns| stats.missed.saturating_sub(ns / stats.period_ns.max(1))),
                acks_unrecorded: stats.acks_unrecorded,
            },
            timing: Timing {
                wake_latency: Percentiles::of(&stats.wake_latency),
                wake_latency_histogram_us: stats
                    .wake_latency
                    .buckets_us()
                    .into_iter()
                    .map(|(us, n)| [us, n])
                    .collect(),
                work: Percentiles::of(&stats.work),
                read: Percentiles::of(&stats.read),
                update: Percentiles::of(&stats.update),
                write: Percentiles::of(&stats.write),
                publish: Percentiles::of(&stats.publish),
            },
            link: Link {
                samples_received: ctx.health.samples_received,
                samples_lost: ctx.health.samples_lost,
                samples_repeated: ctx.health.duplicates,
                board_resets: link.board_resets,
                crc_errors: link.crc_errors,
                frame_errors: link.frame_errors,
                reconnects: link.reconnects,
                stalls: link.stalls,
                longest_stall_ms: link.longest_stall_periods as f64 * period_s * 1e3,
                watchdog_trips: link.watchdog_trips,
                reapproaches: stats.reapproaches,
                read_failures: ReadFailures {
                    timeout: link.read_timeouts,
                    disconnected: link.read_disconnected,
                    protocol: link.read_protocol,
                    other: link.read_other,
                },
                write_failures: link.write_failures,
            },
            control_latency: ControlLatencyReport::of(&stats.latency),
            bus: None,
            realtime: ctx.realtime,
            peak_rss_mib: peak_rss_mib(),
            replay: None,
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serialises")
    }
}

/// A lost link's end text with what started the stall that lost it: a
/// board reset is not "no sample" alone.
fn with_cause(end: String, stats: &RunStats) -> String {
    use crate::controller::Fault;
    use ipc::LinkErrorKind;
    let lost = stats
        .final_output
        .is_some_and(|o| o.fault == Fault::LinkLost);
    let cause = match stats.link.stall_cause {
        Some(LinkErrorKind::Protocol) if stats.link.board_resets > 0 => {
            "after a board reset (its outputs went off)"
        }
        Some(LinkErrorKind::Protocol) => "after a protocol error",
        Some(LinkErrorKind::Disconnected) => "after the port disconnected",
        _ => return end,
    };
    if lost {
        format!("{end}, {cause}")
    } else {
        end
    }
}

fn opt(v: Option<f64>, unit: &str, digits: usize) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.digits$} {unit}"))
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "rdbd run report — {} on {}", self.trajectory, self.board)?;
        writeln!(
            f,
            "  end                 {} (mode {})",
            self.end, self.final_mode
        )?;
        writeln!(
            f,
            "  duration            {:.3} s (playback {:.3} s)",
            self.duration_s, self.playback_s
        )?;
        writeln!(
            f,
            "  distance            {:.3} m ({}){}",
            self.distance_m,
            if self.walking.is_some() {
                "the gait's steps played"
            } else {
                "one revolution = 2πR"
            },
            self.distance_true_m.map_or(String::new(), |d| format!(
                ", simulated robot travelled {d:.3} m"
            ))
        )?;
        writeln!(
            f,
            "  energy motors       {:.2} J  ({})",
            self.energy.motor_j,
            opt(self.energy.motor_j_per_m, "J/m", 1)
        )?;
        writeln!(
            f,
            "  energy magnets      {:.2} J  ({})",
            self.energy.magnet_j,
            opt(self.energy.magnet_j_per_m, "J/m", 1)
        )?;
        writeln!(
            f,
            "  energy total        {:.2} J  ({})",
            self.energy.total_j,
            opt(self.energy.total_j_per_m, "J/m", 1)
        )?;
        if let Some(p) = &self.playback_energy {
            writeln!(
                f,
                "  energy in playback  motors {:.2} J ({}), magnets {:.2} J ({}), total {}",
                p.motor_j,
                opt(p.motor_j_per_m, "J/m", 1),
                p.magnet_j,
                opt(p.magnet_j_per_m, "J/m", 1),
                opt(p.total_j_per_m, "J/m", 1)
            )?;
        }
        writeln!(
            f,
            "  average speed       {}",
            opt(self.average_speed_m_s, "m/s", 4)
        )?;
        let e = self.joint_error_rms_deg;
        writeln!(
            f,
            "  joint error RMS     {:.2}°, {:.2}°, {:.2}°",
            e[0], e[1], e[2]
        )?;
        if let Some(w) = &self.walking {
            writeln!(
                f,
                "  steps completed     {} of {}",
                w.steps_completed, w.steps
            )?;
        } else {
            writeln!(
                f,
                "  rolling angle error {} RMS over every cycle",
                opt(self.rolling_angle_error_rms_deg, "°", 1)
            )?;
            if let Some(s) = &self.still_frames {
                writeln!(
                    f,
                    "                      {} RMS at {} still frames (the paper's measure)",
                    opt(s.error_rms_deg, "°", 1),
                    s.frames.len()
                )?;
            }
            writeln!(
                f,
                "  rolling angle       max {}, final {}, success (max > 330°): {}",
                opt(self.max_rolling_angle_deg, "°", 1),
                opt(self.final_rolling_angle_deg, "°", 1),
                self.success
                    .map_or("n/a (no true φ on hardware)", |s| if s {
                        "yes"
                    } else {
                        "NO"
                    })
            )?;
        }
        writeln!(
            f,
            "  cycles              {} executed + {} missed = {} periods ({} by the clock)",
            self.cycles.executed,
            self.cycles.missed,
            self.cycles.elapsed_periods,
            self.cycles.wall_periods,
        )?;
        writeln!(
            f,
            "                      {} of the missed periods in {} machine pauses of 10 ms or more{}",
            self.cycles.missed_in_pauses,
            self.cycles.pauses,
            match (self.cycles.stolen_ms, self.cycles.missed_beyond_stolen) {
                (Some(ms), Some(beyond)) => format!(
                    "; the hypervisor took {ms:.0} ms of the loop's CPU, {beyond} missed beyond that"
                ),
                _ => String::new(),
            }
        )?;
        let t = &self.timing;
        writeln!(
            f,
            "  wake latency        p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            t.wake_latency.p50_us, t.wake_latency.p99_us, t.wake_latency.max_us
        )?;
        writeln!(
            f,
            "  cycle work          p50 {:.1} µs, p99 {:.1} µs, max {:.0} µs (read p99 {:.1}, update {:.1}, write {:.1}, publish {:.1})",
            t.work.p50_us, t.work.p99_us, t.work.max_us, t.read.p99_us, t.update.p99_us, t.write.p99_us, t.publish.p99_us
        )?;
        let l = &self.link;
        writeln!(
            f,
            "  link                {} samples, {} lost, {} repeated; board resets {}, CRC errors {}, frame errors {}, reconnects {}",
            l.samples_received,
            l.samples_lost,
            l.samples_repeated,
            l.board_resets,
            l.crc_errors,
            l.frame_errors,
            l.reconnects
        )?;
        let r = &l.read_failures;
        writeln!(
            f,
            "                      stalls {} (longest {:.0} ms without a sample); board watchdog trips {}; re-approaches {}; failed reads: timeout {}, disconnected {}, protocol {}, other {}; failed writes {}",
            l.stalls,
            l.longest_stall_ms,
            l.watchdog_trips,
            l.reapproaches,
            r.timeout,
            r.disconnected,
            r.protocol,
            r.other,
            l.write_failures
        )?;
        let c = &self.control_latency;
        if c.commands_measured > 0 {
            writeln!(
                f,
                "  control latency     p50 {} periods, p99 {}, max {} ({} commands); {}; board clock {}, {}",
                c.periods_p50,
                c.periods_p99,
                c.periods_max,
                c.commands_measured,
                match &c.us {
                    Some(us) => format!(
                        "p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs on the board's clock",
                        us.p50_us, us.p99_us, us.max_us
                    ),
                    None => "µs not reported (a protocol 1.0 board)".to_string(),
                },
                match c.board_clock_offset_us {
                    Some(o) => format!("host − board {o:.0} µs"),
                    None => "offset not estimated".to_string(),
                },
                match c.board_clock_drift_ppm {
                    Some(d) => format!("drift {d:+.2} ppm"),
                    None => "drift not estimated".to_string(),
                }
            )?;
        }
        if self.cycles.acks_unrecorded > 0 {
            writeln!(
                f,
                "control             {} applied requests not recorded as events (more in one cycle than the loop's record holds)",
                self.cycles.acks_unrecorded
            )?;
        }
        if let Some(bus) = &self.bus {
            write_bus(f, bus)?;
        }
        writeln!(f, "  real time           {}", self.realtime.summary())?;
        write!(
            f,
            "  peak memory         {}",
            opt(self.peak_rss_mib, "MiB", 1)
        )
    }
}

/// The report's bus lines: its thread's panic first, then what it dropped.
fn write_bus(f: &mut fmt::Formatter<'_>, bus: &BusSummary) -> fmt::Result {
    let label = if let Some(message) = &bus.panicked {
        writeln!(
            f,
            "  bus                 panicked: {message} (from then on rdb-log, rdb-mon and rdb/control lost the run)"
        )?;
        ""
    } else {
        "bus"
    };
    let by = &bus.acks_dropped_by;
    writeln!(
        f,
        "  {label:<20}{} states published, {} dropped, {} refused; events dropped {}; requests {}, acknowledgements dropped {} (ring full {}, late {}, client gone {})",
        bus.states_published,
        bus.states_dropped,
        bus.states_publish_failed,
        bus.events_dropped,
        bus.requests,
        bus.acks_dropped,
        by.ring_full,
        by.late,
        by.client_gone
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The report of a run of 8mm_30dps (0.6 m, 12 s) on a test board.
    fn test_report(stats: &RunStats) -> RunReport {
        RunReport::new(
            stats,
            ReportContext {
                trajectory: "8mm_30dps",
                board: "test".into(),
                run_id: 1,
                end: "Completed".into(),
                full_distance_m: 0.6,
                full_duration_s: 12.0,
                health: LinkHealth::default(),
                realtime: RtStatus::default(),
            },
        )
    }

    fn report_of(stats: &RunStats) -> serde_json::Value {
        serde_json::from_str(&test_report(stats).to_json()).unwrap()
    }

    #[test]
    fn missed_periods_are_set_against_the_time_the_hypervisor_took() {
        let mut stats = RunStats::new(1_000_000);
        stats.finish(13_700, 327, 0.0, 0.0);
        stats.pauses = 2;
        stats.missed_in_pauses = 290;
        stats.stolen_ns = Some(310_000_000);
        let c = &report_of(&stats)["cycles"];
        assert_eq!(c["stolen_ms"], 310.0);
        assert_eq!(c["missed_beyond_stolen"], 17);
        // More stolen than missed (it is read at 10 ms resolution): none beyond.
        stats.stolen_ns = Some(400_000_000);
        assert_eq!(report_of(&stats)["cycles"]["missed_beyond_stolen"], 0);
        // A kernel that does not report steal: both unknown, not zero.
        stats.stolen_ns = None;
        let c = &report_of(&stats)["cycles"];
        assert!(c["stolen_ms"].is_null() && c["missed_beyond_stolen"].is_null());
    }

    /// Issue 12: every kind of link trouble is named, in the text too.
    #[test]
    fn the_text_report_names_each_kind_of_link_trouble() {
        let mut stats = RunStats::new(1_000_000);
        let l = &mut stats.link;
        (l.board_resets, l.crc_errors, l.frame_errors, l.reconnects) = (1, 4, 3, 2);
        (l.read_timeouts, l.read_disconnected, l.read_protocol) = (480, 7, 1);
        (l.stalls, l.longest_stall_periods, l.write_failures) = (5, 512, 9);
        l.watchdog_trips = 6;
        stats.reapproaches = 8;
        let report = test_report(&stats);
        let text = report.to_string();
        for part in [
            "board resets 1",
            "CRC errors 4",
            "frame errors 3",
            "reconnects 2",
            "stalls 5 (longest 512 ms",
            "board watchdog trips 6",
            "re-approaches 8",
            "timeout 480, disconnected 7, protocol 1",
            "failed writes 9",
        ] {
            assert!(text.contains(part), "{part:?} not in\n{text}");
        }
    }

    fn report_for(trajectory: &str, stats: &RunStats, full_duration_s: f64) -> RunReport {
        RunReport::new(
            stats,
            ReportContext {
                trajectory,
                board: "test".into(),
                run_id: 1,
                end: "Completed".into(),
                full_distance_m: 1.0,
                full_duration_s,
                health: LinkHealth::default(),
                realtime: RtStatus::default(),
            },
        )
    }

    /// A simulated run with truth, φ never moving, playback at `playback_s`.
    fn stats_with_truth(playback_s: f64) -> RunStats {
        let mut stats = RunStats::new(1_000_000);
        stats.phi_start = Some(0.0);
        stats.final_output = Some(crate::controller::Output {
            duty: [0.0; 3],
            magnets: [true; 2],
            theta_ref: [0.0; 3],
            phi_ref: f64::NAN,
            mode: ipc::Mode::Done,
            fault: crate::controller::Fault::None,
            playback_s,
            link_stale: false,
        });
        stats
    }

    /// Regression (issue 10): a gait's report said "success: NO", Table 3's
    /// rolling criterion, for a walk that went fine; it gives the steps.
    #[test]
    fn a_gait_reports_its_steps_not_a_rolling_success() {
        let robot = model::Robot::default_rdb();
        let gait = model::Gait::new(&robot, model::GaitKind::Flip, 6);
        let full = gait.duration();
        let done = report_for("flip", &stats_with_truth(full), full);
        assert_eq!(
            done.walking,
            Some(Walking {
                steps: 6,
                steps_completed: 6
            })
        );
        assert_eq!(done.success, None);
        assert_eq!(done.max_rolling_angle_deg, None);
        let text = done.to_string();
        assert!(text.contains("steps completed     6 of 6"), "{text}");
        assert!(!text.contains("success"), "{text}");
        let json: serde_json::Value = serde_json::from_str(&done.to_json()).unwrap();
        assert_eq!(json["walking"]["steps_completed"], 6);
        assert!(json["success"].is_null());

        let half = report_for("flip_4", &stats_with_truth(0.0), full);
        assert_eq!(half.walking.unwrap().steps, 4);
        assert_eq!(half.walking.unwrap().steps_completed, 0);

        // A rolling path keeps its rolling lines and no walking section.
        let rolling = report_for("8mm_30dps", &stats_with_truth(12.0), 12.0);
        assert_eq!(rolling.walking, None);
        assert_eq!(rolling.success, Some(false));
        let text = rolling.to_string();
        assert!(text.contains("success (max > 330°): NO"), "{text}");
        let json: serde_json::Value = serde_json::from_str(&rolling.to_json()).unwrap();
        assert!(json.get("walking").is_none());
    }

    #[test]
    fn playback_energy_is_per_metre_of_the_reports_distance_and_printed() {
        let plain = report_for("8mm_30dps", &stats_with_truth(6.0), 12.0);
        assert_eq!(plain.playback_energy, None);
        assert!(!plain.to_string().contains("energy in playback"));
        let json: serde_json::Value = serde_json::from_str(&plain.to_json()).unwrap();
        assert!(json.get("playback_energy").is_none());
        // Half the path played: half the 1 m of the whole trajectory.
        let r = plain.with_playback_energy(10.0, 0.5);
        let p = r.playback_energy.unwrap();
        assert_eq!((p.total_j, p.motor_j_per_m), (10.5, Some(20.0)));
        assert_eq!((p.magnet_j_per_m, p.total_j_per_m), (Some(1.0), Some(21.0)));
        let text = r.to_string();
        assert!(
            text.contains("energy in playback  motors 10.00 J (20.0 J/m), magnets 0.50 J (1.0 J/m), total 21.0 J/m"),
            "{text}"
        );
        let json: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        assert_eq!(json["playback_energy"]["motor_j_per_m"], 20.0);
    }

    /// The step count follows the gaits' keyframes: a step is complete once
    /// the grip that ends it has been played.
    #[test]
    fn steps_completed_follow_the_gaits_keyframes() {
        let robot = model::Robot::default_rdb();
        for kind in [model::GaitKind::Flip, model::GaitKind::Inchworm] {
            let steps = kind.default_steps();
            let gait = model::Gait::new(&robot, kind, steps);
            let full = gait.duration();
            // Keyframe 0 is the start; step k is keyframes 3k+1..=3k+3.
            let mut end = gait.keyframes[0].dwell;
            for k in 0..steps as usize {
                end += (1..=3)
                    .map(|i| gait.keyframes[3 * k + i].dwell)
                    .sum::<f64>();
                let (before, after) = (end - 1e-6, end + 1e-6);
                assert_eq!(
                    gait_steps_completed(steps, before, full),
                    k as u32,
                    "{kind:?}"
                );
                assert_eq!(
                    gait_steps_completed(steps, after.min(full), full),
                    k as u32 + 1,
                    "{kind:?} step {k}"
                );
            }
            assert!((end - full).abs() < 1e-9);
        }
        assert_eq!(gait_steps_completed(0, 5.0, 10.0), 0);
        assert_eq!(gait_steps_completed(3, 99.0, 10.0), 3);
    }

    /// Issue 19: a panicked bus thread and dropped answers are in the
    /// report, text and JSON; a run without shared memory has no bus section.
    #[test]
    fn the_report_says_the_bus_thread_panicked_and_counts_dropped_acks() {
        let stats = RunStats::new(1_000_000);
        let plain = report_for("8mm_30dps", &stats, 12.0);
        assert!(!plain.to_string().contains("  bus "), "{plain}");
        let json: serde_json::Value = serde_json::from_str(&plain.to_json()).unwrap();
        assert!(json.get("bus").is_none());
        let bus = BusSummary {
            panicked: Some("failed printing to stderr: Broken pipe".into()),
            states_published: 120,
            states_dropped: 880,
            events_dropped: 2,
            requests: 9,
            acks_dropped: 4,
            acks_dropped_by: crate::bus::AcksDropped {
                ring_full: 0,
                late: 1,
                client_gone: 3,
            },
            ..BusSummary::default()
        };
        let r = plain.with_bus(Some(bus));
        let text = r.to_string();
        for part in [
            "  bus                 panicked: failed printing to stderr: Broken pipe",
            "120 states published, 880 dropped",
            "requests 9, acknowledgements dropped 4 (ring full 0, late 1, client gone 3)",
        ] {
            assert!(text.contains(part), "{part:?} not in\n{text}");
        }
        let json: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        assert_eq!(
            json["bus"]["panicked"],
            "failed printing to stderr: Broken pipe"
        );
        assert_eq!(json["bus"]["acks_dropped"], 4);
        assert_eq!(json["bus"]["acks_dropped_by"]["client_gone"], 3);
        assert_eq!(json["bus"]["states_dropped"], 880);
    }

    /// Issue 22: the control latency's distribution, from the States: only a
    /// State whose `latency_count` grew records a figure; a 1.0 board's
    /// (µs NaN) has periods only.
    #[test]
    fn the_report_gives_the_control_latencys_distribution() {
        let state = |count: u32, periods: u32, us: f64| ipc::State {
            latency_count: count,
            latency_periods: periods,
            latency_us: us,
            board_clock_offset_us: -2500.0,
            board_clock_drift_ppm: 1.25,
            ..ipc::State::default()
        };
        let mut stats = RunStats::new(1_000_000);
        let figures = [
            (1, 1, 900.0),
            (2, 2, 1400.0),
            (2, 2, 1400.0),
            (3, 2, 1650.0),
        ];
        for (count, periods, us) in figures.into_iter().chain((4..=100).map(|c| (c, 1, 950.0))) {
            stats.latency.record(&state(count, periods, us));
        }
        stats.latency.record(&state(101, 40, 40_000.0));
        let r = report_of(&stats);
        let c = &r["control_latency"];
        assert_eq!(
            c["commands_measured"], 101,
            "the repeated State is not a figure: {c:#}"
        );
        assert_eq!(
            (c["periods_p50"].as_u64(), c["periods_p99"].as_u64()),
            (Some(1), Some(2))
        );
        assert_eq!(c["periods_max"], 31, "40 periods fall in the last bucket");
        assert_eq!(
            c["periods_histogram"],
            serde_json::json!([[1, 98], [2, 2], [31, 1]])
        );
        assert!(
            (c["us"]["p50_us"].as_f64().unwrap() - 950.0).abs() < 1.0,
            "{c:#}"
        );
        assert_eq!(c["us"]["max_us"], 40_000.0);
        assert_eq!(c["board_clock_offset_us"], -2500.0);
        assert_eq!(c["board_clock_drift_ppm"], 1.25);

        let mut old = RunStats::new(1_000_000);
        for count in 1..=10 {
            old.latency.record(&state(count, 2, f64::NAN));
        }
        let r = report_of(&old);
        let c = &r["control_latency"];
        assert!(c["us"].is_null(), "{c:#}");
        assert_eq!(c["periods_p50"], 2);
        let report = test_report(&old);
        let text = report.to_string();
        assert!(
            text.contains("control latency     p50 2 periods, p99 2, max 2 (10 commands); µs not reported (a protocol 1.0 board)"),
            "{text}"
        );
    }

    #[test]
    fn the_json_report_carries_the_whole_wake_latency_distribution() {
        let mut stats = RunStats::new(1_000_000);
        for ns in [19_500, 19_700, 21_400, 35_200, 99_000_000] {
            stats.wake_latency.record(ns);
        }
        let h = &report_of(&stats)["timing"]["wake_latency_histogram_us"];
        assert_eq!(
            h,
            &serde_json::json!([[19, 2], [21, 1], [35, 1], [10000, 1]])
        );
    }
}

// The replay's section of the report: data only, filled by the rdb-replay
// crate, which re-exports these types.

/// The replay's part of the run report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplaySummary {
    /// The recorded run and its file.
    pub of_run: u64,
    pub file: String,
    pub cycles_replayed: usize,
    pub cycles_in_file: usize,
    /// Why the replay ended before the recorded run did.
    pub cut: Option<String>,
    pub speed: String,
    pub wall_s: f64,
    /// Recorded run time over the replay's wall time.
    pub realtime_factor: f64,
    /// `--verify`: whether every compared value was equal, and the first
    /// that was not. An interrupted replay is not verified; without a
    /// divergence before the interruption, it is verified up to (before)
    /// `interrupted_at_cycle`.
    pub verified: Option<bool>,
    pub divergence: Option<Divergence>,
    /// The cycle at which the replay's own stop signal (Ctrl-C, SIGTERM)
    /// stopped it, if it did.
    pub interrupted_at_cycle: Option<u64>,
    /// A what-if: what was changed, and per signal how much it changed.
    pub what_if: Option<String>,
    pub signals: Vec<SignalDiff>,
}

/// The first difference between a recorded and a replayed run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Divergence {
    pub cycle: u64,
    /// The field (`duty[1]`), or the event (`event ModeChange`).
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cycle {}: {} recorded {} replayed {}",
            self.cycle, self.field, self.recorded, self.replayed
        )
    }
}

/// How one command signal differs between the recording and a what-if.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SignalDiff {
    /// `duty[1]`, `theta_ref[0]`, `magnets`, `mode`.
    pub signal: String,
    /// Unit of `max_abs` and `rms`: `%` (duty), `deg`, `cycles`.
    pub unit: &'static str,
    /// The first cycle where it differs, `None` if never.
    pub first_cycle: Option<u64>,
    /// Largest |recorded − replayed|.
    pub max_abs: f64,
    /// RMS of recorded − replayed over every cycle compared.
    pub rms: f64,
}
