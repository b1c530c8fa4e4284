//! The experiment's directory (`--out`, default `out/experiments/`):
//!
//! ```text
//! tables.md            Tables 2-5 with the paper's values beside, and the scorecard
//! table2.csv … table5.csv   the same tables as CSV
//! index.csv            one row per run: its cell, seed, report file and numbers
//! experiment.json      the grid, every run's outcome and the scorecard
//! rolling_angle.csv    true rolling angle over time per run (simulated runs), for Fig. 6
//! paths/path_<L>mm.csv the joint paths the runs played, for Fig. 4
//! runs/<cell>-run<N>.json   every run's report (a simulated rolling run's with
//!                      the still frames Table 2 is computed from)
//! state.json           a hardware grid's finished runs, for resuming it
//! manifest.txt         every file a grid wrote here ([`MANIFEST`]): only these
//!                      are ever replaced or removed by a later grid
//! .rdbd-new-grid/      a simulated grid while it is written ([`STAGING_DIR`])
//! fig4_paths.png, fig6_rolling_angle.png, table5_energy.png
//!                      the plots ([`PLOTS`], drawn by `rdb-traj plot-experiments DIR`)
//! ```

use super::batch::{Prepared, TracePoint};
use super::grid::{Cell, GridSpec};
use super::outcome::{EnergyWindow, RunOutcome};
use super::score::Scorecard;
use super::tables::{csv_text, index_csv, Grid, Tables};
use super::ExperimentError;
use model::Robot;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Every run's report, as `runs/<cell>-run<N>.json`.
pub const RUNS_DIR: &str = "runs";

/// The joint paths, as `paths/path_<L>mm.csv`.
pub const PATHS_DIR: &str = "paths";

/// A hardware grid's finished runs.
pub const STATE_FILE: &str = "state.json";

/// The grid, every run's outcome and the scorecard.
pub const EXPERIMENT_FILE: &str = "experiment.json";

/// The rolling angle over time.
pub const ROLLING_ANGLE_CSV: &str = "rolling_angle.csv";

/// Where run `key`'s report goes, relative to the directory.
pub fn report_file(key: &str) -> String {
    format!("{RUNS_DIR}/{key}.json")
}

/// Writes `text` into `dir/rel` (creating the directories), atomically: a
/// reader (or an interrupted grid) never sees half a file. The file is
/// claimed in the manifest first, so a grid stopped between the two leaves
/// nothing unlisted behind.
pub fn write(dir: &Path, rel: &str, text: &str) -> Result<PathBuf, ExperimentError> {
    claim(dir, &[rel])?;
    let file = dir.join(rel);
    if let Some(parent) = file.parent() {
        std::fs::create_dir_all(parent).map_err(|source| ExperimentError::Io {
            path: parent.to_owned(),
            source,
        })?;
    }
    traj::write_atomically(&file, text).map_err(|source| ExperimentError::Io {
        path: file.clone(),
        source,
    })?;
    Ok(file)
}

/// The plots `rdb-traj plot-experiments` draws into the directory.
pub const PLOTS: [&str; 3] = [
    "fig4_paths.png",
    "fig6_rolling_angle.png",
    "table5_energy.png",
];

/// Where a simulated grid is written, inside its `--out`, before it
/// replaces the grid there ([`replace_grid`]): a grid that fails while it
/// writes (a full disk) leaves the earlier one whole. A leftover one, from
/// a grid killed while it wrote, is the grid's own and is removed.
pub const STAGING_DIR: &str = ".rdbd-new-grid";

/// A fresh, empty [`STAGING_DIR`] in `dir` (created with `dir`).
pub fn fresh_staging(dir: &Path) -> Result<PathBuf, ExperimentError> {
    let staging = dir.join(STAGING_DIR);
    match std::fs::remove_dir_all(&staging) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io_error(&staging)(e)),
        _ => {}
    }
    std::fs::create_dir_all(&staging).map_err(io_error(&staging))?;
    Ok(staging)
}

/// Replaces the grid in `dir` by the one written into `staging`: the
/// earlier grid's files removed ([`clear_earlier_grid`]), the new ones
/// moved in (renames in one file system: no space needed), its manifest
/// last, the staging folder removed.
pub fn replace_grid(dir: &Path, staging: &Path) -> Result<(), ExperimentError> {
    clear_earlier_grid(dir)?;
    for rel in manifest(staging)? {
        let (from, to) = (staging.join(&rel), dir.join(&rel));
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent).map_err(io_error(parent))?;
        }
        match std::fs::rename(&from, &to) {
            // Claimed, not written yet: the plots, drawn into `dir` later.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            r => r.map_err(io_error(&to))?,
        }
    }
    let to = dir.join(MANIFEST);
    std::fs::rename(staging.join(MANIFEST), &to).map_err(io_error(&to))?;
    std::fs::remove_dir_all(staging).map_err(io_error(staging))
}

/// The list of every file a grid wrote into its directory, one path
/// relative to it per line: what a later grid may replace or remove.
pub const MANIFEST: &str = "manifest.txt";

const MANIFEST_HEADING: &str =
    "# rdbd experiment: the files a grid wrote into this directory (a later grid replaces only these)";

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ExperimentError + '_ {
    move |source| ExperimentError::Io {
        path: path.to_owned(),
        source,
    }
}

/// The files `dir`'s manifest lists (none when it has no manifest). Every
/// entry must be a file a grid writes: one name, in `dir` or in its `runs/`
/// or `paths/`; a manifest naming anything else (`../x`, `/etc/x`: a copied
/// or edited folder) is refused, so that clearing a grid never reaches
/// outside its folder.
pub fn manifest(dir: &Path) -> Result<Vec<String>, ExperimentError> {
    let path = dir.join(MANIFEST);
    let text = match files::read_to_string(&path, files::DATA_FILE) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_error(&path)(e)),
    };
    let mut listed = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !is_grid_file(line) {
            return Err(io_error(&path)(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "line {}: {line:?} is not a file of a grid's folder (a name, or {RUNS_DIR}/NAME or {PATHS_DIR}/NAME): nothing was removed",
                    n + 1
                ),
            )));
        }
        listed.push(line.to_string());
    }
    Ok(listed)
}

/// `name`, `runs/name` or `paths/name`, with `name` a plain file name.
fn is_grid_file(rel: &str) -> bool {
    let plain = |name: &str| !name.is_empty() && name != "." && name != ".." && !name.contains('/');
    match rel.split_once('/') {
        Some((sub, name)) => (sub == RUNS_DIR || sub == PATHS_DIR) && plain(name),
        None => plain(rel),
    }
}

fn save_manifest(dir: &Path, files: &[String]) -> Result<(), ExperimentError> {
    let mut text = format!("{MANIFEST_HEADING}\n");
    for f in files {
        let _ = writeln!(text, "{f}");
    }
    let path = dir.join(MANIFEST);
    traj::write_atomically(&path, &text).map_err(io_error(&path))
}

/// Adds `rels` to `dir`'s manifest (those not yet there).
pub fn claim(dir: &Path, rels: &[&str]) -> Result<(), ExperimentError> {
    let mut listed = manifest(dir)?;
    let before = listed.len();
    for rel in rels {
        if !listed.iter().any(|l| l == rel) {
            listed.push((*rel).to_string());
        }
    }
    if listed.len() == before {
        return Ok(());
    }
    save_manifest(dir, &listed)
}

/// Refuses `dir` (flag `--out`) when it holds a file no grid wrote there: one
/// its manifest does not list (a leftover temporary file of a listed one,
/// from a grid stopped mid-write, is the grid's too). Nothing is removed.
pub fn check_only_grid_files(dir: &Path) -> Result<(), ExperimentError> {
    let listed = manifest(dir)?;
    let ours = |rel: &str| {
        std::iter::once(MANIFEST)
            .chain(listed.iter().map(String::as_str))
            .any(|l| l == rel || traj::is_temporary_file_of(Path::new(rel), Path::new(l)))
    };
    let foreign = |rel: String| ExperimentError::ForeignFile {
        dir: dir.to_owned(),
        file: dir.join(rel),
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_error(dir)(e)),
    };
    for entry in entries {
        let entry = entry.map_err(io_error(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_dir = entry.file_type().map_err(io_error(dir))?.is_dir();
        if !is_dir {
            if !ours(&name) {
                return Err(foreign(name));
            }
            continue;
        }
        if name == STAGING_DIR {
            continue;
        }
        if name != RUNS_DIR && name != PATHS_DIR {
            return Err(foreign(name));
        }
        let sub = entry.path();
        for inner in std::fs::read_dir(&sub).map_err(io_error(&sub))? {
            let inner = inner.map_err(io_error(&sub))?;
            let rel = format!("{name}/{}", inner.file_name().to_string_lossy());
            if inner.file_type().map_err(io_error(&sub))?.is_dir() || !ours(&rel) {
                return Err(foreign(rel));
            }
        }
    }
    Ok(())
}

/// Removes what an earlier simulated grid wrote into `dir` (the files its
/// manifest lists: reports, joint paths, plots…), so that nothing there is
/// from another grid; refused, with nothing removed, when `dir` holds any
/// file no grid wrote ([`check_only_grid_files`]).
pub fn clear_earlier_grid(dir: &Path) -> Result<(), ExperimentError> {
    check_only_grid_files(dir)?;
    let listed = manifest(dir)?;
    // All refused before one is removed: a listed name that is a folder
    // (an edited manifest) stopped the removal half-way.
    for rel in &listed {
        let p = dir.join(rel);
        if p.is_dir() {
            return Err(io_error(&p)(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{MANIFEST} lists it and it is a folder, not a file a grid wrote: nothing was removed"),
            )));
        }
    }
    for rel in listed {
        let p = dir.join(&rel);
        match std::fs::remove_file(&p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(ExperimentError::Io { path: p, source: e })
            }
            _ => {}
        }
    }
    if dir.join(MANIFEST).exists() {
        save_manifest(dir, &[])?;
    }
    Ok(())
}

/// `l_max_mm,rate_dps,run,t_s,phi_deg,phi_ref_deg`: one row per traced
/// instant of every rolling run; `phi_ref_deg` empty after playback.
pub fn rolling_angle_csv(runs: &[(Cell, u32, &[TracePoint])]) -> String {
    let header = "l_max_mm,rate_dps,run,t_s,phi_deg,phi_ref_deg";
    let mut records = vec![header.split(',').map(String::from).collect::<Vec<_>>()];
    for (cell, run, points) in runs {
        let Cell::Rolling { l_max_mm, rate_dps } = cell else {
            continue;
        };
        records.extend(points.iter().map(|p| {
            vec![
                l_max_mm.to_string(),
                rate_dps.to_string(),
                run.to_string(),
                format!("{:.3}", p.t_s),
                format!("{:.3}", p.phi_deg),
                p.phi_ref_deg.map_or(String::new(), |r| format!("{r:.3}")),
            ]
        }));
    }
    csv_text(records)
}

/// The joint path of every rolling L_max in `cells`, as `rdb-traj gen`
/// writes them.
pub fn write_paths(dir: &Path, robot: &Robot, cells: &[Prepared]) -> Result<(), ExperimentError> {
    let mut written: Vec<f64> = Vec::new();
    for p in cells {
        let (Cell::Rolling { l_max_mm, .. }, Some(path)) = (&p.cell, &p.path) else {
            continue;
        };
        if written.contains(l_max_mm) {
            continue;
        }
        written.push(*l_max_mm);
        write(
            dir,
            &format!("{PATHS_DIR}/path_{l_max_mm}mm.csv"),
            &traj::to_csv(robot, path),
        )?;
    }
    Ok(())
}

/// Where the runs came from, for the tables' heading.
#[derive(Debug, Clone)]
pub struct Provenance {
    /// "batch simulator (shipped parameters)", "serial /dev/ttyACM0".
    pub board: String,
    /// The configuration's name ("shipped defaults" or the file).
    pub config: String,
    /// The path objective's name.
    pub objective: String,
    /// Over which part of each run the energy is counted.
    pub energy_window: EnergyWindow,
}

/// "L_max 2, 4 mm × 10, 30 °/s, 5 runs each; flip, 10 runs each; base seed 1".
pub fn describe(grid: &GridSpec) -> String {
    let list = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let runs = |n: u32| match n {
        1 => "1 run".to_string(),
        n => format!("{n} runs"),
    };
    let mut parts = Vec::new();
    if !grid.lengths_mm.is_empty() && !grid.rates_dps.is_empty() {
        parts.push(format!(
            "L_max {} mm × {} °/s, {} each",
            list(&grid.lengths_mm),
            list(&grid.rates_dps),
            runs(grid.rolling_runs)
        ));
    }
    if !grid.gaits.is_empty() {
        let names: Vec<&str> = grid.gaits.iter().map(|g| g.name()).collect();
        parts.push(format!(
            "{}, {} each",
            names.join(", "),
            runs(grid.gait_runs)
        ));
    }
    parts.push(format!("base seed {}", grid.seed));
    parts.join("; ")
}

/// tables.md: the heading, Tables 2-5 and the scorecard.
pub fn tables_markdown(tables: &Tables, card: &Scorecard, from: &Provenance) -> String {
    let mut out =
        String::from("# Phipps & Minor 2007, Tables 2-5, reproduced by `rdbd experiment`\n\n");
    let _ = writeln!(out, "- Board: {}", from.board);
    let _ = writeln!(out, "- Grid: {}", describe(&tables.grid));
    let _ = writeln!(
        out,
        "- Configuration: {}; joint paths: {}",
        from.config, from.objective
    );
    let _ = writeln!(
        out,
        "- Energy: {}",
        match from.energy_window {
            EnergyWindow::Playback =>
                "drawn while the trajectory played (rdbd's approach to the first pose and its final hold excluded)",
            EnergyWindow::WholeRun => "drawn over the whole run (rdbd's approach and final hold included)",
        }
    );
    out.push_str(
        "- Each cell: this grid's value (the paper's value); — where there is none. Table 2 is measured as the \
         paper did, at 12 still frames per revolution (the median of a cell's successful runs); after its \
         slash, rdbd's RMS over every cycle of playback.\n\
         - Every run's report is in runs/; index.csv says which run made which cell, with its seed.\n\n",
    );
    let left_out = tables.left_out();
    if !left_out.is_empty() {
        let runs: Vec<String> = left_out
            .iter()
            .map(|(key, end)| format!("{key} ({end})"))
            .collect();
        let _ = writeln!(
            out,
            "Left out of every table below, as they did not complete: {}.\n",
            runs.join(", ")
        );
    }
    let grid_rolls = tables.grid.cells().iter().any(Cell::is_rolling);
    if tables.rolling.is_empty() && grid_rolls {
        out.push_str("No rolling run is finished yet.\n\n");
    }
    if !tables.rolling.is_empty() {
        for g in Grid::ALL {
            out.push_str(&tables.grid_markdown(g));
            out.push('\n');
        }
    }
    out.push_str(&tables.table5_markdown());
    out.push_str("\n## Scorecard against the paper\n\n```text\n");
    let _ = writeln!(out, "{card}");
    out.push_str("```\n");
    out
}

/// Writes the tables, the index and experiment.json.
pub fn write_tables(
    dir: &Path,
    tables: &Tables,
    card: &Scorecard,
    outcomes: &[RunOutcome],
    from: &Provenance,
) -> Result<(), ExperimentError> {
    // The plots are drawn from these files (by rdbd or `rdb-traj
    // plot-experiments`): they are this grid's to replace too.
    claim(dir, &PLOTS)?;
    write(dir, "tables.md", &tables_markdown(tables, card, from))?;
    for g in Grid::ALL {
        write(
            dir,
            &format!("table{}.csv", g.number()),
            &tables.grid_csv(g),
        )?;
    }
    write(dir, "table5.csv", &tables.table5_csv())?;
    write(dir, "index.csv", &index_csv(outcomes))?;
    let targets: Vec<serde_json::Value> = card
        .targets
        .iter()
        .map(|t| {
            serde_json::json!({
                "name": t.name, "goal": t.goal, "result": t.result, "met": t.met,
            })
        })
        .collect();
    let doc = serde_json::json!({
        "board": from.board,
        "config": from.config,
        "objective": from.objective,
        "energy_window": from.energy_window,
        "grid": tables.grid,
        "runs": outcomes,
        "scorecard": targets,
    });
    let json = serde_json::to_string_pretty(&doc).expect("the experiment serialises");
    write(dir, EXPERIMENT_FILE, &json)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A manifest is the folder's own file: one copied in or edited must not
    /// make a grid delete outside its folder.
    #[test]
    fn a_manifest_naming_a_file_outside_the_grid_folder_is_refused_and_nothing_removed() {
        let root = kit::dir::temp_dir("manifest");
        let grid = root.join("grid");
        std::fs::create_dir_all(grid.join(RUNS_DIR)).unwrap();
        let outside = root.join("precious.txt");
        std::fs::write(&outside, "mine").unwrap();
        std::fs::write(grid.join(RUNS_DIR).join("a.json"), "{}").unwrap();
        for bad in [
            "../precious.txt",
            "runs/../../precious.txt",
            outside.to_str().unwrap(),
            "runs/",
            "other/a.json",
            // A folder of the grid's listed as a file (review, 2026-12-25:
            // the files listed before it were removed, then it failed).
            "runs",
        ] {
            std::fs::write(
                grid.join(MANIFEST),
                format!("{MANIFEST_HEADING}\nruns/a.json\n{bad}\n"),
            )
            .unwrap();
            let e = clear_earlier_grid(&grid).unwrap_err().to_string();
            assert!(
                (e.contains("line 3") || e.contains("it is a folder"))
                    && e.contains("nothing was removed"),
                "{bad}: {e}"
            );
            assert!(outside.exists(), "{bad}");
            assert!(grid.join(RUNS_DIR).join("a.json").exists(), "{bad}");
        }
        // The grid's own entries are cleared.
        std::fs::write(
            grid.join(MANIFEST),
            format!("{MANIFEST_HEADING}\nruns/a.json\n"),
        )
        .unwrap();
        clear_earlier_grid(&grid).unwrap();
        assert!(!grid.join(RUNS_DIR).join("a.json").exists());
        assert!(outside.exists());
    }

    /// Review (2026-12-25): a grid that failed while it wrote (a full disk)
    /// had already removed the earlier grid and left a partial one that
    /// looked whole. It is written into the staging folder first and
    /// replaces the earlier one only when all of it is there.
    #[test]
    fn a_staged_grid_replaces_the_earlier_one_only_when_it_is_moved_in() {
        let root = kit::dir::temp_dir("staging");
        let dir = root.join("grid");
        write(&dir, "tables.md", "old tables").unwrap();
        write(&dir, "runs/old-run1.json", "{}").unwrap();
        let staging = fresh_staging(&dir).unwrap();
        write(&staging, "tables.md", "new tables").unwrap();
        write(&staging, "runs/new-run1.json", "{}").unwrap();
        claim(&staging, &["fig4_paths.png"]).unwrap(); // claimed, drawn later
                                                       // Until it is moved in (a failed grid never is), the earlier one stands.
        assert_eq!(
            std::fs::read_to_string(dir.join("tables.md")).unwrap(),
            "old tables"
        );
        assert!(dir.join("runs/old-run1.json").exists());
        // The staging folder is the grid's own: no foreign file.
        check_only_grid_files(&dir).unwrap();
        replace_grid(&dir, &staging).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("tables.md")).unwrap(),
            "new tables"
        );
        assert!(dir.join("runs/new-run1.json").exists());
        assert!(!dir.join("runs/old-run1.json").exists());
        assert!(!staging.exists());
        assert_eq!(
            manifest(&dir).unwrap(),
            ["tables.md", "runs/new-run1.json", "fig4_paths.png"]
        );
        // A leftover staging folder (a grid killed while writing) is replaced.
        std::fs::create_dir_all(dir.join(STAGING_DIR).join("runs")).unwrap();
        std::fs::write(dir.join(STAGING_DIR).join("runs/x.json"), "{}").unwrap();
        check_only_grid_files(&dir).unwrap();
        let again = fresh_staging(&dir).unwrap();
        assert_eq!(std::fs::read_dir(&again).unwrap().count(), 0);
    }
}
