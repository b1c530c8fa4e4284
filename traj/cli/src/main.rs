//! rdb-traj: generate, inspect and plot the feed-forward joint paths of the
//! paper (Section III.A) and the walking gaits (Section IV.C), without MATLAB.
//!
//! What a command is asked for (tables, summaries, the files it wrote) goes to
//! stdout; diagnostics go to the log on stderr (`--log-format`, `RUST_LOG`).
//! A reader that stops reading (`| head`) ends the command quietly.

mod csv_table;
mod experiments;
mod plot;
mod replay;
mod scene;

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use logging::LogFormat;
use model::trajectory::{PAPER_LENGTHS_MM, PAPER_RATES_DPS};
use model::{Objective, PathSpec, PathSummary, Robot, Trajectory, TrajectoryName};
use std::path::PathBuf;
use std::process::ExitCode;
use traj::{default_cache_dir, PathCache};

#[derive(Parser)]
#[command(name = "rdb-traj", version, about = "Generate, inspect and plot RDB joint paths and gaits", long_about = None)]
struct Cli {
    /// Robot description (TOML); default: the shipped robots/rdb.toml.
    #[arg(long, global = true, value_name = "FILE")]
    robot: Option<PathBuf>,
    /// Objective per sample: least joint articulation at L_max (default) or the paper's max-L.
    #[arg(long, global = true, value_enum, default_value_t = ObjectiveArg::MinArticulation)]
    objective: ObjectiveArg,
    /// Cache directory for generated paths (default: $RDBD_CACHE_DIR or ~/.cache/rdbd/paths).
    #[arg(long, global = true, value_name = "DIR")]
    cache_dir: Option<PathBuf>,
    /// Generate afresh and do not touch the cache.
    #[arg(long, global = true)]
    no_cache: bool,
    /// Log format on stderr: text or json.
    #[arg(long, global = true, value_name = "FORMAT", default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    MinArticulation,
    /// The paper's plain objective: maximise L up to L_max.
    Paper,
}

#[derive(Subcommand)]
enum Command {
    /// List the named trajectories (the paper's grid and the gaits).
    List,
    /// Generate joint paths for one or more L_max values (mm), print their summaries,
    /// write them as CSV and optionally plot them (Fig. 4).
    Gen {
        /// L_max values in mm (e.g. 2 8), or trajectory names (8mm_10dps). Default: 2 4 6 8.
        lengths: Vec<String>,
        /// Resolution in φ, degrees (0.002 to 10).
        #[arg(long, default_value_t = PathSpec::DEFAULT_STEP_DEG)]
        step: f64,
        /// Directory for the CSV files.
        #[arg(long, default_value = "out/paths")]
        out_dir: PathBuf,
        /// Also write a Fig. 4-style PNG here.
        #[arg(long, value_name = "PNG")]
        plot: Option<PathBuf>,
    },
    /// Print the summary of a named trajectory or of a path file (CSV).
    Show {
        /// A name (8mm_10dps, flip, inchworm_4) or a path file.
        what: String,
    },
    /// Plot named trajectories or path files (Fig. 4).
    Plot {
        /// Rolling names (8mm_10dps), L_max values in mm (8), or path files (CSV).
        #[arg(required = true)]
        what: Vec<String>,
        #[arg(long, default_value = "out/fig4.png")]
        out: PathBuf,
    },
    /// Plot a what-if replay: recorded vs replayed duty and θ_ref per joint (PNG).
    ///
    /// Reads the CSV that `rdbd --replay RUN.mcap --kp …` writes (rdbd runs this
    /// command itself when rdb-traj sits beside it) and draws one row per joint:
    /// duty in % on the left, θ_ref in degrees on the right, against time in s;
    /// recorded solid blue, replayed dashed orange. The first cycle where any
    /// duty or θ_ref differs is marked with a red vertical line.
    ///
    /// The CSV needs a header with the columns cycle, t_s, duty_rec_0..2,
    /// duty_rep_0..2 (-1..1), theta_ref_rec_0..2, theta_ref_rep_0..2 (degrees),
    /// in any order, and one row per cycle. Exits 2, naming the file and what is
    /// wrong, if it is empty, lacks a column, or holds a field that is not a number.
    PlotReplay {
        /// The what-if CSV (rdbd-<run>-what-if.csv).
        csv: PathBuf,
        /// The PNG to write; default: the CSV's path with .png.
        #[arg(long, value_name = "PNG")]
        out: Option<PathBuf>,
        /// Title above the plots; default: names the CSV file.
        #[arg(long, value_name = "TEXT")]
        title: Option<String>,
    },
    /// Plot a grid of `rdbd experiment` (rdbd runs this itself when rdb-traj sits beside it).
    ///
    /// Reads DIR/paths/*.csv, DIR/rolling_angle.csv and DIR/table5.csv and
    /// writes into DIR: fig4_paths.png (the joint paths, as Fig. 4),
    /// fig6_rolling_angle.png (rolling angle against time, a panel per Max. CG
    /// Offset Length, every run overlaid in its rate's colour, the reference
    /// dashed, as Fig. 6) and table5_energy.png (energy per metre by mode,
    /// motors and magnets stacked, the grid beside the paper). A plot whose
    /// series is empty is skipped with a note; a missing or malformed file
    /// exits 2, naming it.
    PlotExperiments {
        /// The experiment's directory (rdbd experiment --out; default out/experiments).
        #[arg(default_value = "out/experiments")]
        dir: PathBuf,
    },
    /// Draw the robot as the Foxglove scene channel does (PNG): the closed
    /// ring or a path's pose, its reference ghosted beside it.
    Scene(scene::SceneArgs),
}

fn main() -> ExitCode {
    let cli: Cli = cmdline::parse();
    logging::init(cli.log_format);
    match try_main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // `rdb-traj list | head -1`: the reader has all it wanted.
        Err(e) if files::is_closed_pipe(e.as_ref()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(2)
        }
    }
}

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn try_main(cli: Cli) -> Result<()> {
    let robot = match &cli.robot {
        Some(f) => {
            let text = files::read_to_string(f, files::CONFIG)
                .map_err(|e| format!("--robot {}: {e}", f.display()))?;
            Robot::from_toml_str(&text).map_err(|e| format!("--robot {}: {e}", f.display()))?
        }
        None => Robot::default_rdb(),
    };
    let objective = match cli.objective {
        ObjectiveArg::MinArticulation => Objective::MinArticulation,
        ObjectiveArg::Paper => Objective::MaxLength,
    };
    let cache = if cli.no_cache {
        PathCache::disabled()
    } else {
        PathCache::new(cli.cache_dir.clone().unwrap_or_else(default_cache_dir))
    };
    match cli.command {
        Command::List => list(&robot, &cache, objective),
        Command::Gen {
            lengths,
            step,
            out_dir,
            plot,
        } => gen(&robot, &cache, objective, &lengths, step, &out_dir, plot),
        Command::Show { what } => show(&robot, &cache, objective, &what),
        Command::Plot { what, out } => {
            let paths = what
                .iter()
                .map(|w| path_of(&robot, &cache, objective, w))
                .collect::<Result<Vec<_>>>()?;
            plot::fig4(&paths, &out).map_err(|e| format!("--out {}: {e}", out.display()))?;
            files::outln!("wrote {}", out.display())?;
            Ok(())
        }
        Command::PlotReplay { csv, out, title } => plot_replay(&csv, out, title),
        Command::PlotExperiments { dir } => {
            let plotted = experiments::plot_dir(&dir)?;
            for (png, what) in plotted.wrote {
                files::outln!("wrote {} ({what})", png.display())?;
            }
            for s in plotted.skipped {
                files::outln!("skipped {s}")?;
            }
            Ok(())
        }
        Command::Scene(args) => {
            scene::run(&robot, &args, |w| path_of(&robot, &cache, objective, w))
        }
    }
}

fn plot_replay(csv: &std::path::Path, out: Option<PathBuf>, title: Option<String>) -> Result<()> {
    let text = files::read_to_string(csv, files::DATA_FILE)
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    let rows = replay::parse(&text).map_err(|e| format!("{}: {e}", csv.display()))?;
    let out = out.unwrap_or_else(|| csv.with_extension("png"));
    let title = title.unwrap_or_else(|| {
        let name = csv.file_name().unwrap_or(csv.as_os_str());
        format!("What-if replay vs recording: {}", name.to_string_lossy())
    });
    replay::draw(&rows, &title, &out).map_err(|e| format!("--out {}: {e}", out.display()))?;
    match replay::first_difference(&rows) {
        Some(r) => files::outln!(
            "wrote {} ({} cycles, first difference at cycle {}, t = {:.3} s)",
            out.display(),
            rows.len(),
            r.cycle,
            r.t_s
        )?,
        None => files::outln!(
            "wrote {} ({} cycles, no difference)",
            out.display(),
            rows.len()
        )?,
    }
    Ok(())
}

fn list(robot: &Robot, _cache: &PathCache, _objective: Objective) -> Result<()> {
    files::outln!(
        "{:<14} {:>9} {:>9} {:>10}  what",
        "name",
        "L_max mm",
        "rate °/s",
        "duration s"
    )?;
    for name in TrajectoryName::catalogue() {
        match name {
            TrajectoryName::Rolling { l_max_mm, rate_dps } => files::outln!(
                "{:<14} {:>9} {:>9} {:>10.1}  rolling, one revolution",
                name.to_string(),
                l_max_mm,
                rate_dps,
                360.0 / rate_dps
            )?,
            TrajectoryName::Gait { kind, steps } => {
                let g = model::Gait::new(robot, kind, steps);
                files::outln!(
                    "{:<14} {:>9} {:>9} {:>10.1}  {} steps of {:.0} mm ({:.2} m)",
                    name.to_string(),
                    "-",
                    "-",
                    g.duration(),
                    steps,
                    g.step_length,
                    g.distance() / 1000.0
                )?
            }
        }
    }
    files::outln!(
        "\nAny <L>mm_<rate>dps works (L in (0, {}] mm, rate in (0, {}] °/s); flip_<N> and inchworm_<N> set the step count.",
        model::trajectory::MAX_LENGTH_MM,
        model::trajectory::MAX_RATE_DPS
    )?;
    files::outln!(
        "The paper's grid: L_max {PAPER_LENGTHS_MM:?} mm x rates {PAPER_RATES_DPS:?} °/s."
    )?;
    Ok(())
}

/// `8`, `8mm`, or `8mm_10dps` → 8.0.
fn length_of(arg: &str) -> Result<f64> {
    if let Ok(TrajectoryName::Rolling { l_max_mm, .. }) = TrajectoryName::parse(arg) {
        return Ok(l_max_mm);
    }
    let l: f64 = arg
        .trim_end_matches("mm")
        .parse()
        .map_err(|_| format!("{arg:?} is neither an L_max in mm (e.g. 8) nor a rolling trajectory name (e.g. 8mm_10dps)"))?;
    if !(l > 0.0 && l <= model::trajectory::MAX_LENGTH_MM) {
        return Err(format!(
            "L_max {l} mm is outside (0, {}] mm",
            model::trajectory::MAX_LENGTH_MM
        )
        .into());
    }
    Ok(l)
}

fn gen(
    robot: &Robot,
    cache: &PathCache,
    objective: Objective,
    lengths: &[String],
    step: f64,
    out_dir: &std::path::Path,
    plot: Option<PathBuf>,
) -> Result<()> {
    let (min, max) = (PathSpec::MIN_STEP_DEG, PathSpec::MAX_STEP_DEG);
    if !(step > 0.0 && step <= max) {
        return Err(format!("--step {step}: must be in [{min}, {max}] degrees").into());
    }
    // Bounds the samples (and the memory) the step asks for.
    if step < min {
        let samples = PathSpec {
            step_deg: min,
            ..PathSpec::new(1.0)
        }
        .sample_count();
        return Err(format!(
            "--step {step}: finer than the smallest step allowed, {min}° ({samples} samples a \
             path; {step}° would ask for {:.3e}): give --step {min} or more",
            360.0 / step
        )
        .into());
    }
    let lengths = if lengths.is_empty() {
        PAPER_LENGTHS_MM.to_vec()
    } else {
        lengths
            .iter()
            .map(|l| length_of(l))
            .collect::<Result<Vec<_>>>()?
    };
    let specs: Vec<PathSpec> = lengths
        .iter()
        .map(|&l| PathSpec {
            step_deg: step,
            objective,
            ..PathSpec::new(l)
        })
        .collect();
    let bars = ProgressBars::new(&specs);
    let started = std::time::Instant::now();
    let paths = traj::generate_many(robot, &specs, cache, |i, done, _| bars.set(i, done));
    bars.finish();
    let elapsed = started.elapsed();
    std::fs::create_dir_all(out_dir)
        .map_err(|e| format!("--out-dir {}: {e}", out_dir.display()))?;
    // Every file first: a reader that stops reading the summaries (`| head`)
    // ends the listing, not the work.
    let mut written = Vec::with_capacity(paths.len());
    for path in &paths {
        let file = out_dir.join(format!("path_{}mm.csv", path.spec.l_max));
        traj::write_atomically(&file, &traj::to_csv(robot, path))
            .map_err(|e| format!("{}: {e}", file.display()))?;
        written.push(file);
    }
    if let Some(png) = &plot {
        plot::fig4(&paths, png).map_err(|e| format!("--plot {}: {e}", png.display()))?;
    }
    for (path, file) in paths.iter().zip(&written) {
        files::outln!("{}", PathSummary::of(path, robot.theta_nom))?;
        files::outln!("  wrote {}\n", file.display())?;
    }
    files::outln!(
        "{} paths ({}) in {:.2} s",
        paths.len(),
        objective.name(),
        elapsed.as_secs_f64()
    )?;
    if let Some(png) = plot {
        files::outln!("wrote {}", png.display())?;
    }
    Ok(())
}

/// One indicatif bar per path on stderr (hidden when stderr is not a
/// terminal), fed by the library's progress callback.
struct ProgressBars {
    bars: Vec<ProgressBar>,
}

impl ProgressBars {
    fn new(specs: &[PathSpec]) -> ProgressBars {
        let multi = MultiProgress::new();
        let style =
            ProgressStyle::with_template("{prefix:>8} [{bar:40}] {pos}/{len} samples {elapsed}")
                .expect("valid template")
                .progress_chars("=> ");
        let bars = specs
            .iter()
            .map(|s| {
                let b = multi.add(ProgressBar::new(s.sample_count() as u64));
                b.set_style(style.clone());
                b.set_prefix(format!("{} mm", s.l_max));
                b
            })
            .collect();
        ProgressBars { bars }
    }

    /// Path `i` has `done` samples. Every 64th only: the bar needs no more, and
    /// the callback runs once per sample on every worker.
    fn set(&self, i: usize, done: usize) {
        if done % 64 == 0 {
            self.bars[i].set_position(done as u64);
        }
    }

    fn finish(&self) {
        for b in &self.bars {
            b.finish_and_clear();
        }
    }
}

fn path_of(
    robot: &Robot,
    cache: &PathCache,
    objective: Objective,
    what: &str,
) -> Result<model::JointPath> {
    let file = std::path::Path::new(what);
    if what.ends_with(".csv") || file.is_file() {
        return Ok(traj::read_path_file(file)?);
    }
    let l = length_of(what)?;
    Ok(cache.get(
        robot,
        &PathSpec {
            objective,
            ..PathSpec::new(l)
        },
        |_, _| {},
    ))
}

fn show(robot: &Robot, cache: &PathCache, objective: Objective, what: &str) -> Result<()> {
    if let Ok(TrajectoryName::Gait { .. }) = TrajectoryName::parse(what) {
        let loaded = traj::load(what, robot, cache, objective)?;
        let Trajectory::Gait(g) = loaded.trajectory else {
            unreachable!("a gait name loads a gait")
        };
        files::outln!(
            "{}: {} steps, step {:.1} mm (free foot travels {:.1} mm), {:.2} m in {:.1} s",
            what,
            g.steps,
            g.step_length,
            g.free_foot_travel,
            g.distance() / 1000.0,
            g.duration()
        )?;
        files::outln!(
            "{:>4} {:>9} {:>9} {:>9}  magnets  dwell s",
            "#",
            "θ1 °",
            "θ2 °",
            "θ3 °"
        )?;
        for (i, k) in g.keyframes.iter().enumerate() {
            let m = |on: bool| if on { "on " } else { "off" };
            files::outln!(
                "{:>4} {:>9.2} {:>9.2} {:>9.2}  {} {}  {:.2}",
                i,
                k.theta[0].to_degrees(),
                k.theta[1].to_degrees(),
                k.theta[2].to_degrees(),
                m(k.magnets[0]),
                m(k.magnets[1]),
                k.dwell
            )?;
        }
        return Ok(());
    }
    let path = path_of(robot, cache, objective, what)?;
    files::outln!("{}", PathSummary::of(&path, robot.theta_nom))?;
    if let Ok(TrajectoryName::Rolling { rate_dps, .. }) = TrajectoryName::parse(what) {
        let max_rate = path
            .samples
            .windows(2)
            .flat_map(|w| {
                (0..3).map(move |j| (w[1].theta[j] - w[0].theta[j]).abs() / (w[1].phi - w[0].phi))
            })
            .fold(0.0, f64::max)
            * rate_dps;
        files::outln!(
            "  played at {rate_dps} °/s: {:.1} s per revolution, fastest joint {:.1} °/s (robot limit {:.0} °/s)",
            360.0 / rate_dps,
            max_rate,
            robot.joint_max_speed.to_degrees()
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_well_formed() {
        cmdline::assert_command::<Cli>();
    }

    #[test]
    fn log_format_is_text_by_default_json_on_request_and_nothing_else() {
        let cli = cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "list"]).unwrap();
        assert_eq!(cli.log_format, LogFormat::Text);
        let cli =
            cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "list", "--log-format", "json"])
                .unwrap();
        assert_eq!(cli.log_format, LogFormat::Json);
        let e = cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "--log-format", "xml", "list"])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("xml") && e.contains("--log-format"), "{e}");
    }

    #[test]
    fn lengths_come_from_numbers_or_rolling_names_and_bad_ones_are_named() {
        assert_eq!(length_of("8").unwrap(), 8.0);
        assert_eq!(length_of("6mm").unwrap(), 6.0);
        assert_eq!(length_of("4mm_20dps").unwrap(), 4.0);
        let e = length_of("flip").unwrap_err().to_string();
        assert!(e.contains("\"flip\""), "{e}");
        let e = length_of("0").unwrap_err().to_string();
        assert!(e.contains("L_max 0 mm is outside"), "{e}");
    }

    #[test]
    fn plot_replay_needs_a_csv_and_takes_out_and_title() {
        assert!(cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "plot-replay"]).is_err());
        let cli = cmdline::try_parse_from::<Cli, _, _>([
            "rdb-traj",
            "plot-replay",
            "r.csv",
            "--out",
            "r.png",
            "--title",
            "kp 0.2",
        ])
        .unwrap();
        let Command::PlotReplay { csv, out, title } = cli.command else {
            panic!("not plot-replay")
        };
        assert_eq!(csv, PathBuf::from("r.csv"));
        assert_eq!(out, Some(PathBuf::from("r.png")));
        assert_eq!(title.as_deref(), Some("kp 0.2"));
    }

    #[test]
    fn plot_experiments_takes_a_directory_and_defaults_to_out_experiments() {
        let cli =
            cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "plot-experiments", "grid"]).unwrap();
        let Command::PlotExperiments { dir } = cli.command else {
            panic!("not plot-experiments")
        };
        assert_eq!(dir, PathBuf::from("grid"));
        let cli = cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "plot-experiments"]).unwrap();
        let Command::PlotExperiments { dir } = cli.command else {
            panic!("not plot-experiments")
        };
        assert_eq!(dir, PathBuf::from("out/experiments"));
    }

    #[test]
    fn plot_needs_something_to_plot() {
        assert!(cmdline::try_parse_from::<Cli, _, _>(["rdb-traj", "plot"]).is_err());
    }
}
