//! `plot-replay`: the recorded-vs-what-if CSV that `rdbd --replay RUN.mcap
//! --kp …` writes, parsed and drawn as one PNG (duty and θ_ref per joint).

use crate::csv_table::{self, TableError};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::fmt;
use std::path::Path;

/// The columns the CSV must have (others are ignored, order is free).
pub const COLUMNS: [&str; 14] = [
    "cycle",
    "t_s",
    "duty_rec_0",
    "duty_rec_1",
    "duty_rec_2",
    "duty_rep_0",
    "duty_rep_1",
    "duty_rep_2",
    "theta_ref_rec_0",
    "theta_ref_rec_1",
    "theta_ref_rec_2",
    "theta_ref_rep_0",
    "theta_ref_rep_1",
    "theta_ref_rep_2",
];

/// The PNG's width and height in pixels.
pub const SIZE: (u32, u32) = (1500, 1100);

/// One control cycle of the recording and of its what-if replay.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub cycle: u64,
    pub t_s: f64,
    /// Duty per joint, -1..1.
    pub duty_rec: [f64; 3],
    pub duty_rep: [f64; 3],
    /// Reference angle per joint, degrees.
    pub theta_ref_rec_deg: [f64; 3],
    pub theta_ref_rep_deg: [f64; 3],
}

impl Row {
    /// Whether any duty or θ_ref of the replay differs from the recording.
    /// The CSV holds each f64 in its shortest round-trip form, so equality
    /// after parsing is equality of what rdbd computed; NaN equals NaN here.
    pub fn differs(&self) -> bool {
        let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
        (0..3).any(|j| {
            !same(self.duty_rec[j], self.duty_rep[j])
                || !same(self.theta_ref_rec_deg[j], self.theta_ref_rep_deg[j])
        })
    }
}

/// The first row whose duty or θ_ref differs.
pub fn first_difference(rows: &[Row]) -> Option<&Row> {
    rows.iter().find(|r| r.differs())
}

/// Why a CSV is not a what-if series. Line numbers count from 1, the header
/// being line 1.
#[derive(Debug, Clone, PartialEq)]
pub enum ParseError {
    /// Nothing but whitespace, not even a header.
    Empty,
    /// A header and no row after it.
    NoRows,
    /// The header lacks this column.
    MissingColumn(&'static str),
    /// A row with another number of fields than the header.
    FieldCount {
        line: usize,
        found: usize,
        expected: usize,
    },
    /// A field that does not parse (`cycle` as an unsigned integer, the others as numbers).
    NotANumber {
        line: usize,
        column: &'static str,
        text: String,
    },
    /// `t_s` is NaN or infinite: it is the x axis.
    TimeNotFinite { line: usize, text: String },
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseError::Empty => write!(
                f,
                "empty file: expected the header `{}` and one row per cycle",
                COLUMNS.join(",")
            ),
            ParseError::NoRows => write!(f, "no data: a header but no row of cycles after it"),
            ParseError::MissingColumn(c) => {
                write!(f, "missing column `{c}` in the header (line 1)")
            }
            ParseError::FieldCount {
                line,
                found,
                expected,
            } => write!(
                f,
                "line {line} has {found} fields, the header has {expected}"
            ),
            ParseError::NotANumber { line, column, text } => {
                write!(
                    f,
                    "not a number at line {line}, column `{column}`: {text:?}"
                )
            }
            ParseError::TimeNotFinite { line, text } => {
                write!(
                    f,
                    "line {line}, column `t_s`: time must be finite, not {text:?}"
                )
            }
        }
    }
}

impl std::error::Error for ParseError {}

impl From<TableError> for ParseError {
    fn from(e: TableError) -> ParseError {
        match e {
            TableError::Empty => ParseError::Empty,
            TableError::FieldCount {
                line,
                found,
                expected,
            } => ParseError::FieldCount {
                line,
                found,
                expected,
            },
        }
    }
}

/// Parses the CSV text (comma-separated numbers under a header, read by the
/// csv crate: quoted fields and CRLF accepted, blank lines skipped).
pub fn parse(text: &str) -> Result<Vec<Row>, ParseError> {
    let table = csv_table::read(text)?;
    let mut index = [0usize; COLUMNS.len()];
    for (slot, &column) in index.iter_mut().zip(&COLUMNS) {
        *slot = table
            .names
            .iter()
            .position(|n| n == column)
            .ok_or(ParseError::MissingColumn(column))?;
    }
    table.check_lengths()?;
    let mut rows = Vec::new();
    for (line, fields) in &table.rows {
        let line = *line;
        let field = |k: usize| fields[index[k]].as_str();
        let number = |k: usize| {
            field(k).parse::<f64>().map_err(|_| ParseError::NotANumber {
                line,
                column: COLUMNS[k],
                text: field(k).to_string(),
            })
        };
        let three = |first: usize| -> Result<[f64; 3], ParseError> {
            Ok([number(first)?, number(first + 1)?, number(first + 2)?])
        };
        let cycle = field(0)
            .parse::<u64>()
            .map_err(|_| ParseError::NotANumber {
                line,
                column: COLUMNS[0],
                text: field(0).to_string(),
            })?;
        let t_s = number(1)?;
        if !t_s.is_finite() {
            return Err(ParseError::TimeNotFinite {
                line,
                text: field(1).to_string(),
            });
        }
        rows.push(Row {
            cycle,
            t_s,
            duty_rec: three(2)?,
            duty_rep: three(5)?,
            theta_ref_rec_deg: three(8)?,
            theta_ref_rep_deg: three(11)?,
        });
    }
    if rows.is_empty() {
        return Err(ParseError::NoRows);
    }
    Ok(rows)
}

const RECORDED: RGBColor = RGBColor(0, 90, 200);
const REPLAYED: RGBColor = RGBColor(230, 110, 0);
const MARKER: RGBColor = RGBColor(200, 0, 0);

/// Draws `rows` into `file` (PNG, [`SIZE`]): per joint a row of two charts,
/// duty in % on the left and θ_ref in degrees on the right, recorded solid
/// and replayed dashed, the first difference marked by a vertical line.
pub fn draw(rows: &[Row], title: &str, file: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let first = first_difference(rows);
    let (note, charts) = root.split_vertically(58);
    let summary = match first {
        Some(r) => format!(
            "First difference in duty or θ_ref: cycle {} at t = {:.3} s (red line). {} cycles.",
            r.cycle,
            r.t_s,
            rows.len()
        ),
        None => format!(
            "No difference: duty and θ_ref of the replay equal the recording in all {} cycles.",
            rows.len()
        ),
    };
    note.draw(&Text::new(
        summary,
        (note.dim_in_pixel().0 as i32 / 2, 4),
        ("sans-serif", 18)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Top)),
    ))?;
    legend(&note, 32, first.is_some())?;
    let (t0, t1) = rows.iter().fold((f64::MAX, f64::MIN), |(a, b), r| {
        (a.min(r.t_s), b.max(r.t_s))
    });
    let t_range = if t1 > t0 { t0..t1 } else { t0 - 0.5..t1 + 0.5 };
    let marker = first.map(|r| (r.t_s, r.cycle));
    for (j, pair) in charts.split_evenly((3, 2)).chunks(2).enumerate() {
        let duty = Panel {
            caption: format!("Joint {} duty", j + 1),
            y_desc: "duty (%)",
            recorded: rows
                .iter()
                .map(|r| (r.t_s, r.duty_rec[j] * 100.0))
                .collect(),
            replayed: rows
                .iter()
                .map(|r| (r.t_s, r.duty_rep[j] * 100.0))
                .collect(),
        };
        duty.draw(&pair[0], t_range.clone(), marker)?;
        let theta = Panel {
            caption: format!("Joint {} θ_ref", j + 1),
            y_desc: "θ_ref (°)",
            recorded: rows
                .iter()
                .map(|r| (r.t_s, r.theta_ref_rec_deg[j]))
                .collect(),
            replayed: rows
                .iter()
                .map(|r| (r.t_s, r.theta_ref_rep_deg[j]))
                .collect(),
        };
        theta.draw(&pair[1], t_range.clone(), marker)?;
    }
    root.present()?;
    Ok(())
}

/// One chart: a signal recorded and replayed against time.
struct Panel {
    caption: String,
    y_desc: &'static str,
    recorded: Vec<(f64, f64)>,
    replayed: Vec<(f64, f64)>,
}

impl Panel {
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, plotters::coord::Shift>,
        t_range: std::ops::Range<f64>,
        marker: Option<(f64, u64)>,
    ) -> Result<(), Box<dyn std::error::Error>>
    where
        DB::ErrorType: 'static,
    {
        let (lo, hi) = self
            .recorded
            .iter()
            .chain(&self.replayed)
            .map(|p| p.1)
            .filter(|v| v.is_finite())
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if hi > lo {
            let pad = 0.08 * (hi - lo);
            (lo - pad, hi + pad)
        } else if hi == lo {
            (lo - 1.0, hi + 1.0)
        } else {
            (-1.0, 1.0) // nothing finite to plot
        };
        let mut chart = ChartBuilder::on(area)
            .caption(&self.caption, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(60)
            .build_cartesian_2d(t_range, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(self.y_desc)
            .draw()?;
        chart.draw_series(
            finite_runs(&self.recorded)
                .into_iter()
                .map(|run| PathElement::new(run, RECORDED.stroke_width(2))),
        )?;
        chart.draw_series(
            finite_runs(&self.replayed)
                .into_iter()
                .map(|run| DashedPathElement::new(run, 7, 4, REPLAYED.stroke_width(2))),
        )?;
        if let Some((t, cycle)) = marker {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(t, lo), (t, hi)],
                MARKER.stroke_width(1),
            )))?;
            // Label on the side of the line with more room.
            let range = chart.x_range();
            let right_half = t > range.start + 0.6 * (range.end - range.start);
            let h = if right_half { HPos::Right } else { HPos::Left };
            chart.draw_series(std::iter::once(Text::new(
                format!(" cycle {cycle} "),
                (t, hi),
                ("sans-serif", 14)
                    .into_font()
                    .color(&MARKER)
                    .pos(Pos::new(h, VPos::Top)),
            )))?;
        }
        Ok(())
    }
}

/// One legend for all six charts, centred in `area` at height `y`: a legend
/// per chart would cover the lines it explains.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    y: i32,
    with_marker: bool,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    const LINE: i32 = 36;
    const GAP: i32 = 30;
    let font = ("sans-serif", 16).into_font().color(&BLACK);
    let mut entries = vec!["recorded", "replayed (what-if)"];
    if with_marker {
        entries.push("first difference");
    }
    let mut widths = Vec::new();
    for e in &entries {
        widths.push(area.estimate_text_size(e, &font)?.0 as i32);
    }
    let total: i32 = widths.iter().map(|w| LINE + 8 + w + GAP).sum::<i32>() - GAP;
    let mut x = (area.dim_in_pixel().0 as i32 - total) / 2;
    let mid = y + 9;
    for (k, (e, w)) in entries.iter().zip(widths).enumerate() {
        let ends = vec![(x, mid), (x + LINE, mid)];
        match k {
            0 => area.draw(&PathElement::new(ends, RECORDED.stroke_width(2)))?,
            1 => area.draw(&DashedPathElement::new(
                ends,
                7,
                4,
                REPLAYED.stroke_width(2),
            ))?,
            _ => area.draw(&PathElement::new(
                vec![(x + LINE / 2, y), (x + LINE / 2, y + 18)],
                MARKER.stroke_width(1),
            ))?,
        }
        area.draw(&Text::new(*e, (x + LINE + 8, y), font.clone()))?;
        x += LINE + 8 + w + GAP;
    }
    Ok(())
}

/// The points split where a value is NaN or infinite, so the line breaks there.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|p| !p.1.is_finite())
        .filter(|run| !run.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "cycle,t_s,duty_rec_0,duty_rec_1,duty_rec_2,duty_rep_0,duty_rep_1,duty_rep_2,theta_ref_rec_0,theta_ref_rec_1,theta_ref_rec_2,theta_ref_rep_0,theta_ref_rep_1,theta_ref_rep_2";

    #[test]
    fn rows_parse_by_column_name_and_the_first_difference_is_found() {
        let text = format!(
            "{HEADER}\n\
             0,0.001,0.1,0.2,0.3,0.1,0.2,0.3,1,2,3,1,2,3\r\n\
             \n\
             1,0.002,0.1,0.2,0.3,0.1,0.2,0.3,1,2,3,1,2,3.5\n\
             2,0.003,-0.5,0.2,0.3,0.1,0.2,0.3,1,2,3,1,2,3\n"
        );
        let rows = parse(&text).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            rows[1],
            Row {
                cycle: 1,
                t_s: 0.002,
                duty_rec: [0.1, 0.2, 0.3],
                duty_rep: [0.1, 0.2, 0.3],
                theta_ref_rec_deg: [1.0, 2.0, 3.0],
                theta_ref_rep_deg: [1.0, 2.0, 3.5],
            }
        );
        assert_eq!(rows[2].duty_rec[0], -0.5);
        // θ_ref alone differs at cycle 1.
        assert_eq!(first_difference(&rows).map(|r| r.cycle), Some(1));
        assert_eq!(first_difference(&rows[..1]), None);
    }

    #[test]
    fn a_series_saved_again_by_a_spreadsheet_with_every_field_quoted_reads_the_same() {
        let plain = format!(
            "{HEADER}\n0,0.001,0.1,0.2,0.3,0.1,0.2,0.3,1,2,3,1,2,3\n1,0.002,0.1,0.2,0.3,0.1,0.2,0.3,1,2,3,1,2,3.5\n"
        );
        let quoted: String = plain
            .lines()
            .map(|l| {
                let fields: Vec<String> = l.split(',').map(|f| format!("\"{f}\"")).collect();
                fields.join(",") + "\r\n"
            })
            .collect();
        assert_eq!(parse(&quoted), parse(&plain));
        assert_eq!(parse(&quoted).unwrap().len(), 2);
    }

    #[test]
    fn columns_may_come_in_any_order_with_extras() {
        let mut names: Vec<&str> = COLUMNS.iter().rev().copied().collect();
        names.push("extra");
        let values: Vec<String> = (0..COLUMNS.len())
            .rev()
            .map(|k| k.to_string())
            .chain(["x".to_string()])
            .collect();
        let rows = parse(&format!("{}\n{}\n", names.join(","), values.join(","))).unwrap();
        assert_eq!(rows[0].cycle, 0);
        assert_eq!(rows[0].t_s, 1.0);
        assert_eq!(rows[0].duty_rep, [5.0, 6.0, 7.0]);
        assert_eq!(rows[0].theta_ref_rep_deg, [11.0, 12.0, 13.0]);
    }

    #[test]
    fn nan_equals_nan_but_not_a_number() {
        let mut r = Row {
            cycle: 0,
            t_s: 0.0,
            duty_rec: [f64::NAN, 0.0, 0.0],
            duty_rep: [f64::NAN, 0.0, 0.0],
            theta_ref_rec_deg: [0.0; 3],
            theta_ref_rep_deg: [0.0; 3],
        };
        assert!(!r.differs());
        r.duty_rep[0] = 0.0;
        assert!(r.differs());
    }

    #[test]
    fn bad_input_is_refused_with_what_and_where() {
        assert_eq!(parse(""), Err(ParseError::Empty));
        assert_eq!(parse(" \n\n"), Err(ParseError::Empty));
        assert!(ParseError::Empty.to_string().contains("empty file"));
        assert_eq!(parse(&format!("{HEADER}\n")), Err(ParseError::NoRows));

        let without = HEADER.replace(",duty_rep_1", "");
        let e = parse(&format!("{without}\n")).unwrap_err();
        assert_eq!(e, ParseError::MissingColumn("duty_rep_1"));
        assert!(e.to_string().contains("`duty_rep_1`"), "{e}");

        let good = "0,0.001,0,0,0,0,0,0,0,0,0,0,0,0";
        let e = parse(&format!(
            "{HEADER}\n{good}\n1,0.002,0,0,0,0,zero,0,0,0,0,0,0,0\n"
        ))
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "not a number at line 3, column `duty_rep_1`: \"zero\""
        );

        let e = parse(&format!("{HEADER}\n-1,0.001,0,0,0,0,0,0,0,0,0,0,0,0\n")).unwrap_err();
        assert!(
            matches!(
                e,
                ParseError::NotANumber {
                    line: 2,
                    column: "cycle",
                    ..
                }
            ),
            "{e}"
        );

        let e = parse(&format!("{HEADER}\n{good},7\n")).unwrap_err();
        assert_eq!(e.to_string(), "line 2 has 15 fields, the header has 14");

        let e = parse(&format!("{HEADER}\n0,NaN,0,0,0,0,0,0,0,0,0,0,0,0\n")).unwrap_err();
        assert_eq!(
            e,
            ParseError::TimeNotFinite {
                line: 2,
                text: "NaN".into()
            }
        );
    }

    #[test]
    fn lines_break_at_values_that_are_not_finite() {
        let p = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (4.0, f64::INFINITY),
        ];
        assert_eq!(
            finite_runs(&p),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]
        );
    }

    #[test]
    fn drawing_into_a_missing_directory_is_an_error() {
        let rows = parse(&format!("{HEADER}\n0,0.001,0,0,0,0,0,0,0,0,0,0,0,0\n")).unwrap();
        assert!(draw(&rows, "t", Path::new("/nonexistent-rdb-traj-dir/r.png")).is_err());
    }
}
