//! `plot-experiments DIR`: the plots of a grid that `rdbd experiment` wrote
//! into DIR (rdbd writes the series, this draws them; rdbd links no
//! plotting):
//!
//! - `fig4_paths.png`: the joint paths the runs played (`paths/*.csv`), as Fig. 4;
//! - `fig6_rolling_angle.png`: the true rolling angle against time, one panel
//!   per Max. CG Offset Length, every run of a cell overlaid in its rate's
//!   colour, the reference dashed (`rolling_angle.csv`), as Fig. 6;
//! - `table5_energy.png`: energy per metre by locomotion mode, motors and
//!   magnets stacked, this grid beside the paper (`table5.csv`).

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The files drawn into DIR. rdbd's `experiment::files::PLOTS` names the
/// same (it clears them before a new grid); rdbd's experiment test holds the
/// two together.
pub const FIG4_PNG: &str = "fig4_paths.png";
pub const FIG6_PNG: &str = "fig6_rolling_angle.png";
pub const ENERGY_PNG: &str = "table5_energy.png";

/// Table 3's success criterion, degrees: drawn as a line on Fig. 6.
const SUCCESS_DEG: f64 = 330.0;

/// One traced instant of one run (a row of rolling_angle.csv).
#[derive(Debug, Clone, PartialEq)]
pub struct AnglePoint {
    pub l_max_mm: f64,
    pub rate_dps: f64,
    pub run: u32,
    pub t_s: f64,
    pub phi_deg: f64,
    pub phi_ref_deg: Option<f64>,
}

/// The columns of rolling_angle.csv, in any order.
const ANGLE_COLUMNS: [&str; 6] = [
    "l_max_mm",
    "rate_dps",
    "run",
    "t_s",
    "phi_deg",
    "phi_ref_deg",
];

/// A CSV file's rows, each with its line number (from 1, the header's 1).
type Rows = Vec<(usize, Vec<String>)>;

/// A CSV's header and rows, blank lines skipped; errors name the line.
fn csv_rows(text: &str) -> Result<(Vec<String>, Rows), String> {
    let table = crate::csv_table::read(text).map_err(|e| e.to_string())?;
    table.check_lengths().map_err(|e| e.to_string())?;
    Ok((table.names, table.rows))
}

fn column(names: &[String], name: &str) -> Result<usize, String> {
    names
        .iter()
        .position(|n| n == name)
        .ok_or(format!("missing column `{name}` in the header (line 1)"))
}

fn number(text: &str, line: usize, column: &str) -> Result<f64, String> {
    text.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or(format!(
            "line {line}, column `{column}`: not a finite number: {text:?}"
        ))
}

/// Parses rolling_angle.csv (a header alone is no error: no rolling run).
pub fn parse_angles(text: &str) -> Result<Vec<AnglePoint>, String> {
    let (names, rows) = csv_rows(text)?;
    let mut at = [0usize; 6];
    for (slot, name) in at.iter_mut().zip(ANGLE_COLUMNS) {
        *slot = column(&names, name)?;
    }
    rows.iter()
        .map(|(line, f)| {
            let n = |k: usize| number(&f[at[k]], *line, ANGLE_COLUMNS[k]);
            let run = f[at[2]].parse::<u32>().map_err(|_| {
                format!(
                    "line {line}, column `run`: not a run number: {:?}",
                    f[at[2]]
                )
            })?;
            Ok(AnglePoint {
                l_max_mm: n(0)?,
                rate_dps: n(1)?,
                run,
                t_s: n(3)?,
                phi_deg: n(4)?,
                phi_ref_deg: if f[at[5]].is_empty() {
                    None
                } else {
                    Some(n(5)?)
                },
            })
        })
        .collect()
}

/// One mode of Table 5: this grid's values and the paper's.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// `flipping`, `efficient_rolling`, …
    pub id: String,
    /// The cell this grid picked for it (empty: none), and the paper's.
    pub cell: String,
    pub paper_cell: String,
    pub motors: Option<f64>,
    pub magnets: Option<f64>,
    pub paper_motors: Option<f64>,
    pub paper_magnets: Option<f64>,
}

impl Mode {
    /// "Flipping", "Efficient rolling": the id as a heading.
    pub fn title(&self) -> String {
        let words = self.id.replace('_', " ");
        let mut c = words.chars();
        c.next()
            .map(|f| f.to_uppercase().chain(c).collect())
            .unwrap_or_default()
    }
}

/// Parses table5.csv: a column per mode and one `<mode>_paper` beside it;
/// rows `cell`, `motors_j_per_m`, `magnets_j_per_m` (others ignored).
pub fn parse_table5(text: &str) -> Result<Vec<Mode>, String> {
    let (names, rows) = csv_rows(text)?;
    let row = |name: &str| {
        rows.iter()
            .find(|(_, f)| f.first().map(String::as_str) == Some(name))
            .ok_or(format!("no row `{name}`"))
    };
    let (_, cells) = row("cell")?;
    let (motor_line, motors) = row("motors_j_per_m")?;
    let (magnet_line, magnets) = row("magnets_j_per_m")?;
    let opt = |fields: &[String], i: usize, line: usize| -> Result<Option<f64>, String> {
        let t = &fields[i];
        if t.is_empty() {
            Ok(None)
        } else {
            number(t, line, &names[i]).map(Some)
        }
    };
    let mut modes = Vec::new();
    for (i, name) in names.iter().enumerate().skip(1) {
        if name.ends_with("_paper") {
            continue;
        }
        let p = column(&names, &format!("{name}_paper"))?;
        modes.push(Mode {
            id: name.clone(),
            cell: cells[i].clone(),
            paper_cell: cells[p].clone(),
            motors: opt(motors, i, *motor_line)?,
            magnets: opt(magnets, i, *magnet_line)?,
            paper_motors: opt(motors, p, *motor_line)?,
            paper_magnets: opt(magnets, p, *magnet_line)?,
        });
    }
    if modes.is_empty() {
        return Err("no mode column in the header (line 1)".into());
    }
    Ok(modes)
}

/// A colour per rate, in ascending order of rate.
const RATE_COLOURS: [RGBColor; 6] = [
    RGBColor(0, 90, 200),
    RGBColor(230, 110, 0),
    RGBColor(20, 150, 60),
    RGBColor(160, 40, 160),
    RGBColor(200, 0, 0),
    RGBColor(90, 90, 90),
];

type Draw = Result<(), Box<dyn std::error::Error>>;

/// Fig. 6: a panel per L_max (two columns), every run of every rate
/// overlaid, each rate's reference dashed, the 330° line dotted.
pub fn fig6(points: &[AnglePoint], file: &Path) -> Draw {
    // L_max → rate → run → points (keys as bits: exact, and ordered for
    // the positive values these are).
    let mut by: BTreeMap<u64, BTreeMap<u64, BTreeMap<u32, Vec<&AnglePoint>>>> = BTreeMap::new();
    for p in points {
        by.entry(p.l_max_mm.to_bits())
            .or_default()
            .entry(p.rate_dps.to_bits())
            .or_default()
            .entry(p.run)
            .or_default()
            .push(p);
    }
    let mut rates: Vec<u64> = by.values().flat_map(|r| r.keys().copied()).collect();
    rates.sort_unstable();
    rates.dedup();
    let colour = |rate: u64| {
        let i = rates.iter().position(|&r| r == rate).unwrap_or(0);
        RATE_COLOURS[i % RATE_COLOURS.len()]
    };
    let panels = by.len().max(1);
    let cols = panels.min(2);
    let rows = panels.div_ceil(cols);
    let root = BitMapBackend::new(file, (750 * cols as u32, 480 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, (l_bits, by_rate)) in areas.iter().zip(&by) {
        let l_max = f64::from_bits(*l_bits);
        let all = by_rate.values().flat_map(|runs| runs.values().flatten());
        let (t_hi, lo, hi) = all.fold((1.0f64, -10.0f64, 360.0f64), |(t, lo, hi), p| {
            let r = p.phi_ref_deg.unwrap_or(p.phi_deg);
            (
                t.max(p.t_s),
                lo.min(p.phi_deg).min(r),
                hi.max(p.phi_deg).max(r),
            )
        });
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("Rolling angle, Max. CG Offset Length {l_max} mm"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(34)
            .y_label_area_size(54)
            .build_cartesian_2d(0f64..t_hi, (lo - 10.0)..(hi + 20.0))?;
        chart
            .configure_mesh()
            .x_desc("time since playback started (s)")
            .y_desc("rolling angle φ − φ₀ (°)")
            .draw()?;
        chart.draw_series(std::iter::once(DashedPathElement::new(
            vec![(0.0, SUCCESS_DEG), (t_hi, SUCCESS_DEG)],
            2,
            6,
            BLACK.mix(0.5).stroke_width(1),
        )))?;
        for (&rate_bits, runs) in by_rate {
            let c = colour(rate_bits);
            let rate = f64::from_bits(rate_bits);
            for (i, pts) in runs.values().enumerate() {
                let line = chart.draw_series(std::iter::once(PathElement::new(
                    pts.iter().map(|p| (p.t_s, p.phi_deg)).collect::<Vec<_>>(),
                    c.stroke_width(1),
                )))?;
                if i == 0 {
                    line.label(format!("{rate} °/s: {} runs", runs.len()))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                        });
                }
            }
            // The reference is the same for every run of a cell: the first's.
            if let Some(first) = runs.values().next() {
                let reference: Vec<(f64, f64)> = first
                    .iter()
                    .filter_map(|p| p.phi_ref_deg.map(|r| (p.t_s, r)))
                    .collect();
                chart
                    .draw_series(std::iter::once(DashedPathElement::new(
                        reference,
                        8,
                        5,
                        c.stroke_width(2),
                    )))?
                    .label(format!("{rate} °/s: reference"))
                    .legend(move |(x, y)| {
                        DashedPathElement::new(vec![(x, y), (x + 18, y)], 5, 3, c.stroke_width(2))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// The energy plot's y range over the tallest bar: the bars' labels, the
/// cells' names at 1.1, and above them the legend.
const LEGEND_HEADROOM: f64 = 1.45;

const MOTORS: RGBColor = RGBColor(0, 90, 200);
const MAGNETS: RGBColor = RGBColor(230, 110, 0);

/// Table 5 as bars: per mode this grid's (left, solid) and the paper's
/// (right, pale), motors below magnets.
pub fn energy(modes: &[Mode], file: &Path) -> Draw {
    let total = |m: Option<f64>, g: Option<f64>| m.unwrap_or(0.0) + g.unwrap_or(0.0);
    let top = modes
        .iter()
        .map(|m| total(m.motors, m.magnets).max(total(m.paper_motors, m.paper_magnets)))
        .fold(1.0, f64::max);
    let n = modes.len() as f64;
    let root = BitMapBackend::new(file, (1400, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Energy per metre by locomotion mode (Table 5): this grid (left) and the paper (right)",
            ("sans-serif", 22),
        )
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        // Headroom above the cells' names for the legend (upper right), so
        // that it covers no name.
        .build_cartesian_2d(0f64..n, 0f64..top * LEGEND_HEADROOM)?;
    // The modes' names under their bars instead of numbers on the x axis.
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("energy per metre (J/m)")
        .draw()?;
    for (i, m) in modes.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
        root.draw(&Text::new(
            m.title(),
            (px, py + 10),
            ("sans-serif", 18)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
    }
    let pale = |c: RGBColor| c.mix(0.35).filled();
    for (i, m) in modes.iter().enumerate() {
        let x = i as f64;
        let bars = [
            (x + 0.08, x + 0.46, m.motors, m.magnets, false),
            (x + 0.54, x + 0.92, m.paper_motors, m.paper_magnets, true),
        ];
        for (a, b, motors, magnets, paper) in bars {
            let mo = motors.unwrap_or(0.0);
            let mg = magnets.unwrap_or(0.0);
            let (cm, cg) = if paper {
                (pale(MOTORS), pale(MAGNETS))
            } else {
                (MOTORS.filled(), MAGNETS.filled())
            };
            chart.draw_series([
                Rectangle::new([(a, 0.0), (b, mo)], cm),
                Rectangle::new([(a, mo), (b, mo + mg)], cg),
            ])?;
            let label = match (paper, motors) {
                (true, _) => format!("paper {:.0}", mo + mg),
                (false, None) => "not run".to_string(),
                (false, Some(_)) => format!("{:.0}", mo + mg),
            };
            chart.draw_series(std::iter::once(Text::new(
                label,
                (a, mo + mg + top * 0.035),
                ("sans-serif", 15),
            )))?;
        }
        if !m.cell.is_empty() {
            let cell = if m.cell == m.paper_cell || m.paper_cell.is_empty() {
                m.cell.clone()
            } else {
                format!("{} (paper {})", m.cell, m.paper_cell)
            };
            chart.draw_series(std::iter::once(Text::new(
                cell,
                (x + 0.08, top * 1.1),
                ("sans-serif", 15),
            )))?;
        }
    }
    // Legend entries without data of their own.
    for (name, style) in [
        ("motors, this grid", MOTORS.filled()),
        ("magnets, this grid", MAGNETS.filled()),
        ("motors, paper", pale(MOTORS)),
        ("magnets, paper", pale(MAGNETS)),
    ] {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
            .label(name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], style));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The joint path files under DIR/paths, by L_max.
fn path_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let paths = dir.join("paths");
    let Ok(entries) = std::fs::read_dir(&paths) else {
        return Ok(Vec::new());
    };
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    files.sort();
    Ok(files)
}

/// What [`plot_dir`] did: the PNGs written, each with a note, and the
/// plots not drawn, each with why.
#[derive(Debug)]
pub struct Plotted {
    pub wrote: Vec<(PathBuf, String)>,
    pub skipped: Vec<String>,
}

/// Draws every plot the directory has the series for.
pub fn plot_dir(dir: &Path) -> Result<Plotted, String> {
    let read = |name: &str| {
        let f = dir.join(name);
        files::read_to_string(&f, files::DATA_FILE).map_err(|e| {
            format!(
                "{}: {e} (not a directory written by `rdbd experiment`?)",
                f.display()
            )
        })
    };
    let mut wrote = Vec::new();
    let mut skipped = Vec::new();
    let mut paths = Vec::new();
    for f in path_files(dir)? {
        paths.push(traj::read_path_file(&f).map_err(|e| format!("{}: {e}", f.display()))?);
    }
    paths.sort_by(|a, b| a.spec.l_max.total_cmp(&b.spec.l_max));
    if paths.is_empty() {
        skipped.push(format!(
            "{FIG4_PNG}: no joint path in paths/ (no rolling cell)"
        ));
    } else {
        let png = dir.join(FIG4_PNG);
        crate::plot::fig4(&paths, &png).map_err(|e| format!("{}: {e}", png.display()))?;
        wrote.push((png, format!("{} joint paths", paths.len())));
    }
    let angle_file = "rolling_angle.csv";
    let angles = parse_angles(&read(angle_file)?)
        .map_err(|e| format!("{}: {e}", dir.join(angle_file).display()))?;
    if angles.is_empty() {
        skipped.push(format!(
            "{FIG6_PNG}: {angle_file} has no rows (no rolling run with a true rolling angle)"
        ));
    } else {
        let png = dir.join(FIG6_PNG);
        fig6(&angles, &png).map_err(|e| format!("{}: {e}", png.display()))?;
        let runs: std::collections::BTreeSet<(u64, u64, u32)> = angles
            .iter()
            .map(|p| (p.l_max_mm.to_bits(), p.rate_dps.to_bits(), p.run))
            .collect();
        wrote.push((png, format!("{} runs", runs.len())));
    }
    let modes = parse_table5(&read("table5.csv")?)
        .map_err(|e| format!("{}: {e}", dir.join("table5.csv").display()))?;
    let png = dir.join(ENERGY_PNG);
    energy(&modes, &png).map_err(|e| format!("{}: {e}", png.display()))?;
    wrote.push((png, format!("{} modes", modes.len())));
    Ok(Plotted { wrote, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ANGLES: &str = "l_max_mm,rate_dps,run,t_s,phi_deg,phi_ref_deg\n\
        8,30,1,0.000,0.000,0.000\n8,30,1,0.100,2.500,3.000\n8,30,1,12.100,350.000,\n\
        8,30,2,0.000,0.000,0.000\n8,30,2,12.100,200.000,\n2,30,1,0.000,0.000,0.000\n";

    const TABLE5: &str = "quantity,flipping,flipping_paper,efficient_rolling,efficient_rolling_paper\n\
        cell,flip,flip,8mm_30dps,2mm_30dps\nmotors_j_per_m,168,44,47,38\n\
        magnets_j_per_m,144,105,0.1,\ntotal_j_per_m,312,149,47.1,38\nspeed_m_s,0.045,0.136,0.05,0.057\n";

    #[test]
    fn the_series_parse_and_bad_ones_are_named() {
        let a = parse_angles(ANGLES).unwrap();
        assert_eq!(a.len(), 6);
        assert_eq!(a[2].phi_ref_deg, None);
        assert_eq!((a[4].run, a[4].phi_deg), (2, 200.0));
        assert!(
            parse_angles("l_max_mm,rate_dps,run,t_s,phi_deg,phi_ref_deg\n")
                .unwrap()
                .is_empty()
        );
        let e = parse_angles("l_max_mm,rate_dps,run,t_s,phi_deg\n").unwrap_err();
        assert!(e.contains("missing column `phi_ref_deg`"), "{e}");
        let bad = ANGLES.replace("2.500", "x");
        let e = parse_angles(&bad).unwrap_err();
        assert_eq!(e, "line 3, column `phi_deg`: not a finite number: \"x\"");
        let e = parse_angles(&ANGLES.replace("8,30,2,0.000", "8,30,2")).unwrap_err();
        assert!(
            e.starts_with("line 5 has 5 fields, the header has 6"),
            "{e}"
        );

        let m = parse_table5(TABLE5).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].title(), "Flipping");
        assert_eq!(m[1].title(), "Efficient rolling");
        assert_eq!(
            (m[0].motors, m[0].paper_magnets),
            (Some(168.0), Some(105.0))
        );
        assert_eq!(
            (m[1].cell.as_str(), m[1].paper_magnets),
            ("8mm_30dps", None)
        );
        assert_eq!(m[1].paper_cell, "2mm_30dps");
        let e = parse_table5(&TABLE5.replace("magnets_j_per_m", "magnets")).unwrap_err();
        assert_eq!(e, "no row `magnets_j_per_m`");
    }

    #[test]
    fn quoted_fields_read_as_the_values_they_quote() {
        let quoted = TABLE5
            .replace("cell,flip,flip,", "\"cell\",\"flip\",flip,")
            .replace("motors_j_per_m,168,", "motors_j_per_m,\"168\",");
        assert_eq!(parse_table5(&quoted), parse_table5(TABLE5));
        let quoted = ANGLES.replace(
            "8,30,1,0.100,2.500,3.000",
            "8,30,\"1\",0.100,\"2.500\",3.000",
        );
        assert_eq!(parse_angles(&quoted), parse_angles(ANGLES));
    }

    fn png_size(file: &Path) -> (u32, u32) {
        let bytes = std::fs::read(file).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
        let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
        (be(&bytes[16..20]), be(&bytes[20..24]))
    }

    #[test]
    fn a_directory_gets_its_plots_and_what_is_missing_is_said() {
        let dir = kit::dir::temp_dir("traj-exp");
        let e = plot_dir(&dir).unwrap_err();
        assert!(
            e.contains("rolling_angle.csv") && e.contains("rdbd experiment"),
            "{e}"
        );
        std::fs::write(dir.join("rolling_angle.csv"), ANGLES).unwrap();
        std::fs::write(dir.join("table5.csv"), TABLE5).unwrap();
        let Plotted { wrote, skipped } = plot_dir(&dir).unwrap();
        let names: Vec<String> = wrote
            .iter()
            .map(|(p, _)| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [FIG6_PNG, ENERGY_PNG]);
        assert_eq!(wrote[0].1, "3 runs");
        assert!(skipped[0].starts_with(FIG4_PNG), "{skipped:?}");
        // Two L_max: two panels side by side.
        assert_eq!(png_size(&dir.join(FIG6_PNG)), (1500, 480));
        assert_eq!(png_size(&dir.join(ENERGY_PNG)), (1400, 700));
    }
}
