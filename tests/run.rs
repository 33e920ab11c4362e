//! `run`: a table is built and printed, a second run takes everything from the store, the
//! `--json` counts are right, a recipe prints its outputs, a failing node stops only its
//! dependents.

use crate::support::{Project, words_project};

#[test]
fn run_builds_and_prints_the_table() {
    let project = words_project();
    insta::assert_snapshot!(
        "run_table_first",
        project.snapshot(&["run", "tables/words.toml"])
    );
    insta::assert_snapshot!(
        "run_table_second",
        project.snapshot(&["run", "tables/words.toml"])
    );
}

#[test]
fn run_json_counts_executed_and_cached_nodes() {
    let project = words_project();
    let first: serde_json::Value =
        serde_json::from_slice(&project.run(&["run", "--json", "tables/words.toml"]).stdout)
            .unwrap();
    // Two sources, three distinct counts (the two `factor` columns of each row), the table.
    assert_eq!(first["executed"], 7);
    assert_eq!(first["cached"], 0);
    assert_eq!(first["table"]["rows"][0]["text"][0], "6");
    let second: serde_json::Value =
        serde_json::from_slice(&project.run(&["run", "--json", "tables/words.toml"]).stdout)
            .unwrap();
    assert_eq!(second["executed"], 0);
    assert_eq!(second["cached"], 7);
    assert_eq!(second["table"], first["table"]);
}

#[test]
fn run_of_a_recipe_prints_its_outputs() {
    let project = words_project();
    insta::assert_snapshot!(
        "run_recipe",
        project.snapshot(&["run", "recipes/count.toml"])
    );
}

#[test]
fn a_failing_node_stops_only_its_dependents_and_the_rest_stays_cached() {
    let project = Project::new();
    project.write(
        "recipes/fail.toml",
        r#"[node.good]
op = "exec"
argv = ["sh", "-c", "echo '{\"value\": 1}' > {out.result}"]
outputs = { result = "r.json" }

[node.bad]
op = "exec"
argv = ["sh", "-c", "echo about to fail; exit 3"]
outputs = { result = "r.json" }

[node.after_bad]
op = "exec"
in = { x = "bad.result" }
argv = ["cp", "{in.x}", "{out.result}"]
outputs = { result = "r.json" }
"#,
    );
    insta::assert_snapshot!(
        "run_failure",
        project.snapshot(&["run", "recipes/fail.toml"])
    );
    let again: serde_json::Value =
        serde_json::from_slice(&project.run(&["run", "--json", "recipes/fail.toml"]).stdout)
            .unwrap();
    assert_eq!(again["cached"], 1, "the good node stayed cached: {again}");
    assert_eq!(again["failed"], 1);
    assert_eq!(again["skipped"], 1);
}

#[test]
fn a_program_that_exits_zero_without_its_output_fails_and_caches_nothing() {
    let project = Project::new();
    project.write(
        "recipes/missing.toml",
        r#"[node.lazy]
op = "exec"
argv = ["true"]
outputs = { result = "r.json" }
"#,
    );
    insta::assert_snapshot!(
        "run_missing_output",
        project.snapshot(&["run", "recipes/missing.toml"])
    );
    let nodes = std::fs::read_dir(project.store().join("v1/nodes"))
        .unwrap()
        .count();
    assert_eq!(nodes, 0);
}

#[test]
fn overrides_from_the_command_line_change_the_result() {
    let project = words_project();
    let output = project.run(&["run", "--json", "recipes/count.toml", "--set", "factor=7"]);
    let value: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let key = value["nodes"][1]["outputs"]["result"]
        .as_str()
        .unwrap()
        .to_string();
    let object = project
        .store()
        .join("v1/objects")
        .join(&key[..2])
        .join(&key[2..]);
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(object).unwrap()).unwrap();
    assert_eq!(result["factor"], 7);
}

/// Regression: `--store NAME` (a relative path of one component) failed with `cannot create :
/// No such file or directory`: the store's folders were created up to the path's parent, which
/// for such a path is the empty path, not the working directory; and an `exec` node given paths
/// inside a relative store could not find them from its own folder.
#[test]
fn a_store_named_by_a_relative_path_is_created_in_the_working_directory() {
    let project = words_project();
    let output = project.run(&["--store", "store2", "-q", "run", "tables/words.toml"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(project.path().join("store2/v1/FORMAT").is_file());
}
