//! Tables whose `[[column]]`s are different measurements of the same rows, each column with
//! its own template and, where it wants, its own cell node; a row without a measurement lists
//! the column in `absent` and shows "—". Then the repository's own diagnostics table and
//! figures, built from an empty store at the `tiny` scale.

use crate::support::{COUNT_RECIPE, Project, words_project};
use std::path::Path;

/// The count recipe with a second node (the characters), so a column can name it.
const MEASURE_RECIPE: &str = r#"extends = ["count.toml"]

[node.chars]
op = "exec"
in = { text = "data.out" }
argv = ["sh", "-c", "printf '{\"chars\": %d}' $(wc -c < {in.text}) > {out.result}"]
outputs = { result = "result.json" }
"#;

const MEASURE_TABLE: &str = r#"title = "Measurements"
cell = "count.result"

[[column]]
label = "Words"
value = "{value}"

[[column]]
label = "Words × factor"
value = "{value} × {factor}"

[[column]]
label = "Characters"
cell = "chars.result"
value = "{chars}"

[[row]]
label = "both"
recipe = "../recipes/measure.toml"

[[row]]
label = "words only"
recipe = "../recipes/count.toml"
set = { file = "../other.txt" }
absent = ["Characters"]
"#;

fn measure_project() -> Project {
    let project = words_project();
    project
        .write("recipes/measure.toml", MEASURE_RECIPE)
        .write("tables/measure.toml", MEASURE_TABLE);
    project
}

#[test]
fn columns_name_their_own_cells_and_absent_cells_show_a_dash() {
    let project = measure_project();
    insta::assert_snapshot!(
        "measure_columns_run",
        project.snapshot(&["run", "tables/measure.toml"])
    );
}

#[test]
fn a_column_node_the_row_lacks_is_an_error_that_points_at_absent() {
    let project = measure_project();
    project.write(
        "tables/measure.toml",
        &MEASURE_TABLE.replace("absent = [\"Characters\"]\n", ""),
    );
    insta::assert_snapshot!(
        "measure_columns_missing_node",
        project.snapshot(&["run", "tables/measure.toml"])
    );
}

#[test]
fn absent_must_name_a_column() {
    let project = measure_project();
    project.write(
        "tables/measure.toml",
        &MEASURE_TABLE.replace("absent = [\"Characters\"]", "absent = [\"Charactres\"]"),
    );
    insta::assert_snapshot!(
        "measure_columns_unknown_absent",
        project.snapshot(&["run", "tables/measure.toml"])
    );
}

#[test]
fn columns_and_column_parameters_do_not_mix() {
    let project = Project::new();
    project
        .write("data.txt", "one two\n")
        .write("recipes/count.toml", COUNT_RECIPE)
        .write(
            "tables/mixed.toml",
            &format!("columns = {{ factor = [1, 2] }}\n{MEASURE_TABLE}")
                .replace("../recipes/measure.toml", "../recipes/count.toml"),
        );
    insta::assert_snapshot!(
        "measure_columns_mixed",
        project.snapshot(&["run", "tables/mixed.toml"])
    );
}

/// `run --json` of a repository file at the tiny scale into `store`: the report.
fn run_repository(store: &Path, file: &str) -> serde_json::Value {
    let root = env!("CARGO_MANIFEST_DIR");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_gra-repro"))
        .args([
            "--store",
            store.to_str().unwrap(),
            "--quiet",
            "run",
            "--json",
        ])
        .args(["--scale", "tiny", file])
        .current_dir(root)
        .env_remove("GRA_REPRO_STORE")
        .output()
        .expect("the binary runs");
    assert!(
        output.status.success(),
        "{file}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("a JSON report")
}

/// The bytes of output `output` of the node labelled `… › node`.
fn output_bytes(store: &Path, report: &serde_json::Value, node: &str, output: &str) -> Vec<u8> {
    let suffix = format!(" › {node}");
    let entry = report["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["label"].as_str().unwrap().ends_with(&suffix))
        .unwrap_or_else(|| panic!("no node {node}"));
    let digest = entry["outputs"][output].as_str().unwrap();
    let path = store
        .join("v1/objects")
        .join(&digest[..2])
        .join(&digest[2..]);
    std::fs::read(path).unwrap()
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn the_diagnostics_table_and_figures_build_at_tiny_and_are_cached_on_a_second_run() {
    let store = tempfile::tempdir().unwrap();
    let store = store.path();
    let table = run_repository(store, "tables/diagnostics.toml");
    let rows = table["table"]["rows"].as_array().unwrap();
    let labels: Vec<&str> = rows.iter().map(|r| r["label"].as_str().unwrap()).collect();
    assert_eq!(
        labels,
        [
            "Pre-trained backbone (reference)",
            "Real-only",
            "DreamGen-style",
            "MimicDreamer-style",
            "GRA"
        ]
    );
    // The backbone alone has no action head: its action columns are missing, not numbers.
    assert_eq!(rows[0]["text"][2], "—");
    assert_eq!(rows[0]["text"][3], "—");
    assert!(rows[0]["cells"][2].is_null());
    for row in rows {
        assert!(row["text"][0].as_str().unwrap().contains(" ± "), "{row}");
        assert!(row["cells"][0]["splits"] == 5, "{row}");
    }
    for row in &rows[1..] {
        let mm = row["cells"][2]["first_step_position_mm"].as_f64().unwrap();
        assert!(mm.is_finite() && mm > 0.0, "{row}");
    }

    let figure = run_repository(store, "figures/preservation_gap.toml");
    let png = output_bytes(store, &figure, "figure", "png");
    assert_eq!(png_size(&png), (960, 400));
    let svg = String::from_utf8(output_bytes(store, &figure, "figure", "svg")).unwrap();
    assert!(svg.contains("simulated world") && svg.contains(">Stage 1</text>"));
    let values: serde_json::Value =
        serde_json::from_slice(&output_bytes(store, &figure, "figure", "values")).unwrap();
    for (_, cell) in values.as_object().unwrap() {
        let gap = cell["s_to_r_mean"].as_f64().unwrap() - cell["r_to_r_mean"].as_f64().unwrap();
        assert!(
            (gap - cell["gap_mean"].as_f64().unwrap()).abs() < 1e-9,
            "{cell}"
        );
    }

    let overlays = run_repository(store, "figures/stage1_overlays_cup_coaster.toml");
    let sheet = output_bytes(store, &overlays, "overlays", "png");
    // Five 64-px frames enlarged 4× per row, three rows, 4 px gaps.
    assert_eq!(png_size(&sheet), (5 * 260 + 4, 3 * 260 + 4));
    let panels: serde_json::Value =
        serde_json::from_slice(&output_bytes(store, &overlays, "overlays", "panels")).unwrap();
    assert_eq!(panels["panels"].as_array().unwrap().len(), 15);

    let again = run_repository(store, "figures/preservation_gap.toml");
    assert_eq!(again["executed"], 0);
    assert_eq!(output_bytes(store, &again, "figure", "png"), png);
}
