//! The configuration file a calibration writes into: the text to start from
//! (the file, completed, or the shipped configuration), the edit of
//! `[calibration.pots]` (with toml_edit, so that comments and layout stay),
//! and the write through a temporary file.

use crate::config::{Config, ConfigError, DEFAULT_CONFIG_TOML};
use drivers::calibration::Pots;
use drivers::{Calibration, CalibrationError};
use std::path::{Path, PathBuf};

/// What is wrong with a configuration text.
#[derive(Debug, thiserror::Error)]
pub enum ConfigTextError {
    /// rdbd's own sections do not load (the message names the key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Not TOML (the message shows where).
    #[error(transparent)]
    Toml(#[from] toml_edit::TomlError),
    /// The `[calibration]` section does not load (the message names the key).
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// There is no `[calibration.pots]` table to write into.
    #[error("no [calibration.pots] table")]
    NoPotsTable,
    /// `[calibration.pots]` lacks this key.
    #[error("no calibration.pots.{0}")]
    NoPotsKey(&'static str),
    /// The edited text loads other pots than those written: the edit is
    /// wrong, so nothing is written.
    #[error("the written pots read back as {found:?}, not {wanted:?}")]
    ReadBack { found: Pots, wanted: Pots },
}

/// Why the configuration file cannot be calibrated. Each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file exists but cannot be read: check its permissions.
    #[error("--config {name}: {source}")]
    Read {
        name: String,
        source: std::io::Error,
    },
    /// The file is not a configuration rdbd loads: fix it, or calibrate into
    /// a new file.
    #[error("--config {name}: {source}")]
    Invalid {
        name: String,
        // Boxed: the text errors are large, and this one is rare.
        source: Box<ConfigTextError>,
    },
    /// The new text could not be written (directory missing or read-only);
    /// the file is as it was.
    #[error("writing {}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The file to calibrate, read and checked before the board is opened.
#[derive(Debug, Clone)]
pub struct ConfigFile {
    pub path: PathBuf,
    /// The path as messages name it.
    pub name: String,
    /// Whether the file exists (its other settings are kept); if not, it is
    /// created from the shipped configuration.
    pub existed: bool,
    /// The text the pots are written into ([`base_config_text`]).
    pub text: String,
    /// The current calibration, from `text`.
    pub calibration: Calibration,
    /// The daemon sections, from `text`.
    pub config: Config,
}

impl ConfigFile {
    /// Reads `path` (a missing file is fine) and checks its text.
    pub fn load(path: &Path) -> Result<ConfigFile, ConfigFileError> {
        let name = path.display().to_string();
        let existing = match files::read_to_string(path, files::CONFIG) {
            Ok(t) => Some(t),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(source) => return Err(ConfigFileError::Read { name, source }),
        };
        let text = base_config_text(existing.as_deref(), &name)?;
        let invalid = |source: ConfigTextError| ConfigFileError::Invalid {
            name: name.clone(),
            source: Box::new(source),
        };
        let calibration = Calibration::from_toml_str(&text).map_err(|e| invalid(e.into()))?;
        let config = Config::from_toml_str(&text).map_err(|e| invalid(e.into()))?;
        // Before the session, not after the operator's measurements: a
        // read-only place would lose them at the end.
        probe_writable(path)?;
        Ok(ConfigFile {
            path: path.to_owned(),
            name,
            existed: existing.is_some(),
            text,
            calibration,
            config,
        })
    }

    /// Writes the file with `pots` in `[calibration.pots]` ([`with_pots`]).
    pub fn write_pots(&self, pots: &Pots) -> Result<(), ConfigFileError> {
        let text = with_pots(&self.text, pots).map_err(|source| ConfigFileError::Invalid {
            name: self.name.clone(),
            source: Box::new(source),
        })?;
        write_atomically(&self.path, &text)
    }
}

/// The text of a configuration file to calibrate: `existing` (the file's
/// contents, if it exists) checked and completed with the shipped
/// `[calibration]` section if it has none; the shipped configuration
/// otherwise. `name` names the file in errors.
pub fn base_config_text(existing: Option<&str>, name: &str) -> Result<String, ConfigFileError> {
    base_text(existing).map_err(|source| ConfigFileError::Invalid {
        name: name.to_string(),
        source: Box::new(source),
    })
}

fn base_text(existing: Option<&str>) -> Result<String, ConfigTextError> {
    let text = match existing {
        None => format!(
            "{DEFAULT_CONFIG_TOML}\n{}",
            drivers::DEFAULT_CALIBRATION_TOML
        ),
        Some(t) => {
            Config::from_toml_str(t)?;
            let doc: toml_edit::DocumentMut = t.parse()?;
            if doc.contains_key("calibration") {
                t.to_string()
            } else {
                let sep = if t.ends_with('\n') { "\n" } else { "\n\n" };
                format!("{t}{sep}{}", drivers::DEFAULT_CALIBRATION_TOML)
            }
        }
    };
    Calibration::from_toml_str(&text)?;
    Ok(text)
}

/// `text` with `[calibration.pots]` `zero_counts` and `gain_deg_per_count`
/// replaced by `pots`; everything else (other keys, comments, layout) kept.
/// The result is checked to load as rdbd's configuration.
pub fn with_pots(text: &str, pots: &Pots) -> Result<String, ConfigTextError> {
    let mut doc: toml_edit::DocumentMut = text.parse()?;
    let table = doc
        .get_mut("calibration")
        .and_then(|c| c.get_mut("pots"))
        .and_then(|p| p.as_table_like_mut())
        .ok_or(ConfigTextError::NoPotsTable)?;
    for (key, values) in [
        ("zero_counts", pots.zero_counts),
        ("gain_deg_per_count", pots.gain_deg_per_count),
    ] {
        let mut array: toml_edit::Array = values.iter().copied().collect();
        let item = table.get_mut(key).ok_or(ConfigTextError::NoPotsKey(key))?;
        if let Some(old) = item.as_value() {
            // Keep a trailing comment on the line.
            *array.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(toml_edit::Value::Array(array));
    }
    let out = doc.to_string();
    Config::from_toml_str(&out)?;
    let back = Calibration::from_toml_str(&out)?;
    if back.pots() != pots {
        return Err(ConfigTextError::ReadBack {
            found: *back.pots(),
            wanted: *pots,
        });
    }
    Ok(out)
}

/// The file a write to `path` replaces: a symlink's target (the link is
/// kept), else `path` itself.
fn target_of(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

/// The temporary file beside `target` that [`write_atomically`] renames.
fn temporary_for(target: &Path) -> PathBuf {
    let mut tmp = target.as_os_str().to_owned();
    tmp.push(".rdbd-calibrate-tmp");
    PathBuf::from(tmp)
}

/// Creates and removes the temporary file [`write_atomically`] will write:
/// whether the file can be written, known before the session.
fn probe_writable(path: &Path) -> Result<(), ConfigFileError> {
    let tmp = temporary_for(&target_of(path));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|_| std::fs::remove_file(&tmp))
        .map_err(|source| ConfigFileError::Write {
            path: path.to_owned(),
            source,
        })
}

/// Writes `text` to `path` through a temporary file in the same directory,
/// synced, and a rename, so that a crash never leaves half a file. A
/// symlink's target is written (the link stays a link) and an existing
/// file keeps its permissions.
pub fn write_atomically(path: &Path, text: &str) -> Result<(), ConfigFileError> {
    use std::io::Write;
    let target = target_of(path);
    let tmp = temporary_for(&target);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        if let Ok(old) = std::fs::metadata(&target) {
            f.set_permissions(old.permissions())?;
        }
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, &target)
    };
    write().map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        ConfigFileError::Write {
            path: path.to_owned(),
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EDITED: &str = "# my rig\n\n[calibration.pots]\n# zero per joint\nzero_counts = [1.0, 2.0, 3.0] # keep me\ngain_deg_per_count = [0.1, 0.1, 0.1]\n";

    fn pots(z: [f64; 3], g: [f64; 3]) -> Pots {
        Pots {
            zero_counts: z,
            gain_deg_per_count: g,
        }
    }

    #[test]
    fn writing_the_pots_keeps_the_rest_of_the_file() {
        let base = base_config_text(None, "new.toml").unwrap();
        let text = base
            .replace(
                "# Proportional gain per joint",
                "# Proportional gain per joint (mine)",
            )
            .replace(
                "kp_per_deg = [0.1, 0.1, 0.1]",
                "kp_per_deg = [0.2, 0.1, 0.1]",
            )
            .replace(
                "zero_counts = [1700.0, 1700.0, 1700.0]",
                "zero_counts = [1700.0, 1700.0, 1700.0] # old",
            );
        let p = pots([1699.5, 2010.25, 3000.0], [0.1000123, -0.08, 0.0995]);
        let out = with_pots(&text, &p).unwrap();
        assert!(
            out.contains("zero_counts = [1699.5, 2010.25, 3000.0] # old"),
            "{out}"
        );
        assert!(
            out.contains("gain_deg_per_count = [0.1000123, -0.08, 0.0995]"),
            "{out}"
        );
        // Everything but the two lines is unchanged.
        let changed: Vec<_> = text
            .lines()
            .zip(out.lines())
            .filter(|(a, b)| a != b)
            .collect();
        assert_eq!(changed.len(), 2, "{changed:?}");
        assert_eq!(text.lines().count(), out.lines().count());
        assert_eq!(Calibration::from_toml_str(&out).unwrap().pots(), &p);
        assert_eq!(
            Config::from_toml_str(&out).unwrap().control.kp_per_deg[0],
            0.2
        );
    }

    #[test]
    fn base_config_completes_or_refuses_existing_files() {
        let shipped = base_config_text(None, "x").unwrap();
        assert!(Config::from_toml_str(&shipped).is_ok());
        let daemon_only = DEFAULT_CONFIG_TOML;
        let t = base_config_text(Some(daemon_only), "mine.toml").unwrap();
        assert!(t.starts_with(daemon_only));
        assert_eq!(
            Calibration::from_toml_str(&t).unwrap(),
            Calibration::default()
        );
        let e = base_config_text(Some("[control]\nkp = 1\n"), "bad.toml").unwrap_err();
        assert!(e.to_string().contains("--config bad.toml"), "{e}");
        let e = base_config_text(
            Some(&format!("{DEFAULT_CONFIG_TOML}\n{EDITED}")),
            "half.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("half.toml"), "{e}");
    }

    #[test]
    fn a_new_file_starts_from_the_shipped_configuration_and_is_kept_next_time() {
        let dir = kit::dir::temp_dir("calibrate-config-file");
        let path = dir.join("rig.toml");
        let new = ConfigFile::load(&path).unwrap();
        assert!(!new.existed);
        assert_eq!(new.calibration, Calibration::default());
        let p = pots([1699.5, 2010.25, 3000.0], [0.1000123, -0.08, 0.0995]);
        new.write_pots(&p).unwrap();
        let again = ConfigFile::load(&path).unwrap();
        assert!(again.existed);
        assert_eq!(again.calibration.pots(), &p);
        assert!(!dir.join("rig.toml.rdbd-calibrate-tmp").exists());
        let e = write_atomically(&dir.join("missing").join("x.toml"), "")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("writing ") && e.contains("x.toml"), "{e}");
    }

    /// Review (2026-12-25): an unwritable place was found only after the
    /// whole session (the operator's measurements lost), a symlinked
    /// configuration was replaced by a plain file and a 600 file came back
    /// 644.
    #[test]
    fn the_file_is_known_writable_before_the_session_and_keeps_its_link_and_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = kit::dir::temp_dir("calibrate-config-link");
        let real = dir.join("real.toml");
        std::fs::write(&real, base_config_text(None, "real.toml").unwrap()).unwrap();
        std::fs::set_permissions(&real, std::fs::Permissions::from_mode(0o600)).unwrap();
        let link = dir.join("link.toml");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        let file = ConfigFile::load(&link).unwrap();
        let p = pots([1699.5, 2010.25, 3000.0], [0.1000123, -0.08, 0.0995]);
        file.write_pots(&p).unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(ConfigFile::load(&real).unwrap().calibration.pots(), &p);
        let mode = std::fs::metadata(&real).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        // A directory that cannot take the file: refused at load, by name.
        let e = ConfigFile::load(&dir.join("missing").join("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("writing ") && e.contains("x.toml"), "{e}");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            2,
            "no probe left"
        );
    }
}
