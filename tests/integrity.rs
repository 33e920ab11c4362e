//! A cache that cannot serve damaged results: every kind of damage to a stored table object or
//! record is detected, nothing damaged is printed, the next run rebuilds and prints the clean
//! table, and `store verify` reports (and with `--repair` moves aside) what is damaged. And
//! exec nodes: a background job dies with its program, a timeout kills the whole group, an
//! output that is a link is refused.

use crate::support::{Project, words_project};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

fn object_path(store: &Path, digest: &str) -> PathBuf {
    store
        .join("v1/objects")
        .join(&digest[..2])
        .join(&digest[2..])
}

/// The first node of op `op` in the output of `run --json`.
fn node_of<'a>(run: &'a serde_json::Value, op: &str) -> &'a serde_json::Value {
    let nodes = run["nodes"].as_array().expect("a node list");
    nodes
        .iter()
        .find(|n| n["op"] == op)
        .expect("a node of the op")
}

/// The digest of the table's markdown and the key of the report node, from `run --json`.
fn report_node(run: &serde_json::Value) -> (String, String) {
    let node = node_of(run, "report.table");
    (
        node["outputs"]["markdown"].as_str().unwrap().to_string(),
        node["key"].as_str().unwrap().to_string(),
    )
}

fn writable(path: &Path) {
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644)).unwrap();
}

fn stdout(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn damaged_table_objects_and_records_are_never_printed_and_the_next_run_heals() {
    let project = words_project();
    let clean = stdout(&project.run(&["run", "tables/words.toml", "-q"]));
    let run = project.json(&["run", "tables/words.toml", "--json"]);
    let (markdown, report_key) = report_node(&run);
    let store = project.store();
    let object = object_path(&store, &markdown);
    let record = store.join("v1/nodes").join(format!("{report_key}.json"));
    let exec_key = node_of(&run, "exec")["key"].as_str().unwrap().to_string();
    let other_record = store.join("v1/nodes").join(format!("{exec_key}.json"));
    let cases: [(&str, &dyn Fn()); 6] = [
        ("flip a bit of the table", &|| {
            writable(&object);
            let mut bytes = std::fs::read(&object).unwrap();
            bytes[0] ^= 1;
            std::fs::write(&object, bytes).unwrap();
        }),
        ("truncate the table", &|| {
            writable(&object);
            let bytes = std::fs::read(&object).unwrap();
            std::fs::write(&object, &bytes[..bytes.len() / 2]).unwrap();
        }),
        ("delete the table", &|| {
            std::fs::remove_file(&object).unwrap()
        }),
        ("break the record", &|| {
            writable(&record);
            std::fs::write(&record, b"{ \"key\": ").unwrap();
        }),
        ("empty the record", &|| {
            writable(&record);
            std::fs::write(&record, b"").unwrap();
        }),
        ("swap in another node's record", &|| {
            writable(&record);
            std::fs::copy(&other_record, &record).unwrap();
        }),
    ];
    for (name, damage) in cases {
        damage();
        let audit = project.run(&["store", "verify"]);
        assert_eq!(
            audit.status.code(),
            Some(1),
            "{name}: store verify: {}",
            stdout(&audit)
        );
        assert!(
            stdout(&audit).contains(&markdown) || stdout(&audit).contains(&report_key),
            "{name}: store verify names neither the object nor the record:\n{}",
            stdout(&audit)
        );
        let first = project.run(&["run", "tables/words.toml", "-q"]);
        let printed = stdout(&first);
        assert!(
            printed.is_empty() || printed == clean,
            "{name}: printed something other than the clean table:\n{printed}"
        );
        if !first.status.success() {
            assert!(
                stderr(&first).contains("corrupted"),
                "{name}: {}",
                stderr(&first)
            );
        } else {
            assert!(
                stderr(&first).contains("cannot be used"),
                "{name}: no warning: {}",
                stderr(&first)
            );
        }
        let second = project.run(&["run", "tables/words.toml", "-q"]);
        assert!(second.status.success(), "{name}: {}", stderr(&second));
        assert_eq!(
            stdout(&second),
            clean,
            "{name}: the next run prints the clean table"
        );
    }
}

#[test]
fn store_verify_reports_a_flipped_bit_and_repair_lets_the_next_run_rebuild() {
    let project = words_project();
    let run = project.json(&["run", "tables/words.toml", "--json"]);
    let clean = stdout(&project.run(&["run", "tables/words.toml", "-q"]));
    let healthy = project.run(&["store", "verify", "--json"]);
    assert!(healthy.status.success(), "{}", stderr(&healthy));
    let report: serde_json::Value = serde_json::from_slice(&healthy.stdout).unwrap();
    assert_eq!(report["problems"], serde_json::json!([]));

    let (markdown, _) = report_node(&run);
    let object = object_path(&project.store(), &markdown);
    writable(&object);
    let mut bytes = std::fs::read(&object).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&object, bytes).unwrap();

    let found = project.run(&["store", "verify"]);
    assert_eq!(found.status.code(), Some(1));
    assert!(
        stdout(&found).contains(&format!("object {markdown}")),
        "{}",
        stdout(&found)
    );
    assert!(object.exists(), "a report-only verify moves nothing");

    let repaired = project.run(&["store", "verify", "--repair"]);
    assert_eq!(repaired.status.code(), Some(1));
    assert!(!object.exists());
    let after = project.run(&["run", "tables/words.toml", "-q"]);
    assert!(after.status.success(), "{}", stderr(&after));
    assert_eq!(stdout(&after), clean);
    assert!(project.run(&["store", "verify"]).status.success());
}

const EXEC_RECIPE: &str = r#"[node.job]
op = "exec"
argv = ["sh", "-c", "ARGS"]
outputs = { result = "result.txt" }
timeout_s = 2.0
"#;

fn exec_project(script: &str) -> Project {
    let project = Project::new();
    project.write("recipes/job.toml", &EXEC_RECIPE.replace("ARGS", script));
    project
}

/// Whether a process whose command line contains `marker` is alive.
fn alive(marker: &str) -> bool {
    std::fs::read_dir("/proc").unwrap().flatten().any(|entry| {
        std::fs::read(entry.path().join("cmdline"))
            .map(|c| {
                String::from_utf8_lossy(&c)
                    .replace('\0', " ")
                    .contains(marker)
            })
            .unwrap_or(false)
    })
}

#[test]
fn a_background_job_dies_with_its_program_and_cannot_hold_the_node_open() {
    // The sleeper keeps stdout open; the node must finish long before it would.
    let marker = "47.123";
    let project = exec_project(&format!("sleep {marker} & echo done > {{out.result}}"));
    let started = std::time::Instant::now();
    let output = project.run(&["run", "recipes/job.toml", "-q"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        started.elapsed().as_secs() < 20,
        "the node waited for the sleeper"
    );
    assert!(
        !alive(&format!("sleep {marker}")),
        "the sleeper outlived its program"
    );
}

#[test]
fn a_timeout_kills_the_whole_process_group() {
    let marker = "53.321";
    let project = exec_project(&format!(
        "sleep {marker} & sleep {marker}; echo > {{out.result}}"
    ));
    let output = project.run(&["run", "recipes/job.toml", "-q"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr(&output).contains("timeout"), "{}", stderr(&output));
    assert!(
        !alive(&format!("sleep {marker}")),
        "a sleeper survived the timeout"
    );
}

#[test]
fn an_output_that_is_a_link_is_refused() {
    let project = exec_project("ln -s /etc/passwd {out.result}");
    let output = project.run(&["run", "recipes/job.toml", "-q"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("symbolic link"),
        "{}",
        stderr(&output)
    );
}

fn sandbox_failure(script: &str) -> std::process::Output {
    let project = exec_project(script);
    let output = project.run(&["run", "recipes/job.toml", "-q"]);
    assert_eq!(
        output.status.code(),
        Some(1),
        "{script}: {}",
        stderr(&output)
    );
    assert!(
        stderr(&output).contains("Permission denied"),
        "{script}: {}",
        stderr(&output)
    );
    assert!(
        stderr(&output).contains("exec sandbox"),
        "{script}: {}",
        stderr(&output)
    );
    output
}

#[test]
fn the_sandbox_refuses_writes_outside_the_work_folder_into_the_store_and_through_links() {
    let outside = std::env::temp_dir().join(format!("gra-sandbox-probe-{}", std::process::id()));
    let _ = std::fs::remove_file(&outside);
    sandbox_failure(&format!(
        "echo x > {} && echo > {{out.result}}",
        outside.display()
    ));
    assert!(
        !outside.exists(),
        "the program wrote outside its work folder"
    );

    let linked = std::env::temp_dir().join(format!("gra-sandbox-link-{}", std::process::id()));
    let _ = std::fs::remove_file(&linked);
    sandbox_failure(&format!(
        "ln -s {} {{work}}/link && echo x > {{work}}/link && echo > {{out.result}}",
        linked.display()
    ));
    assert!(!linked.exists(), "the program wrote through a link");

    // The store of another project, by absolute path.
    let victim = words_project();
    assert!(
        victim
            .run(&["run", "tables/words.toml", "-q"])
            .status
            .success()
    );
    let objects = victim.store().join("v1/objects");
    let planted = objects.join("planted");
    sandbox_failure(&format!(
        "echo x > {} && echo > {{out.result}}",
        planted.display()
    ));
    assert!(!planted.exists(), "the program wrote into a store");
    assert!(victim.run(&["store", "verify"]).status.success());
}

#[test]
fn sandbox_none_opts_out_by_name() {
    let outside = std::env::temp_dir().join(format!("gra-sandbox-optout-{}", std::process::id()));
    let project = Project::new();
    project.write(
        "recipes/job.toml",
        &format!(
            "[node.job]\nop = \"exec\"\nsandbox = \"none\"\nargv = [\"sh\", \"-c\", \"echo x > {} && echo > {{out.result}}\"]\noutputs = {{ result = \"result.txt\" }}\n",
            outside.display()
        ),
    );
    let output = project.run(&["run", "recipes/job.toml", "-q"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(outside.exists());
    std::fs::remove_file(&outside).unwrap();
}

/// A store the user cannot write still serves a run that is wholly cached (with a warning that
/// the run is not recorded), and a run that must compute fails with the store's path named.
/// Permissions do not bind root: as root the commands run as `nobody` (uid 65534), for whom
/// the root-owned store is read-only.
#[test]
fn a_read_only_store_serves_a_fully_cached_run() {
    use std::os::unix::process::CommandExt;
    let project = words_project();
    let clean = stdout(&project.run(&["run", "tables/words.toml", "-q"]));
    let as_root = unsafe { libc::geteuid() } == 0;
    let store = project.store();
    let set_mode = |mode: u32, dirs: bool| {
        let mut stack = vec![store.clone()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap().flatten() {
                if entry.file_type().unwrap().is_dir() {
                    stack.push(entry.path());
                }
            }
            if dirs {
                std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(mode)).unwrap();
            }
        }
    };
    let binary = if as_root {
        // `nobody` must reach the project and the binary: a copy inside the project.
        std::fs::set_permissions(project.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
        let copy = project.path().join("gra-repro");
        std::fs::copy(env!("CARGO_BIN_EXE_gra-repro"), &copy).unwrap();
        copy
    } else {
        set_mode(0o555, true);
        PathBuf::from(env!("CARGO_BIN_EXE_gra-repro"))
    };
    let run = |args: &[&str]| {
        let mut command = std::process::Command::new(&binary);
        command
            .args(args)
            .current_dir(project.path())
            .env_remove("GRA_REPRO_STORE")
            .env("NO_COLOR", "1");
        if as_root {
            command.uid(65534).gid(65534);
        }
        command.output().expect("the binary runs")
    };
    let cached = run(&["run", "tables/words.toml", "-q"]);
    assert!(cached.status.success(), "{}", stderr(&cached));
    assert_eq!(stdout(&cached), clean);
    assert!(
        stderr(&cached).contains("read-only"),
        "no warning: {}",
        stderr(&cached)
    );

    project.write("data.txt", "one two\n");
    let computing = run(&["run", "tables/words.toml", "-q"]);
    assert_eq!(computing.status.code(), Some(1), "{}", stderr(&computing));
    assert!(stdout(&computing).is_empty(), "{}", stdout(&computing));
    assert!(
        stderr(&computing).contains("artifacts"),
        "the error names the store: {}",
        stderr(&computing)
    );
    if !as_root {
        set_mode(0o755, true);
    }
}
