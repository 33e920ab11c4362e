//! `geometry.retarget_actions`: delta actions straight from retargeted hand tracks (no IK, no
//! replay) → an action tree (`docs/formats.md` §10), for the MimicDreamer-style baseline and the
//! "w/o geometric path" ablation.

use crate::artifact_formats::action_tree::{ActionRecord, write_action_record};
use crate::artifact_formats::hand_tree::read_hand_tree;
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::geometry::retarget_actions;
use crate::hand::RetargetParams;

pub struct RetargetActions;

impl TypedOp for RetargetActions {
    type Params = RetargetParams;
    const NAME: &'static str = "geometry.retarget_actions";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "hand tracks + camera → retargeted delta actions (`actions`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &RetargetParams) -> Signature {
        Signature::new(&["hands", "camera"], &["actions"]).trees(&["actions"])
    }

    fn run(params: &RetargetParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let hands_dir = context.work_dir().join("hands");
        context.materialize_input("hands", &hands_dir)?;
        let entries = read_hand_tree(&hands_dir).map_err(|e| e.within(&hands_dir, "hands"))?;
        let out = context.work_dir().join("actions");
        std::fs::create_dir_all(&out)?;
        for entry in &entries {
            let actions = retarget_actions(&entry.track, &camera, params)
                .map_err(|e| OpError::new(format!("hand track `{}`: {e}", entry.meta.id)))?;
            let record = ActionRecord {
                id: entry.meta.id.clone(),
                actions,
            };
            write_action_record(&out, &record)?;
        }
        context.log(format!("{} tracks retargeted", entries.len()));
        context.put_output_dir("actions", &out)?;
        Ok(())
    }
}
