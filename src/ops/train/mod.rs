//! `train.*`: the policy's training procedures as nodes (GRA Stage 1 and 2, behaviour cloning,
//! the DreamGen-style IDM, and the generic pre-training that stands in for SigLIP). The ablations
//! are parameters of these ops. `train.pretrain`, `train.stage1`, `train.stage2` and `train.bc`
//! take the schedule as one nested table, `train = { steps, batch_size, seed, optimizer,
//! augment }` (`policy::TrainConfig`: its defaults and its validation are the only ones).
//! Every op publishes its model as a tree (docs/formats.md §12) and
//! a `losses` JSON summary; training on floats is metric-stable, not bitwise, across CPUs.

pub mod bc;
pub mod idm;
pub mod pretrain;
pub mod stage1;
pub mod stage2;

use crate::engine::op::{Determinism, ParamsError};
use crate::policy::PolicyError;

/// Tolerance of the `losses` summaries: the same seed gives the same bytes on one machine (the
/// policy's checkpoint test); another CPU's kernels round differently, and the difference grows
/// over a run, so the window means are compared within 10 %.
pub const TRAINING_DETERMINISM: Determinism = Determinism::MetricStable {
    abs: 1e-3,
    rel: 0.1,
};

/// The fields of the shared `train` table (`policy::TrainConfig`) that its validation names.
const TRAIN_FIELDS: [&str; 3] = ["steps", "batch_size", "optimizer"];

/// A domain configuration's validation error as a parameter error at its field: the shared
/// training schedule's fields under `train`, the op's own at the top level. The domain holds
/// the one validation; the op runs it at plan time, the training function again at run time.
pub(crate) fn located(error: PolicyError) -> ParamsError {
    match error {
        PolicyError::InvalidConfig { field, message } if TRAIN_FIELDS.contains(&field) => {
            ParamsError::at_path(&["train", field], message)
        }
        PolicyError::InvalidConfig { field, message } => ParamsError::at(field, message),
        other => ParamsError::at("train", other.to_string()),
    }
}

/// A domain configuration's validation error at its (top-level) field, for an op whose
/// parameters are the domain configuration itself (`train.idm`).
pub(crate) fn at_field(error: PolicyError) -> ParamsError {
    match error {
        PolicyError::InvalidConfig { field, message } => ParamsError::at(field, message),
        other => ParamsError::at("optimizer", other.to_string()),
    }
}
