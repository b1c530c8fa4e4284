//! A fresh directory per test (tempfile): removed when the test passes, kept
//! when it fails, because an end-to-end failure is read from what the
//! processes left there (rdbd's report, rdb-log's files, truth logs).

use std::path::Path;

use tempfile::TempDir;

/// A directory of one test; derefs to its path.
#[derive(Debug)]
pub struct TestDir(TempDir);

/// A new empty directory `rdb-<tag>-XXXXXX` under the system's temp dir.
pub fn temp_dir(tag: &str) -> TestDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("rdb-{tag}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("cannot create a temp dir for {tag}: {e}"));
    TestDir(dir)
}

impl TestDir {
    /// The directory's path.
    pub fn path(&self) -> &Path {
        self.0.path()
    }
}

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        self.0.path()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.disable_cleanup(true);
            eprintln!("test failed: kept {}", self.0.path().display());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn a_passing_tests_dir_is_removed_and_a_failing_tests_kept() {
        let passed = temp_dir("kit-pass");
        let path = passed.path().to_owned();
        assert!(path.is_dir());
        drop(passed);
        assert!(!path.exists());

        let failed = std::panic::catch_unwind(|| {
            let d = temp_dir("kit-fail");
            std::panic::panic_any(d.path().to_owned())
        })
        .unwrap_err();
        let path = failed.downcast::<PathBuf>().unwrap();
        assert!(path.is_dir(), "kept for debugging");
        std::fs::remove_dir_all(*path).unwrap();
    }
}
