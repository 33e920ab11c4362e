//! `meta/info.json`: LeRobot's `DatasetInfo` (`src/lerobot/datasets/utils.py`) and its
//! feature descriptions (`dtype`, `shape`, `names`). Features keep the order they are written
//! in, as LeRobot's Python dict does; unknown keys of a foreign `info.json` are ignored, as
//! LeRobot's `DatasetInfo.from_dict` ignores them.

use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use std::collections::BTreeMap;

/// One feature of `info.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Feature {
    /// `float64`, `float32`, `int64`, `bool`, `image`, `video`, `string`.
    pub dtype: String,
    pub shape: Vec<usize>,
    /// A list of names per dimension, a dict of such lists, or `null`.
    #[serde(default)]
    pub names: serde_json::Value,
    /// Video features' encoding details (never written here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<serde_json::Value>,
}

impl Feature {
    pub fn new(dtype: &str, shape: &[usize], names: serde_json::Value) -> Self {
        Self {
            dtype: dtype.to_string(),
            shape: shape.to_vec(),
            names,
            info: None,
        }
    }

    /// Values per frame (the product of the shape).
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Features in order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features(pub Vec<(String, Feature)>);

impl Features {
    pub fn get(&self, name: &str) -> Option<&Feature> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, f)| f)
    }
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.iter().map(|(n, _)| n.as_str())
    }
}

impl serde::Serialize for Features {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (name, feature) in &self.0 {
            map.serialize_entry(name, feature)?;
        }
        map.end()
    }
}

impl<'de> serde::Deserialize<'de> for Features {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct InOrder;
        impl<'de> Visitor<'de> for InOrder {
            type Value = Features;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a map of feature names to {dtype, shape, names}")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Features, A::Error> {
                let mut features = Vec::new();
                while let Some((name, feature)) = map.next_entry::<String, Feature>()? {
                    features.push((name, feature));
                }
                Ok(Features(features))
            }
        }
        deserializer.deserialize_map(InOrder)
    }
}

/// `meta/info.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LeRobotInfo {
    pub codebase_version: String,
    #[serde(default)]
    pub robot_type: Option<String>,
    pub fps: u32,
    #[serde(default)]
    pub total_episodes: usize,
    #[serde(default)]
    pub total_frames: usize,
    #[serde(default)]
    pub total_tasks: usize,
    /// Files per `chunk-CCC` folder (LeRobot's default 1000).
    #[serde(default = "default_chunks_size")]
    pub chunks_size: usize,
    /// A data file is closed once it holds this many MB (LeRobot's default 100).
    #[serde(default = "default_data_mb")]
    pub data_files_size_in_mb: usize,
    #[serde(default = "default_video_mb")]
    pub video_files_size_in_mb: usize,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: Features,
    /// `{"train": "0:N"}`.
    #[serde(default)]
    pub splits: BTreeMap<String, String>,
}

fn default_chunks_size() -> usize {
    1000
}
fn default_data_mb() -> usize {
    100
}
fn default_video_mb() -> usize {
    200
}
