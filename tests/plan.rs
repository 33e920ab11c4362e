//! `plan`: what would run and why.

use crate::support::{COUNT_RECIPE, words_project};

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
const FRAGMENTS: [&str; 9] = [
    "recipes/base.toml",
    "recipes/generated_videos.toml",
    "recipes/synthetic.toml",
    "recipes/external/base.toml",
    "recipes/external/synthetic.toml",
    "recipes/diagnostics/heldout_real.toml",
    "recipes/diagnostics/spatial_probe.toml",
    "recipes/diagnostics/teacher_forcing.toml",
    "recipes/sweeps/generator_knobs.toml",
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

/// A record `run` would not serve plans as a rebuild, saying what is wrong, and `plan` moves
/// nothing (it only reads).
#[test]
fn plan_reports_a_damaged_cached_result_as_a_rebuild() {
    let project = words_project();
    let run = project.json(&["run", "--json", "tables/words.toml"]);
    let node = run["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["op"] == "report.table")
        .unwrap();
    let key = node["key"].as_str().unwrap();
    let markdown = node["outputs"]["markdown"].as_str().unwrap();
    let store = project.store();
    let record = store.join("v1/nodes").join(format!("{key}.json"));
    let object = store
        .join("v1/objects")
        .join(&markdown[..2])
        .join(&markdown[2..]);
    let writable = |path: &std::path::Path| {
        std::fs::set_permissions(path, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap()
    };

    let reasons_of = |plan: &serde_json::Value| {
        let nodes = plan["nodes"].as_array().unwrap();
        let node = nodes.iter().find(|n| n["key"] == key).unwrap();
        node["reasons"].to_string()
    };

    std::fs::remove_file(&object).unwrap();
    let plan = project.json(&["plan", "--json", "tables/words.toml"]);
    assert_eq!(plan["run"], 1, "{plan}");
    let reasons = reasons_of(&plan);
    assert!(
        reasons.contains("its cached result is damaged") && reasons.contains(markdown),
        "{reasons}"
    );
    assert!(record.exists(), "plan moves nothing aside");

    writable(&record);
    std::fs::write(&record, b"{ \"key\": ").unwrap();
    let plan = project.json(&["plan", "--json", "tables/words.toml"]);
    assert_eq!(plan["run"], 1, "{plan}");
    let reasons = reasons_of(&plan);
    assert!(reasons.contains("its record is unreadable"), "{reasons}");
    assert!(project.run(&["run", "tables/words.toml"]).status.success());
    assert_eq!(
        project.json(&["plan", "--json", "tables/words.toml"])["run"],
        0
    );
}

/// Checks that span nodes fail `plan` (exit 2) at the field, before anything is built: more
/// episodes than the teleop node records, a rest posture of the wrong length for the URDF, a
/// TCP link the URDF does not have.
#[test]
fn cross_node_checks_fail_at_plan_time_at_the_field() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let store = tempfile::tempdir().expect("temp dir");
    let mut shown = String::new();
    for set in [
        "n_real=500",
        "node.eval.rest_posture_rad=[0.0, 0.1]",
        "node.eval.tcp_link=\"fr3_hand_tpc\"",
    ] {
        let output = std::process::Command::new(env!("CARGO_BIN_EXE_gra-repro"))
            .args(["-q", "--store"])
            .arg(store.path())
            .args(["plan", "recipes/methods/real_only.toml", "--set", set])
            .current_dir(root)
            .env_remove("GRA_REPRO_STORE")
            .env("NO_COLOR", "1")
            .output()
            .expect("the binary runs");
        assert_eq!(output.status.code(), Some(2), "{set}");
        shown.push_str(&format!(
            "$ plan recipes/methods/real_only.toml --set {set}\n{}\n",
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    insta::assert_snapshot!("plan_cross_node_checks", shown);
}

/// The paper-scale recipes (recipes/external/) resolve the whole main table, five methods × three
/// tasks, and `plan` shows the command of each external program: HaMeR, Mitty's fine-tuning and
/// generation, OpenVLA-OFT's fine-tuning (Real-only, GRA's two stages), with the resources a
/// cluster executor would ask for. They cannot run here; the snapshot pins what they would run.
#[test]
fn paper_scale_recipes_plan_the_main_table_with_each_command() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let store = tempfile::tempdir().expect("temp dir");
    let plan = |json: bool| {
        let mut args = vec!["-q", "--store"];
        let store = store.path().to_str().unwrap();
        args.push(store);
        args.extend(["plan", "--scale", "paper", "tables/external/main.toml"]);
        if json {
            args.push("--json");
        }
        let output = std::process::Command::new(env!("CARGO_BIN_EXE_gra-repro"))
            .args(&args)
            .current_dir(root)
            .env_remove("GRA_REPRO_STORE")
            .env("NO_COLOR", "1")
            .output()
            .expect("the binary runs");
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        String::from_utf8(output.stdout).expect("UTF-8")
    };
    let value: serde_json::Value = serde_json::from_str(&plan(true)).expect("JSON");
    let nodes = value["nodes"].as_array().unwrap();
    // 5 rows × 3 tasks, each with its policy, trial sheet, evaluation and cell.
    let ending = |suffix: &str| {
        nodes
            .iter()
            .filter(|n| n["label"].as_str().unwrap().ends_with(suffix))
            .count()
    };
    assert_eq!(ending(" › policy"), 15);
    assert_eq!(ending(" › eval"), 15);
    // One Mitty adapter for the three tasks; one HaMeR run and one generation per task.
    assert_eq!(ending(" › mitty_adapter"), 1);
    assert_eq!(ending(" › hamer"), 3);
    assert_eq!(ending(" › generate"), 3);
    let mut shown = String::new();
    for label in [
        "DreamGen-style › Cube → Pad › hamer",
        "DreamGen-style › Cube → Pad › mitty_adapter",
        "DreamGen-style › Cube → Pad › generate",
        "Real-only › Cube → Pad › policy",
        "GRA › Cube → Pad › stage1",
        "GRA › Cube → Pad › policy",
    ] {
        let label = format!("tables/external/main.toml › {label}");
        let node = nodes
            .iter()
            .find(|n| n["label"] == label.as_str())
            .unwrap_or_else(|| panic!("no node {label}"));
        shown.push_str(&format!("--- {label}\nresources {}\n", node["resources"]));
        for word in node["argv"].as_array().expect("an exec node's argv") {
            shown.push_str(word.as_str().unwrap());
            shown.push('\n');
        }
    }
    insta::assert_snapshot!("plan_paper_cluster_commands", shown);
    // The text form shows the same commands, shell-quoted, under their nodes.
    let text = plan(false);
    assert!(text.starts_with("110 to run, 0 cached"), "{text}");
    assert!(
        text.contains("$ apptainer exec --nv --bind {work} --pwd /app"),
        "{text}"
    );
    assert!(
        text.contains("resources: 16 cpus, 128 GiB, 1 GPU, 1-00:00:00"),
        "{text}"
    );
    // The copies of the lab's recordings and the trial sheets run where the coordinator runs.
    let local = nodes
        .iter()
        .filter(|n| n["label"].as_str().unwrap().ends_with("_recordings"))
        .inspect(|n| assert_eq!(n["resources"]["local"], true, "{n}"))
        .count();
    assert_eq!(local, 3 + 3 + 1 + 15);
}

/// A scale may cite the paper's stated values (`${paper.NAME}` from recipes/paper.toml's
/// `[params.paper]`) whatever the recipe extends; a citation of a value the file does not have
/// points into the scale file. The shipped paper scale resolves for every shipped recipe
/// (`every_shipped_recipe_table_and_figure_resolves_at_every_scale`).
#[test]
fn a_scale_cites_the_papers_values_for_any_recipe() {
    let project = words_project();
    project
        .write("recipes/paper.toml", "[params.paper]\nfactor = 7\n")
        .write(
            "recipes/scales/cited.toml",
            "steps = 1\nfactor = \"${paper.factor}\"\n",
        )
        .write(
            "recipes/cited.toml",
            &COUNT_RECIPE.replace("factor = 2", "factor = \"${scale.factor}\""),
        );
    let output = project.run(&["plan", "--json", "--scale", "cited", "recipes/cited.toml"]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{text}");
    assert!(text.contains("\\\"factor\\\": 7"), "{text}");
    project.write(
        "recipes/scales/cited.toml",
        "steps = 1\nfactor = \"${paper.factr}\"\n",
    );
    let output = project.run(&["plan", "--scale", "cited", "recipes/cited.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("recipes/scales/cited.toml"), "{stderr}");
    assert!(stderr.contains("paper.factor"), "{stderr}");
}
