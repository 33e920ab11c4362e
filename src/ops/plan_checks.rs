//! Checks that span nodes, shared by the ops' `check_inputs`: run at plan time against the
//! nodes that feed a node, so that a count or a joint vector that cannot work fails `plan`
//! (exit 2, at the field) instead of a run after every upstream node was built.

use crate::engine::op::{ParamsError, Producer};
use crate::robot::Robot;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

/// `n` (a parameter `field` taking the first N items of `input`) against what the producer
/// of `input` will record, where its op says.
pub fn at_most_recorded(
    n: Option<usize>,
    field: &str,
    input: &str,
    inputs: &BTreeMap<String, Producer<'_>>,
) -> Result<(), ParamsError> {
    let (Some(n), Some(producer)) = (n, inputs.get(input)) else {
        return Ok(());
    };
    match producer.items {
        Some(recorded) if n > recorded => Err(ParamsError::at(
            field,
            format!(
                "asks for the first {n} items of input `{input}`, but `{}` records {recorded}",
                producer.label
            ),
        )
        .with_hint(format!(
            "lower `{field}` to at most {recorded}, or record more in that node (the scale \
             profile's `n_real_full` for the teleop episodes)"
        ))),
        _ => Ok(()),
    }
}

/// The robot of input `input` when a `source` node feeds it from a file: parsed once per
/// file content in this process. `None` when the input comes from another op (it exists only
/// after a run) or is not connected.
pub fn source_robot(
    input: &str,
    inputs: &BTreeMap<String, Producer<'_>>,
) -> Option<Result<Arc<Robot>, ParamsError>> {
    let producer = inputs.get(input)?;
    if producer.op != "source" || producer.local["kind"] != "file" {
        return None;
    }
    let path = producer.local["path"].as_str()?;
    let digest = producer.local["digest"].as_str()?.to_string();
    static PARSED: OnceLock<Mutex<BTreeMap<String, Arc<Robot>>>> = OnceLock::new();
    let parsed = PARSED.get_or_init(Default::default);
    if let Some(robot) = parsed.lock().ok()?.get(&digest) {
        return Some(Ok(robot.clone()));
    }
    let robot = match Robot::from_urdf_path(path) {
        Ok(robot) => Arc::new(robot),
        Err(error) => {
            return Some(Err(ParamsError {
                path: Vec::new(),
                message: format!("input `{input}` (`{}`): {error}", producer.label),
                hint: None,
            }));
        }
    };
    if let Ok(mut parsed) = parsed.lock() {
        parsed.insert(digest, robot.clone());
    }
    Some(Ok(robot))
}

/// That `robot` has a serial chain to `tip` (the parameter `field`), and that `posture`, when
/// given (the parameter `posture_field`), has one finite value per joint of it.
pub fn check_chain(
    robot: &Robot,
    tip: &str,
    field: &str,
    posture: Option<(&[f64], &str)>,
) -> Result<(), ParamsError> {
    let chain = robot.chain(tip).map_err(|e| at(field, &e))?;
    if let Some((posture, posture_field)) = posture {
        chain.check_joints(posture).map_err(|e| {
            at(posture_field, &e).with_hint(format!(
                "give one value per joint of the chain to `{tip}`: {}",
                chain.variable_names.join(", ")
            ))
        })?;
    }
    Ok(())
}

/// A robot error at `field`, its hint (a suggested name) kept apart from the message.
fn at(field: &str, error: &crate::robot::RobotError) -> ParamsError {
    let text = error.to_string();
    match text.split_once("\n\nhint: ") {
        Some((message, hint)) => ParamsError::at(field, message).with_hint(hint),
        None => ParamsError::at(field, text),
    }
}
