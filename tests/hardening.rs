//! Hostile input, each case a finding of the hardening campaign (issue 29) that gra-repro
//! once got wrong: names that are paths, a record edited to name another node's outputs, a
//! damaged run record that `gc` could not get past, a source that reads outside itself,
//! readers given a FIFO or a device, a table template that panicked, `${}` references that
//! doubled the recipe, mapping errors without a place, and a `source` with an empty path.
//! Every case must end in a clear error (exit 2 for bad input) or a rebuild, quickly.

use crate::support::Project;
use std::os::unix::fs::PermissionsExt;
use std::process::Output;
use std::time::{Duration, Instant};

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// `gra-repro ARGS`, which must fail with exit 2 (bad input) within `seconds`; its stderr.
fn refused(project: &Project, args: &[&str], seconds: u64) -> String {
    refused_with(project, args, seconds, &[2])
}

/// `gra-repro ARGS`, which must end within `seconds` with one of `codes`; its stderr.
fn refused_with(project: &Project, args: &[&str], seconds: u64, codes: &[i32]) -> String {
    let mut child = project
        .command(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if started.elapsed() > Duration::from_secs(seconds) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?} did not end within {seconds} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let output = child.wait_with_output().unwrap();
    assert!(
        output
            .status
            .code()
            .is_some_and(|code| codes.contains(&code)),
        "{args:?} ended with {:?}: {}{}",
        output.status.code(),
        stdout(&output),
        stderr(&output)
    );
    // `episode check` writes its report, problems included, on stdout.
    format!("{}{}", stdout(&output), stderr(&output))
}

/// Whether `text` holds `file:line:column` for `file`.
fn located(text: &str, file: &str) -> bool {
    text.match_indices(file).any(|(at, _)| {
        let rest = &text[at + file.len()..];
        let mut parts = rest.splitn(3, ':');
        parts.next() == Some("")
            && parts
                .next()
                .is_some_and(|l| !l.is_empty() && l.chars().all(|c| c.is_ascii_digit()))
            && parts
                .next()
                .is_some_and(|c| c.chars().next().is_some_and(|c| c.is_ascii_digit()))
    })
}

#[test]
fn input_names_that_are_paths_fail_plan_at_their_place() {
    for name in ["/tmp/gra-planted", "../up", "a/b", ".."] {
        let project = Project::new();
        project.write(
            "recipes/names.toml",
            &format!(
                "[node.a]\nop = \"exec\"\nargv = [\"sh\", \"-c\", \"echo > {{out.r}}\"]\noutputs \
                 = {{ r = \"r.txt\" }}\n\n[node.b]\nop = \"exec\"\nin = {{ \"{name}\" = \
                 \"a.r\" }}\nargv = [\"sh\", \"-c\", \"echo > {{out.r}}\"]\noutputs = {{ r = \
                 \"r.txt\" }}\n"
            ),
        );
        let error = refused(&project, &["plan", "recipes/names.toml"], 20);
        assert!(error.contains("is one file name"), "{name}: {error}");
        assert!(located(&error, "recipes/names.toml"), "{name}: {error}");
        let error = refused(&project, &["run", "recipes/names.toml", "-q"], 20);
        assert!(error.contains("is one file name"), "{name}: {error}");
    }
    assert!(!std::path::Path::new("/tmp/gra-planted").exists());
}

#[test]
fn output_names_that_are_paths_fail_plan_and_export_stays_inside_its_folder() {
    for name in ["/tmp/gra-export-planted", "../up", "sub/name"] {
        let project = Project::new();
        project.write(
            "recipes/names.toml",
            &format!(
                "[node.a]\nop = \"exec\"\nargv = [\"sh\", \"-c\", \"mkdir {{out.r}}\"]\noutputs \
                 = {{ \"{name}\" = \".\" }}\n"
            ),
        );
        let error = refused(&project, &["plan", "recipes/names.toml"], 20);
        assert!(error.contains("is one file name"), "{name}: {error}");
        assert!(located(&error, "recipes/names.toml"), "{name}: {error}");
        let to = project.path().join("out");
        let error = refused(
            &project,
            &[
                "export",
                "recipes/names.toml",
                &format!("a.{name}"),
                "--to",
                to.to_str().unwrap(),
            ],
            20,
        );
        assert!(!error.is_empty());
    }
    assert!(!std::path::Path::new("/tmp/gra-export-planted").exists());
}

#[test]
fn a_source_with_an_empty_path_fails_plan() {
    let project = Project::new();
    project.write(
        "recipes/empty.toml",
        "[node.s]\nop = \"source\"\npath = \"\"\n",
    );
    let error = refused(&project, &["plan", "recipes/empty.toml"], 20);
    assert!(error.contains("`path` is empty"), "{error}");
    assert!(located(&error, "recipes/empty.toml"), "{error}");
}

/// A bag folder `bags/demo` whose `metadata.yaml` lists `names`.
fn bag(project: &Project, names: &[&str]) {
    let list: String = names.iter().map(|n| format!("    - {n}\n")).collect();
    project.write(
        "bags/demo/metadata.yaml",
        &format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  \
             relative_file_paths:\n{list}"
        ),
    );
    project.write("bags/demo/demo_0.mcap", "");
}

#[test]
fn a_bag_that_lists_a_file_outside_itself_is_refused_at_plan_time() {
    let outside = tempfile::tempdir().unwrap();
    let outside_file = outside.path().join("elsewhere.mcap");
    std::fs::write(&outside_file, "").unwrap();
    for listed in [
        outside_file.to_str().unwrap(),
        "../outside.mcap",
        "linked.mcap",
    ] {
        let project = Project::new();
        bag(&project, &[listed]);
        project.write("bags/outside.mcap", "");
        std::os::unix::fs::symlink(&outside_file, project.path().join("bags/demo/linked.mcap"))
            .unwrap();
        project.write(
            "recipes/bag.toml",
            "[node.bag]\nop = \"source\"\npath = \"../bags/demo\"\n",
        );
        let error = refused(&project, &["plan", "recipes/bag.toml"], 20);
        assert!(
            error.contains("metadata.yaml") && error.contains("inside its own folder")
                || error.contains("symbolic link"),
            "{listed}: {error}"
        );
        assert!(located(&error, "recipes/bag.toml"), "{listed}: {error}");
        let error = refused(&project, &["episode", "info", "bags/demo"], 20);
        assert!(error.contains("metadata.yaml"), "{listed}: {error}");
    }
}

#[test]
fn a_bag_that_lists_one_file_a_hundred_thousand_times_is_refused_at_once() {
    let project = Project::new();
    let names: Vec<&str> = std::iter::repeat_n("demo_0.mcap", 100_000).collect();
    bag(&project, &names);
    for args in [
        &["episode", "info", "bags/demo"][..],
        &["episode", "check", "bags/demo"][..],
    ] {
        // `check` reports a recording it cannot read as a failed check (exit 1).
        let error = refused_with(&project, args, 10, &[1, 2]);
        assert!(error.contains("more than once"), "{args:?}: {error}");
    }
}

fn fifo(project: &Project, name: &str) -> String {
    let path = project.path().join(name);
    let text = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo(3) on a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(text.as_ptr(), 0o600) }, 0);
    path.to_str().unwrap().to_string()
}

#[test]
fn fifos_and_devices_given_to_readers_are_refused_instead_of_read_forever() {
    let root = env!("CARGO_MANIFEST_DIR");
    let project = Project::new();
    let pipe = fifo(&project, "pipe");
    let camera = format!("{root}/cameras/d435_third_person.toml");
    for path in [pipe.as_str(), "/dev/zero"] {
        let cases: Vec<Vec<&str>> = vec![
            vec!["episode", "info", path],
            vec!["episode", "check", path],
            vec!["robot", "info", path],
            vec!["camera", "project", &camera, "--points", path],
            vec!["camera", "project", path, "--points", path],
        ];
        for args in cases {
            let error = refused(&project, &args, 10);
            assert!(
                error.contains("FIFO") || error.contains("character device"),
                "{args:?}: {error}"
            );
        }
    }
    // A mapping that is a FIFO: refused before the recording is read.
    project.write("episode.mcap", "");
    let error = refused(
        &project,
        &["episode", "check", "episode.mcap", "--mapping", &pipe],
        10,
    );
    assert!(error.contains("FIFO"), "{error}");
}

#[test]
fn a_broken_table_template_fails_plan_at_its_place_without_a_panic() {
    for template in ["{rate:.1]", "{rate:.100000000000}", "{rate:x}"] {
        let project = crate::support::words_project();
        let table = std::fs::read_to_string(project.path().join("tables/words.toml")).unwrap();
        project.write(
            "tables/words.toml",
            &table.replace("value = \"{value}\"", &format!("value = \"{template}\"")),
        );
        let error = refused(&project, &["plan", "tables/words.toml"], 20);
        assert!(!error.contains("panicked"), "{template}: {error}");
        assert!(!error.contains("invalid TOML"), "{template}: {error}");
        assert!(located(&error, "tables/words.toml"), "{template}: {error}");
    }
}

#[test]
fn references_that_double_the_recipe_stop_with_a_located_error() {
    let project = Project::new();
    let mut params = "[params]\na0 = [1, 1]\n".to_string();
    for i in 1..24 {
        params.push_str(&format!(
            "a{i} = [\"${{a{p}}}\", \"${{a{p}}}\"]\n",
            p = i - 1
        ));
    }
    project.write(
        "recipes/doubling.toml",
        &format!(
            "{params}\n[node.a]\nop = \"exec\"\nargv = [\"sh\", \"-c\", \"echo > {{out.r}}\"]\n\
             outputs = {{ r = \"r.txt\" }}\nenv = {{ X = \"${{a23}}\" }}\n"
        ),
    );
    let error = refused(&project, &["plan", "recipes/doubling.toml"], 10);
    assert!(error.contains("copy more than"), "{error}");
    assert!(located(&error, "recipes/doubling.toml"), "{error}");
}

#[test]
fn every_mapping_error_names_its_line_and_column() {
    let root = env!("CARGO_MANIFEST_DIR");
    let shipped =
        std::fs::read_to_string(format!("{root}/mappings/fr3_realsense_d435.toml")).unwrap();
    let project = Project::new();
    project.write("episode.mcap", "");
    let mutations: Vec<(&str, String)> = vec![
        ("a syntax error", shipped.replacen('=', "==", 1)),
        ("an unknown key", format!("{shipped}\n[topics]\n")),
        (
            "an empty topic",
            shipped.replacen(
                &shipped[shipped.find("image = ").unwrap()..]
                    .lines()
                    .next()
                    .unwrap()
                    .to_string(),
                "image = \"\"",
                1,
            ),
        ),
        (
            "a wrong type",
            shipped.replacen("image = \"", "image = 3 #\"", 1),
        ),
    ];
    for (what, text) in mutations {
        project.write("mapping.toml", &text);
        let error = refused(
            &project,
            &[
                "episode",
                "check",
                "episode.mcap",
                "--mapping",
                "mapping.toml",
            ],
            10,
        );
        assert!(located(&error, "mapping.toml"), "{what}: {error}");
    }
}

fn words_run(project: &Project) -> serde_json::Value {
    project.json(&["run", "tables/words.toml", "--json"])
}

#[test]
fn a_record_edited_to_name_another_nodes_outputs_is_refused_and_rebuilt() {
    let project = Project::new();
    project.write(
        "recipes/two.toml",
        "[node.a]\nop = \"exec\"\nargv = [\"sh\", \"-c\", \"echo aaaa > {out.r}\"]\noutputs = \
         { r = \"r.txt\" }\n\n[node.b]\nop = \"exec\"\nargv = [\"sh\", \"-c\", \"echo bbbb > \
         {out.r}\"]\noutputs = { r = \"r.txt\" }\n",
    );
    let run = project.json(&["run", "recipes/two.toml", "--json"]);
    let nodes = run["nodes"].as_array().unwrap();
    let by_label = |suffix: &str| {
        nodes
            .iter()
            .find(|n| n["label"].as_str().unwrap().ends_with(suffix))
            .unwrap()
            .clone()
    };
    let (a, b) = (by_label("› a"), by_label("› b"));
    let record_path = project
        .store()
        .join("v1/nodes")
        .join(format!("{}.json", a["key"].as_str().unwrap()));
    let mut record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&record_path).unwrap()).unwrap();
    record["outputs"]["r"] = b["outputs"]["r"].clone();
    std::fs::set_permissions(&record_path, std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(&record_path, serde_json::to_vec_pretty(&record).unwrap()).unwrap();

    let audit = project.run(&["store", "verify"]);
    assert_eq!(audit.status.code(), Some(1), "{}", stdout(&audit));
    assert!(stdout(&audit).contains("signature"), "{}", stdout(&audit));

    let again = project.json(&["run", "recipes/two.toml", "--json"]);
    assert_eq!(again["executed"], 1, "{again}");
    let rebuilt = again["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["label"].as_str().unwrap().ends_with("› a"))
        .unwrap();
    assert_eq!(rebuilt["outputs"]["r"], a["outputs"]["r"]);
    assert!(project.run(&["store", "verify"]).status.success());
}

#[test]
fn a_damaged_run_record_is_repaired_and_never_stops_gc() {
    let project = crate::support::words_project();
    words_run(&project);
    let runs = project.store().join("v1/runs");
    let damaged = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    std::fs::set_permissions(&damaged, std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(&damaged, b"{ not json").unwrap();

    let gc = project.run(&["gc", "--dry-run"]);
    assert!(gc.status.success(), "{}", stderr(&gc));
    let audit = project.run(&["store", "verify"]);
    assert_eq!(audit.status.code(), Some(1));
    assert!(stdout(&audit).contains("run record"), "{}", stdout(&audit));
    let repaired = project.run(&["store", "verify", "--repair"]);
    assert_eq!(repaired.status.code(), Some(1), "{}", stdout(&repaired));
    assert!(
        !damaged.exists(),
        "the damaged run record was not moved aside"
    );
    let clean = project.run(&["store", "verify"]);
    assert!(clean.status.success(), "{}", stdout(&clean));

    // gc itself never fails on one either, and no failure of gc tells the user to run gc.
    words_run(&project);
    let again = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    std::fs::set_permissions(&again, std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(&again, b"").unwrap();
    let gc = project.run(&["gc"]);
    assert!(gc.status.success(), "{}", stderr(&gc));
    assert!(!again.exists());
    let _open = std::fs::File::open(project.store().join("v1/store.lock")).unwrap();
    let store = gra_repro::store::Store::open(&project.store()).unwrap();
    let busy = project.run(&["gc"]);
    assert!(!busy.status.success());
    assert!(!stderr(&busy).contains("gra-repro gc"), "{}", stderr(&busy));
    drop(store);
}

/// A varint's bytes at `at`: their count.
fn varint_length(bytes: &[u8], at: usize) -> usize {
    bytes[at..].iter().position(|b| b & 0x80 == 0).unwrap() + 1
}

#[test]
fn a_parquet_page_declaring_two_gigabytes_is_refused_without_allocating_them() {
    // Under a 1 GiB address-space limit: allocating what the header declares would abort.
    crate::fuzz_readers::limited(
        "hardening::a_parquet_page_declaring_two_gigabytes_is_refused_without_allocating_them",
        || {
            let dir = tempfile::tempdir().unwrap();
            let dataset = dir.path().join("dataset");
            let data_file = crate::fuzz_readers::lerobot_seed(&dataset);
            let mut bytes = std::fs::read(&data_file).unwrap();
            // The first page header follows the magic `PAR1`: field 1 (i32 type), then field
            // 2 (i32 uncompressed_page_size), both zigzag varints of the compact protocol.
            assert_eq!(&bytes[..4], b"PAR1");
            assert_eq!(bytes[4], 0x15);
            let second = 5 + varint_length(&bytes, 5);
            assert_eq!(bytes[second], 0x15);
            let size_at = second + 1;
            let old = varint_length(&bytes, size_at);
            // zigzag(2^31) = 2^32: five bytes.
            bytes.splice(size_at..size_at + old, [0x80, 0x80, 0x80, 0x80, 0x10]);
            std::fs::write(&data_file, &bytes).unwrap();
            let error =
                gra_repro::episode::dataset::lerobot::reader::read_lerobot_dataset(&dataset, None)
                    .unwrap_err()
                    .to_string();
            assert!(error.contains("file-000.parquet"), "{error}");
            assert!(error.contains("declares"), "{error}");
        },
    );
}
