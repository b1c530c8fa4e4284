//! `rdbd experiment --out DIR` replaces only what an earlier grid wrote
//! there (its manifest.txt lists it): a directory that holds anything else
//! (an rdbd run's report in runs/, a CSV in paths/, a plot, any file) is
//! refused with the file named and exit status 2, and nothing is removed.

use std::path::Path;
use std::process::{Command, Output};

use kit::dir::temp_dir;

/// The smallest grid: one flip run, no plots.
fn grid(out: &Path) -> Output {
    Command::new(kit::process::bin("rdbd"))
        .args([
            "experiment",
            "--lengths",
            "none",
            "--gaits",
            "flip",
            "--runs",
            "1",
            "--no-plots",
            "--out",
        ])
        .arg(out)
        .output()
        .expect("rdbd experiment runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[track_caller]
fn refused_naming(out: &Path, file: &str) {
    let o = grid(out);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "holds {}, which no grid",
            out.join(file).display()
        )),
        "{err}"
    );
}

#[test]
fn a_folder_with_files_no_grid_wrote_is_refused_and_left_as_it_was() {
    let dir = temp_dir("rdbd-exp-foreign");
    // What rdbd's own runs leave in a folder (runs/ is --out-dir's default).
    let mine = [
        ("runs/rdbd-1766500000000-report.json", "{\"run_id\": 1}"),
        ("paths/my_path.csv", "phi_deg\n0\n"),
        ("fig4_paths.png", "not a grid's plot"),
    ];
    for (rel, body) in mine {
        let out = dir.join(rel.replace('/', "_"));
        let f = out.join(rel);
        std::fs::create_dir_all(f.parent().unwrap()).unwrap();
        std::fs::write(&f, body).unwrap();
        refused_naming(&out, rel);
        assert_eq!(
            std::fs::read_to_string(&f).unwrap(),
            body,
            "{rel} untouched"
        );
        let left: Vec<_> = walk(&out);
        assert_eq!(left, [rel.to_string()], "nothing written beside it");
    }
}

#[test]
fn a_grid_replaces_an_earlier_grids_files_and_nothing_else() {
    let dir = temp_dir("rdbd-exp-manifest");
    let out = dir.join("grid");
    let o = grid(&out);
    assert!(o.status.success(), "{}", text(&o));
    let first = walk(&out);
    assert!(first.contains(&"manifest.txt".to_string()), "{first:?}");
    assert!(
        first.contains(&"runs/flip-run1.json".to_string()),
        "{first:?}"
    );
    // Every file of the grid is in its manifest.
    let listed = std::fs::read_to_string(out.join("manifest.txt")).unwrap();
    for f in first.iter().filter(|f| *f != "manifest.txt") {
        assert!(listed.lines().any(|l| l == f), "{f} not in\n{listed}");
    }
    // A second grid replaces the first's files.
    let o = grid(&out);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(walk(&out), first);
    // A report of a live run put into its runs/ stops the next grid.
    let foreign = "runs/rdbd-1766500000001-report.json";
    std::fs::write(out.join(foreign), "{}").unwrap();
    refused_naming(&out, foreign);
    let mut with_it = first.clone();
    with_it.push(foreign.to_string());
    with_it.sort();
    assert_eq!(walk(&out), with_it, "nothing removed");
}

/// Every file under `dir`, relative, sorted.
fn walk(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    out.sort();
    out
}

/// Before: `rdbd experiment sim-sweep --out X` made the paths and ran the
/// whole grid, and only then failed on an X `rdbd experiment` refuses at
/// once. Now it checks --out the same way first: refused (exit 2, naming
/// --out), nothing run, not even a path made (the cache stays empty), X
/// as it was.
#[test]
fn sim_sweep_refuses_an_out_it_cannot_use_before_anything_runs() {
    let dir = temp_dir("rdbd-sweep-out");
    let file = dir.join("a-file");
    std::fs::write(&file, "mine").unwrap();
    let foreign = dir.join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let mut cases = vec![
        (
            file.clone(),
            format!("--out {}: is not a directory", file.display()),
        ),
        (
            foreign.clone(),
            format!(
                "holds {}, which no grid",
                foreign.join("notes.txt").display()
            ),
        ),
    ];
    let read_only = dir.join("read-only");
    std::fs::create_dir(&read_only).unwrap();
    let mut perms = std::fs::metadata(&read_only).unwrap().permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&read_only, perms).unwrap();
    // root writes into it anyway.
    if std::fs::write(read_only.join("probe"), "").is_err() {
        cases.push((
            read_only.clone(),
            format!("--out {}: cannot be written", read_only.display()),
        ));
    }
    let cache = dir.join("cache");
    for (out, says) in cases {
        let o = Command::new(kit::process::bin("rdbd"))
            .args(["experiment", "sim-sweep", "--lengths", "2", "--rates", "30"])
            .args(["--gaits", "none", "--runs", "1", "--out"])
            .arg(&out)
            .env("RDBD_CACHE_DIR", &cache)
            .output()
            .expect("rdbd experiment sim-sweep runs");
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&says), "{}: {err}", out.display());
        assert!(o.stdout.is_empty(), "nothing ran: {}", text(&o));
        let made = if cache.exists() {
            walk(&cache)
        } else {
            Vec::new()
        };
        assert!(made.is_empty(), "no path made: {made:?}");
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    assert_eq!(walk(&foreign), ["notes.txt"]);
}
