//! Recorded trials: closed-loop results judged by a person on a real robot (or anywhere
//! outside this simulator), read from a TOML or JSON file into the same `EvalResult` the
//! simulated evaluator produces, so they fill the same table cell.
//!
//! File layout (TOML; JSON has the same fields):
//!
//! ```toml
//! method = "GRA (ours)"
//! task = "cup_coaster"
//! source = "real robot, judged by the experimenter"   # optional
//!
//! [[trial]]
//! outcome = "success"          # success | missed_grasp | dropped | misplaced | timeout
//! steps = 212                  # optional
//! note = "slight slip at release"   # optional
//! ```

use super::error::WorldError;
use super::evaluate::{EvalResult, TrialLog, TrialOutcome};
use super::task::Task;

/// One trial line as written by a person.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordedTrial {
    pub outcome: TrialOutcome,
    #[serde(default)]
    pub steps: Option<usize>,
    #[serde(default)]
    pub note: Option<String>,
}

/// A recorded-trials file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordedTrials {
    pub method: String,
    pub task: Task,
    #[serde(default)]
    pub source: Option<String>,
    #[serde(rename = "trial")]
    pub trials: Vec<RecordedTrial>,
}

impl RecordedTrials {
    /// Parses `text`; `name` (a path) picks the format by extension (`.json`, else TOML) and
    /// names the file in errors.
    pub fn parse(text: &str, name: &str) -> Result<Self, WorldError> {
        let parsed: Result<Self, String> = if name.ends_with(".json") {
            serde_json::from_str(text).map_err(|e| e.to_string())
        } else {
            toml::from_str(text).map_err(|e| e.to_string())
        };
        let trials = parsed.map_err(|message| WorldError::RecordedTrials {
            path: name.to_string(),
            message,
        })?;
        if trials.trials.is_empty() {
            return Err(WorldError::RecordedTrials {
                path: name.to_string(),
                message: "no trials: add one `[[trial]]` table per trial".to_string(),
            });
        }
        Ok(trials)
    }

    /// Reads and parses a file.
    pub fn read(path: &std::path::Path) -> Result<Self, WorldError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::RecordedTrials {
            path: name.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &name)
    }

    /// The same result type the simulated evaluator returns.
    pub fn to_result(&self) -> EvalResult {
        let log = self
            .trials
            .iter()
            .enumerate()
            .map(|(i, t)| TrialLog {
                trial: i,
                seed: None,
                outcome: t.outcome,
                steps: t.steps,
                note: t.note.clone(),
                closest_approach_m: None,
            })
            .collect();
        let source = self.source.as_deref().unwrap_or("recorded trials");
        EvalResult::from_log(&self.method, self.task, source, log)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_toml_file_fills_the_result_and_json_matches() {
        let text = r#"
method = "GRA (ours)"
task = "cup_coaster"
source = "real robot"

[[trial]]
outcome = "success"
steps = 200

[[trial]]
outcome = "dropped"
note = "opened before contact"

[[trial]]
outcome = "success"
"#;
        let trials = RecordedTrials::parse(text, "gra.toml").unwrap();
        let result = trials.to_result();
        assert_eq!((result.trials, result.successes), (3, 2));
        assert!((result.success_rate - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(result.log[1].outcome, TrialOutcome::Dropped);
        assert_eq!(result.source, "real robot");
        let json = serde_json::to_string(&trials).unwrap();
        assert_eq!(RecordedTrials::parse(&json, "gra.json").unwrap(), trials);
    }

    #[test]
    fn mistakes_are_named() {
        let error = RecordedTrials::parse(
            "method = \"x\"\ntask = \"cup_coaster\"\n[[trial]]\noutcome = \"sucess\"\n",
            "a.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("a.toml") && error.contains("sucess"),
            "{error}"
        );
        let error = RecordedTrials::parse(
            "method = \"x\"\ntask = \"cup_coaster\"\ntrial = []\n",
            "b.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(error.contains("no trials"), "{error}");
    }
}
