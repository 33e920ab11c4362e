//! `diff`: parameters that differ after resolution, nodes whose ids change, shared nodes,
//! and the table cells that would move.

use crate::support::words_project;

#[test]
fn diff_of_a_recipe_and_its_variant() {
    let project = words_project();
    project.write(
        "recipes/count_x3.toml",
        "extends = [\"count.toml\"]\n[params]\nfactor = 3\n",
    );
    insta::assert_snapshot!(
        "diff_recipes",
        project.snapshot(&["diff", "recipes/count.toml", "recipes/count_x3.toml"])
    );
    let output = project.run(&[
        "diff",
        "--json",
        "recipes/count.toml",
        "recipes/count_x3.toml",
    ]);
    let value: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(value["params"][0]["path"], "factor");
    assert_eq!(value["shared"], serde_json::json!(["data"]));
    assert_eq!(value["changed"][0]["name"], "count");
    // Both rows of the words table use count.toml; each row's own factor column wins over the
    // recipe's, so no cell moves.
    assert_eq!(value["cells"], serde_json::json!([]));
}

#[test]
fn diff_names_the_cells_that_move() {
    let project = words_project();
    project.write(
        "recipes/count_other.toml",
        "extends = [\"count.toml\"]\n[node.count]\nargv = [\"sh\", \"-c\", \"echo '{\\\"value\\\": 0}' > {out.result}\"]\n",
    );
    insta::assert_snapshot!(
        "diff_moving_cells",
        project.snapshot(&["diff", "recipes/count.toml", "recipes/count_other.toml"])
    );
}

#[test]
fn diff_of_two_points_of_a_table_shows_the_knob_and_the_cells_that_move() {
    let project = words_project();
    // A second table that reads the same nodes: its cells move with the words table's.
    project.write(
        "tables/words_again.toml",
        &crate::support::WORDS_TABLE.replace("title = \"Words\"", "title = \"Words again\""),
    );
    insta::assert_snapshot!(
        "diff_points",
        project.snapshot(&[
            "diff",
            "tables/words.toml:base/1",
            "tables/words.toml:base/2"
        ])
    );
    let value = project.json(&[
        "diff",
        "--json",
        "tables/words.toml:base/1",
        "tables/words.toml:other/1",
    ]);
    assert_eq!(value["params"][0]["path"], "file");
    assert_eq!(value["changed"][0]["name"], "count");
    assert_eq!(value["changed"][1]["name"], "data");
    assert_eq!(value["cells"].as_array().unwrap().len(), 2);
    assert_eq!(value["cells"][0]["row"], "base");
    assert_eq!(value["cells"][0]["column"], "1");
    // The same point twice: nothing differs, nothing moves.
    let same = project.json(&[
        "diff",
        "--json",
        "tables/words.toml:other/2",
        "tables/words.toml:other/2",
    ]);
    assert_eq!(same["changed"], serde_json::json!([]));
    assert_eq!(same["cells"], serde_json::json!([]));
}

#[test]
fn a_point_that_is_no_cell_is_a_usage_error_with_the_labels() {
    let project = words_project();
    insta::assert_snapshot!(
        "diff_points_bad_row",
        project.snapshot(&[
            "diff",
            "tables/words.toml:bsae/1",
            "tables/words.toml:base/2"
        ])
    );
    let output = project.run(&[
        "diff",
        "tables/words.toml:base/3",
        "tables/words.toml:base/2",
    ]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("has no column `3`"), "{stderr}");
    let output = project.run(&["diff", "tables/words.toml:base/1", "recipes/count.toml"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("not one of each"));
}
