//! The private IPC domain (directory, /dev/shm prefix) and the one-publisher
//! claim, through the public API every process uses.

use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;

use tempfile::TempDir;

use ipc::{claim_prefix_in, create_node_in, IpcDir, IpcError, ServicePrefix};

/// A nobody uid to own planted files (the tests run as root here and in CI).
const OTHER_UID: u32 = 65534;

/// A fresh private (0700) directory under the system's temp dir.
fn scratch(tag: &str) -> TempDir {
    tempfile::Builder::new()
        .prefix(&format!("rdb-ipc-domain-{tag}-"))
        .permissions(fs::Permissions::from_mode(0o700))
        .tempdir()
        .unwrap()
}

/// Removes a scratch domain: its directory, and its files in /dev/shm
/// (`global_mgmt` outlives every node).
fn remove_domain(base: TempDir, dir: &IpcDir) {
    for e in fs::read_dir(ipc::domain::SHM_DIR).unwrap().flatten() {
        if e.file_name()
            .to_string_lossy()
            .starts_with(dir.file_prefix())
        {
            let _ = fs::remove_file(e.path());
        }
    }
    base.close().unwrap();
}

fn is_root() -> bool {
    nix::unistd::geteuid().is_root()
}

#[test]
fn a_node_keeps_its_files_in_the_private_directory_and_its_shared_memory_private() {
    let tmp = scratch("node");
    let base = tmp.path();
    let dir = IpcDir::at(&base.join("ipc")).unwrap();
    let (node, _) = create_node_in(&dir, "domain-test").unwrap();
    let prefix = ServicePrefix::unique("domain");
    let _state = ipc::state_publisher(&node, &prefix).unwrap();
    let _events = ipc::event_subscriber(&node, &prefix, ipc::SubscribeOptions::EVENTS).unwrap();

    assert!(dir.path().join("nodes").is_dir(), "iceoryx2's node files");
    assert!(
        dir.path().join("services").is_dir(),
        "iceoryx2's service files"
    );
    let ours: Vec<_> = fs::read_dir(ipc::domain::SHM_DIR)
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(dir.file_prefix())
        })
        .map(|e| (e.path(), fs::metadata(e.path()).unwrap()))
        .collect();
    assert!(
        ours.iter()
            .any(|(p, _)| p.to_string_lossy().ends_with(".global_mgmt")),
        "{ours:?}"
    );
    assert!(
        ours.len() >= 3,
        "global_mgmt, the services' segments: {ours:?}"
    );
    for (path, meta) in &ours {
        assert_eq!(meta.uid(), nix::unistd::geteuid().as_raw());
        assert_eq!(
            meta.mode() & 0o077,
            0,
            "{} is open to others: {:o}",
            path.display(),
            meta.mode()
        );
    }
    drop((_state, _events, node));
    remove_domain(tmp, &dir);
}

#[test]
fn a_shared_memory_file_of_our_prefix_that_another_user_owns_is_refused() {
    if !is_root() {
        eprintln!("skipped: planting a file of another uid needs root");
        return;
    }
    let tmp = scratch("planted");
    let base = tmp.path();
    let dir = IpcDir::at(&base.join("ipc")).unwrap();
    let planted = Path::new(ipc::domain::SHM_DIR).join(format!(
        "{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
        dir.file_prefix()
    ));
    fs::write(&planted, [0u8; 16]).unwrap();
    std::os::unix::fs::chown(&planted, Some(OTHER_UID), Some(OTHER_UID)).unwrap();
    let result = create_node_in(&dir, "domain-test");
    fs::remove_file(&planted).unwrap();
    let e = result.expect_err("a planted file is refused").to_string();
    assert!(e.contains(&planted.display().to_string()), "{e}");
    assert!(e.contains(&format!("(uid {OTHER_UID})")), "{e}");
    assert!(e.contains("remove them as root"), "{e}");
    // With it gone, the domain works.
    drop(create_node_in(&dir, "domain-test").unwrap());
    remove_domain(tmp, &dir);
}

#[test]
fn a_directory_of_another_user_is_refused_with_what_to_do() {
    if !is_root() {
        eprintln!("skipped: making a directory of another uid needs root");
        return;
    }
    let tmp = scratch("theirs");
    let base = tmp.path();
    let theirs = base.join("ipc");
    fs::create_dir(&theirs).unwrap();
    fs::set_permissions(&theirs, fs::Permissions::from_mode(0o700)).unwrap();
    std::os::unix::fs::chown(&theirs, Some(OTHER_UID), Some(OTHER_UID)).unwrap();
    let e = IpcDir::at(&theirs).unwrap_err();
    assert!(matches!(e, IpcError::UnsafeDir { .. }), "{e:?}");
    let e = e.to_string();
    assert!(
        e.contains(&format!("belongs to uid {OTHER_UID}, not to this user")),
        "{e}"
    );
    assert!(e.contains("RDB_IPC_DIR"), "{e}");
    tmp.close().unwrap();
}

#[test]
fn a_prefix_has_one_publisher_until_it_lets_go() {
    let tmp = scratch("claim");
    let base = tmp.path();
    let dir = IpcDir::at(&base.join("ipc")).unwrap();
    let prefix = ServicePrefix::new("lab/rdb").unwrap();
    let first = claim_prefix_in(&dir, &prefix).unwrap();
    assert_eq!(
        fs::read_to_string(first.path()).unwrap(),
        format!("{}\n", std::process::id())
    );

    let e = claim_prefix_in(&dir, &prefix).unwrap_err();
    match &e {
        IpcError::PrefixInUse { prefix: p, pid, .. } => {
            assert_eq!(p, "lab/rdb");
            assert_eq!(*pid, Some(std::process::id()));
        }
        other => panic!("{other:?}"),
    }
    let text = e.to_string();
    assert!(text.contains("prefix \"lab/rdb\" is in use"), "{text}");
    assert!(
        text.contains(&format!("pid {}", std::process::id())),
        "{text}"
    );
    // Another prefix is another claim.
    let other = claim_prefix_in(&dir, &ServicePrefix::new("lab/rdb2").unwrap()).unwrap();

    let path = first.path().to_owned();
    drop(first);
    assert!(!path.exists(), "an orderly owner removes its lock file");
    let again = claim_prefix_in(&dir, &prefix).unwrap();
    drop((again, other));
    tmp.close().unwrap();
}
