//! How rdb's programs read their input files and write to stdout.
//!
//! Input: every file a user names (`--config`, `--robot`, `--sim-config`,
//! `--replay`, `rdb-log export`/`recover`) and every path cache entry is
//! read through [`read`] or [`read_to_string`]: it must be a regular file
//! once symlinks are followed (not a FIFO, whose open blocks until a writer
//! comes, nor `/dev/zero` or `/dev/urandom`, which never end) and no larger
//! than its kind's [`Bound`], checked before a byte is read; the read itself
//! stops one byte past the bound, so a file that grows while it is read (or
//! a file system that reports a wrong size) cannot exceed it either.
//!
//! Output: `rdbd --print-config | head -1` must end quietly, not panic as
//! `println!` does when the reader has gone: [`outln!`] returns the write's
//! error, and [`is_closed_pipe`] tells a closed pipe (the end of the
//! output) from a real error (a full disk).
//!
//! Output files: [`write_atomically`] writes through a temporary file
//! beside the output, fsynced, then renamed over it, so a full disk or a
//! crash leaves the old file whole; [`same_file`] tells a program that an
//! output it was given is one of its inputs (which the write would destroy);
//! [`move_to_free_name`] gives a file a name no other file has.
//!
//! std and thiserror only: the simulator and rdb-traj use it without
//! linking the shared-memory stack.

use std::fs::{File, Metadata};
use std::io::{self, BufWriter, Read, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};

/// The largest file of one kind a program reads, and how messages name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bound {
    /// What the file is, in messages: "configuration file".
    pub what: &'static str,
    pub max_bytes: u64,
}

const MIB: u64 = 1 << 20;

/// Configurations (with the calibration), robot descriptions and the
/// simulator's parameters: hand-written TOML of a few KiB (the shipped ones
/// are 2 to 7 KiB). 1 MiB leaves room for any comments, and keeps a
/// configuration well inside what a run can publish as a document
/// (`ipc::RUN_DOCUMENT_MAX_BYTES`, 64 MiB).
pub const CONFIG: Bound = Bound {
    what: "configuration file",
    max_bytes: MIB,
};

/// A joint path file (the path cache's entries, `rdb-traj show FILE`):
/// about 150 bytes per sample, 3601 samples at the default 0.1° step (0.5
/// MiB). 64 MiB holds a path at the finest step `rdb-traj gen --step` takes
/// (`PathSpec::MIN_STEP_DEG`, 0.002°: 180 001 samples, about 26 MiB) with
/// room to spare.
pub const PATH_FILE: Bound = Bound {
    what: "path file",
    max_bytes: 64 * MIB,
};

/// A run recording (MCAP, zstd chunks) as `rdbd --replay`, `rdb-log
/// export` and `rdb-log recover` read it: whole, into memory. rdb-log writes
/// about 320 bytes per cycle of a 1 kHz run, so 2 GiB is 1.9 hours of run:
/// the longest the default trajectory plays (`--revolutions 100` of
/// 8mm_10dps, one hour, 1.1 GiB) fits, and a replay of a file at the bound
/// needs about 9 GiB (the file and about 1 KiB per decoded cycle).
pub const RECORDING: Bound = Bound {
    what: "recording",
    max_bytes: 2048 * MIB,
};

/// A data file rdbd wrote and a tool reads back: an experiment folder's
/// state.json, manifest, tables and rolling-angle series, a replay's
/// what-if series (one CSV row per cycle, about 200 bytes: a one-hour run
/// is 0.7 GiB). As large as a recording, so a series of the longest run
/// reads.
pub const DATA_FILE: Bound = Bound {
    what: "data file",
    max_bytes: 2048 * MIB,
};

/// Why an input file was refused.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A FIFO, a device, a directory, a socket.
    #[error("is {kind}, not a regular file")]
    NotRegular { kind: &'static str },
    /// Larger than its kind's bound.
    #[error(
        "is {} ({size} bytes), more than the {} a {} may have",
        size_text(*size),
        size_text(bound.max_bytes),
        bound.what
    )]
    TooLarge { size: u64, bound: Bound },
    /// Passed the bound while it was read: it grew, or its size said less
    /// than it holds (a /proc file's is 0).
    #[error(
        "holds more than the {} a {} may have (more than its size said)",
        size_text(bound.max_bytes),
        bound.what
    )]
    Grew { bound: Bound },
}

impl From<InputError> for io::Error {
    fn from(e: InputError) -> io::Error {
        let kind = match e {
            InputError::NotRegular { .. } => io::ErrorKind::InvalidInput,
            InputError::TooLarge { .. } | InputError::Grew { .. } => io::ErrorKind::FileTooLarge,
        };
        io::Error::new(kind, e)
    }
}

/// `1.0 MiB`, `532 KiB`, `17 bytes`.
fn size_text(bytes: u64) -> String {
    match bytes {
        b if b >= MIB => format!("{:.1} MiB", b as f64 / MIB as f64),
        b if b >= 1024 => format!("{} KiB", b / 1024),
        b => format!("{b} bytes"),
    }
}

/// What a file that is not a regular one is, for [`InputError::NotRegular`].
fn kind_of(meta: &Metadata) -> Option<&'static str> {
    let t = meta.file_type();
    Some(if t.is_file() {
        return None;
    } else if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    })
}

fn check_metadata(meta: &Metadata, bound: Bound) -> Result<u64, InputError> {
    if let Some(kind) = kind_of(meta) {
        return Err(InputError::NotRegular { kind });
    }
    match meta.len() {
        size if size > bound.max_bytes => Err(InputError::TooLarge { size, bound }),
        size => Ok(size),
    }
}

/// Checks, without opening it, that `path` (symlinks followed) is a regular
/// file within `bound`; returns its size. Errors are [`InputError`]s in an
/// `io::Error` (and the usual ones: not found, permission denied); they do
/// not name the path, which the caller's message does.
pub fn check(path: &Path, bound: Bound) -> io::Result<u64> {
    Ok(check_metadata(&std::fs::metadata(path)?, bound)?)
}

/// The bytes of `path`, refused as [`check`] refuses it. Reads at most one
/// byte past the bound whatever the file does meanwhile.
pub fn read(path: &Path, bound: Bound) -> io::Result<Vec<u8>> {
    // Checked before the open: opening a FIFO blocks until a writer comes.
    check(path, bound)?;
    let file = File::open(path)?;
    // Checked again on what was opened, in case the path changed since.
    let size = check_metadata(&file.metadata()?, bound)?;
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(bound.max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > bound.max_bytes {
        return Err(InputError::Grew { bound }.into());
    }
    Ok(bytes)
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(path: &Path, bound: Bound) -> io::Result<String> {
    String::from_utf8(read(path, bound)?)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.utf8_error()))
}

/// Whether `a` and `b` are the same file once symlinks are followed (same
/// device and inode: `./x`, `x`, a symlink or a hard link to it all are);
/// false when either does not exist.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Writes `path` with `write`, through a temporary file in the same
/// directory that is fsynced and then renamed over `path`: a write that
/// fails (a full disk) removes the temporary file and leaves an existing
/// `path` as it was, and a crash leaves the old file or the new one, never
/// half of it. A symlink keeps pointing at the file it names, which is
/// replaced; an existing file's permissions are kept. A `path` that exists
/// and is not a regular file (`/dev/stdout`, a FIFO) is written in place:
/// there is no old content to keep, and a rename would replace the device.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    let target = match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => {
            let mut out = BufWriter::new(File::create(path)?);
            write(&mut out)?;
            return out.flush();
        }
        // The file a symlink names, so the link stays a link.
        Ok(_) => std::fs::canonicalize(path)?,
        Err(e) if e.kind() == io::ErrorKind::NotFound => path.to_owned(),
        Err(e) => return Err(e),
    };
    let tmp = temporary_beside(&target);
    let written = write_and_rename(&tmp, &target, write);
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// `dir/.name.tmp<pid>`: hidden, and one per process.
fn temporary_beside(target: &Path) -> PathBuf {
    let name = target.file_name().unwrap_or_default().to_string_lossy();
    target.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}

fn write_and_rename(
    tmp: &Path,
    target: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    // create_new: never through a file (or symlink) already there.
    let file = File::options().write(true).create_new(true).open(tmp)?;
    if let Ok(old) = std::fs::metadata(target) {
        file.set_permissions(old.permissions())?;
    }
    let mut out = BufWriter::new(file);
    write(&mut out)?;
    let file = out.into_inner().map_err(io::IntoInnerError::into_error)?;
    // On disk before the rename: otherwise a crash can leave the new name
    // on an empty file.
    file.sync_all()?;
    std::fs::rename(tmp, target)?;
    // The rename itself, durable; a directory that cannot be opened for
    // it (no read permission) leaves that to the file system.
    if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Moves `from` to `<dir>/<stem><suffix>`, or `<stem>-1<suffix>`, `-2`…
/// when that is taken, never replacing a file (two runs may finish under
/// the same name): a hard link, which fails if the name exists, then the
/// old name removed. A plain rename where hard links are not supported.
/// Returns the name taken.
pub fn move_to_free_name(from: &Path, dir: &Path, stem: &str, suffix: &str) -> io::Result<PathBuf> {
    for n in 0u32.. {
        let path = match n {
            0 => dir.join(format!("{stem}{suffix}")),
            n => dir.join(format!("{stem}-{n}{suffix}")),
        };
        match std::fs::hard_link(from, &path) {
            Ok(()) => {
                std::fs::remove_file(from)?;
                return Ok(path);
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::Unsupported | io::ErrorKind::PermissionDenied
                ) =>
            {
                if path.exists() {
                    continue;
                }
                std::fs::rename(from, &path)?;
                return Ok(path);
            }
            Err(e) => return Err(e),
        }
    }
    unreachable!("u32 names run out only after 4 billion files")
}

/// Whether `e`, or an error it wraps, is a write into a pipe whose reader
/// has gone (`| head`, `| true`): the end of the output, not a failure.
pub fn is_closed_pipe(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause = Some(e);
    while let Some(c) = cause {
        if c.downcast_ref::<io::Error>()
            .is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe)
        {
            return true;
        }
        cause = c.source();
    }
    false
}

/// `writeln!` to stdout: an `io::Result` where `println!` panics (a closed
/// pipe, a full disk). Callers `?` it and end quietly on [`is_closed_pipe`].
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        ::std::writeln!(::std::io::stdout().lock(), $($arg)*)
    }};
}

/// `write!` to stdout and flush: [`outln!`] without the newline.
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let mut out = ::std::io::stdout().lock();
        ::std::write!(out, $($arg)*).and_then(|()| out.flush())
    }};
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::os::unix::net::UnixListener;
    use std::process::{Command, Stdio};

    const SMALL: Bound = Bound {
        what: "test file",
        max_bytes: 16,
    };

    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    fn input_error(e: &io::Error) -> &InputError {
        e.get_ref()
            .and_then(|e| e.downcast_ref::<InputError>())
            .unwrap_or_else(|| panic!("not an InputError: {e}"))
    }

    #[test]
    fn a_regular_file_within_its_bound_is_read_whole() {
        let d = dir();
        let f = d.path().join("ok.toml");
        std::fs::write(&f, "sixteen bytes..\n").unwrap();
        assert_eq!(check(&f, SMALL).unwrap(), 16);
        assert_eq!(read_to_string(&f, SMALL).unwrap(), "sixteen bytes..\n");
        // A symlink to it is the file.
        let link = d.path().join("link.toml");
        std::os::unix::fs::symlink(&f, &link).unwrap();
        assert_eq!(read(&link, SMALL).unwrap().len(), 16);
    }

    #[test]
    fn a_file_over_its_bound_is_refused_before_it_is_read_with_both_sizes() {
        let d = dir();
        let f = d.path().join("big.toml");
        std::fs::write(&f, [b'#'; 17]).unwrap();
        let e = read(&f, SMALL).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::FileTooLarge);
        assert!(matches!(
            input_error(&e),
            InputError::TooLarge { size: 17, .. }
        ));
        assert_eq!(
            e.to_string(),
            "is 17 bytes (17 bytes), more than the 16 bytes a test file may have"
        );
        let big = InputError::TooLarge {
            size: 100 * MIB,
            bound: CONFIG,
        };
        assert_eq!(
            big.to_string(),
            "is 100.0 MiB (104857600 bytes), more than the 1.0 MiB a configuration file may have"
        );
    }

    #[test]
    fn devices_fifos_directories_and_sockets_are_refused_by_what_they_are() {
        let d = dir();
        let link = d.path().join("zero.csv");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        let fifo = d.path().join("fifo");
        let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success());
        let socket = d.path().join("socket");
        let _listener = UnixListener::bind(&socket).unwrap();
        for (path, kind) in [
            (Path::new("/dev/zero"), "a character device"),
            (Path::new("/dev/urandom"), "a character device"),
            (&link, "a character device"),
            // Refused without being opened: the open would block.
            (&fifo, "a FIFO (named pipe)"),
            (d.path(), "a directory"),
            (&socket, "a socket"),
        ] {
            let e = read(path, CONFIG).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{}", path.display());
            assert_eq!(
                e.to_string(),
                format!("is {kind}, not a regular file"),
                "{}",
                path.display()
            );
            assert!(check(path, RECORDING).is_err());
        }
    }

    #[test]
    fn a_missing_file_is_the_usual_not_found() {
        let e = read(&dir().path().join("missing"), CONFIG).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound);
    }

    /// A file whose size says it fits but whose content goes on (as a
    /// /proc file's does: its size is 0) is read up to one byte past the
    /// bound and refused.
    #[test]
    fn a_file_longer_than_its_size_says_is_cut_at_the_bound_and_refused() {
        let status = Path::new("/proc/self/status");
        assert_eq!(std::fs::metadata(status).unwrap().len(), 0);
        let e = read(status, SMALL).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::FileTooLarge);
        assert!(matches!(input_error(&e), InputError::Grew { .. }), "{e}");
        assert!(read_to_string(status, CONFIG).unwrap().contains("Pid:"));
    }

    #[test]
    fn text_that_is_not_utf8_is_invalid_data() {
        let d = dir();
        let f = d.path().join("latin1.toml");
        std::fs::write(&f, b"name = \"caf\xe9\"").unwrap();
        let e = read_to_string(&f, CONFIG).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
    }

    #[test]
    fn same_file_sees_through_dot_slash_symlinks_and_hard_links() {
        let d = dir();
        let f = d.path().join("run.mcap");
        std::fs::write(&f, "x").unwrap();
        let link = d.path().join("link.mcap");
        std::os::unix::fs::symlink(&f, &link).unwrap();
        let hard = d.path().join("hard.mcap");
        std::fs::hard_link(&f, &hard).unwrap();
        let dotted = d.path().join(".").join("run.mcap");
        for other in [&f, &link, &hard, &dotted] {
            assert!(same_file(&f, other), "{}", other.display());
        }
        let copy = d.path().join("copy.mcap");
        std::fs::write(&copy, "x").unwrap();
        assert!(!same_file(&f, &copy));
        assert!(!same_file(&f, &d.path().join("missing")));
    }

    #[test]
    fn a_failed_atomic_write_leaves_the_old_file_whole_and_no_temporary() {
        let d = dir();
        let f = d.path().join("sim.toml");
        std::fs::write(&f, "old\n").unwrap();
        let e = write_atomically(&f, |w| {
            w.write_all(b"half")?;
            Err(io::Error::from_raw_os_error(28)) // ENOSPC
        })
        .unwrap_err();
        assert_eq!(e.raw_os_error(), Some(28));
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "old\n");
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "{names:?}");

        write_atomically(&f, |w| w.write_all(b"new\n")).unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "new\n");
        let fresh = d.path().join("fresh.csv");
        write_atomically(&fresh, |w| w.write_all(b"a,b\n")).unwrap();
        assert_eq!(std::fs::read_to_string(&fresh).unwrap(), "a,b\n");
    }

    #[test]
    fn an_atomic_write_through_a_symlink_replaces_its_file_and_keeps_the_link() {
        use std::os::unix::fs::PermissionsExt;
        let d = dir();
        let f = d.path().join("real.csv");
        std::fs::write(&f, "old").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o640)).unwrap();
        let link = d.path().join("link.csv");
        std::os::unix::fs::symlink(&f, &link).unwrap();
        write_atomically(&link, |w| w.write_all(b"new")).unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().is_symlink());
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "new");
        let mode = std::fs::metadata(&f).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o640);
        // Not a regular file: written in place, not replaced.
        write_atomically(Path::new("/dev/null"), |w| w.write_all(b"gone")).unwrap();
        assert!(std::fs::metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device());
    }

    #[test]
    fn a_free_name_never_replaces_a_file() {
        let d = dir();
        let mut taken = Vec::new();
        for text in ["first", "second", "third"] {
            let tmp = d.path().join(".tmp");
            std::fs::write(&tmp, text).unwrap();
            taken.push(move_to_free_name(&tmp, d.path(), "report", ".json").unwrap());
            assert!(!tmp.exists());
        }
        let names: Vec<_> = taken
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap())
            .collect();
        assert_eq!(names, ["report.json", "report-1.json", "report-2.json"]);
        assert_eq!(std::fs::read_to_string(&taken[0]).unwrap(), "first");
        assert_eq!(std::fs::read_to_string(&taken[2]).unwrap(), "third");
    }

    #[test]
    fn a_closed_pipe_is_told_apart_from_other_errors_however_wrapped() {
        #[derive(Debug, thiserror::Error)]
        #[error("writing the listing: {0}")]
        struct Wrapped(#[source] io::Error);

        // A real closed pipe: the reader exits before the write.
        let mut child = Command::new("true").stdin(Stdio::piped()).spawn().unwrap();
        let mut pipe = child.stdin.take().unwrap();
        child.wait().unwrap();
        let e = pipe.write_all(b"line\n").unwrap_err();
        assert!(is_closed_pipe(&e));
        let boxed: Box<dyn std::error::Error> = Box::new(Wrapped(e));
        assert!(is_closed_pipe(boxed.as_ref()));
        let full = io::Error::from_raw_os_error(28); // ENOSPC
        assert!(!is_closed_pipe(&full));
        assert!(!is_closed_pipe(&Wrapped(full)));
    }
}
