//! The trajectory catalogue: turns a name such as `8mm_10dps` into a
//! [`Trajectory`] ready to play, generating the joint path once and keeping it in
//! an on-disk cache so that rdbd starts in well under a second. Everything
//! numeric lives in the `model` crate; this crate adds files and threads.
//!
//! Progress is reported through callbacks, never drawn: the `rdb-traj` command
//! (package `rdb-traj-cli`) turns them into progress bars and adds the plots,
//! so rdbd links neither.

use model::format::{self, FormatError};
use model::{
    generate, Gait, Generator, JointPath, Objective, PathSpec, Robot, RollingPlayback, Trajectory,
    TrajectoryName,
};
use std::io;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Written into every path file and into the cache key: a new model version
/// invalidates old cache entries. Which solver made the path is the spec's
/// `model::Generator` (`# path_generator`, also in the key).
pub const GENERATOR: &str = concat!("rdb-model ", env!("CARGO_PKG_VERSION"), " slsqp");

#[derive(Debug, Error)]
pub enum CatalogueError {
    #[error(transparent)]
    Name(#[from] model::trajectory::NameError),
    #[error("path file {path}: {source}")]
    Format { path: PathBuf, source: FormatError },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
}

/// Where generated paths are cached: `$RDBD_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/rdbd/paths`, else `~/.cache/rdbd/paths`.
pub fn default_cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("RDBD_CACHE_DIR") {
        return PathBuf::from(d);
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("rdbd").join("paths")
}

/// The hash that names a robot description in file headers and cache keys.
pub fn robot_hash(robot: &Robot) -> u64 {
    format::fnv1a(robot.to_toml_string().as_bytes())
}

/// Joint paths by spec, cached on disk.
#[derive(Debug, Clone)]
pub struct PathCache {
    dir: Option<PathBuf>,
}

impl PathCache {
    pub fn new(dir: impl Into<PathBuf>) -> PathCache {
        PathCache {
            dir: Some(dir.into()),
        }
    }

    /// No cache: always generate.
    pub fn disabled() -> PathCache {
        PathCache { dir: None }
    }

    fn file_for(&self, robot: &Robot, spec: &PathSpec) -> Option<PathBuf> {
        let key = format!(
            "{}|{}|{}|{}|{}|{}",
            GENERATOR,
            robot.to_toml_string(),
            spec.l_max,
            spec.step_deg,
            spec.objective.name(),
            spec.generator.name()
        );
        let name = format!(
            "{}mm_{}deg_{}_{}_{:016x}.csv",
            spec.l_max,
            spec.step_deg,
            spec.objective.name(),
            spec.generator.name(),
            format::fnv1a(key.as_bytes())
        );
        self.dir.as_ref().map(|d| d.join(name))
    }

    /// The path from the cache, or generated (and stored) when the cache has no
    /// valid entry. A corrupt entry is regenerated, never trusted.
    ///
    /// `progress(done, total)` is called while the path generates, as
    /// [`model::generate`] calls it (`done` samples of `total`); it is not
    /// called on a cache hit.
    pub fn get(
        &self,
        robot: &Robot,
        spec: &PathSpec,
        progress: impl FnMut(usize, usize),
    ) -> JointPath {
        let file = self.file_for(robot, spec);
        if let Some(f) = &file {
            // A symlink to /dev/zero or a huge entry is refused unread, and
            // generated again as a missing one is.
            let read = files::read_to_string(f, files::PATH_FILE);
            if let Err(e) = &read {
                if e.kind() != io::ErrorKind::NotFound {
                    tracing::warn!(file = %f.display(), error = %e, "cannot read the cache entry; regenerating");
                }
            }
            if let Ok(text) = read {
                match format::from_csv(&text) {
                    Ok((path, header))
                        if header.robot_hash == robot_hash(robot) && path.spec == *spec =>
                    {
                        tracing::debug!(file = %f.display(), "joint path from the cache");
                        return path;
                    }
                    Ok(_) => {
                        tracing::warn!(file = %f.display(), "cache entry is for another robot or spec; regenerating")
                    }
                    Err(e) => {
                        tracing::warn!(file = %f.display(), error = %e, "corrupt cache entry; regenerating")
                    }
                }
            }
        }
        let generated = generate(robot, spec, progress);
        let text = to_csv(robot, &generated);
        if let Some(f) = &file {
            // A cache that cannot be written only costs time next start.
            if let Err(e) = write_atomically(f, &text) {
                tracing::warn!(file = %f.display(), error = %e, "cannot write the path cache");
            }
        }
        // The path as the cache file holds it (its text rounds the samples),
        // not as generated: a run on a cold cache plays exactly what its
        // replay, on the warm cache, will read.
        match format::from_csv(&text) {
            Ok((path, _)) => path,
            Err(e) => {
                tracing::warn!(error = %e, "the generated path does not read back from its file text; a replay of this run will not verify");
                generated
            }
        }
    }
}

/// The path file text for `path`, with this generator's header.
pub fn to_csv(robot: &Robot, path: &JointPath) -> String {
    format::to_csv(path, &robot.name, robot_hash(robot), GENERATOR)
}

/// Reads a path file.
pub fn read_path_file(file: &Path) -> Result<JointPath, CatalogueError> {
    let text =
        files::read_to_string(file, files::PATH_FILE).map_err(|source| CatalogueError::Io {
            path: file.into(),
            source,
        })?;
    format::from_csv(&text)
        .map(|(p, _)| p)
        .map_err(|source| CatalogueError::Format {
            path: file.into(),
            source,
        })
}

/// Writes via a temporary file beside `file` and a rename, so a reader never
/// sees half a file; a write that fails (a full disk) removes its temporary
/// file and leaves `file` as it was.
pub fn write_atomically(file: &Path, text: &str) -> io::Result<()> {
    if let Some(dir) = file.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = file.with_extension(format!("{TEMPORARY_EXTENSION}{}", std::process::id()));
    let written = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, file));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// [`write_atomically`] writes `x.json` through `x.tmp<pid>`.
const TEMPORARY_EXTENSION: &str = "tmp";

/// Whether `candidate` is a temporary file [`write_atomically`] (of any
/// process) writes `file` through: left behind by one stopped mid-write.
pub fn is_temporary_file_of(candidate: &Path, file: &Path) -> bool {
    candidate.parent() == file.parent()
        && candidate.file_stem() == file.file_stem()
        && candidate
            .extension()
            .and_then(|x| {
                x.to_str()?
                    .strip_prefix(TEMPORARY_EXTENSION)?
                    .parse::<u32>()
                    .ok()
            })
            .is_some()
}

/// A named trajectory, ready to play, with the joint path it plays (rolling).
#[derive(Debug, Clone)]
pub struct Loaded {
    pub name: TrajectoryName,
    pub trajectory: Trajectory,
    pub path: Option<JointPath>,
}

/// Resolves `name` against `robot`, using `cache` for rolling paths.
pub fn load(
    name: &str,
    robot: &Robot,
    cache: &PathCache,
    objective: Objective,
) -> Result<Loaded, CatalogueError> {
    load_generated(name, robot, cache, objective, Generator::CURRENT)
}

/// [`load`] with the path made by `generator`: a replay's, as its recording's
/// plan names it.
pub fn load_generated(
    name: &str,
    robot: &Robot,
    cache: &PathCache,
    objective: Objective,
    generator: Generator,
) -> Result<Loaded, CatalogueError> {
    let parsed = TrajectoryName::parse(name)?;
    Ok(match parsed {
        TrajectoryName::Rolling { l_max_mm, rate_dps } => {
            let spec = PathSpec {
                objective,
                generator,
                ..PathSpec::new(l_max_mm)
            };
            let path = cache.get(robot, &spec, |_, _| {});
            Loaded {
                name: parsed,
                trajectory: Trajectory::Rolling(RollingPlayback::new(&path, rate_dps)),
                path: Some(path),
            }
        }
        TrajectoryName::Gait { kind, steps } => Loaded {
            name: parsed,
            trajectory: Trajectory::Gait(Gait::new(robot, kind, steps)),
            path: None,
        },
    })
}

/// Generates several paths at once, one thread per core, each with its own
/// warm-started sequence (a path is sequential in φ; different paths are not).
///
/// `progress(i, done, total)`: path `specs[i]` has `done` of its `total`
/// samples. It is called from the worker threads, so it must be `Sync`; paths
/// that come from the cache report nothing.
pub fn generate_many(
    robot: &Robot,
    specs: &[PathSpec],
    cache: &PathCache,
    progress: impl Fn(usize, usize, usize) + Sync,
) -> Vec<JointPath> {
    parallel_map(specs, |i, spec| {
        cache.get(robot, spec, |done, total| progress(i, done, total))
    })
}

/// `f(index, item)` for every item, on one thread per core taking the next
/// item as it finishes one (jobs of uneven length keep every core busy), the
/// results in the items' order.
pub fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(usize, &T) -> R + Sync) -> Vec<R> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<R>> = std::iter::repeat_with(|| None).take(items.len()).collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break mine };
                        mine.push((i, f(i, item)));
                    }
                })
            })
            .collect();
        for h in handles {
            for (i, r) in h.join().expect("a parallel_map job panicked") {
                out[i] = Some(r);
            }
        }
    });
    out.into_iter()
        .map(|r| r.expect("every item was taken by a worker"))
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_temporary_file_of_write_atomically_is_known_whatever_its_pid() {
        let of = Path::new("runs/x.json");
        assert!(is_temporary_file_of(Path::new("runs/x.tmp4242"), of));
        let own = of.with_extension(format!("tmp{}", std::process::id()));
        assert!(is_temporary_file_of(&own, of));
        for other in [
            "runs/x.tmp",
            "runs/x.tmpa",
            "paths/x.tmp1",
            "runs/y.tmp1",
            "runs/x.json",
        ] {
            assert!(!is_temporary_file_of(Path::new(other), of), "{other}");
        }
    }

    use super::*;

    #[test]
    fn parallel_map_keeps_the_items_order_whatever_finishes_first() {
        let items: Vec<u64> = (0..40).collect();
        // The first items take longest, so later ones finish first.
        let out = parallel_map(&items, |i, &x| {
            std::thread::sleep(std::time::Duration::from_millis(40u64.saturating_sub(x)));
            (i, x * x)
        });
        assert_eq!(
            out,
            items
                .iter()
                .map(|&x| (x as usize, x * x))
                .collect::<Vec<_>>()
        );
        assert!(parallel_map(&[] as &[u8], |_, &x| x).is_empty());
    }

    #[test]
    fn cache_returns_what_it_stored_and_survives_corruption() {
        let robot = Robot::default_rdb();
        let dir = kit::dir::temp_dir("traj-cache");
        let cache = PathCache::new(dir.path());
        let spec = PathSpec {
            step_deg: 1.0,
            ..PathSpec::new(4.0)
        };
        let mut calls = 0;
        let first = cache.get(&robot, &spec, |_, _| calls += 1);
        assert!(calls > 0);
        let mut calls_again = 0;
        let second = cache.get(&robot, &spec, |_, _| calls_again += 1);
        assert_eq!(calls_again, 0, "second get must come from the cache");
        assert_eq!(first.samples.len(), second.samples.len());
        // Exactly: a run on a cold cache plays what a replay reads back.
        assert_eq!(first, second);
        // Corrupt the entry: it is regenerated, not trusted.
        let file = std::fs::read_dir(&dir)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        std::fs::write(&file, "# rdbd joint path v1\ngarbage\n").unwrap();
        let mut regenerated = 0;
        cache.get(&robot, &spec, |_, _| regenerated += 1);
        assert!(regenerated > 0);
        // A different robot does not hit the same entry.
        let mut other = robot.clone();
        other.links[1].mass += 1.0;
        let mut other_calls = 0;
        cache.get(&other, &spec, |_, _| other_calls += 1);
        assert!(other_calls > 0);
    }

    #[test]
    fn loads_rolling_and_gait_names() {
        let robot = Robot::default_rdb();
        let dir = kit::dir::temp_dir("traj-load");
        let cache = PathCache::new(dir.path());
        let l = load("flip_2", &robot, &cache, Objective::MinArticulation).unwrap();
        assert!(matches!(l.trajectory, Trajectory::Gait(_)));
        let e = load("8mm_fast", &robot, &cache, Objective::MinArticulation).unwrap_err();
        assert!(e.to_string().contains("8mm_fast"), "{e}");
    }
}
