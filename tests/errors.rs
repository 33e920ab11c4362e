//! Every kind of bad input gets a diagnostic naming the file, line and column, showing the
//! line with a caret and a hint, exits with status 2 and touches nothing in the store.

use crate::support::{Project, words_project};

/// Writes `recipe` as `recipes/bad.toml` (beside the count recipe), runs it, and checks the
/// store was not created.
fn check(name: &str, recipe: &str) {
    let project = words_project();
    project.write("recipes/bad.toml", recipe);
    let text = project.snapshot(&["run", "recipes/bad.toml"]);
    assert!(text.starts_with("status: 2\n"), "{text}");
    assert!(!project.store().exists(), "an error touched the store");
    insta::assert_snapshot!(name, text);
}

#[test]
fn syntax_error() {
    check(
        "error_syntax",
        "[node.a]\nop = \"exec\"\nargv = [\"true\"\n",
    );
}

#[test]
fn unknown_field_suggests_the_intended_one() {
    check(
        "error_unknown_field",
        "[node.a]\nop = \"exec\"\nargv = [\"true\"]\noutptus = { r = \"r.json\" }\noutputs = { r = \"r.json\" }\n",
    );
}

#[test]
fn wrong_type() {
    check(
        "error_wrong_type",
        "[node.a]\nop = \"exec\"\nargv = \"true\"\noutputs = { r = \"r.json\" }\n",
    );
}

#[test]
fn unknown_op() {
    check("error_unknown_op", "[node.a]\nop = \"exce\"\n");
}

#[test]
fn unknown_node_reference() {
    check(
        "error_unknown_node",
        "[node.data]\nop = \"source\"\npath = \"../data.txt\"\n\n[node.b]\nop = \"exec\"\nin = { x = \"dta.out\" }\nargv = [\"true\"]\noutputs = { r = \"r\" }\n",
    );
}

#[test]
fn unknown_output_reference() {
    check(
        "error_unknown_output",
        "[node.data]\nop = \"source\"\npath = \"../data.txt\"\n\n[node.b]\nop = \"exec\"\nin = { x = \"data.ouput\" }\nargv = [\"true\"]\noutputs = { r = \"r\" }\n",
    );
}

#[test]
fn cycle() {
    check(
        "error_cycle",
        "[node.a]\nop = \"exec\"\nin = { x = \"b.r\" }\nargv = [\"true\"]\noutputs = { r = \"r\" }\n\n[node.b]\nop = \"exec\"\nin = { x = \"a.r\" }\nargv = [\"true\"]\noutputs = { r = \"r\" }\n",
    );
}

#[test]
fn missing_source_file() {
    check(
        "error_missing_source",
        "[node.data]\nop = \"source\"\npath = \"../dta.txt\"\n",
    );
}

#[test]
fn unknown_reference() {
    check(
        "error_unknown_reference",
        "[params]\nfactor = 2\n[node.a]\nop = \"exec\"\nargv = [\"echo\", \"${factr}\"]\noutputs = { r = \"r\" }\n",
    );
}

#[test]
fn unknown_parameter_in_set() {
    let project = words_project();
    let text = project.snapshot(&["run", "recipes/count.toml", "--set", "fator=3"]);
    assert!(!project.store().exists());
    insta::assert_snapshot!("error_unknown_set", text);
}

#[test]
fn unknown_scale() {
    let project = words_project();
    insta::assert_snapshot!(
        "error_unknown_scale",
        project.snapshot(&["run", "recipes/count.toml", "--scale", "tinny"])
    );
}

#[test]
fn missing_file() {
    let project = Project::new();
    insta::assert_snapshot!(
        "error_missing_file",
        project.snapshot(&["run", "tables/nope.toml"])
    );
}

#[test]
fn table_errors_point_into_the_table() {
    let project = words_project();
    project.write(
        "tables/bad.toml",
        "title = \"t\"\ncell = \"count.result\"\nformat = { delta_vs = \"bsae\" }\n\n[[row]]\nlabel = \"base\"\nrecipe = \"../recipes/count.toml\"\n",
    );
    insta::assert_snapshot!(
        "error_table_delta_vs",
        project.snapshot(&["run", "tables/bad.toml"])
    );
    project.write(
        "tables/bad.toml",
        "titel = \"t\"\ncell = \"count.result\"\n\n[[row]]\nlabel = \"base\"\nrecipe = \"../recipes/count.toml\"\n",
    );
    insta::assert_snapshot!(
        "error_table_unknown_key",
        project.snapshot(&["run", "tables/bad.toml"])
    );
}

#[test]
fn a_misspelt_resources_field_suggests_the_intended_one() {
    check(
        "error_resources_field",
        "[node.a]\nop = \"exec\"\nargv = [\"true\"]\noutputs = { r = \"r\" }\nresources = { gpu = 1 }\n",
    );
}

#[test]
fn a_time_limit_slurm_cannot_read_is_placed_at_its_value() {
    check(
        "error_resources_time",
        "[node.a]\nop = \"exec\"\nargv = [\"true\"]\noutputs = { r = \"r\" }\nresources = { cpus = 2, time = \"1:2:3:4\" }\n",
    );
}

/// An evaluation node: a trained policy (a source stands in for its model; nothing runs).
fn eval_node(protocol: &str) -> String {
    format!(
        "[node.m]\nop = \"source\"\npath = \"../data.txt\"\n[node.eval]\nop = \"eval.closed_loop\"\n\
         in = {{ policy = \"m.out\", robot = \"m.out\", camera = \"m.out\" }}\ntask = \"cube_pad\"\n{protocol}"
    )
}

#[test]
fn a_trained_policy_evaluation_states_its_protocol() {
    check("error_protocol_missing", &eval_node(""));
    check("error_protocol_half", &eval_node("actions_per_query = 8\n"));
}

#[test]
fn an_ensemble_of_one_chunk_and_an_ensemble_of_open_loop_chunks_are_refused() {
    check(
        "error_protocol_ensemble_of_one",
        &eval_node("actions_per_query = 1\ntemporal_ensemble = 1\n"),
    );
    check(
        "error_protocol_ensemble_open_loop",
        &eval_node("actions_per_query = 8\ntemporal_ensemble = 8\n"),
    );
}

#[test]
fn zero_cores_are_refused() {
    check(
        "error_resources_cpus",
        "[node.a]\nop = \"exec\"\nargv = [\"true\"]\noutputs = { r = \"r\" }\nresources = { cpus = 0 }\n",
    );
}

#[test]
fn a_bad_project_file_and_detach_without_slurm_are_usage_errors() {
    let project = words_project();
    project.write(
        "recipes/ok.toml",
        "[node.a]\nop = \"exec\"\nargv = [\"touch\", \"{out.r}\"]\noutputs = { r = \"r\" }\n",
    );
    project.write("gra-repro.toml", "[executor.slurm]\npartiton = \"gpu\"\n");
    let bad_file = project.snapshot(&["run", "recipes/ok.toml", "--executor", "slurm"]);
    project.write("gra-repro.toml", "[executor]\nkind = \"local\"\n");
    let detach = project.snapshot(&["run", "recipes/ok.toml", "--detach"]);
    let poll = project.snapshot(&[
        "run",
        "recipes/ok.toml",
        "--executor",
        "slurm",
        "--poll-interval",
        "0",
    ]);
    assert!(!project.store().exists(), "an error touched the store");
    insta::assert_snapshot!(
        "error_executor_settings",
        format!("{bad_file}\n{detach}\n{poll}")
    );
}

#[test]
fn the_slurm_executor_without_slurm_names_the_missing_client_and_the_fix() {
    let project = words_project();
    project.write(
        "recipes/ok.toml",
        "[node.a]\nop = \"exec\"\nargv = [\"touch\", \"{out.r}\"]\noutputs = { r = \"r\" }\n",
    );
    let output = project
        .command(&["run", "recipes/ok.toml", "--executor", "slurm"])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let text = crate::support::render(project.path(), &output);
    assert!(text.starts_with("status: 1\n"), "{text}");
    insta::assert_snapshot!("error_slurm_missing", text);
}
