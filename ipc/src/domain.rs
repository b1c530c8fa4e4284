//! Where iceoryx2 keeps its resources, and who may touch them.
//!
//! iceoryx2's default root (`/tmp/iceoryx2`) is shared by every user, so
//! another user who creates it first can block rdbd's start and reach its
//! services; and its `global_mgmt` segment in `/dev/shm` is world-writable.
//! So every rdb process ([`crate::create_node`]) uses:
//!
//! * a private root directory: `$RDB_IPC_DIR`, else `/tmp/rdb-iceoryx2-<uid>`,
//!   owned by this user, mode 0700 (created so when absent). iceoryx2 puts
//!   its service and node files, and the node monitors (file locks), there,
//!   and rdbd its publisher lock ([`crate::claim_prefix`]). A directory that
//!   is another user's, or open to others, is refused, never repaired;
//! * a per-user file prefix for what iceoryx2 keeps in POSIX shared memory,
//!   which Linux puts flat in `/dev/shm` and no directory can hold:
//!   `rdb<uid>_<hash of the root>_`. A file there with that prefix that
//!   another user owns is refused (it was planted), and our own files lose
//!   any group and other permission bits (`global_mgmt` is created 0666).

use std::fs;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString};

use crate::service::IpcError;

/// Environment variable naming the private directory of every rdb process
/// (default `/tmp/rdb-iceoryx2-<uid>`). Every process that should meet
/// must be given the same one, as with `RDB_IPC_PREFIX`.
pub const DIR_ENV: &str = "RDB_IPC_DIR";

/// Where POSIX shared memory lives on Linux (`shm_open`).
pub const SHM_DIR: &str = "/dev/shm";

/// How many planted files an error lists by name.
const LISTED: usize = 5;

/// A checked private directory and the shared-memory file prefix that goes
/// with it: the iceoryx2 domain of one user.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcDir {
    path: PathBuf,
    file_prefix: String,
}

fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

fn io_err(what: &'static str, path: &Path, source: std::io::Error) -> IpcError {
    IpcError::Io {
        what,
        path: path.to_owned(),
        source,
    }
}

fn unsafe_dir(dir: &Path, problem: String, fix: String) -> IpcError {
    IpcError::UnsafeDir {
        dir: dir.to_owned(),
        problem,
        fix,
    }
}

/// FNV-1a, 32 bits: a short stable name for a directory (not a secret).
fn fnv32(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5, |h, b| {
        (h ^ u32::from(*b)).wrapping_mul(0x0100_0193)
    })
}

impl IpcDir {
    /// `/tmp/rdb-iceoryx2-<uid>`: fixed, so every process of a user finds
    /// it whatever its environment (a login shell, sudo, a service).
    pub fn default_path() -> PathBuf {
        PathBuf::from(format!("/tmp/rdb-iceoryx2-{}", euid()))
    }

    /// `$RDB_IPC_DIR` if set and non-empty, else [`IpcDir::default_path`];
    /// checked as [`IpcDir::at`] does.
    pub fn from_env() -> Result<IpcDir, IpcError> {
        match std::env::var_os(DIR_ENV) {
            Some(v) if !v.is_empty() => IpcDir::at(Path::new(&v)),
            _ => IpcDir::at(&IpcDir::default_path()),
        }
    }

    /// `path` as this user's private directory: created (mode 0700) if
    /// absent; refused unless it is a directory (not a symlink) owned by
    /// this user with no permission for group or others, and every
    /// directory above it can be changed only by this user or root (or is
    /// sticky, as /tmp). The error says what to do.
    pub fn at(path: &Path) -> Result<IpcDir, IpcError> {
        if !path.is_absolute() {
            return Err(unsafe_dir(
                path,
                "is not an absolute path".into(),
                format!("set {DIR_ENV} to an absolute path, the same for every rdb process"),
            ));
        }
        let meta = match fs::symlink_metadata(path) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                // umask can only take bits away from 0700. A directory made
                // by someone else meanwhile fails here or in the check below.
                fs::DirBuilder::new()
                    .recursive(true)
                    .mode(0o700)
                    .create(path)
                    .map_err(|e| io_err("creating the IPC directory", path, e))?;
                fs::symlink_metadata(path)
                    .map_err(|e| io_err("reading the IPC directory", path, e))?
            }
            Err(e) => return Err(io_err("reading the IPC directory", path, e)),
        };
        let me = euid();
        let elsewhere = format!(
            "or set {DIR_ENV} to a directory of your own (mode 700), the same for every rdb process"
        );
        if !meta.file_type().is_dir() {
            return Err(unsafe_dir(
                path,
                "is not a directory (a symlink or a file)".into(),
                format!("remove it, {elsewhere}"),
            ));
        }
        if meta.uid() != me {
            return Err(unsafe_dir(
                path,
                format!(
                    "belongs to uid {}, not to this user (uid {me}): another user made it, \
                     perhaps to reach or block rdb's shared memory",
                    meta.uid()
                ),
                format!(
                    "have it removed (by its owner or root: rm -r {}), {elsewhere}",
                    path.display()
                ),
            ));
        }
        let mode = meta.mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(unsafe_dir(
                path,
                format!("is open to other users (mode {mode:o})"),
                format!("chmod 700 {}", path.display()),
            ));
        }
        let canonical =
            fs::canonicalize(path).map_err(|e| io_err("resolving the IPC directory", path, e))?;
        for parent in canonical.ancestors().skip(1) {
            let m = fs::metadata(parent)
                .map_err(|e| io_err("reading a parent of the IPC directory", parent, e))?;
            let writable_by_others = m.mode() & 0o022 != 0 && m.mode() & 0o1000 == 0;
            if (m.uid() != 0 && m.uid() != me) || writable_by_others {
                return Err(unsafe_dir(
                    path,
                    format!(
                        "lies in {}, which another user can change (owner uid {}, mode {:o})",
                        parent.display(),
                        m.uid(),
                        m.mode() & 0o7777
                    ),
                    format!(
                        "use a directory whose parents only you or root can change: {elsewhere}"
                    ),
                ));
            }
        }
        let file_prefix = format!("rdb{me}_{:08x}_", fnv32(canonical.as_os_str().as_bytes()));
        Ok(IpcDir {
            path: canonical,
            file_prefix,
        })
    }

    /// The directory (canonical).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The prefix of this domain's files in `/dev/shm`.
    pub fn file_prefix(&self) -> &str {
        &self.file_prefix
    }

    /// iceoryx2's configuration for this domain: its defaults, with this
    /// root and file prefix (no iceoryx2.toml is read).
    pub fn config(&self) -> Result<Config, IpcError> {
        let bad = |detail: String| IpcError::InvalidName {
            name: self.path.display().to_string(),
            detail,
        };
        let mut root = self.path.as_os_str().as_bytes().to_vec();
        root.push(b'/');
        let root = iceoryx2::prelude::Path::new(&root).map_err(|e| bad(format!("{e:?}")))?;
        let prefix =
            FileName::new(self.file_prefix.as_bytes()).map_err(|e| bad(format!("{e:?}")))?;
        let mut cfg = Config::default();
        cfg.global.set_root_path(&root);
        cfg.global.prefix = prefix;
        Ok(cfg)
    }

    /// [`check_shm`] for this domain's prefix.
    pub fn check_shm(&self) -> Result<(), IpcError> {
        check_shm(&self.file_prefix)
    }
}

/// Looks at this domain's files in `/dev/shm` (names starting with
/// `file_prefix`): refuses if another user owns any (planted, to be opened
/// by us), and takes group and other permission bits off our own.
pub fn check_shm(file_prefix: &str) -> Result<(), IpcError> {
    let shm = Path::new(SHM_DIR);
    let entries = match fs::read_dir(shm) {
        Ok(e) => e,
        // No /dev/shm: iceoryx2 will say so itself.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err("listing shared memory", shm, e)),
    };
    let me = euid();
    let mut foreign = Vec::new();
    for entry in entries.flatten() {
        if !entry
            .file_name()
            .as_bytes()
            .starts_with(file_prefix.as_bytes())
        {
            continue;
        }
        let path = entry.path();
        // Gone since the listing: a process of ours removed it.
        let Ok(meta) = fs::symlink_metadata(&path) else {
            continue;
        };
        if meta.uid() != me {
            foreign.push(format!("{} (uid {})", path.display(), meta.uid()));
        } else if meta.file_type().is_file() && meta.mode() & 0o077 != 0 {
            // Owner bits stay: iceoryx2 marks a segment still being set up
            // by its owner bits alone.
            let tight = fs::Permissions::from_mode(meta.mode() & 0o700);
            if let Err(e) = fs::set_permissions(&path, tight) {
                if e.kind() != std::io::ErrorKind::NotFound {
                    return Err(io_err("taking others' access off", &path, e));
                }
            }
        }
    }
    if foreign.is_empty() {
        return Ok(());
    }
    let n = foreign.len();
    let mut files = foreign
        .into_iter()
        .take(LISTED)
        .collect::<Vec<_>>()
        .join(", ");
    if n > LISTED {
        files.push_str(&format!(" and {} more", n - LISTED));
    }
    Err(IpcError::ForeignFiles {
        prefix: file_prefix.to_owned(),
        files,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh private (0700) directory under the system's temp dir.
    fn scratch(tag: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("rdb-ipcdir-{tag}-"))
            .permissions(fs::Permissions::from_mode(0o700))
            .tempdir()
            .unwrap()
    }

    #[test]
    fn an_absent_directory_is_created_private_and_a_prefix_names_user_and_directory() {
        let tmp = scratch("new");
        let base = tmp.path();
        let d = IpcDir::at(&base.join("ipc")).unwrap();
        let m = fs::metadata(d.path()).unwrap();
        assert_eq!(m.mode() & 0o777, 0o700);
        assert!(d.file_prefix().starts_with(&format!("rdb{}_", euid())));
        let again = IpcDir::at(&base.join("ipc/")).unwrap();
        assert_eq!(again, d, "the same directory gives the same prefix");
        let other = IpcDir::at(&base.join("ipc2")).unwrap();
        assert_ne!(other.file_prefix(), d.file_prefix());
        tmp.close().unwrap();
    }

    #[test]
    fn an_open_directory_a_symlink_and_a_relative_path_are_refused_with_what_to_do() {
        let tmp = scratch("bad");
        let base = tmp.path();
        let open = base.join("open");
        fs::DirBuilder::new().mode(0o700).create(&open).unwrap();
        fs::set_permissions(&open, fs::Permissions::from_mode(0o777)).unwrap();
        let e = IpcDir::at(&open).unwrap_err().to_string();
        assert!(e.contains("open to other users (mode 777)"), "{e}");
        assert!(e.contains(&format!("chmod 700 {}", open.display())), "{e}");
        // Left as it was: refused, not repaired.
        assert_eq!(fs::metadata(&open).unwrap().mode() & 0o777, 0o777);

        let link = base.join("link");
        std::os::unix::fs::symlink(&open, &link).unwrap();
        let e = IpcDir::at(&link).unwrap_err().to_string();
        assert!(
            e.contains("is not a directory (a symlink or a file)"),
            "{e}"
        );

        let e = IpcDir::at(Path::new("relative/dir"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("absolute path"), "{e}");
        tmp.close().unwrap();
    }

    #[test]
    fn a_directory_under_a_world_writable_parent_is_refused() {
        let tmp = scratch("parent");
        let base = tmp.path();
        fs::set_permissions(base, fs::Permissions::from_mode(0o777)).unwrap();
        let e = IpcDir::at(&base.join("ipc")).unwrap_err().to_string();
        assert!(e.contains("which another user can change"), "{e}");
        assert!(e.contains(&base.display().to_string()), "{e}");
        // Sticky, as /tmp: others cannot rename or remove what is ours.
        fs::set_permissions(base, fs::Permissions::from_mode(0o1777)).unwrap();
        IpcDir::at(&base.join("ipc")).unwrap();
        tmp.close().unwrap();
    }

    #[test]
    fn our_shared_memory_files_lose_group_and_other_bits() {
        let tmp = scratch("shm");
        let d = IpcDir::at(tmp.path()).unwrap();
        let f = Path::new(SHM_DIR).join(format!("{}test_mode", d.file_prefix()));
        fs::write(&f, b"x").unwrap();
        fs::set_permissions(&f, fs::Permissions::from_mode(0o666)).unwrap();
        d.check_shm().unwrap();
        let mode = fs::metadata(&f).unwrap().mode() & 0o777;
        fs::remove_file(&f).unwrap();
        assert_eq!(mode, 0o600);
        tmp.close().unwrap();
    }
}
