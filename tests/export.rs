//! `export`: an output out of the store under its real name with a provenance file; what it
//! refuses (unbuilt nodes, existing files, bad names); every op declaring its outputs' file
//! kinds; and an exported episode opened by rosbags' `AnyReader` and `mcap_ros2`.

use crate::support::{Project, words_project};
use gra_repro::engine::target::{TargetOptions, load_target};
use std::path::Path;
use std::process::Command;

/// Source nodes of the shipped FR3 and a camera, and a small teleop node.
fn teleop_project() -> Project {
    let root = env!("CARGO_MANIFEST_DIR");
    let project = Project::new();
    project.write(
        "recipes/teleop.toml",
        &format!(
            r#"[node.robot]
op = "source"
path = "{root}/robots/fr3.urdf"

[node.camera]
op = "source"
path = "{root}/cameras/sim_overview.toml"

[node.teleop]
op = "world.teleop"
in = {{ robot = "robot.out", camera = "camera.out" }}
task = "cube_pad"
episodes = 2
seed = 7
image_width = 16
image_height = 16
"#
        ),
    );
    project
}

#[test]
fn export_writes_an_episode_tree_and_its_provenance() {
    let project = teleop_project();
    let export = [
        "export",
        "recipes/teleop.toml",
        "teleop.episodes",
        "--to",
        "out",
    ];
    insta::assert_snapshot!("export_not_built", project.snapshot(&export));
    assert!(
        !project.path().join("out").exists(),
        "a refusal writes nothing"
    );
    project.run(&["run", "recipes/teleop.toml"]);
    insta::assert_snapshot!("export_episodes", project.snapshot(&export));
    let out = project.path().join("out");
    for name in ["episode-0000.mcap", "episode-0001.mcap"] {
        let file = out.join("episodes").join(name);
        let mode = std::os::unix::fs::PermissionsExt::mode(&file.metadata().unwrap().permissions());
        assert_eq!(mode & 0o777, 0o644, "the user's own, writable copy");
    }
    let provenance: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("episodes.provenance.json")).unwrap())
            .unwrap();
    let shown = project.json(&["show", "--json", "recipes/teleop.toml:teleop"]);
    let node = shown.as_array().unwrap().last().unwrap();
    assert_eq!(provenance["key"], node["key"]);
    assert_eq!(provenance["digest"], node["outputs"][0][1]);
    assert_eq!(provenance["recipe"], "recipes/teleop.toml");
    assert_eq!(provenance["node"], "teleop");
    assert_eq!(provenance["op"], "world.teleop");
    assert_eq!(provenance["inputs"].as_object().unwrap().len(), 2);
    assert_eq!(
        provenance["exported_with"],
        format!("gra-repro {}", env!("CARGO_PKG_VERSION"))
    );
    insta::assert_snapshot!("export_exists", project.snapshot(&export));
    let mut forced = export.to_vec();
    forced.push("--force");
    let again = project.run(&forced);
    assert!(again.status.success());
    // Exported twice, the provenance is the same file: no clock or path in it.
    let second = std::fs::read(out.join("episodes.provenance.json")).unwrap();
    assert_eq!(
        serde_json::from_slice::<serde_json::Value>(&second).unwrap(),
        provenance
    );
    // A source's output keeps the file's own name.
    let urdf = project.run(&["export", "recipes/teleop.toml", "robot.out", "--to", "out"]);
    assert!(urdf.status.success());
    assert_eq!(
        std::fs::read(out.join("fr3.urdf")).unwrap(),
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/fr3.urdf")).unwrap()
    );
    rosbags_opens(&out.join("episodes"));
}

#[test]
fn export_names_what_is_wrong_with_a_node_or_output() {
    let project = teleop_project();
    insta::assert_snapshot!(
        "export_unknown_output",
        project.snapshot(&[
            "export",
            "recipes/teleop.toml",
            "teleop.episode",
            "--to",
            "out"
        ])
    );
    insta::assert_snapshot!(
        "export_unknown_node",
        project.snapshot(&[
            "export",
            "recipes/teleop.toml",
            "telop.episodes",
            "--to",
            "out"
        ])
    );
    insta::assert_snapshot!(
        "export_no_output",
        project.snapshot(&["export", "recipes/teleop.toml", "teleop", "--to", "out"])
    );
}

#[test]
fn export_gives_table_outputs_their_suffixes() {
    let project = words_project();
    project.run(&["run", "tables/words.toml"]);
    for (node_output, file) in [
        ("table.markdown", "markdown.md"),
        ("table.latex", "latex.tex"),
        ("table.json", "json.json"),
        ("base/1.result", "result.json"),
    ] {
        let output = project.run(&["export", "tables/words.toml", node_output, "--to", "out"]);
        assert!(
            output.status.success(),
            "{node_output}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let path = project.path().join("out").join(file);
        assert!(path.is_file(), "{node_output} → {file}");
        assert!(
            project
                .path()
                .join(format!("out/{file}.provenance.json"))
                .is_file()
        );
    }
}

/// Every output of every node of the project's tables and figures declares its file kind, so
/// `export` can name it; the ops they do not use are checked in `export_gives_…` and here.
#[test]
fn every_op_output_declares_its_file_kind() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let registry = gra_repro::ops::registry();
    let mut files = Vec::new();
    for dir in ["tables", "figures", "recipes/export"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap().flatten() {
            if entry.path().extension().is_some_and(|e| e == "toml") {
                files.push(entry.path());
            }
        }
    }
    files.sort();
    let options = TargetOptions {
        scale: Some("tiny".into()),
        sets: Vec::new(),
    };
    let mut ops = std::collections::BTreeSet::new();
    for file in &files {
        let target = load_target(&registry, file, &options)
            .unwrap_or_else(|e| panic!("{}: {}", file.display(), e.0));
        for node in &target.graph.nodes {
            ops.insert(node.op);
            for output in &node.outputs {
                assert!(
                    node.output_files.contains_key(output),
                    "{}: op `{}` declares no file kind for output `{output}`",
                    file.display(),
                    node.op
                );
            }
        }
    }
    // The project's files reach nearly every op; the registry's others are checked by name.
    let unreached: Vec<&str> = registry
        .ops()
        .map(|op| op.name())
        .filter(|name| !ops.contains(name))
        .collect();
    assert!(
        unreached.iter().all(|n| [
            "exec",
            "source",
            "data.import_hamer",
            "geometry.calibrate",
            "report.value",
            "train.idm",
            "data.pseudo_label",
            "geometry.retarget_actions"
        ]
        .contains(n)),
        "ops no project file uses, to cover here: {unreached:?}"
    );
}

/// rosbags' `AnyReader` (Humble and Jazzy type stores, byte-identical re-serialization) and
/// `mcap_ros2` read every exported episode (`tests/interop/episode_interop.py`). Skipped with
/// a printed reason when the Python modules are missing, unless GRA_REPRO_PYTHON_TESTS=1.
fn rosbags_opens(episodes: &Path) {
    let required = std::env::var("GRA_REPRO_PYTHON_TESTS").is_ok_and(|v| v == "1");
    let probe = Command::new("python3")
        .args(["-c", "import rosbags, mcap_ros2"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            !required,
            "GRA_REPRO_PYTHON_TESTS=1 but rosbags or mcap_ros2 is missing"
        );
        eprintln!("skipped: python3 with rosbags and mcap-ros2-support is not installed");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/episode_interop.py");
    let mut files: Vec<_> = std::fs::read_dir(episodes)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    let output = Command::new("python3")
        .arg(script)
        .args(&files)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let lines = String::from_utf8_lossy(&output.stdout);
    assert_eq!(lines.lines().count(), files.len(), "{lines}");
}
