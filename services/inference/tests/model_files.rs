//! Loading and validating model files with the real ONNX Runtime and the real exported model.

mod common;

use common::{config, fixture};
use inference::{LoadError, Model, Provider, golden_features};
use ipc_types::prelude::*;

#[test]
fn a_valid_model_loads_and_answers_a_frame() {
    let mut model = Model::load(&config(&fixture("valid-a.onnx"))).expect("valid model loads");
    assert_eq!(model.version(), "test-a");
    assert_eq!(model.provider(), Provider::Cpu);
    // the file's batch axis is dynamic ("batch"); the stage fixes it to one frame at load
    assert_eq!(model.batch(), 1);

    let mut features = golden_features();
    features.header.frame_id = 7;
    features.map_from_ego = [10.0, -3.0, 0.5];
    // one agent valid at the current step, one valid only in the past
    features.agent_count = 2;
    features.agent_track_ids[0] = 41;
    features.agent_track_ids[1] = 42;
    features.agents[0][T_H - 1] = [8.0, 3.5, 1.0, 0.0, 4.0, 0.0, 4.5, 1.9, 1.0, 0.0, 0.0];
    features.agents_mask[0] = [1; T_H];
    features.agents[1][0] = [20.0, -3.5, 1.0, 0.0, 4.0, 0.0, 4.5, 1.9, 1.0, 0.0, 0.0];
    features.agents_mask[1][0] = 1;
    assert_eq!(validate_feature_tensors(&features, None), Ok(()));

    let mut out = PlanCandidates::boxed_zeroed();
    let stats = model.infer(&features, &mut out).expect("inference runs");
    assert_eq!(stats.provider, Provider::Cpu);
    assert!(stats.total_us >= stats.ort_us);
    assert_eq!(out.candidate_count, K_A as u32);
    assert_eq!(out.header.frame_id, 7);
    assert_eq!(out.header.model_version_str(), Some("test-a"));
    assert_eq!(out.header.flags & flags::PROVIDER_CPU, flags::PROVIDER_CPU);
    assert_eq!(out.header.flags & flags::PROVIDER_CUDA, 0);
    assert_eq!(out.map_from_ego, [10.0, -3.0, 0.5]);
    assert_eq!(&out.agent_track_ids[..3], &[41, 42, 0]);
    assert_eq!(&out.prediction_mask[..3], &[1, 0, 0]);
    assert_eq!(out.predictions[1], [[0.0; 3]; T_F]);
    // softmax outputs
    let p: f32 = out.probabilities.iter().sum();
    let s: f32 = out.scene_probabilities.iter().sum();
    assert!((p - 1.0).abs() < 1e-3, "candidate probabilities sum to {p}");
    assert!((s - 1.0).abs() < 1e-3, "scene probabilities sum to {s}");
    let argmax = (0..N_SCENE)
        .max_by(|&a, &b| out.scene_probabilities[a].total_cmp(&out.scene_probabilities[b]))
        .unwrap_or(0);
    assert_eq!(
        out.scene_probabilities[out.routed_scene as usize],
        out.scene_probabilities[argmax]
    );
    // headings are angles, wrapped
    for cand in &out.trajectories {
        for point in cand {
            assert!(point[2].abs() <= std::f32::consts::PI + 1e-6);
        }
    }
    assert_eq!(validate_plan_candidates(&out, None), Ok(()));

    // deterministic: the same input gives bit-identical candidates
    let mut again = PlanCandidates::boxed_zeroed();
    model.infer(&features, &mut again).expect("second run");
    again.inference_us = out.inference_us;
    assert!(*again == *out, "two runs on the same input differ");
}

#[test]
fn a_wrong_contract_hash_is_refused_naming_both_hashes() {
    let err = Model::load(&config(&fixture("wrong-hash.onnx"))).expect_err("must refuse");
    match &err {
        LoadError::ContractHash {
            expected, found, ..
        } => {
            assert_eq!(expected, &contract_hash_hex());
            assert_eq!(found, "0123456789abcdef");
        }
        other => panic!("wrong error: {other}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("0123456789abcdef") && text.contains(&contract_hash_hex()),
        "{text}"
    );
}

#[test]
fn a_model_without_a_hash_is_refused() {
    let err = Model::load(&config(&fixture("no-hash.onnx"))).expect_err("must refuse");
    assert!(
        matches!(
            err,
            LoadError::MissingMetadata {
                key: "emoe.contract_hash",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_truncated_file_is_refused_as_truncated() {
    let err = Model::load(&config(&fixture("truncated.onnx"))).expect_err("must refuse");
    assert!(matches!(err, LoadError::Truncated { .. }), "{err}");
}

#[test]
fn a_text_file_is_refused_as_not_onnx() {
    let err = Model::load(&config(&fixture("not-onnx.onnx"))).expect_err("must refuse");
    assert!(matches!(err, LoadError::NotOnnx { .. }), "{err}");
}

#[test]
fn a_directory_is_refused_as_not_a_file() {
    let err = Model::load(&config(common::fixtures())).expect_err("must refuse");
    assert!(matches!(err, LoadError::NotAFile { .. }), "{err}");
}

#[test]
fn a_missing_file_is_refused_with_its_path() {
    let path = common::fixtures().join("does-not-exist.onnx");
    let err = Model::load(&config(&path)).expect_err("must refuse");
    assert!(matches!(err, LoadError::Read { .. }), "{err}");
    assert!(err.to_string().contains("does-not-exist.onnx"));
}

#[test]
fn wrong_input_names_are_refused() {
    let err = Model::load(&config(&fixture("wrong-io.onnx"))).expect_err("must refuse");
    match &err {
        LoadError::WrongIo { which, detail, .. } => {
            assert_eq!(*which, "inputs");
            assert!(detail.contains("agent_features"), "{detail}");
        }
        other => panic!("wrong error: {other}"),
    }
}

#[test]
fn nan_outputs_are_refused_at_warm_up() {
    let err = Model::load(&config(&fixture("nan.onnx"))).expect_err("must refuse");
    assert!(
        matches!(
            err,
            LoadError::NonFiniteOutput {
                output: "trajectories",
                index: 0,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn cuda_configured_falls_back_to_the_cpu_with_the_reason() {
    let mut c = config(&fixture("valid-a.onnx"));
    c.provider = inference::ProviderChoice::Cuda { device_id: 0 };
    let mut model = Model::load(&c).expect("loads on some provider");
    let info = inference::runtime_info().expect("runtime loaded");
    if !info.cuda_compiled_in {
        // the CPU wheel: CUDA cannot register, so the CPU serves and says why
        assert_eq!(model.provider(), Provider::Cpu);
        let note = model.provider_note().expect("a reason for the CPU");
        assert!(note.contains("CUDA"), "{note}");
    }
    let mut out = PlanCandidates::boxed_zeroed();
    model.infer(&golden_features(), &mut out).expect("runs");
    let flag = model.provider().header_flag();
    assert_eq!(
        out.header.flags & (flags::PROVIDER_CPU | flags::PROVIDER_CUDA),
        flag
    );
}

#[test]
fn the_small_constant_graph_loads() {
    // the control for the two format tests below: the same graph within the spec loads
    let model = Model::load(&config(&fixture("small-ok.onnx"))).expect("loads");
    assert_eq!(model.version(), "test-small");
}

#[test]
fn an_opset_below_17_is_refused() {
    let err = Model::load(&config(&fixture("old-opset.onnx"))).expect_err("must refuse");
    assert!(
        matches!(&err, LoadError::UnsupportedFormat { detail, .. } if detail.contains("16")),
        "{err}"
    );
}

#[test]
fn an_ir_version_above_10_is_refused() {
    let err = Model::load(&config(&fixture("ir11.onnx"))).expect_err("must refuse");
    assert!(
        matches!(&err, LoadError::UnsupportedFormat { detail, .. } if detail.contains("11")),
        "{err}"
    );
}

#[test]
fn deployment_variants_load_and_plan_like_their_source() {
    let mut base = Model::load(&config(&common::base_model())).expect("base model loads");
    let mut want = PlanCandidates::boxed_zeroed();
    base.infer(&golden_features(), &mut want)
        .expect("base runs");

    // a batch of one, offline-optimised: the same plan
    let mut b1 =
        Model::load(&config(&common::optimized_model("none"))).expect("batch-1 variant loads");
    assert_eq!(b1.version(), format!("{}-b1", base.version()));
    let mut got = PlanCandidates::boxed_zeroed();
    b1.infer(&golden_features(), &mut got)
        .expect("batch-1 variant runs");
    assert_eq!(validate_plan_candidates(&got, None), Ok(()));
    let max_abs = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let worst = max_abs(
        want.trajectories.as_flattened().as_flattened(),
        got.trajectories.as_flattened().as_flattened(),
    );
    assert!(worst <= 1e-3, "batch-1 variant differs by {worst}");
    let worst_p = max_abs(&want.probabilities, &got.probabilities);
    assert!(worst_p <= 1e-4, "batch-1 probabilities differ by {worst_p}");

    // INT8 encoders: loads through the same checks, says so in its version, plans validly
    let mut q8 =
        Model::load(&config(&common::optimized_model("encoders"))).expect("INT8 variant loads");
    assert_eq!(q8.version(), format!("{}-q8e", base.version()));
    let mut q = PlanCandidates::boxed_zeroed();
    q8.infer(&golden_features(), &mut q)
        .expect("INT8 variant runs");
    assert_eq!(validate_plan_candidates(&q, None), Ok(()));
    assert_eq!(q.header.model_version_str(), Some(q8.version()));
    for scope in ["none", "encoders"] {
        let path = common::optimized_model(scope);
        let _ = std::fs::remove_file(path.with_extension("json"));
        let _ = std::fs::remove_file(path);
    }
}
