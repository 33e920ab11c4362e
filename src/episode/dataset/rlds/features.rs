//! The features of the RLDS episodes gra-repro writes, and `features.json` as TFDS writes it
//! (the `Feature` proto of tensorflow_datasets/core/proto/feature.proto in its JSON form, keys
//! sorted, four-space indent: what `FeatureConnector.save_config` produces).
//!
//! An episode is a `FeaturesDict` of `steps` (a `tfds.features.Dataset`, the RLDS steps) and
//! `episode_metadata`. In the records, TFDS flattens the nested names with `/` and stacks each
//! step feature over the steps (`steps/observation/image` holds one PNG per step,
//! `steps/action` 7 floats per step); booleans are stored as int64.

use serde_json::{Map, Value, json};

/// A leaf feature.
#[derive(Clone, Debug, PartialEq)]
pub enum Leaf {
    /// `tfds.features.Image`, PNG-encoded, uint8, `[height, width, 3]`.
    Image { height: u32, width: u32 },
    /// `tfds.features.Tensor` of float32 with this shape.
    Float32(Vec<usize>),
    /// `tfds.features.Scalar`: float32.
    ScalarFloat32,
    /// `tfds.features.Scalar`: bool (int64 in the records).
    ScalarBool,
    /// `tfds.features.Text` (UTF-8 bytes in the records).
    Text,
}

/// A leaf with its flattened name (`steps/observation/state`) and description.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSpec {
    pub name: String,
    pub leaf: Leaf,
    pub description: String,
}

/// What the features depend on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureShape {
    pub height: u32,
    pub width: u32,
    /// Arm joints of `observation/joint_state`.
    pub joints: usize,
    /// Waypoint horizon K of `observation/waypoints` (2K numbers).
    pub horizon: usize,
}

/// The leaves, in name order (the records' key order).
pub fn feature_specs(shape: &FeatureShape) -> Vec<FeatureSpec> {
    let spec = |name: &str, leaf: Leaf, description: &str| FeatureSpec {
        name: name.to_string(),
        leaf,
        description: description.to_string(),
    };
    let mut specs = vec![
        spec(
            "episode_metadata/episode_id",
            Leaf::Text,
            "The episode's id (EpisodeMeta::episode_id).",
        ),
        spec(
            "episode_metadata/success",
            Leaf::ScalarBool,
            "Whether the operator completed the task.",
        ),
        spec(
            "episode_metadata/task",
            Leaf::Text,
            "The task's id, e.g. cube_pad.",
        ),
        spec(
            "steps/action",
            Leaf::Float32(vec![7]),
            "Delta EE action in the robot base frame: dx, dy, dz (m), roll, pitch, yaw (rad) \
             of R_{t+1} R_t^T, gripper (1 open, 0 closed).",
        ),
        spec("steps/discount", Leaf::ScalarFloat32, "Discount, 1.0."),
        spec(
            "steps/is_first",
            Leaf::ScalarBool,
            "True on the first step.",
        ),
        spec("steps/is_last", Leaf::ScalarBool, "True on the last step."),
        spec(
            "steps/is_terminal",
            Leaf::ScalarBool,
            "True on the last step (an episode ends when its task ends).",
        ),
        spec(
            "steps/language_instruction",
            Leaf::Text,
            "The episode's language instruction.",
        ),
        spec(
            "steps/observation/image",
            Leaf::Image {
                height: shape.height,
                width: shape.width,
            },
            "Third-person camera RGB observation.",
        ),
        spec(
            "steps/observation/joint_state",
            Leaf::Float32(vec![shape.joints]),
            "Arm joint positions (rad), in chain order.",
        ),
        spec(
            "steps/observation/state",
            Leaf::Float32(vec![8]),
            "EE (TCP) position x, y, z (m) and roll, pitch, yaw (rad) in the base frame, then \
             the two finger positions (m, half the gripper opening each).",
        ),
        spec(
            "steps/observation/waypoints",
            Leaf::Float32(vec![2 * shape.horizon]),
            "Waypoints y^r: the EE's next K positions projected through the camera, normalized \
             image coordinates u_1, v_1, ..., u_K, v_K.",
        ),
        spec(
            "steps/observation/waypoints_valid",
            Leaf::ScalarBool,
            "Whether every waypoint of the step projects into the image.",
        ),
        spec(
            "steps/reward",
            Leaf::ScalarFloat32,
            "1.0 on the last step of a successful episode, else 0.0.",
        ),
    ];
    specs.sort_by(|a, b| a.name.cmp(&b.name));
    specs
}

const FEATURES_DICT: &str = "tensorflow_datasets.core.features.features_dict.FeaturesDict";
const DATASET: &str = "tensorflow_datasets.core.features.dataset_feature.Dataset";

fn dimensions(shape: &[usize]) -> Value {
    match shape {
        [] => json!({}),
        _ => json!({"dimensions": shape.iter().map(|d| d.to_string()).collect::<Vec<_>>()}),
    }
}

fn leaf_json(spec: &FeatureSpec) -> Value {
    let tensor = |class: &str, shape: &[usize], dtype: &str| {
        json!({
            "description": spec.description,
            "pythonClassName": format!("tensorflow_datasets.core.features.{class}"),
            "tensor": {"dtype": dtype, "encoding": "none", "shape": dimensions(shape)},
        })
    };
    match &spec.leaf {
        Leaf::Image { height, width } => json!({
            "description": spec.description,
            "image": {
                "dtype": "uint8",
                "encodingFormat": "png",
                "shape": dimensions(&[*height as usize, *width as usize, 3]),
            },
            "pythonClassName": "tensorflow_datasets.core.features.image_feature.Image",
        }),
        Leaf::Float32(shape) => tensor("tensor_feature.Tensor", shape, "float32"),
        Leaf::ScalarFloat32 => tensor("scalar.Scalar", &[], "float32"),
        Leaf::ScalarBool => tensor("scalar.Scalar", &[], "bool"),
        Leaf::Text => json!({
            "description": spec.description,
            "pythonClassName": "tensorflow_datasets.core.features.text_feature.Text",
            "text": {},
        }),
    }
}

fn features_dict(features: Map<String, Value>) -> Value {
    json!({"featuresDict": {"features": features}, "pythonClassName": FEATURES_DICT})
}

/// A nested dictionary of the leaves under `prefix/`, keyed by the next name part.
fn nest(specs: &[&FeatureSpec], depth: usize) -> Map<String, Value> {
    let mut groups: Vec<(&str, Vec<&FeatureSpec>)> = Vec::new();
    for spec in specs {
        let part = spec
            .name
            .split('/')
            .nth(depth)
            .expect("names have this depth");
        match groups.last_mut() {
            Some((name, members)) if *name == part => members.push(spec),
            _ => groups.push((part, vec![spec])),
        }
    }
    let mut out = Map::new();
    for (part, members) in groups {
        let value = match &members[..] {
            [leaf] if leaf.name.split('/').count() == depth + 1 => leaf_json(leaf),
            _ => features_dict(nest(&members, depth + 1)),
        };
        out.insert(part.to_string(), value);
    }
    out
}

/// `features.json`'s value: the episode `FeaturesDict`, with `steps` a `Dataset` of the
/// step features.
pub fn features_json(specs: &[FeatureSpec]) -> Value {
    let sorted: Vec<&FeatureSpec> = specs.iter().collect();
    let mut top = nest(&sorted, 0);
    if let Some(steps) = top.get_mut("steps") {
        let feature = steps.take();
        *steps = json!({
            "pythonClassName": DATASET,
            "sequence": {"feature": feature, "length": "-1"},
        });
    }
    features_dict(top)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_json_nests_as_tfds_writes_it() {
        let shape = FeatureShape {
            height: 4,
            width: 6,
            joints: 7,
            horizon: 2,
        };
        let json = features_json(&feature_specs(&shape));
        let steps = &json["featuresDict"]["features"]["steps"];
        assert_eq!(steps["pythonClassName"], DATASET);
        assert_eq!(steps["sequence"]["length"], "-1");
        let step = &steps["sequence"]["feature"]["featuresDict"]["features"];
        assert_eq!(
            step["observation"]["featuresDict"]["features"]["image"]["image"],
            json!({"dtype": "uint8", "encodingFormat": "png",
                "shape": {"dimensions": ["4", "6", "3"]}})
        );
        assert_eq!(step["is_first"]["tensor"]["shape"], json!({}));
        assert_eq!(step["is_first"]["tensor"]["dtype"], "bool");
        assert_eq!(
            step["observation"]["featuresDict"]["features"]["waypoints"]["tensor"]["shape"],
            json!({"dimensions": ["4"]})
        );
        let metadata = &json["featuresDict"]["features"]["episode_metadata"];
        assert_eq!(metadata["pythonClassName"], FEATURES_DICT);
        assert_eq!(
            metadata["featuresDict"]["features"]["task"]["text"],
            json!({})
        );
    }
}
