//! The joint-path file: CSV with a `#` metadata header, read as it is by pandas
//! (`pd.read_csv(f, comment="#")`) and MATLAB (`readtable(f, "CommentStyle", "#")`).
//! Angles in degrees, lengths in mm. See docs/trajectory-format.md.
//!
//! The table is written and read by the csv crate ([`csv_text`],
//! [`csv_records`]), which the other CSV files of rdb (the experiment's
//! tables, the replay's what-if series, rdb-traj's plot inputs) go through
//! as well: in memory, so this crate still does no I/O.

use crate::pathgen::{Active, Generator, JointPath, Objective, PathSample, PathSpec};
use thiserror::Error;

/// First line of every path file; the number is the format version.
pub const MAGIC: &str = "# rdbd joint path v1";
/// The column header, in order.
pub const COLUMNS: &str = "phi_deg,theta1_deg,theta2_deg,theta3_deg,L_mm,psi_deg,psi_residual_deg,feasible,at_l_max,joint_bound,foot_active,pinned,delta1_deg,delta2_deg,delta3_deg,foot_margin_mm";

#[derive(Debug, Error, PartialEq)]
pub enum FormatError {
    #[error("line 1: not an rdbd joint path (expected {MAGIC:?})")]
    Magic,
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("header: missing `# {0} = ...`")]
    MissingKey(&'static str),
    #[error("expected {expected} samples for step {step_deg}°, found {found}")]
    SampleCount {
        expected: usize,
        found: usize,
        step_deg: f64,
    },
}

/// Writes `path` with its metadata. `robot_toml` and `generator` go into the
/// header so that a file says what made it.
pub fn to_csv(path: &JointPath, robot_name: &str, robot_hash: u64, generator: &str) -> String {
    let mut s = String::with_capacity(path.samples.len() * 160 + 512);
    s += MAGIC;
    s += "\n";
    s += &format!("# l_max_mm = {}\n", path.spec.l_max);
    s += &format!("# step_deg = {}\n", path.spec.step_deg);
    s += &format!("# objective = {}\n", path.spec.objective.name());
    s += &format!("# path_generator = {}\n", path.spec.generator.name());
    s += &format!("# robot = {robot_name:?}\n");
    s += &format!("# robot_hash = {robot_hash:016x}\n");
    s += &format!("# generator = {generator}\n");
    s += &format!("# evaluations = {}\n", path.evaluations);
    let d = |v: f64| v.to_degrees();
    let header = COLUMNS.split(',').map(String::from).collect::<Vec<_>>();
    let rows = path.samples.iter().map(|p| {
        let a = p.active;
        let flag = |on: bool| u8::from(on).to_string();
        vec![
            format!("{:.4}", d(p.phi)),
            format!("{:.9}", d(p.theta[0])),
            format!("{:.9}", d(p.theta[1])),
            format!("{:.9}", d(p.theta[2])),
            format!("{:.9}", p.length),
            format!("{:.9}", d(p.psi)),
            format!("{:.3e}", d(p.psi_residual)),
            flag(p.feasible()),
            flag(a.has(Active::AT_L_MAX)),
            (0..3)
                .fold(0u8, |m, j| {
                    m | (u8::from(a.has(Active::JOINT_BOUND[j])) << j)
                })
                .to_string(),
            flag(a.has(Active::FOOT)),
            flag(a.has(Active::PINNED)),
            format!("{:.9}", d(p.delta[0])),
            format!("{:.9}", d(p.delta[1])),
            format!("{:.9}", d(p.delta[2])),
            format!("{:.6}", p.foot_margin),
        ]
    });
    s += &csv_text(std::iter::once(header).chain(rows));
    s
}

/// Records as CSV text, through the csv crate (which quotes a field only
/// when it must). Every record has the first's length: another length is
/// a bug of the writer's, not a property of the data.
pub fn csv_text<R>(records: impl IntoIterator<Item = R>) -> String
where
    R: IntoIterator,
    R::Item: AsRef<[u8]>,
{
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in records {
        w.write_record(r)
            .expect("every record has the header's length");
    }
    let bytes = w.into_inner().expect("writing into memory");
    String::from_utf8(bytes).expect("the fields are UTF-8")
}

/// The records of a CSV text through the csv crate (quoted fields, CRLF),
/// each with the line it starts on (from 1) and its fields trimmed, of any
/// length. Empty lines and lines of blanks are skipped, and with `comment`
/// the lines starting with it.
pub fn csv_records(text: &str, comment: Option<u8>) -> Vec<(usize, Vec<String>)> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(comment)
        .from_reader(text.as_bytes());
    // The line a record starts on, counted from its byte offset: the
    // reader's own count, and its offset, stop before the lines it skips.
    let bytes = text.as_bytes();
    let (mut line, mut counted) = (1, 0);
    let mut out = Vec::new();
    for record in reader.records() {
        // In-memory UTF-8 with rows of any length: the reader has no I/O,
        // encoding or length error to report.
        let record = record.expect("CSV read from a str");
        let mut start = record.position().map_or(counted, |p| p.byte() as usize);
        loop {
            match bytes.get(start) {
                Some(b'\r' | b'\n') => start += 1,
                Some(c) if Some(*c) == comment => {
                    start += bytes[start..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .map_or(bytes.len() - start, |n| n + 1);
                }
                _ => break,
            }
        }
        line += bytes[counted..start]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        counted = start;
        // A line of blanks reads as one empty field: blank, as an empty line.
        if record.len() == 1 && record[0].is_empty() {
            continue;
        }
        out.push((line, record.iter().map(str::to_string).collect()));
    }
    out
}

/// Metadata read back from a path file.
#[derive(Debug, Clone, PartialEq)]
pub struct PathFileHeader {
    pub robot_name: String,
    pub robot_hash: u64,
    pub generator: String,
}

/// Parses a path file written by [`to_csv`] (or by hand, in the same format).
pub fn from_csv(text: &str) -> Result<(JointPath, PathFileHeader), FormatError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    match lines.next() {
        Some((_, l)) if l.trim_end() == MAGIC => {}
        _ => return Err(FormatError::Magic),
    }
    let mut l_max = None;
    let mut step = None;
    let mut objective = None;
    // Files written before the key existed were made by the warm-start solver.
    let mut path_generator = Generator::WarmStart;
    let mut robot_name = String::new();
    let mut robot_hash = 0;
    let mut generator = String::new();
    let mut evaluations = 0;
    for (n, line) in lines {
        let bad = |message: String| FormatError::Line { line: n, message };
        let Some(meta) = line.strip_prefix('#') else {
            continue;
        };
        let Some((k, v)) = meta.split_once('=') else {
            continue;
        };
        let (k, v) = (k.trim(), v.trim());
        let num = |v: &str| v.parse::<f64>().map_err(|e| bad(format!("{k}: {e}")));
        match k {
            "l_max_mm" => l_max = Some(num(v)?),
            "step_deg" => step = Some(num(v)?),
            "objective" => {
                objective = Some(
                    Objective::from_name(v)
                        .ok_or_else(|| bad(format!("unknown objective {v:?}")))?,
                )
            }
            "path_generator" => {
                path_generator = Generator::from_name(v)
                    .ok_or_else(|| bad(format!("unknown path_generator {v:?}")))?
            }
            "robot" => robot_name = v.trim_matches('"').to_string(),
            "robot_hash" => {
                robot_hash =
                    u64::from_str_radix(v, 16).map_err(|e| bad(format!("robot_hash: {e}")))?
            }
            "generator" => generator = v.to_string(),
            "evaluations" => {
                evaluations = v.parse().map_err(|e| bad(format!("evaluations: {e}")))?
            }
            _ => {}
        }
    }
    // The table: the column header, then one record per sample.
    let mut records = csv_records(text, Some(b'#')).into_iter();
    if let Some((n, header)) = records.next() {
        if !header.iter().eq(COLUMNS.split(',')) {
            return Err(FormatError::Line {
                line: n,
                message: format!("expected the column header {COLUMNS:?}"),
            });
        }
    }
    let mut samples = Vec::new();
    for (n, fields) in records {
        let bad = |message: String| FormatError::Line { line: n, message };
        if fields.len() != 16 {
            return Err(bad(format!(
                "expected 16 comma-separated fields, found {}",
                fields.len()
            )));
        }
        let f = |i: usize| -> Result<f64, FormatError> {
            let v: f64 = fields[i]
                .parse()
                .map_err(|_| bad(format!("field {} ({:?}) is not a number", i + 1, fields[i])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("field {} is not finite", i + 1)))
            }
        };
        let flag = |i: usize| -> Result<bool, FormatError> {
            match fields[i].as_str() {
                "0" => Ok(false),
                "1" => Ok(true),
                other => Err(bad(format!(
                    "field {} must be 0 or 1, found {other:?}",
                    i + 1
                ))),
            }
        };
        let r = f64::to_radians;
        let mut active = 0u8;
        if flag(8)? {
            active |= Active::AT_L_MAX;
        }
        let bounds = f(9)? as u8;
        for j in 0..3 {
            if bounds & (1 << j) != 0 {
                active |= Active::JOINT_BOUND[j];
            }
        }
        if flag(10)? {
            active |= Active::FOOT;
        }
        if flag(11)? {
            active |= Active::PINNED;
        }
        let feasible = flag(7)?;
        let residual = r(f(6)?);
        if !feasible && residual.abs() >= crate::pathgen::PSI_TOLERANCE {
            active |= Active::PSI_UNREACHED;
        }
        samples.push(PathSample {
            phi: r(f(0)?),
            theta: [r(f(1)?), r(f(2)?), r(f(3)?)],
            delta: [r(f(12)?), r(f(13)?), r(f(14)?)],
            length: f(4)?,
            psi: r(f(5)?),
            psi_residual: residual,
            foot_margin: f(15)?,
            active: Active(active),
        });
    }
    let spec = PathSpec {
        l_max: l_max.ok_or(FormatError::MissingKey("l_max_mm"))?,
        step_deg: step.ok_or(FormatError::MissingKey("step_deg"))?,
        objective: objective.ok_or(FormatError::MissingKey("objective"))?,
        generator: path_generator,
    };
    if !(spec.step_deg > 0.0 && spec.step_deg <= 10.0) {
        return Err(FormatError::Line {
            line: 3,
            message: format!("step_deg {} outside (0, 10]", spec.step_deg),
        });
    }
    if samples.len() != spec.sample_count() {
        return Err(FormatError::SampleCount {
            expected: spec.sample_count(),
            found: samples.len(),
            step_deg: spec.step_deg,
        });
    }
    Ok((
        JointPath {
            spec,
            samples,
            evaluations,
        },
        PathFileHeader {
            robot_name,
            robot_hash,
            generator,
        },
    ))
}

/// FNV-1a, 64 bit: a stable hash of a robot description for cache keys and
/// file headers (std's hasher is not stable across releases).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{generate, Robot};

    fn small_path() -> JointPath {
        let robot = Robot::default_rdb();
        generate(
            &robot,
            &PathSpec {
                l_max: 4.0,
                step_deg: 2.0,
                objective: Objective::MinArticulation,
                generator: Generator::CURRENT,
            },
            |_, _| {},
        )
    }

    #[test]
    fn round_trips() {
        let path = small_path();
        let text = to_csv(&path, "rdb", 0xabcdef, "test");
        let (back, header) = from_csv(&text).unwrap();
        assert_eq!(header.robot_hash, 0xabcdef);
        assert_eq!(header.robot_name, "rdb");
        assert_eq!(back.spec, path.spec);
        assert_eq!(back.samples.len(), path.samples.len());
        for (a, b) in path.samples.iter().zip(&back.samples) {
            for j in 0..3 {
                assert!((a.theta[j] - b.theta[j]).abs() < 1e-9);
            }
            assert_eq!(
                a.active.0 & !Active::PSI_UNREACHED,
                b.active.0 & !Active::PSI_UNREACHED
            );
            assert_eq!(a.feasible(), b.feasible());
        }
    }

    #[test]
    fn bad_files_name_the_line() {
        let text = to_csv(&small_path(), "rdb", 1, "test");
        assert_eq!(from_csv("hello"), Err(FormatError::Magic));
        let broken = text.replacen(",0,", ",x,", 1);
        let e = from_csv(&broken).unwrap_err().to_string();
        assert!(e.starts_with("line 11:"), "{e}");
        let truncated: String = text.lines().take(50).map(|l| format!("{l}\n")).collect();
        assert!(matches!(
            from_csv(&truncated),
            Err(FormatError::SampleCount { .. })
        ));
        let no_lmax = text.replace("# l_max_mm = 4\n", "");
        assert_eq!(from_csv(&no_lmax), Err(FormatError::MissingKey("l_max_mm")));
        let unknown = text.replace(
            "path_generator = two-starts-lead",
            "path_generator = simplex",
        );
        let e = from_csv(&unknown).unwrap_err().to_string();
        assert!(e.contains("unknown path_generator \"simplex\""), "{e}");
    }

    /// A file from before the generator was written says nothing of it: the
    /// warm-start solver made it, so a cache lookup for today's never takes it.
    #[test]
    fn a_path_file_without_its_generator_was_made_by_the_warm_start_solver() {
        let text = to_csv(&small_path(), "rdb", 1, "test");
        assert!(
            text.contains("# path_generator = two-starts-lead\n"),
            "{text}"
        );
        let old = text.replace("# path_generator = two-starts-lead\n", "");
        let (back, _) = from_csv(&old).unwrap();
        assert_eq!(back.spec.generator, Generator::WarmStart);
        assert_eq!(
            from_csv(&text).unwrap().0.spec.generator,
            Generator::TwoStartsLead
        );
    }

    /// A path file saved again by a spreadsheet (every field quoted, CRLF,
    /// a blank line) reads as the file it was.
    #[test]
    fn a_path_file_saved_again_with_quotes_reads_the_same() {
        let text = to_csv(&small_path(), "rdb", 1, "test");
        let quoted: String = text
            .lines()
            .map(|l| match l.starts_with('#') {
                true => format!("{l}\r\n"),
                false => {
                    let fields: Vec<String> = l.split(',').map(|f| format!("\"{f}\"")).collect();
                    fields.join(",") + "\r\n\r\n"
                }
            })
            .collect();
        assert_eq!(from_csv(&quoted), from_csv(&text));
        // Line numbers still count every line: the first sample is on
        // line 12 (the magic line, 8 keys, the header, a blank line).
        let broken = quoted.replacen(",\"0\",", ",\"x\",", 1);
        let e = from_csv(&broken).unwrap_err().to_string();
        assert!(e.starts_with("line 12:"), "{e}");
    }

    #[test]
    fn fnv_is_the_reference() {
        // FNV-1a 64 test vectors.
        assert_eq!(fnv1a(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
    }
}
