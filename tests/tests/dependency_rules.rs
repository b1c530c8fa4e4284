//! What may link what, checked from the manifests and Cargo.lock (no cargo
//! run): the normal dependencies of a workspace crate are its Cargo.toml's
//! `[dependencies]` (dev-dependencies are not linked into its programs), and
//! an outside crate's are its `dependencies` list in Cargo.lock (which holds
//! only what the workspace's feature set enables). What a crate reaches is
//! the closure of both, as `cargo tree -e normal` shows it.
//!
//! The rules (docs/architecture.md):
//! * the real-time core (rdb-daemon) links no recorder, plotting, progress bar
//!   or Foxglove: none of mcap, zstd, plotters, indicatif, foxglove;
//! * rdb-bridge and rdb-contract do not depend on rdb-log (the contract is
//!   not the recorder);
//! * rdb-sim, rdb-traj-cli, rdb-logging and rdb-cmdline do not link iceoryx2.
//!
//! `RDB_WORKSPACE_DIR` checks another tree (e.g. an old checkout) instead of
//! this one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every package's normal dependencies by name: the workspace's from their
/// manifests, the others' from Cargo.lock.
struct Graph {
    deps: BTreeMap<String, BTreeSet<String>>,
}

fn read_toml(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()))
}

fn table<'a>(t: &'a toml::Table, key: &str) -> Option<&'a toml::Table> {
    t.get(key).and_then(toml::Value::as_table)
}

/// The package names of a manifest's linked dependency tables (`package =`
/// renames followed), target-specific ones included.
fn manifest_deps(manifest: &toml::Table) -> BTreeSet<String> {
    let mut tables: Vec<&toml::Table> = ["dependencies", "build-dependencies"]
        .iter()
        .filter_map(|k| table(manifest, k))
        .collect();
    if let Some(targets) = table(manifest, "target") {
        for t in targets.values().filter_map(toml::Value::as_table) {
            tables.extend(
                ["dependencies", "build-dependencies"]
                    .iter()
                    .filter_map(|k| table(t, k)),
            );
        }
    }
    tables
        .into_iter()
        .flat_map(|t| t.iter())
        .map(|(key, spec)| {
            spec.get("package")
                .and_then(toml::Value::as_str)
                .unwrap_or(key)
                .to_owned()
        })
        .collect()
}

impl Graph {
    fn load(root: &Path) -> Graph {
        let mut deps: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        let lock = read_toml(&root.join("Cargo.lock"));
        let packages = lock["package"]
            .as_array()
            .expect("Cargo.lock lists packages");
        for p in packages {
            let name = p["name"].as_str().unwrap().to_owned();
            // "name", "name version" or "name version (source)".
            let list = p.get("dependencies").and_then(toml::Value::as_array);
            let names = list
                .into_iter()
                .flatten()
                .map(|d| d.as_str().unwrap().split(' ').next().unwrap().to_owned());
            deps.entry(name).or_default().extend(names);
        }
        let workspace = read_toml(&root.join("Cargo.toml"));
        let members = workspace["workspace"]["members"]
            .as_array()
            .expect("the workspace lists its members");
        for m in members {
            let manifest = read_toml(&root.join(m.as_str().unwrap()).join("Cargo.toml"));
            let name = manifest["package"]["name"].as_str().unwrap().to_owned();
            // The manifest, not the lock: the lock mixes in dev-dependencies.
            deps.insert(name, manifest_deps(&manifest));
        }
        Graph { deps }
    }

    /// Every package `from` links, itself excluded.
    fn reach(&self, from: &str) -> BTreeSet<String> {
        assert!(self.deps.contains_key(from), "no package {from}");
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.to_owned()];
        while let Some(p) = todo.pop() {
            for d in self.deps.get(&p).into_iter().flatten() {
                if seen.insert(d.clone()) {
                    todo.push(d.clone());
                }
            }
        }
        seen
    }

    /// The packages of `from`'s tree that are one of `banned` or of its family
    /// (`zstd` bans `zstd-sys` too), each with the path it is reached by.
    fn violations(&self, from: &str, banned: &[&str]) -> Vec<String> {
        if !self.deps.contains_key(from) {
            return vec![format!("no package {from}")];
        }
        self.reach(from)
            .into_iter()
            .filter(|d| {
                banned
                    .iter()
                    .any(|b| d == b || d.starts_with(&format!("{b}-")))
            })
            .map(|d| {
                format!(
                    "{from} reaches {d} via {}",
                    self.path(from, &d).join(" -> ")
                )
            })
            .collect()
    }

    /// One chain of dependencies from `from` to `to` (breadth first).
    fn path(&self, from: &str, to: &str) -> Vec<String> {
        let mut parent: BTreeMap<String, String> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([from.to_owned()]);
        while let Some(p) = queue.pop_front() {
            if p == to {
                break;
            }
            for d in self.deps.get(&p).into_iter().flatten() {
                if d != from && !parent.contains_key(d) {
                    parent.insert(d.clone(), p.clone());
                    queue.push_back(d.clone());
                }
            }
        }
        let mut chain = vec![to.to_owned()];
        while let Some(p) = parent.get(chain.last().unwrap()) {
            chain.push(p.clone());
        }
        chain.reverse();
        chain
    }
}

fn root() -> PathBuf {
    std::env::var_os("RDB_WORKSPACE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
}

#[test]
fn each_crate_links_only_what_its_layer_allows() {
    let g = Graph::load(&root());
    let rules: [(&str, &[&str]); 10] = [
        (
            "rdb-daemon",
            &["mcap", "zstd", "plotters", "indicatif", "foxglove"],
        ),
        ("rdb-bridge", &["rdb-log"]),
        // rdbd reads recordings through rdb-runfile, without the recorder.
        ("rdbd", &["rdb-log"]),
        ("rdb-replay", &["rdb-log"]),
        ("rdb-runfile", &["rdb-log"]),
        ("rdb-contract", &["rdb-log", "mcap", "zstd", "foxglove"]),
        ("rdb-sim", &["iceoryx2"]),
        ("rdb-traj-cli", &["iceoryx2"]),
        ("rdb-logging", &["iceoryx2"]),
        ("rdb-cmdline", &["iceoryx2"]),
    ];
    let broken: Vec<String> = rules
        .iter()
        .flat_map(|(from, banned)| g.violations(from, banned))
        .collect();
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn the_graph_sees_what_the_crates_really_link() {
    // The rules above are only as good as the walk: these links are real.
    let g = Graph::load(&root());
    assert!(
        g.reach("rdb-log").contains("zstd-sys"),
        "rdb-log writes zstd chunks"
    );
    assert!(g.reach("rdb-bridge").contains("foxglove"));
    assert!(g.reach("rdb-daemon").contains("iceoryx2"));
    assert!(g.reach("rdb-traj-cli").contains("plotters"));
    assert!(g.reach("rdbd").contains("mcap"), "rdbd reads recordings");
    // A dev-dependency is not linked: rdb-daemon's tests use the test kit,
    // which reads MCAP files.
    assert!(g.reach("rdb-test-kit").contains("mcap"));
    assert!(!g.reach("rdb-daemon").contains("rdb-test-kit"));
}
