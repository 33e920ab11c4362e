//! The ingest choices on the machine's real file systems: the temp folder (ext4 or tmpfs here:
//! no reflink, so `auto` copies and `link` hard-links) and `/dev/shm` as another file system.
//! Where the temp folder can reflink, the tests accept a reflink where they expect a copy or a
//! link (the reflink itself is tested on XFS by `tests/source_mode.rs`).

use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;

use super::*;
use crate::store::test_support::seeded_bytes;
use crate::store::tree::hash_dir;

fn setup() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("store")).unwrap();
    (dir, store)
}

fn mode(path: &Path) -> u32 {
    fs::metadata(path).unwrap().permissions().mode() & 0o777
}

fn same_inode(a: &Path, b: &Path) -> bool {
    let (a, b) = (fs::metadata(a).unwrap(), fs::metadata(b).unwrap());
    (a.dev(), a.ino()) == (b.dev(), b.ino())
}

#[test]
fn every_mode_gives_put_files_digest_and_a_read_only_object() {
    for mode_used in [IngestMode::Copy, IngestMode::Auto, IngestMode::Link] {
        let (dir, store) = setup();
        let file = dir.path().join("bag.mcap");
        let bytes = seeded_bytes(3, 3 * 1024 * 1024 + 17);
        fs::write(&file, &bytes).unwrap();
        let (digest, report) = store.import_file(&file, mode_used).unwrap();
        assert_eq!(digest, Digest::from(blake3::hash(&bytes)), "{mode_used:?}");
        assert_eq!(store.read(&digest).unwrap(), bytes);
        assert_eq!(mode(&store.object_path(&digest)), 0o444);
        assert_eq!(
            report.present + report.reflink + report.hardlink + report.copy,
            1
        );
        assert_eq!(report.new_bytes, bytes.len() as u64);
        match mode_used {
            IngestMode::Copy => {
                assert_eq!(report.copy, 1, "{report:?}");
                assert!(!same_inode(&file, &store.object_path(&digest)));
                assert_eq!(report.copied_bytes, bytes.len() as u64);
                assert_eq!(mode(&file), 0o644, "copy leaves the user's file alone");
            }
            IngestMode::Auto => {
                assert_eq!(report.hardlink, 0, "auto never links: {report:?}");
                assert!(!same_inode(&file, &store.object_path(&digest)));
                assert_eq!(report.reflink_unavailable.is_some(), report.copy == 1);
                assert_eq!(mode(&file), 0o644, "auto leaves the user's file alone");
            }
            IngestMode::Link if report.reflink == 0 => {
                assert_eq!(report.hardlink, 1, "{report:?}");
                assert!(same_inode(&file, &store.object_path(&digest)));
                assert_eq!(fs::metadata(&file).unwrap().nlink(), 2);
                assert_eq!(mode(&file), 0o444, "the original is the object: read-only");
                assert_eq!(report.copied_bytes, 0);
            }
            IngestMode::Link => {}
        }
        // Nothing is left in tmp/ and a second import finds the object.
        assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
        let (again, report) = store.import_file(&file, mode_used).unwrap();
        assert_eq!((again, report.present), (digest, 1));
        assert!(report.summary().contains("already in the store"));
    }
}

#[test]
fn folders_get_put_dirs_digest_in_every_mode() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("bag");
    fs::create_dir_all(source.join("sub")).unwrap();
    fs::write(
        source.join("metadata.yaml"),
        b"rosbag2_bagfile_information: {}\n",
    )
    .unwrap();
    fs::write(source.join("sub/bag_0.mcap"), seeded_bytes(9, 200_000)).unwrap();
    fs::write(source.join("tool.sh"), b"#!/bin/sh\n").unwrap();
    fs::set_permissions(source.join("tool.sh"), fs::Permissions::from_mode(0o755)).unwrap();
    let expected = hash_dir(&source).unwrap();
    for mode_used in [IngestMode::Copy, IngestMode::Auto, IngestMode::Link] {
        let store = Store::open(&dir.path().join(format!("store-{mode_used:?}"))).unwrap();
        let (digest, report) = store.import_dir(&source, mode_used).unwrap();
        assert_eq!(digest, expected, "{mode_used:?}");
        assert!(store.is_complete(&digest).unwrap());
        assert_eq!(
            report.present + report.reflink + report.hardlink + report.copy,
            3
        );
        if mode_used == IngestMode::Link && report.reflink == 0 {
            // The executable is copied: a read-only link would clear its executable bit.
            assert_eq!((report.hardlink, report.copy), (2, 1), "{report:?}");
            let reason = report.hardlink_unavailable.as_deref().unwrap();
            assert!(reason.contains("executable"), "{reason}");
            assert_eq!(mode(&source.join("tool.sh")), 0o755);
        }
    }
    // Linking made the originals read-only, which changes no digest.
    assert_eq!(hash_dir(&source).unwrap(), expected);
}

#[test]
fn a_link_across_file_systems_is_a_copy_that_says_why() {
    let shm = Path::new("/dev/shm");
    let (dir, store) = setup();
    let Ok(outside) = tempfile::tempdir_in(shm) else {
        eprintln!("skipped: no /dev/shm");
        return;
    };
    if fs::metadata(outside.path()).unwrap().dev() == fs::metadata(dir.path()).unwrap().dev() {
        eprintln!("skipped: /dev/shm is the temp folder's file system");
        return;
    }
    let file = outside.path().join("episode.mcap");
    fs::write(&file, seeded_bytes(4, 10_000)).unwrap();
    let (digest, report) = store.import_file(&file, IngestMode::Link).unwrap();
    assert_eq!(report.copy, 1, "{report:?}");
    assert!(!same_inode(&file, &store.object_path(&digest)));
    let summary = report.summary();
    assert!(
        summary.contains("another file system") && summary.contains("--store"),
        "{summary}"
    );
    assert!(
        !summary.contains(&outside.path().display().to_string()),
        "no path: {summary}"
    );
    assert_eq!(mode(&file), 0o644);
}

#[test]
fn a_linked_original_written_in_place_is_reported_by_the_audit_and_never_read() {
    let (dir, store) = setup();
    let file = dir.path().join("bag.mcap");
    fs::write(&file, b"recorded bytes").unwrap();
    let (digest, report) = store.import_file(&file, IngestMode::Link).unwrap();
    if report.hardlink == 0 {
        eprintln!("skipped: the temp folder reflinks, so nothing is hard-linked");
        return;
    }
    let healthy = store.audit(false).unwrap();
    assert_eq!((healthy.linked, healthy.problems.len()), (1, 0));
    // The user makes the original writable again and edits it in place.
    fs::set_permissions(&file, fs::Permissions::from_mode(0o644)).unwrap();
    fs::write(&file, b"RECORDED bytes").unwrap();
    let found = store.audit(false).unwrap();
    assert_eq!(found.problems.len(), 1, "{:?}", found.problems);
    assert!(
        found.problems[0].contains("hard link"),
        "{}",
        found.problems[0]
    );
    assert!(matches!(
        store.read(&digest),
        Err(StoreError::CorruptObject { .. })
    ));
    // Moving the object aside keeps the user's file, as edited.
    assert!(!store.has(&digest));
    assert_eq!(fs::read(&file).unwrap(), b"RECORDED bytes");
}

#[test]
fn missing_and_unreadable_sources_fail_naming_the_file_and_store_nothing() {
    let (dir, store) = setup();
    let missing = dir.path().join("absent.mcap");
    let error = store.import_file(&missing, IngestMode::Link).unwrap_err();
    assert!(error.to_string().contains("absent.mcap"), "{error}");
    assert!(matches!(
        store.import_file(dir.path(), IngestMode::Auto),
        Err(StoreError::UnsupportedFileType { .. })
    ));
    let file = dir.path().join("locked.mcap");
    fs::write(&file, b"x").unwrap();
    fs::set_permissions(&file, fs::Permissions::from_mode(0o000)).unwrap();
    if fs::File::open(&file).is_err() {
        // Not root: the file cannot be read.
        let error = store.import_file(&file, IngestMode::Copy).unwrap_err();
        assert!(error.to_string().contains("locked.mcap"), "{error}");
    }
    assert!(store.object_digests().unwrap().is_empty());
    assert_eq!(fs::read_dir(store.tmp_dir()).unwrap().count(), 0);
}

#[test]
fn the_summary_counts_each_way_and_names_no_path() {
    let mut report = Ingest::default();
    report.add(Ingested::Reflink, 282_000_000);
    assert_eq!(
        report.summary(),
        "1 file: 1 by reflink (282.0 MB new, 0.0 MB copied)"
    );
    report.add(Ingested::Copy, 1_000_000);
    report.reflink_unavailable = Some("no reflink: why".into());
    assert_eq!(
        report.summary(),
        "2 files: 1 by reflink, 1 copied (283.0 MB new, 1.0 MB copied); no reflink: why"
    );
}
