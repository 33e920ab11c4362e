//! The training, evaluation and diagnostic ops through the CLI on tiny data: a 16×16 policy,
//! tens of steps, datasets built with the domain functions (scripted teleop in the embedded
//! world → `episode::build_real_dataset`; other teleop episodes with their projected EE path
//! and recorded deltas as the "generated" videos → `episode::build_syn_dataset`). Checks real
//! content (losses fall, trees hold their files, cells are consistent, the ablations change what
//! they should) and that a rebuild in a fresh store gives the same bytes on this machine.

use crate::support::Project;
use gra_repro::episode::dataset::action_chunks::episode_delta_actions;
use gra_repro::episode::{
    ChunkParams, RealDatasetParams, SynDatasetParams, SynVideo, TailRule, build_real_dataset,
    build_syn_dataset,
};
use gra_repro::store::{Digest, Store};
use gra_repro::world::arm::ArmKinematics;
use gra_repro::world::scene::default_camera;
use gra_repro::world::task::Task;
use gra_repro::world::teleop::{TeleopParams, record_episodes};
use gra_repro::world::urdf_arm::UrdfArm;
use nalgebra::Point3;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

/// `real.gradset`, `heldout.gradset`, `syn.gradset`, `stats.json` bytes, built once.
fn data_files() -> &'static BTreeMap<&'static str, Vec<u8>> {
    static FILES: OnceLock<BTreeMap<&'static str, Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        let arm: Arc<dyn ArmKinematics> = Arc::new(UrdfArm::fr3().unwrap());
        let camera = default_camera().unwrap();
        let teleop = |seed: u64, episodes: usize| TeleopParams {
            episodes,
            seed,
            max_steps: 60,
            ..TeleopParams::default()
        };
        let record = |seed, n| {
            record_episodes(&arm, &camera, None, Task::CubePad, &teleop(seed, n)).unwrap()
        };
        let params = RealDatasetParams {
            image_width: 16,
            image_height: 16,
            ..RealDatasetParams::default()
        };
        let real = build_real_dataset(&record(1, 6), &camera, &params, None).unwrap();
        let stats = real.info.action_stats.clone().unwrap();
        let heldout = build_real_dataset(&record(2, 2), &camera, &params, Some(&stats)).unwrap();
        let videos: Vec<SynVideo> = record(3, 4)
            .iter()
            .map(|e| SynVideo {
                video_id: e.meta.episode_id.clone(),
                instruction: e.meta.instruction.clone(),
                frames: e.steps.iter().map(|s| s.image.clone()).collect(),
                ee_normalized: e
                    .steps
                    .iter()
                    .map(|s| {
                        let p = s.ee_pose.translation.vector;
                        e.camera.project_normalized(&Point3::from(p)).coordinates()
                    })
                    .collect(),
                pseudo_actions: Some(episode_delta_actions(e)),
            })
            .collect();
        // OFT's drop rule here: the episodes are cut at 60 steps, in the slow final approach,
        // and dropping the last 23 keeps the frames where the arm travels (Stage 1 then beats
        // the mean within 300 steps at 16×16; with every frame it does not).
        let syn_params = SynDatasetParams {
            image_width: 16,
            image_height: 16,
            chunk: ChunkParams {
                tail: TailRule::Drop,
                ..ChunkParams::default()
            },
            ..SynDatasetParams::default()
        };
        let syn = build_syn_dataset(&videos, &syn_params, None).unwrap();
        BTreeMap::from([
            ("real.gradset", real.to_bytes()),
            ("heldout.gradset", heldout.to_bytes()),
            ("syn.gradset", syn.to_bytes()),
            ("stats.json", stats.to_json().into_bytes()),
        ])
    })
}

const MODEL: &str = r#"{ image_width_px = 16, image_height_px = 16, patch_size_px = 8, vision_width = 16, vision_depth = 1, vision_heads = 2, lm_width = 16, lm_depth = 1, lm_heads = 2, action_queries = 2, action_head_hidden = 32, aux_hidden = [16, 16, 16], lora_rank = 4, lora_alpha = 8.0 }"#;

/// Every op of this feature in one recipe: sources, pre-training, GRA, the baselines, the
/// ablations, evaluation and the diagnostics.
fn pipeline_recipe() -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    format!(
        r#"[node.real]
op = "source"
path = "../real.gradset"
[node.heldout]
op = "source"
path = "../heldout.gradset"
[node.syn]
op = "source"
path = "../syn.gradset"
[node.stats]
op = "source"
path = "../stats.json"
[node.robot]
op = "source"
path = "{root}/robots/fr3.urdf"
[node.camera]
op = "source"
path = "{root}/cameras/d435_third_person.toml"

[node.pretrain]
op = "train.pretrain"
in = {{ images = "syn.out", images_2 = "real.out" }}
train = {{ steps = 30, batch_size = 8 }}
model = {MODEL}

[node.stage1]
op = "train.stage1"
in = {{ init = "pretrain.model", syn = "syn.out" }}
train = {{ steps = 300, batch_size = 8, optimizer = {{ lr = 3e-3, warmup_fraction = 0.02 }} }}

[node.stage2]
op = "train.stage2"
in = {{ init = "stage1.model", real = "real.out", stats = "stats.out" }}
train = {{ steps = 60, batch_size = 8, optimizer = {{ lr = 3e-3, warmup_fraction = 0.02 }} }}
anchor_weight = 0.5

[node.no_anchor]
op = "train.stage2"
in = {{ init = "stage1.model", real = "real.out" }}
train = {{ steps = 10, batch_size = 8 }}
anchor_weight = 0.0

[node.stage1_delta]
op = "train.stage1"
in = {{ init = "pretrain.model", syn = "syn.out", stats = "stats.out" }}
train = {{ steps = 10, batch_size = 8 }}
aux_target = "delta_actions"

[node.no_geometric_path]
op = "train.stage2"
in = {{ init = "stage1_delta.model", real = "real.out" }}
train = {{ steps = 10, batch_size = 8 }}
aux_target = "delta_actions"
anchor_weight = 0.5

[node.idm]
op = "train.idm"
in = {{ init = "pretrain.model", real = "real.out" }}
epochs = 3
hidden = 32

[node.pseudo]
op = "data.pseudo_label"
in = {{ idm = "idm.idm", syn = "syn.out" }}

[node.dreamgen]
op = "train.bc"
in = {{ init = "pretrain.model", real = "real.out", syn = "pseudo.dataset" }}
train = {{ steps = 10, batch_size = 8 }}

[node.mimicdreamer]
op = "train.bc"
in = {{ init = "pretrain.model", real = "real.out", syn = "syn.out" }}
train = {{ steps = 10, batch_size = 8 }}
synthetic_fraction = 0.25

[node.eval]
op = "eval.closed_loop"
in = {{ policy = "stage2.model", robot = "robot.out", camera = "camera.out" }}
task = "cube_pad"
n_trials = 2
timeout_s = 2.0
actions_per_query = 1
temporal_ensemble = 0

[node.spatial]
op = "diag.spatial_probe"
in = {{ model = "stage2.model", dataset = "real.out" }}
probe = {{ steps = 40, hidden = 32 }}

[node.teacher]
op = "diag.teacher_forcing"
in = {{ model = "stage2.model", dataset = "heldout.out" }}

[node.gap]
op = "diag.preservation_gap"
in = {{ model = "stage1.model", real = "real.out", syn = "syn.out" }}
target = "delta_actions"
splits = {{ count = 2 }}
probe = {{ steps = 40, hidden = 32 }}

[node.heldout_waypoints]
op = "diag.stage1_heldout"
in = {{ model = "stage1.model", dataset = "syn.out" }}
"#
    )
}

fn project() -> Project {
    let project = Project::new();
    for (name, bytes) in data_files() {
        let path = project.path().join(name);
        std::fs::write(path, bytes).unwrap();
    }
    project.write("recipes/pipeline.toml", &pipeline_recipe());
    project
}

/// `run --json` into `store`: node label → (status, outputs).
fn run_json(
    project: &Project,
    store: &str,
    recipe: &str,
) -> BTreeMap<String, (String, BTreeMap<String, String>)> {
    let store = project.path().join(store);
    let store = store.to_str().unwrap();
    let output = project.run(&["--store", store, "--quiet", "run", "--json", recipe]);
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|_| {
        panic!(
            "no JSON report; stderr:\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    });
    report["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            let label = n["label"].as_str().unwrap();
            let label = label.rsplit(" › ").next().unwrap().to_string();
            let outputs = n["outputs"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
                .collect();
            (label, (n["status"].as_str().unwrap().to_string(), outputs))
        })
        .collect()
}

fn read_json(project: &Project, store: &str, digest: &str) -> serde_json::Value {
    let store = Store::open(&project.path().join(store)).unwrap();
    let bytes = store.read(&Digest::from_hex(digest).unwrap()).unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

/// The files of a tree output, materialized.
fn tree_files(project: &Project, store: &str, digest: &str) -> BTreeMap<String, Vec<u8>> {
    let store = Store::open(&project.path().join(store)).unwrap();
    let dest = project.path().join(format!("tree-{digest}"));
    store
        .materialize(&Digest::from_hex(digest).unwrap(), &dest)
        .unwrap();
    std::fs::read_dir(&dest)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().to_string(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn term(losses: &serde_json::Value, name: &str, at: &str) -> f64 {
    losses["terms"][name][at]
        .as_f64()
        .unwrap_or_else(|| panic!("no {name}.{at} in {losses}"))
}

#[test]
fn every_training_eval_and_diagnostic_op_runs_with_real_content_and_rebuilds_bitwise() {
    let project = project();
    let first = run_json(&project, "store-a", "recipes/pipeline.toml");
    for (label, (status, _)) in &first {
        assert_eq!(status, "executed", "{label}");
    }
    let output = |node: &str, name: &str| first[node].1[name].clone();
    let losses = |node: &str| read_json(&project, "store-a", &output(node, "losses"));

    // Losses fall on their own data.
    let stage1 = losses("stage1");
    assert!(term(&stage1, "aux_l2", "last") < term(&stage1, "aux_l2", "first"));
    let stage2 = losses("stage2");
    assert!(term(&stage2, "action_l1", "last") < term(&stage2, "action_l1", "first"));
    assert!(stage2["terms"]["anchor_l2"].is_object());
    let pretrain = losses("pretrain");
    assert!(
        term(&pretrain, "reconstruction_l1", "last")
            < term(&pretrain, "reconstruction_l1", "first")
    );
    // The ablations change what they should: no anchor term at λ = 0; the delta-action h_2D
    // is K × 7 = 56 wide.
    assert!(losses("no_anchor")["terms"].get("anchor_l2").is_none());
    let tree = tree_files(&project, "store-a", &output("no_geometric_path", "model"));
    let config: serde_json::Value = serde_json::from_slice(&tree["config.json"]).unwrap();
    assert_eq!(config["aux_output_dim"], 56);

    // A model tree holds the checkpoint, readable copies, the statistics and its provenance.
    let tree = tree_files(&project, "store-a", &output("stage2", "model"));
    let names: Vec<&str> = tree.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "action_stats.json",
            "config.json",
            "model.safetensors",
            "training.json",
            "vocab.json"
        ]
    );
    let stats: serde_json::Value = serde_json::from_slice(&tree["action_stats.json"]).unwrap();
    let given: serde_json::Value = serde_json::from_slice(&data_files()["stats.json"]).unwrap();
    assert_eq!(stats, given);
    let vocabulary: Vec<String> = serde_json::from_slice(&tree["vocab.json"]).unwrap();
    assert!(
        vocabulary.contains(&"coaster".to_string()),
        "{vocabulary:?}"
    );
    // Pre-training knows no action statistics.
    let tree = tree_files(&project, "store-a", &output("pretrain", "model"));
    assert!(!tree.contains_key("action_stats.json"));

    // The IDM is validated on held-out episodes against predicting the mean.
    let report = read_json(&project, "store-a", &output("idm", "report"));
    assert_eq!(report["validation_episodes"].as_array().unwrap().len(), 1);
    assert!(report["validation_l1"].as_f64().unwrap() > 0.0);
    assert!(report["validation_l1_of_mean"].as_f64().unwrap() > 0.0);

    // The table cell agrees with its trial log.
    let cell = read_json(&project, "store-a", &output("eval", "success"));
    let trials = read_json(&project, "store-a", &output("eval", "trials"));
    assert_eq!(cell["n"], 2);
    let successes = trials["log"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["outcome"] == "success")
        .count();
    assert_eq!(cell["succ"], successes);
    assert_eq!(
        cell["rate"].as_f64().unwrap(),
        100.0 * successes as f64 / 2.0
    );
    assert!(trials["log"][0]["steps"].as_u64().unwrap() <= 20);

    // Diagnostic cells: named, finite, in range, consistent.
    let spatial = read_json(&project, "store-a", &output("spatial", "cell"));
    assert_eq!(spatial["splits"], 5);
    assert!(spatial["l1_mean"].as_f64().unwrap() > 0.0);
    let within = spatial["within_px_percent_mean"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&within));
    let teacher = read_json(&project, "store-a", &output("teacher", "cell"));
    assert!(teacher["first_step_position_mm"].as_f64().unwrap() > 0.0);
    assert!(teacher["chunk_total_l1"].as_f64().unwrap() > 0.0);
    let gap = read_json(&project, "store-a", &output("gap", "cell"));
    let (rr, sr) = (
        gap["r_to_r_mean"].as_f64().unwrap(),
        gap["s_to_r_mean"].as_f64().unwrap(),
    );
    assert!((gap["gap_mean"].as_f64().unwrap() - (sr - rr)).abs() < 1e-9);
    let held = read_json(&project, "store-a", &output("heldout_waypoints", "cell"));
    let mae = held["mae_px"].as_f64().unwrap();
    assert!((held["relative_percent"].as_f64().unwrap() - 100.0 * mae / 64.0).abs() < 1e-9);
    // Stage 1 has learned something of the path: better than the mean of the very set.
    assert!(
        mae < held["mean_predictor_mae_px"].as_f64().unwrap(),
        "{held}"
    );

    // A rebuild from an empty store gives the same bytes on this machine, for every output.
    let second = run_json(&project, "store-b", "recipes/pipeline.toml");
    for (label, (_, outputs)) in &first {
        assert_eq!(&second[label].1, outputs, "{label}");
    }
}

#[test]
fn closed_loop_kinds_fill_the_same_cell() {
    let project = project();
    let root = env!("CARGO_MANIFEST_DIR");
    project.write(
        "trials.toml",
        "method = \"GRA\"\ntask = \"cup_coaster\"\n[[trial]]\noutcome = \"success\"\n\
         [[trial]]\noutcome = \"dropped\"\nnote = \"slipped\"\n[[trial]]\noutcome = \"success\"\n",
    );
    project.write(
        "recipes/eval.toml",
        &format!(
            r#"[node.robot]
op = "source"
path = "{root}/robots/fr3.urdf"
[node.camera]
op = "source"
path = "{root}/cameras/d435_third_person.toml"
[node.trials]
op = "source"
path = "../trials.toml"
[node.scripted]
op = "eval.closed_loop"
in = {{ robot = "robot.out", camera = "camera.out" }}
policy_kind = "scripted"
task = "cube_pad"
n_trials = 3
[node.zero]
op = "eval.closed_loop"
in = {{ robot = "robot.out", camera = "camera.out" }}
policy_kind = "zero"
task = "cube_pad"
n_trials = 2
timeout_s = 3.0
[node.recorded]
op = "eval.closed_loop"
in = {{ trials = "trials.out" }}
policy_kind = "recorded"
task = "cup_coaster"
"#
        ),
    );
    let nodes = run_json(&project, "store", "recipes/eval.toml");
    let cell = |node: &str| read_json(&project, "store", &nodes[node].1["success"]);
    let scripted = cell("scripted");
    assert_eq!(scripted["n"], 3);
    assert!(scripted["succ"].as_u64().unwrap() >= 2, "{scripted}");
    let zero = cell("zero");
    assert_eq!(
        (&zero["succ"], &zero["n"], &zero["rate"]),
        (
            &serde_json::json!(0),
            &serde_json::json!(2),
            &serde_json::json!(0.0)
        )
    );
    // The zero policy never moves: the grasp point stays far (this camera's scenes, 3 s).
    assert!(zero["approach_cm"].as_f64().unwrap() > 10.0, "{zero}");
    assert!(
        scripted["approach_cm"].as_f64().unwrap() < 1.0,
        "{scripted}"
    );
    let zero_log = read_json(&project, "store", &nodes["zero"].1["trials"]);
    assert_eq!(zero_log["log"][0]["outcome"], "missed_grasp");
    assert_eq!(zero_log["log"][0]["steps"], 30);
    let recorded = cell("recorded");
    assert!(recorded.get("approach_cm").is_none(), "{recorded}");
    assert_eq!(recorded["succ"], 2);
    assert_eq!(recorded["n"], 3);
    assert!((recorded["rate"].as_f64().unwrap() - 200.0 / 3.0).abs() < 1e-9);
    let log = read_json(&project, "store", &nodes["recorded"].1["trials"]);
    assert_eq!(log["log"][1]["outcome"], "dropped");
    assert_eq!(log["log"][1]["note"], "slipped");
}

#[test]
fn bad_inputs_and_params_name_the_place() {
    let project = project();
    project.write(
        "recipes/bad.toml",
        r#"[node.stats]
op = "source"
path = "../stats.json"
[node.real]
op = "source"
path = "../real.gradset"
[node.stage2]
op = "train.stage2"
in = { init = "stats.out", real = "real.out" }
anchor_weight = 0.5
"#,
    );
    let output = project.run(&["--quiet", "run", "recipes/bad.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("input `init` is a file, not a model tree"),
        "{stderr}"
    );
    project.write(
        "recipes/bad_params.toml",
        r#"[node.real]
op = "source"
path = "../real.gradset"
[node.stage2]
op = "train.stage2"
in = { init = "real.out", real = "real.out" }
anchor_weight = -1.0
"#,
    );
    let output = project.run(&["--quiet", "run", "recipes/bad_params.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("anchor_weight"), "{stderr}");
    // The shared schedule is one nested table, located at its field; λ has no code default.
    for (params, place, what) in [
        (
            "anchor_weight = 0.5\ntrain = { steps = 0 }",
            "train.steps",
            "must be at least 1",
        ),
        (
            "anchor_weight = 0.5\ntrain = { stpes = 3 }",
            "train",
            "stpes",
        ),
        ("train = { steps = 3 }", "anchor_weight", "missing field"),
    ] {
        project.write(
            "recipes/bad_train.toml",
            &format!(
                "[node.real]\nop = \"source\"\npath = \"../real.gradset\"\n[node.stage2]\n\
                 op = \"train.stage2\"\nin = {{ init = \"real.out\", real = \"real.out\" }}\n{params}\n"
            ),
        );
        let output = project.run(&["--quiet", "run", "recipes/bad_train.toml"]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(place) && stderr.contains(what),
            "{params}: {stderr}"
        );
    }
    project.write(
        "recipes/bad_recorded.toml",
        r#"[node.trials]
op = "source"
path = "../stats.json"
[node.recorded]
op = "eval.closed_loop"
in = { trials = "trials.out" }
policy_kind = "recorded"
task = "cube_pad"
"#,
    );
    let output = project.run(&["--quiet", "run", "recipes/bad_recorded.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("input `trials`"), "{stderr}");
}

/// The pre-training and Stage 2 of the pipeline above, alone: what the damage test trains.
fn damage_recipe() -> String {
    format!(
        r#"[node.real]
op = "source"
path = "../real.gradset"
[node.stats]
op = "source"
path = "../stats.json"

[node.pretrain]
op = "train.pretrain"
in = {{ images = "real.out" }}
train = {{ steps = 4, batch_size = 8 }}
model = {MODEL}

[node.stage2]
op = "train.stage2"
in = {{ init = "pretrain.model", real = "real.out", stats = "stats.out" }}
train = {{ steps = 4, batch_size = 8 }}
anchor_weight = 0.5
"#
    )
}

fn object_file(store: &std::path::Path, digest: &str) -> std::path::PathBuf {
    store
        .join("v1/objects")
        .join(&digest[..2])
        .join(&digest[2..])
}

/// Which object a damage case hits, found from a run's nodes and the store.
type Target = fn(&BTreeMap<String, (String, BTreeMap<String, String>)>, &Store) -> String;
/// How a damage case hits a file.
type Damage = fn(&std::path::Path);

/// The objects the damage cases hit: a file of the initial model, the dataset, the model
/// tree's manifest.
fn damage_targets() -> [(&'static str, Target); 3] {
    let model_file: Target = |nodes, store| {
        let manifest = &nodes["pretrain"].1["model"];
        let bytes = store.read(&manifest.parse::<Digest>().unwrap()).unwrap();
        let tree = gra_repro::store::Tree::from_bytes(&bytes).unwrap();
        let weights = tree
            .entries
            .iter()
            .find(|e| e.name.ends_with(".safetensors"))
            .expect("a weights file in the model tree");
        weights.digest.to_string()
    };
    let dataset: Target = |nodes, _| nodes["real"].1["out"].clone();
    let manifest: Target = |nodes, _| nodes["pretrain"].1["model"].clone();
    [
        ("a file of the initial model", model_file),
        ("the dataset", dataset),
        ("the model tree's manifest", manifest),
    ]
}

/// The damages: a flipped bit, a truncation, a deletion.
fn damages() -> [(&'static str, Damage); 3] {
    [
        ("flip a bit of", |path| {
            let mut bytes = std::fs::read(path).unwrap();
            let middle = bytes.len() / 2;
            bytes[middle] ^= 0x10;
            std::fs::write(path, bytes).unwrap();
        }),
        ("truncate", |path| {
            let bytes = std::fs::read(path).unwrap();
            std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
        }),
        ("delete", |path| std::fs::remove_file(path).unwrap()),
    ]
}

/// The Stage 2 model a run's report names.
fn stage2_of(report: &serde_json::Value) -> String {
    report["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["op"] == "train.stage2")
        .map(|n| n["outputs"]["model"].as_str().unwrap().to_string())
        .unwrap()
}

/// Each node's outputs by label, from `run_json`'s nodes.
fn outputs(
    nodes: &BTreeMap<String, (String, BTreeMap<String, String>)>,
) -> Vec<(String, BTreeMap<String, String>)> {
    nodes
        .iter()
        .map(|(label, (_, out))| (label.clone(), out.clone()))
        .collect()
}

/// `store verify` fails and names the damaged object.
fn store_verify_names(project: &Project, store_arg: &str, digest: &str, case: &str) {
    let audit = project.run(&["--store", store_arg, "store", "verify"]);
    let report = String::from_utf8_lossy(&audit.stdout).into_owned();
    assert_eq!(
        audit.status.code(),
        Some(1),
        "{case}: store verify:\n{report}"
    );
    assert!(
        report.contains(digest),
        "{case}: store verify does not name {digest}:\n{report}"
    );
}

/// The nine damage cases of a training's inputs (a bit flipped, the file truncated, the file
/// deleted; for a file of the model it starts from, for its dataset, and for the model tree's
/// manifest): the training that would read the damage never runs on it (it fails with the
/// object named, or the producer is rebuilt first), and the next run trains the model a clean
/// store trains, bit for bit.
#[test]
fn damaged_training_inputs_are_never_trained_on_and_the_next_run_heals() {
    let project = Project::new();
    for (name, bytes) in data_files() {
        std::fs::write(project.path().join(name), bytes).unwrap();
    }
    project.write("recipes/damage.toml", &damage_recipe());
    // A second setting of Stage 2 is what trains on the damaged inputs (the first one is cached).
    let changed = ["--set", "node.stage2.train.steps=5"];
    let reference = run_json(&project, "clean", "recipes/damage.toml");
    let clean_store = project.path().join("clean");
    let clean_store = clean_store.to_str().unwrap();
    let clean_run = project.run(
        &[
            &[
                "--store",
                clean_store,
                "-q",
                "run",
                "--json",
                "recipes/damage.toml",
            ][..],
            &changed[..],
        ]
        .concat(),
    );
    assert!(clean_run.status.success());
    let clean: serde_json::Value = serde_json::from_slice(&clean_run.stdout).unwrap();
    let clean_model = stage2_of(&clean);

    let store_dir = project.path().join("damaged");
    let store_arg = store_dir.to_str().unwrap().to_string();
    let run = |extra: &[&str]| {
        project.run(
            &[
                &[
                    "--store",
                    store_arg.as_str(),
                    "-q",
                    "run",
                    "--json",
                    "recipes/damage.toml",
                ][..],
                extra,
            ]
            .concat(),
        )
    };
    for (what, target) in damage_targets() {
        for (how, damage) in damages() {
            let case = format!("{how} {what}");
            let _ = std::fs::remove_dir_all(&store_dir);
            let built = run(&[]);
            assert!(
                built.status.success(),
                "{case}: {}",
                String::from_utf8_lossy(&built.stderr)
            );
            let nodes = run_json(&project, "damaged", "recipes/damage.toml");
            assert_eq!(
                outputs(&nodes),
                outputs(&reference),
                "{case}: the store builds as a clean one"
            );
            let store = Store::open(&store_dir).unwrap();
            let digest = target(&nodes, &store);
            drop(store);
            let path = object_file(&store_dir, &digest);
            std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o644))
                .unwrap();
            damage(&path);
            store_verify_names(&project, &store_arg, &digest, &case);

            let first = run(&changed);
            let stderr = String::from_utf8_lossy(&first.stderr).into_owned();
            eprintln!(
                "{case}: {}",
                if first.status.success() {
                    "rebuilt before the training"
                } else {
                    "the training failed, naming the object"
                }
            );
            if first.status.success() {
                // The damage was found before the training ran, and its producer rebuilt.
                assert!(
                    stderr.contains("cannot be used"),
                    "{case}: no warning:\n{stderr}"
                );
                let report: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
                assert_eq!(
                    stage2_of(&report),
                    clean_model,
                    "{case}: trained on the damage"
                );
            } else {
                assert!(
                    stderr.contains("corrupted") && stderr.contains(&digest),
                    "{case}: the failure does not name the damaged object:\n{stderr}"
                );
            }
            let second = run(&changed);
            assert!(
                second.status.success(),
                "{case}: the next run does not heal:\n{}",
                String::from_utf8_lossy(&second.stderr)
            );
            let report: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
            assert_eq!(
                stage2_of(&report),
                clean_model,
                "{case}: a model other than the clean one"
            );
        }
    }
}
