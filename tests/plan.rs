//! `plan`: what would run and why.

use crate::support::words_project;

#[test]
fn plan_says_why_each_node_must_run() {
    let project = words_project();
    insta::assert_snapshot!(
        "plan_empty_store",
        project.snapshot(&["plan", "tables/words.toml"])
    );
    project.run(&["run", "tables/words.toml"]);
    insta::assert_snapshot!(
        "plan_all_cached",
        project.snapshot(&["plan", "tables/words.toml"])
    );
    project.write("other.txt", "alpha beta\n");
    insta::assert_snapshot!(
        "plan_after_source_edit",
        project.snapshot(&["plan", "tables/words.toml"])
    );
    insta::assert_snapshot!(
        "plan_after_param_change",
        project.snapshot(&["plan", "recipes/count.toml", "--set", "factor=3"])
    );
}

#[test]
fn plan_json_is_stable() {
    let project = words_project();
    let output = project.run(&["plan", "--json", "tables/words.toml"]);
    let value: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(value["run"], 7);
    assert_eq!(value["cached"], 0);
    assert_eq!(value["nodes"][0]["reasons"][0], "never built");
}

/// Recipe files of the project that only exist to be extended: they leave parameters or nodes
/// to the files that extend them, so they do not resolve alone.
const FRAGMENTS: [&str; 5] = [
    "recipes/base.toml",
    "recipes/synthetic.toml",
    "recipes/diagnostics/heldout_real.toml",
    "recipes/diagnostics/spatial_probe.toml",
    "recipes/diagnostics/teacher_forcing.toml",
];

fn toml_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("readable folder")
        .flatten()
        .map(|e| e.path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            if path.file_name().is_some_and(|n| n != "scales") {
                toml_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_shipped_recipe_table_and_figure_resolves_at_every_scale() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["recipes", "tables", "figures"] {
        toml_files(&root.join(dir), &mut files);
    }
    let store = tempfile::tempdir().expect("temp dir");
    let mut checked = 0;
    for file in &files {
        let relative = file
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let fragment = FRAGMENTS.contains(&relative.as_str());
        for scale in ["tiny", "mini", "paper"] {
            let output = std::process::Command::new(env!("CARGO_BIN_EXE_gra-repro"))
                .args(["-q", "--store"])
                .arg(store.path())
                .args(["plan", "--scale", scale, &relative])
                .current_dir(root)
                .env_remove("GRA_REPRO_STORE")
                .env("NO_COLOR", "1")
                .output()
                .expect("the binary runs");
            assert_eq!(
                output.status.success(),
                !fragment,
                "{relative} at scale {scale}: {}",
                String::from_utf8_lossy(&output.stderr)
            );
            checked += 1;
        }
    }
    // The shipped methods, ablations, diagnostics, reports, tables and figures.
    assert!(checked >= 3 * 30, "{checked}");
}
