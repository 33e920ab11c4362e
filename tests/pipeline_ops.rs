//! The data-path ops through the command line: a tiny recipe per op in a temporary project
//! (robot and camera files from the repository by absolute path), checks on what the outputs
//! hold, and a second run that takes every node from the store with identical digests.

use crate::support::Project;
use gra_repro::artifact_formats::{
    action_tree, episode_tree, hand_tree, video_tree, waypoint_tree,
};
use gra_repro::episode::{ActionStats, ReadOptions, TrainingDataset};
use gra_repro::store::{Digest, Store};
use std::path::PathBuf;

/// Source nodes of the shipped FR3 and D435 camera.
pub fn sources() -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    format!(
        r#"[node.robot]
op = "source"
path = "{root}/robots/fr3.urdf"

[node.camera]
op = "source"
path = "{root}/cameras/d435_third_person.toml"
"#
    )
}

const TELEOP: &str = r#"
[node.teleop]
op = "world.teleop"
in = { robot = "robot.out", camera = "camera.out" }
task = "cube_pad"
episodes = 3
seed = 7
image_width = 16
image_height = 16
"#;

const DEMOS: &str = r#"
[node.demos]
op = "world.human_demos"
in = { robot = "robot.out", camera = "camera.out" }
task = "cup_coaster"
demos = 2
seed = 3
"#;

/// The simulated hand's pinch point seen from its wrist (`world::human_hand`), and Franka's
/// ready posture as IK rest posture.
const DERIVE: &str = r#"
[node.derive]
op = "geometry.derive_waypoints"
in = { hands = "demos.demos", robot = "robot.out", camera = "camera.out" }
retarget = { tcp_offset_hand_m = [0.085, 0.0, 0.05] }
ik = { rest_posture = [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483] }
"#;

const GENERATE: &str = r#"
[node.generate]
op = "world.generate"
in = { demos = "demos.demos", robot = "robot.out", camera = "camera.out" }
image_width = 16
image_height = 16
"#;

/// A finished run: its JSON and a way to reach the outputs.
pub struct Built {
    project: Project,
    json: serde_json::Value,
}

impl Built {
    /// The project the recipe was built in (its store, for `export`).
    pub fn project(&self) -> &Project {
        &self.project
    }

    pub fn digest(&self, node: &str, output: &str) -> Digest {
        let suffix = format!("› {node}");
        let found = self.json["nodes"]
            .as_array()
            .expect("nodes")
            .iter()
            .find(|n| {
                let label = n["label"].as_str().unwrap_or_default();
                label == node || label.ends_with(&suffix)
            })
            .unwrap_or_else(|| panic!("no node `{node}` in {}", self.json));
        Digest::from_hex(found["outputs"][output].as_str().expect("output digest")).unwrap()
    }

    /// The output materialized in a fresh folder of the project.
    pub fn path(&self, node: &str, output: &str) -> PathBuf {
        let store = Store::open(&self.project.store()).unwrap();
        let dest = self
            .project
            .path()
            .join("out")
            .join(format!("{node}.{output}"));
        if !dest.exists() {
            store
                .materialize(&self.digest(node, output), &dest)
                .unwrap();
        }
        dest
    }

    pub fn bytes(&self, node: &str, output: &str) -> Vec<u8> {
        std::fs::read(self.path(node, output)).unwrap()
    }
}

/// Runs `nodes` (after the sources) twice: the second run must take every node from the
/// store and give the same digests.
pub fn build(nodes: &[&str]) -> Built {
    build_in(Project::new(), nodes)
}

pub fn build_in(project: Project, nodes: &[&str]) -> Built {
    let mut recipe = sources();
    for node in nodes {
        recipe.push_str(node);
    }
    project.write("recipes/pipeline.toml", &recipe);
    let run = || -> serde_json::Value {
        let output = project.run(&["run", "--json", "recipes/pipeline.toml"]);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        serde_json::from_slice(&output.stdout).unwrap()
    };
    let first = run();
    assert_eq!(first["failed"], 0, "{first}");
    let second = run();
    assert_eq!(
        second["executed"], 0,
        "second run is fully cached: {second}"
    );
    assert_eq!(
        second["nodes"],
        first["nodes"]
            .clone()
            .as_array()
            .map(|nodes| {
                serde_json::Value::Array(
                    nodes
                        .iter()
                        .map(|n| {
                            let mut n = n.clone();
                            n["status"] = "cached".into();
                            n
                        })
                        .collect(),
                )
            })
            .unwrap()
    );
    Built {
        project,
        json: first,
    }
}

/// The digests of every node's outputs.
fn outputs(json: &serde_json::Value) -> Vec<(String, serde_json::Value)> {
    json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["label"].as_str().unwrap().to_string(),
                n["outputs"].clone(),
            )
        })
        .collect()
}

/// The same recipe built from an empty store in another folder gives the same bytes.
fn assert_bitwise_in_a_fresh_store(built: &Built) {
    let project = Project::new();
    let recipe =
        std::fs::read_to_string(built.project.path().join("recipes/pipeline.toml")).unwrap();
    project.write("recipes/pipeline.toml", &recipe);
    let output = project.run(&["run", "--json", "recipes/pipeline.toml"]);
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["cached"], 0);
    assert_eq!(outputs(&json), outputs(&built.json));
}

#[test]
fn teleop_writes_readable_episodes_that_succeed() {
    let built = build(&[TELEOP]);
    let dir = built.path("teleop", "episodes");
    let files = episode_tree::episode_files(&dir).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "episode-0000.mcap",
            "episode-0001.mcap",
            "episode-0002.mcap"
        ]
    );
    let episodes = episode_tree::read_episode_tree(&dir, &ReadOptions::default(), None).unwrap();
    for (i, episode) in episodes.iter().enumerate() {
        assert_eq!(episode.meta.task, "cube_pad");
        assert_eq!(episode.meta.episode_id, format!("cube_pad-{i:04}"));
        assert!(episode.meta.success, "the scripted operator succeeds");
        assert!(episode.steps.len() > 20 && episode.steps.len() <= 300);
        assert_eq!(
            (episode.steps[0].image.width, episode.steps[0].image.height),
            (16, 16)
        );
        assert_eq!(episode.steps[0].joint_positions_rad.len(), 7);
        assert!(episode.urdf.as_deref().is_some_and(|u| u.contains("fr3")));
    }
    assert_ne!(episodes[0].steps.len(), 0);
    assert_ne!(episodes[0].steps, episodes[1].steps, "seeded scenes differ");
    assert_bitwise_in_a_fresh_store(&built);
}

#[test]
fn real_dataset_rows_follow_the_chunk_rule_and_n_real_takes_the_first_episodes() {
    let built = build(&[
        TELEOP,
        r#"
[node.real_all]
op = "data.real_dataset"
in = { episodes = "teleop.episodes", camera = "camera.out" }
image_width = 8
image_height = 8

[node.real_two]
op = "data.real_dataset"
in = { episodes = "teleop.episodes", camera = "camera.out" }
image_width = 8
image_height = 8
n_real = 2
"#,
    ]);
    let episodes = episode_tree::read_episode_tree(
        &built.path("teleop", "episodes"),
        &ReadOptions::default(),
        None,
    )
    .unwrap();
    for (node, count) in [("real_all", 3), ("real_two", 2)] {
        let path = built.path(node, "dataset");
        let dataset = TrainingDataset::load(&path).unwrap();
        // Padded tails: every one of the T − 1 transitions starts a chunk, but for the idle
        // ones (the operator's pauses and waits).
        let expected: usize = episodes[..count]
            .iter()
            .map(|e| {
                let actions = gra_repro::episode::episode_delta_actions(e);
                (0..actions.len())
                    .filter(|&t| {
                        !gra_repro::episode::dataset::real_dataset::is_idle_step(e, &actions, t)
                    })
                    .count()
            })
            .sum();
        let transitions: usize = episodes[..count].iter().map(|e| e.steps.len() - 1).sum();
        assert!(
            expected < transitions,
            "the operator pauses in some episode"
        );
        assert_eq!(dataset.len(), expected, "{node}");
        assert_eq!(dataset.info.chunk_length, 24);
        assert_eq!(dataset.info.horizon, 8);
        assert_eq!(dataset.info.episode_ids.len(), count);
        assert!(dataset.actions.iter().all(|a| (-1.0..=1.0).contains(a)));
        assert!(dataset.waypoints.iter().all(|w| (0.0..=1.0).contains(w)));
        let stats = ActionStats::from_json(&String::from_utf8(built.bytes(node, "stats")).unwrap())
            .unwrap();
        assert_eq!(Some(stats), dataset.info.action_stats);
    }
    assert_bitwise_in_a_fresh_store(&built);
}

#[test]
fn human_demos_derive_and_generate_fit_together() {
    let built = build(&[
        DEMOS,
        DERIVE,
        GENERATE,
        r#"
[node.retarget]
op = "geometry.retarget_actions"
in = { hands = "demos.demos", camera = "camera.out" }
tcp_offset_hand_m = [0.085, 0.0, 0.05]

[node.syn]
op = "data.syn_dataset"
in = { videos = "generate.videos", waypoints = "derive.waypoints" }
image_width = 8
image_height = 8

[node.syn_actions]
op = "data.syn_dataset"
in = { videos = "generate.videos", waypoints = "derive.waypoints", pseudo_actions = "retarget.actions" }
image_width = 8
image_height = 8

[node.syn_rendered]
op = "data.syn_dataset"
in = { videos = "generate.videos", camera = "camera.out" }
image_width = 8
image_height = 8
waypoint_source = "rendered"

[node.alignment]
op = "diag.label_alignment"
in = { videos = "generate.videos", waypoints = "derive.waypoints", camera = "camera.out", demos = "demos.demos" }
image_width = 64
image_height = 48
"#,
    ]);
    // Demos: two tracks of 81 frames with their truth.
    let entries = hand_tree::read_hand_tree(&built.path("demos", "demos")).unwrap();
    assert_eq!(entries.len(), 2);
    for entry in &entries {
        assert_eq!(entry.track.frames.len(), 81);
        assert_eq!(entry.meta.task.as_deref(), Some("cup_coaster"));
        assert!(entry.truth_path().is_some());
    }
    // Waypoints: one record per demo, in [0, 1], close to the true hand path.
    let records = waypoint_tree::read_waypoint_tree(&built.path("derive", "waypoints")).unwrap();
    assert_eq!(records.len(), 2);
    assert_eq!(records[0].id, entries[0].meta.id);
    for record in &records {
        assert_eq!(record.ee_normalized.len(), 81);
        assert_eq!(record.ee_position_m.len(), 81);
        let seen = record.ee_normalized.iter().flatten().count();
        assert!(seen >= 75, "{seen} projected frames");
        for point in record.ee_normalized.iter().flatten() {
            assert!(point.iter().all(|x| (0.0..=1.0).contains(x)), "{point:?}");
        }
    }
    let report: serde_json::Value =
        serde_json::from_slice(&built.bytes("derive", "report")).unwrap();
    assert_eq!(report["summary"]["episodes"], 2);
    assert_eq!(report["summary"]["frames"], 162);
    let error = report["summary"]["mean_true_path_error_px"]
        .as_f64()
        .unwrap();
    assert!(
        error < 8.0,
        "replayed path {error} px from the true hand path"
    );
    assert_eq!(report["episodes"].as_array().unwrap().len(), 2);
    // Videos: 81 frames of 16×16 per demo, aligned with the source frames.
    let videos = video_tree::read_video_tree(&built.path("generate", "videos")).unwrap();
    assert_eq!(videos.len(), 2);
    for (meta, frames) in &videos {
        assert_eq!(frames.len(), 81);
        assert_eq!((meta.width, meta.height), (16, 16));
        assert_eq!(meta.source_frame_index, (0..81).collect::<Vec<_>>());
    }
    // Retargeted actions: frames − 1 per demo.
    let actions = action_tree::read_action_tree(&built.path("retarget", "actions")).unwrap();
    assert_eq!(actions.len(), 2);
    assert!(actions.iter().all(|a| a.actions.len() == 80));
    // Synthetic datasets: without actions every frame is a sample; with them, chunk starts.
    let syn = TrainingDataset::load(&built.path("syn", "dataset")).unwrap();
    assert!(syn.len() >= 150 && syn.len() <= 162, "{}", syn.len());
    assert_eq!(syn.info.chunk_length, 0);
    let with_actions = TrainingDataset::load(&built.path("syn_actions", "dataset")).unwrap();
    assert_eq!(with_actions.info.chunk_length, 24);
    assert!(
        with_actions.len() <= 2 * 80 && !with_actions.is_empty(),
        "{}",
        with_actions.len()
    );
    assert!(with_actions.info.action_stats.is_some());
    // The demos and their paths run on the control clock.
    assert!(entries.iter().all(|e| e.track.fps == 10.0));
    assert!(records.iter().all(|r| r.fps == 10.0));
    assert!(videos.iter().all(|(meta, _)| meta.fps == 10.0));
    rendered_labels_are_the_shown_tcp(&built, &videos);
    label_alignment_splits_the_offset(&built);
    assert_bitwise_in_a_fresh_store(&built);
}

/// Rendered labels: each row's current EE point is the projected TCP its frame shows.
fn rendered_labels_are_the_shown_tcp(
    built: &Built,
    videos: &[(
        gra_repro::artifact_formats::video_tree::VideoMeta,
        Vec<gra_repro::image::RgbImage>,
    )],
) {
    let rendered = TrainingDataset::load(&built.path("syn_rendered", "dataset")).unwrap();
    let camera = gra_repro::camera::Camera::from_toml_str(
        gra_repro::camera::D435_THIRD_PERSON_TOML,
        "camera",
    )
    .unwrap();
    assert!(!rendered.is_empty());
    for row in 0..rendered.len() {
        let (meta, _) = &videos[rendered.episode_index[row] as usize];
        let shown = meta.shown_tcp_m[rendered.step_index[row] as usize];
        let point = camera
            .project_normalized(&nalgebra::Point3::from(shown))
            .coordinates()
            .unwrap();
        let stored = &rendered.ee_normalized[2 * row..2 * row + 2];
        assert!((f64::from(stored[0]) - point[0]).abs() < 1e-6, "row {row}");
        assert!((f64::from(stored[1]) - point[1]).abs() < 1e-6, "row {row}");
    }
}

/// Label alignment: the shown TCP against its derived label, split into the generator's share
/// (its 8 mm offset: about a centimetre in 3-D) and the derivation's.
fn label_alignment_splits_the_offset(built: &Built) {
    let cell: serde_json::Value =
        serde_json::from_slice(&built.bytes("alignment", "cell")).unwrap();
    assert_eq!(
        (cell["videos"].as_u64(), cell["frames"].as_u64()),
        (Some(2), Some(162))
    );
    assert_eq!(cell["mean_timing_offset_frames"], 0.0);
    let mean_px = cell["mean_px"].as_f64().unwrap();
    assert!(
        mean_px > 0.0 && mean_px <= cell["p90_px"].as_f64().unwrap() * 2.0,
        "{cell}"
    );
    assert!(cell["rms_px"].as_f64().unwrap() >= mean_px, "{cell}");
    let generator_cm = cell["content_to_truth"]["mean_cm"].as_f64().unwrap();
    assert!(generator_cm > 0.2 && generator_cm < 3.0, "{cell}");
    assert!(
        cell["label_to_truth"]["mean_px"].as_f64().unwrap() > 0.0,
        "{cell}"
    );
}

/// Every pairing of frames with labels or actions is on the control clock: a demo at 16 fps
/// fails the synthetic dataset and the retargeted actions at run time, naming the video and
/// the fix, and a synthetic dataset on another clock than the IDM's fails `plan`.
#[test]
fn frames_off_the_control_clock_are_refused_with_the_fix() {
    let demos_16_fps = format!("{DEMOS}fps = 16.0\n");
    let project = Project::new();
    let mut recipe = sources();
    for node in [demos_16_fps.as_str(), DERIVE, GENERATE] {
        recipe.push_str(node);
    }
    let syn = r#"
[node.syn]
op = "data.syn_dataset"
in = { videos = "generate.videos", waypoints = "derive.waypoints" }
image_width = 8
image_height = 8
"#;
    let retarget = r#"
[node.retarget]
op = "geometry.retarget_actions"
in = { hands = "demos.demos", camera = "camera.out" }
tcp_offset_hand_m = [0.085, 0.0, 0.05]
"#;
    project.write("recipes/syn.toml", &format!("{recipe}{syn}"));
    project.write("recipes/retarget.toml", &format!("{recipe}{retarget}"));
    for (file, needle) in [
        (
            "recipes/syn.toml",
            "runs at 16 frames per second, not at the control clock",
        ),
        (
            "recipes/retarget.toml",
            "hand track `cup_coaster-human-0000` runs at 16 frames",
        ),
    ] {
        let output = project.run(&["run", file]);
        assert_eq!(output.status.code(), Some(1), "{file}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(needle), "{stderr}");
        assert!(stderr.contains("fps = \"${paper.control_hz}\""), "{stderr}");
    }
    // The same nodes told the demos' clock build.
    let told = format!("{recipe}{syn}control_hz = 16.0\n{retarget}control_hz = 16.0\n");
    project.write("recipes/told.toml", &told);
    let output = project.run(&["run", "recipes/told.toml"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The IDM's clock against the synthetic dataset's, at plan time.
    let pseudo = r#"
[node.pseudo]
op = "data.pseudo_label"
in = { idm = "derive.report", syn = "syn.dataset" }
"#;
    project.write("recipes/pseudo.toml", &format!("{told}{pseudo}"));
    let output = project.run(&["plan", "recipes/pseudo.toml"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("control_hz") && stderr.contains("holds its videos to a 16 Hz clock"),
        "{stderr}"
    );
}

/// The mechanism recipes select what they say: the ideal generator is
/// `GeneratorParams::ideal()`, the rendered-label Stage 1 reads a dataset labelled from the
/// frames' own TCP, and Stage 1 on real frames reads the real dataset.
#[test]
fn the_mechanism_recipes_select_their_variants() {
    use gra_repro::engine::target::{TargetOptions, load_target};
    use gra_repro::world::generator::GeneratorParams;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let registry = gra_repro::ops::registry();
    let options = TargetOptions {
        scale: Some("tiny".into()),
        sets: Vec::new(),
    };
    let load = |file: &str| {
        load_target(&registry, &root.join(file), &options)
            .unwrap_or_else(|e| panic!("{file}: {}", e.0))
            .graph
    };
    let only = |graph: &gra_repro::engine::graph::Graph, op: &str| {
        let mut nodes = graph.nodes.iter().filter(|n| n.op == op);
        let node = nodes.next().unwrap_or_else(|| panic!("no {op}"));
        assert!(nodes.next().is_none(), "one {op}");
        node.clone()
    };
    let ideal = load("recipes/mechanism/ideal_generator.toml");
    let generate: GeneratorParams =
        serde_json::from_value(only(&ideal, "world.generate").run_params).unwrap();
    assert_eq!(generate, GeneratorParams::default().ideal());
    let default = load("recipes/methods/gra.toml");
    let generate: GeneratorParams =
        serde_json::from_value(only(&default, "world.generate").run_params).unwrap();
    assert_eq!(generate, GeneratorParams::default());
    let producer_of_syn = |graph: &gra_repro::engine::graph::Graph| {
        let stage1 = only(graph, "train.stage1");
        graph.nodes[stage1.inputs["syn"].0].clone()
    };
    let rendered = producer_of_syn(&load("recipes/mechanism/rendered_labels.toml"));
    assert_eq!(rendered.op, "data.syn_dataset");
    assert_eq!(rendered.run_params["waypoint_source"], "rendered");
    assert!(rendered.inputs.contains_key("camera") && !rendered.inputs.contains_key("waypoints"));
    let derived = producer_of_syn(&default);
    assert_eq!(derived.run_params["waypoint_source"], "derived");
    let real = producer_of_syn(&load("recipes/mechanism/stage1_real.toml"));
    assert_eq!(real.op, "data.real_dataset");
}

#[test]
fn bad_inputs_fail_the_node_with_the_input_named() {
    let project = Project::new();
    let mut recipe = sources();
    recipe.push_str(TELEOP);
    recipe.push_str(
        r#"
[node.hands_only]
op = "source"
path = "../hands"

[node.no_truth]
op = "world.generate"
in = { demos = "hands_only.out", robot = "robot.out", camera = "camera.out" }
"#,
    );
    project.write("recipes/pipeline.toml", &recipe);
    project.write(
        "hands/clip/track.json",
        r#"{"fps": 16.0, "handedness": "right", "frames": [null, null]}"#,
    );
    // More episodes than the teleop node records: found at plan time, before anything runs.
    project.write(
        "recipes/too_many.toml",
        &format!(
            "{recipe}\n[node.too_many]\nop = \"data.real_dataset\"\nin = {{ episodes = \"teleop.episodes\", camera = \"camera.out\" }}\nn_real = 5\n"
        ),
    );
    let output = project.run(&["run", "recipes/too_many.toml"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("asks for the first 5 items of input `episodes`")
            && stderr.contains("records 3"),
        "{stderr}"
    );
    assert!(stderr.contains("lower `n_real`"), "{stderr}");
    assert!(
        !project.store().join("v1/nodes").exists()
            || std::fs::read_dir(project.store().join("v1/nodes"))
                .unwrap()
                .next()
                .is_none(),
        "nothing ran"
    );

    let output = project.run(&["run", "recipes/pipeline.toml"]);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("`clip` has no truth.json"), "{stderr}");
    assert!(
        !stderr.contains("scratch"),
        "no store paths in messages: {stderr}"
    );
    // A bad parameter is caught before anything runs.
    project.write(
        "recipes/bad.toml",
        &format!(
            "{}\n[node.g]\nop = \"world.generate\"\nin = {{ demos = \"robot.out\", robot = \"robot.out\", camera = \"camera.out\" }}\ndrop_probability = 0.9\n",
            sources()
        ),
    );
    let output = project.run(&["run", "recipes/bad.toml"]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("drop_probability"), "{stderr}");
}
