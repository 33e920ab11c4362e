//! `run --source-mode auto|copy|link` and `[store] source_mode`: a `source` node's key and
//! object are the same in every mode; `link` on the store's file system makes the object a
//! read-only hard link to the user's file, whose damage `store verify` reports; on a file
//! system with reflinks (a loop-mounted XFS image, `GRA_REPRO_REFLINK_TESTS=1`, as root with
//! xfsprogs; `.ci/run` sets it where the mount works) a 280 MB source grows the store by
//! less than 1 MB. Without the variable the reflink test says it was skipped and passes.

use crate::support::Project;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A recipe with a file source and a folder source.
const RECIPE: &str = "[node.bag]\nop = \"source\"\npath = \"../data/bag.mcap\"\n\n\
                      [node.folder]\nop = \"source\"\npath = \"../data/episodes\"\n";

fn project() -> Project {
    let project = Project::new();
    project
        .write("recipes/r.toml", RECIPE)
        .write(
            "data/episodes/a/metadata.yaml",
            "rosbag2_bagfile_information: {}\n",
        )
        .write("data/episodes/b.mcap", "second episode bytes");
    let bag: Vec<u8> = (0..300_000u32).map(|i| (i * 7 % 251) as u8).collect();
    std::fs::write(project.path().join("data/bag.mcap"), bag).unwrap();
    project
}

/// `(label, key, out digest)` of each node of a `run --json`.
fn run_nodes(project: &Project, args: &[&str]) -> Vec<(String, String, String)> {
    let mut all = vec!["run", "--json", "recipes/r.toml"];
    all.extend_from_slice(args);
    let report = project.json(&all);
    let mut nodes: Vec<_> = report["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["label"].as_str().unwrap().to_string(),
                n["key"].as_str().unwrap().to_string(),
                n["outputs"]["out"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    nodes.sort();
    nodes
}

fn object(store: &Path, digest: &str) -> PathBuf {
    store
        .join("v1/objects")
        .join(&digest[..2])
        .join(&digest[2..])
}

fn mode(path: &Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

fn show(project: &Project, store: &Path, node: &str) -> String {
    let store = store.display().to_string();
    let output = project.run(&["--store", &store, "show", &format!("recipes/r.toml:{node}")]);
    assert!(output.status.success(), "{output:?}");
    String::from_utf8(output.stdout).unwrap()
}

#[test]
fn keys_and_objects_are_the_same_in_every_mode() {
    let project = project();
    let bag = std::fs::read(project.path().join("data/bag.mcap")).unwrap();
    let mut seen = Vec::new();
    for mode_name in ["copy", "auto", "link"] {
        let store = project.path().join(format!("store-{mode_name}"));
        let store_arg = store.display().to_string();
        let nodes = run_nodes(
            &project,
            &["--store", &store_arg, "--source-mode", mode_name],
        );
        let bag_node = nodes.iter().find(|n| n.0.ends_with("bag")).unwrap();
        assert_eq!(std::fs::read(object(&store, &bag_node.2)).unwrap(), bag);
        assert_eq!(mode(&object(&store, &bag_node.2)), 0o444, "{mode_name}");
        let shown = show(&project, &store, "bag");
        assert!(shown.contains("  stored   out: 1 file: 1 "), "{shown}");
        let verified = project.run(&["--store", &store_arg, "store", "verify"]);
        assert!(verified.status.success(), "{mode_name}: {verified:?}");
        seen.push(nodes);
    }
    assert_eq!(seen[0], seen[1], "auto differs from copy");
    assert_eq!(seen[0], seen[2], "link differs from copy");
}

/// Whether the project's folder can reflink (then `link` reflinks instead of linking).
fn reflinks_here(project: &Project) -> bool {
    let probe = project.path().join("probe");
    std::fs::write(&probe, b"x").unwrap();
    let done = Command::new("cp")
        .args(["--reflink=always", "probe", "probe2"])
        .current_dir(project.path())
        .output()
        .is_ok_and(|o| o.status.success());
    let _ = std::fs::remove_file(project.path().join("probe2"));
    done
}

#[test]
fn link_mode_hard_links_a_read_only_object_and_damage_to_the_original_is_reported() {
    let project = project();
    if reflinks_here(&project) {
        eprintln!("skipped: the temp folder reflinks, so `link` makes no hard link here");
        return;
    }
    // The project file asks for `link`; no flag needed.
    project.write("gra-repro.toml", "[store]\nsource_mode = \"link\"\n");
    let nodes = run_nodes(&project, &[]);
    let original = project.path().join("data/bag.mcap");
    let digest = &nodes.iter().find(|n| n.0.ends_with("bag")).unwrap().2;
    let stored = object(&project.store(), digest);
    let (a, b) = (
        std::fs::metadata(&original).unwrap(),
        std::fs::metadata(&stored).unwrap(),
    );
    assert_eq!((a.dev(), a.ino(), a.nlink()), (b.dev(), b.ino(), 2));
    assert_eq!(mode(&stored), 0o444);
    assert_eq!(
        mode(&original),
        0o444,
        "the original is the object: read-only"
    );
    let shown = show(&project, &project.store(), "bag");
    assert!(shown.contains("1 by read-only hard link"), "{shown}");
    let folder = show(&project, &project.store(), "folder");
    assert!(
        folder.contains("2 files: 2 by read-only hard link"),
        "{folder}"
    );
    let healthy = project.run(&["store", "verify"]);
    let text = String::from_utf8_lossy(&healthy.stdout);
    assert!(healthy.status.success(), "{healthy:?}");
    assert!(
        text.contains("3 hard-linked to files outside the store"),
        "{text}"
    );

    // The user makes the original writable and edits it in place: the object changes with
    // it, and the store's check reports it instead of serving it.
    std::fs::set_permissions(&original, std::fs::Permissions::from_mode(0o644)).unwrap();
    let mut bytes = std::fs::read(&original).unwrap();
    bytes[1000] ^= 0xff;
    std::fs::write(&original, &bytes).unwrap();
    let damaged = project.run(&["store", "verify"]);
    let text = String::from_utf8_lossy(&damaged.stdout);
    assert_eq!(damaged.status.code(), Some(1), "{damaged:?}");
    assert!(
        text.contains(&format!("object {digest}")) && text.contains("hard link"),
        "{text}"
    );
    // `--source-mode copy` overrides the project file; the edited file is a new source.
    let again = run_nodes(&project, &["--source-mode", "copy"]);
    let new_digest = &again.iter().find(|n| n.0.ends_with("bag")).unwrap().2;
    assert_ne!(new_digest, digest);
    let copied = std::fs::metadata(object(&project.store(), new_digest)).unwrap();
    assert_eq!(copied.nlink(), 1);
    assert_eq!(
        std::fs::read(object(&project.store(), new_digest)).unwrap(),
        bytes
    );
}

#[test]
fn a_wrong_mode_is_refused_naming_the_choices() {
    let project = project();
    let output = project.run(&["run", "recipes/r.toml", "--source-mode", "symlink"]);
    assert_eq!(output.status.code(), Some(2));
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(text.contains("auto") && text.contains("link"), "{text}");
    project.write("gra-repro.toml", "[store]\nsource_mode = \"hardlink\"\n");
    let output = project.run(&["run", "recipes/r.toml"]);
    assert_eq!(output.status.code(), Some(2));
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(
        text.contains("gra-repro.toml") && text.contains("source_mode"),
        "{text}"
    );
    assert!(
        !project.store().join("v1/objects").exists() || {
            std::fs::read_dir(project.store().join("v1/objects"))
                .unwrap()
                .count()
                == 0
        }
    );
}

/// A loop-mounted XFS image with reflinks, unmounted and removed on drop.
struct XfsMount {
    dir: tempfile::TempDir,
    mounted: bool,
}

impl XfsMount {
    fn new(size: &str) -> Result<XfsMount, String> {
        let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
        let image = dir.path().join("xfs.img");
        let mount = dir.path().join("mnt");
        std::fs::create_dir(&mount).map_err(|e| e.to_string())?;
        let run = |program: &str, args: &[&str]| -> Result<(), String> {
            let output = Command::new(program)
                .args(args)
                .output()
                .map_err(|e| format!("{program}: {e}"))?;
            if output.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "{program} {args:?}: {}",
                    String::from_utf8_lossy(&output.stderr)
                ))
            }
        };
        let image_arg = image.display().to_string();
        let mount_arg = mount.display().to_string();
        run("truncate", &["-s", size, &image_arg])?;
        run("mkfs.xfs", &["-q", "-m", "reflink=1", &image_arg])?;
        let mut fs = XfsMount {
            dir,
            mounted: false,
        };
        run("mount", &["-o", "loop", &image_arg, &mount_arg])?;
        fs.mounted = true;
        Ok(fs)
    }

    fn path(&self) -> PathBuf {
        self.dir.path().join("mnt")
    }

    /// Bytes in use on the file system, after flushing it.
    fn used(&self) -> u64 {
        let mount = self.path().display().to_string();
        assert!(
            Command::new("sync")
                .args(["-f", &mount])
                .status()
                .unwrap()
                .success()
        );
        let output = Command::new("df")
            .args(["-B1", "--output=used", &mount])
            .output()
            .unwrap();
        let text = String::from_utf8(output.stdout).unwrap();
        text.lines().nth(1).unwrap().trim().parse().unwrap()
    }
}

impl Drop for XfsMount {
    fn drop(&mut self) {
        if self.mounted {
            let _ = Command::new("umount").arg(self.path()).status();
        }
    }
}

#[test]
fn a_large_source_on_a_reflink_file_system_barely_grows_the_store() {
    if std::env::var("GRA_REPRO_REFLINK_TESTS").as_deref() != Ok("1") {
        eprintln!(
            "skipped: set GRA_REPRO_REFLINK_TESTS=1 (as root, with xfsprogs) to test reflinks \
             on a loop-mounted XFS image"
        );
        return;
    }
    let fs = XfsMount::new("1200M").unwrap_or_else(|why| {
        panic!("GRA_REPRO_REFLINK_TESTS=1 but no XFS image could be mounted: {why}")
    });
    let root = fs.path();
    std::fs::create_dir_all(root.join("recipes")).unwrap();
    std::fs::create_dir_all(root.join("data")).unwrap();
    std::fs::write(
        root.join("recipes/r.toml"),
        "[node.bag]\nop = \"source\"\npath = \"../data/bag.mcap\"\n",
    )
    .unwrap();
    let status = Command::new("sh")
        .args(["-c", "head -c 280000000 /dev/urandom > data/bag.mcap"])
        .current_dir(&root)
        .status()
        .unwrap();
    assert!(status.success());
    let mut growth = Vec::new();
    for mode_name in ["auto", "copy"] {
        let store = root.join(format!("store-{mode_name}"));
        let before = fs.used();
        let output = Command::new(crate::support::binary())
            .args(["--store", &store.display().to_string(), "run", "--json"])
            .args(["recipes/r.toml", "--source-mode", mode_name])
            .current_dir(&root)
            .env("NO_COLOR", "1")
            .output()
            .unwrap();
        assert!(output.status.success(), "{output:?}");
        growth.push(fs.used().saturating_sub(before));
        let shown = Command::new(crate::support::binary())
            .args([
                "--store",
                &store.display().to_string(),
                "show",
                "recipes/r.toml:bag",
            ])
            .current_dir(&root)
            .output()
            .unwrap();
        let shown = String::from_utf8_lossy(&shown.stdout).to_string();
        let expected = if mode_name == "auto" {
            "1 by reflink"
        } else {
            "1 copied"
        };
        assert!(shown.contains(expected), "{shown}");
        let verified = Command::new(crate::support::binary())
            .args(["--store", &store.display().to_string(), "store", "verify"])
            .current_dir(&root)
            .output()
            .unwrap();
        assert!(verified.status.success(), "{verified:?}");
    }
    eprintln!(
        "store growth for a 280 MB source on XFS (reflink=1): auto {} bytes, copy {} bytes",
        growth[0], growth[1]
    );
    assert!(
        growth[0] < 1_000_000,
        "auto grew the store by {} bytes",
        growth[0]
    );
    assert!(
        growth[1] > 270_000_000,
        "copy grew it by only {} bytes",
        growth[1]
    );
}
