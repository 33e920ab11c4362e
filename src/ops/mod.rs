//! The ops: one file each, thin typed adapters between the engine and the domain libraries.
//! Adding an op means writing its file and adding one line to [`registry`].

pub mod data;
pub mod diag;
pub mod eval;
pub mod exec;
pub mod geometry;
pub mod idm_tree;
pub mod model_tree;
pub mod plan_checks;
pub mod reduce_success;
pub mod report_preservation_figure;
pub mod report_stage1_overlays;
pub mod report_table;
pub mod report_value;
pub mod sandbox;
pub mod source;
pub mod supervisor;
pub mod train;
pub mod world;

use crate::engine::op::Typed;
use crate::engine::registry::Registry;

/// Every op of gra-repro.
pub fn registry() -> Registry {
    Registry::new(vec![
        Typed::<data::import_hamer::ImportHamer>::boxed(),
        Typed::<data::lerobot_dataset::LeRobotDataset>::boxed(),
        Typed::<data::lerobot_export::LeRobotExport>::boxed(),
        Typed::<data::pseudo_label::PseudoLabel>::boxed(),
        Typed::<data::real_dataset::RealDataset>::boxed(),
        Typed::<data::rlds_export::RldsExport>::boxed(),
        Typed::<data::syn_dataset::SynDataset>::boxed(),
        Typed::<diag::label_alignment::LabelAlignment>::boxed(),
        Typed::<diag::preservation_gap::PreservationGap>::boxed(),
        Typed::<diag::spatial_probe::SpatialProbe>::boxed(),
        Typed::<diag::stage1_heldout::Stage1Heldout>::boxed(),
        Typed::<diag::teacher_forcing::TeacherForcing>::boxed(),
        Typed::<eval::closed_loop::ClosedLoop>::boxed(),
        Typed::<exec::Exec>::boxed(),
        Typed::<geometry::calibrate::Calibrate>::boxed(),
        Typed::<geometry::derive_waypoints::DeriveWaypoints>::boxed(),
        Typed::<geometry::retarget_actions::RetargetActions>::boxed(),
        Typed::<reduce_success::ReduceSuccess>::boxed(),
        Typed::<report_preservation_figure::PreservationFigure>::boxed(),
        Typed::<report_stage1_overlays::Stage1Overlays>::boxed(),
        Typed::<report_table::ReportTable>::boxed(),
        Typed::<report_value::ReportValue>::boxed(),
        Typed::<source::Source>::boxed(),
        Typed::<train::bc::Bc>::boxed(),
        Typed::<train::idm::Idm>::boxed(),
        Typed::<train::pretrain::Pretrain>::boxed(),
        Typed::<train::stage1::Stage1>::boxed(),
        Typed::<train::stage2::Stage2>::boxed(),
        Typed::<world::generate::Generate>::boxed(),
        Typed::<world::human_demos::HumanDemos>::boxed(),
        Typed::<world::teleop::Teleop>::boxed(),
    ])
}
