//! `data.import_hamer`: a folder of HaMeR outputs (one subfolder per video, `docs/formats.md`
//! §4) and the camera → a hand-track tree (§6), the input of the geometric path.

use crate::artifact_formats::hamer_tree::import_hamer_tree;
use crate::artifact_formats::hand_tree::write_hand_entry;
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::hand::HamerImportParams;

pub struct ImportHamer;

impl TypedOp for ImportHamer {
    type Params = HamerImportParams;
    const NAME: &'static str = "data.import_hamer";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "HaMeR output folders + camera → hand-track tree (`hands`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &HamerImportParams) -> Signature {
        Signature::new(&["hamer", "camera"], &["hands"]).trees(&["hands"])
    }

    fn check(
        params: &HamerImportParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if !(params.fps.is_finite() && params.fps > 0.0) {
            return Err(ParamsError::at("fps", "must be a positive frame rate"));
        }
        if !(0.0..=1.0).contains(&params.min_confidence) {
            return Err(ParamsError::at("min_confidence", "must be in [0, 1]"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &HamerImportParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        if !context.input_is_tree("hamer")? {
            return Err(OpError::new("input `hamer` is a file, not a folder")
                .with_hint("point its source at the folder that holds one subfolder per video"));
        }
        let dir = context.work_dir().join("hamer");
        context.materialize_input("hamer", &dir)?;
        let videos =
            import_hamer_tree(&dir, &camera, params).map_err(|e| e.within(&dir, "hamer"))?;
        let out = context.work_dir().join("hands");
        std::fs::create_dir_all(&out)?;
        let mut detected = 0;
        let mut frames = 0;
        for (meta, track) in &videos {
            detected += track.frames.iter().filter(|f| f.is_some()).count();
            frames += track.frames.len();
            write_hand_entry(&out, meta, track, &[])?;
        }
        context.log(format!(
            "{} videos, a hand in {detected} of {frames} frames",
            videos.len()
        ));
        context.put_output_dir("hands", &out)?;
        Ok(())
    }
}
