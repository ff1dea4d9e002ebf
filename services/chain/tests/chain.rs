//! The chain on real frames with the real ONNX Runtime and the untrained export: one answer
//! per frame, the stages' validation where asked for, none where not.

use chain::{Chain, ChainError, Validation};
use inference::{InferenceConfig, Model};
use ipc_types::{PerceptionFrame, SafeTrajectory, Zeroable, plan_status};
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use safety::{SafetyConfig, Supervisor};
use tensorizer::{Tensorizer, TensorizerConfig};

fn chain(validation: Validation) -> Chain {
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(std::path::PathBuf::from);
    assert!(
        ort.as_ref().is_some_and(|p| p.is_file()),
        "ORT_DYLIB_PATH = {ort:?} is not a file: run `source scripts/env.sh` first"
    );
    let model = test_support::require_file(
        test_support::repo_root().join("models/build/emoe-untrained.onnx"),
        "`bash scripts/setup.sh` exports it",
    );
    let mut ic = InferenceConfig::new(&model);
    ic.ort_dylib_path = ort;
    ic.intra_threads = 1;
    ic.warmup_runs = 1;
    let model = Model::load(&ic).expect("model loads");
    let supervisor = Supervisor::new(SafetyConfig::default()).expect("supervisor");
    Chain::new(
        Tensorizer::new(TensorizerConfig::default()),
        model,
        supervisor,
        validation,
    )
}

/// Frames 20 and 25 of the first real scenario.
fn frames() -> (Box<PerceptionFrame>, Box<PerceptionFrame>) {
    let path = &test_support::real_scenarios()[0];
    let scenario = scenario::Scenario::load(path).expect("real scenario");
    let mut b = FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("builder");
    let (mut a, mut c) = (
        PerceptionFrame::boxed_zeroed(),
        PerceptionFrame::boxed_zeroed(),
    );
    b.build_logged(20, 1, &mut a).expect("frame");
    b.build_logged(25, 2, &mut c).expect("frame");
    (a, c)
}

#[test]
fn the_chain_answers_each_frame_and_validates_between_stages_where_asked() {
    let (first, second) = frames();
    let mut out = SafeTrajectory::boxed_zeroed();
    let mut checked = chain(Validation::Stages);
    let t = checked.run(&first, 0, &mut out).expect("first frame");
    assert_eq!(out.header.frame_id, 1);
    assert!(
        out.status <= plan_status::MAX,
        "a status the contract knows"
    );
    assert_eq!(checked.features().header.frame_id, 1);
    assert_eq!(checked.candidates().header.frame_id, 1);
    assert!(t.total_ns >= t.tensorizer_ns + t.inference_ns + t.safety_ns);
    checked.run(&second, 0, &mut out).expect("second frame");
    assert_eq!(out.header.frame_id, 2);
    // the first frame again: its id and time go backwards, which the stages refuse
    let e = checked
        .run(&first, 0, &mut out)
        .expect_err("a frame from the past");
    assert!(
        matches!(
            e,
            ChainError::Invalid {
                what: "PerceptionFrame",
                frame_id: 1,
                ..
            }
        ),
        "{e}"
    );
    // without validation (a new scenario starts over) it is planned like any frame
    let mut open = chain(Validation::Off);
    open.run(&second, 0, &mut out).expect("second frame");
    open.run(&first, 0, &mut out)
        .expect("the first frame after it");
    assert_eq!(out.header.frame_id, 1);
}
