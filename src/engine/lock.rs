//! `artifacts/lock.toml`: the pinned result of every table cell at one scale, committed so
//! that CI can prove a clean rebuild still produces them.
//!
//! ```toml
//! format = 1
//! scale = "tiny"
//!
//! [[cell]]
//! table = "tables/main.toml"
//! row = "GRA"
//! column = "cube_pad"
//! digest = "…"                      # blake3 of the cell's JSON
//! values = { succ = 27, rate = 90.0 }
//! tolerance = { abs = 0.0, rel = 0.0 } # present for metric-stable cells
//! ```

use super::op::Determinism;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The lock file's current format.
pub const LOCK_FORMAT: u32 = 1;

/// The lock file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    pub format: u32,
    pub scale: String,
    #[serde(default)]
    pub cell: Vec<LockedCell>,
}

/// One pinned cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockedCell {
    pub table: String,
    pub row: String,
    pub column: String,
    pub digest: String,
    pub values: serde_json::Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<LockedTolerance>,
}

/// Tolerances of a metric-stable cell.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockedTolerance {
    pub abs: f64,
    pub rel: f64,
}

impl LockedTolerance {
    pub fn of(determinism: Determinism) -> Option<Self> {
        match determinism {
            Determinism::Bitwise => None,
            Determinism::MetricStable { abs, rel } => Some(Self { abs, rel }),
        }
    }
}

impl Lock {
    /// Reads a lock file; a missing file is an empty lock.
    pub fn read(path: &Path) -> Result<Option<Lock>, String> {
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read `{}`: {e}", path.display())),
        };
        let lock: Lock = toml::from_str(&text).map_err(|e| {
            format!(
                "`{}` is not a valid lock file: {}\n\nhint: regenerate it with `gra-repro verify --update-lock TABLE…`",
                path.display(),
                e.message()
            )
        })?;
        if lock.format != LOCK_FORMAT {
            return Err(format!(
                "`{}` has lock format {}, this gra-repro reads {LOCK_FORMAT}",
                path.display(),
                lock.format
            ));
        }
        Ok(Some(lock))
    }

    /// Writes the lock, cells sorted, with a header saying how to regenerate it.
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let mut sorted = self.clone();
        sorted
            .cell
            .sort_by(|a, b| (&a.table, &a.row, &a.column).cmp(&(&b.table, &b.row, &b.column)));
        let body = toml::to_string(&sorted).map_err(|e| e.to_string())?;
        let text = format!(
            "# Pinned table cells at the `{}` scale; CI rebuilds them from an empty store.\n# Regenerate with `gra-repro verify --update-lock --scale {} tables/*.toml figures/*.toml`.\n{body}",
            self.scale, self.scale
        );
        let tmp = path.with_extension("toml.tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("cannot write `{}`: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("cannot write `{}`: {e}", path.display()))
    }
}

/// Whether two JSON values agree: exactly, or for numbers within `abs + rel·|expected|`.
pub fn values_agree(
    expected: &serde_json::Value,
    actual: &serde_json::Value,
    tolerance: Option<LockedTolerance>,
) -> bool {
    use serde_json::Value;
    match (expected, actual, tolerance) {
        (Value::Number(a), Value::Number(b), Some(t)) => {
            let (a, b) = (
                a.as_f64().unwrap_or(f64::NAN),
                b.as_f64().unwrap_or(f64::NAN),
            );
            (a - b).abs() <= t.abs + t.rel * a.abs()
        }
        (Value::Object(a), Value::Object(b), _) => {
            a.len() == b.len()
                && a.iter()
                    .all(|(k, v)| b.get(k).is_some_and(|w| values_agree(v, w, tolerance)))
        }
        (Value::Array(a), Value::Array(b), _) => {
            a.len() == b.len() && a.iter().zip(b).all(|(v, w)| values_agree(v, w, tolerance))
        }
        (a, b, _) => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn tolerance_applies_to_numbers_only() {
        let t = Some(LockedTolerance {
            abs: 0.01,
            rel: 0.0,
        });
        assert!(values_agree(
            &json!({"rate": 0.5}),
            &json!({"rate": 0.505}),
            t
        ));
        assert!(!values_agree(
            &json!({"rate": 0.5}),
            &json!({"rate": 0.52}),
            t
        ));
        assert!(!values_agree(
            &json!({"rate": 0.5}),
            &json!({"rate": 0.5001}),
            None
        ));
        assert!(!values_agree(
            &json!({"name": "a"}),
            &json!({"name": "b"}),
            t
        ));
    }
}
