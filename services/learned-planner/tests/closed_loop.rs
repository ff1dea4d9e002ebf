//! The EMoE planner in the closed-loop simulator with the real ONNX Runtime and the real exported
//! model on a real scenario. A missing runtime or model fails the test with what to do.

use learned_planner::{EmoePlanner, EmoePlannerConfig, EmoePlannerError, logged_point_state};
use sim::{MetricConfig, SimConfig, World, logged_ego_state, run_one};
use std::path::{Path, PathBuf};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shortest real scenario (the 11 s motion-forecasting one).
fn real_world() -> World {
    let path = workspace_root().join(
        "../shared/data/real/argoverse2-motion-forecasting__0a1e6f0a-1817-4a98-b02e-db8c9327d151.json",
    );
    let scenario = scenario::Scenario::load(&path)
        .unwrap_or_else(|e| panic!("real scenario {}: {e}", path.display()));
    World::new(scenario).expect("the real scenario prepares")
}

fn model_and_ort() -> PathBuf {
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    assert!(
        ort.as_ref().is_some_and(|p| p.is_file()),
        "ORT_DYLIB_PATH = {ort:?} is not a file: these tests need the real ONNX Runtime; run \
         `source scripts/env.sh` first"
    );
    let model = std::env::var_os("EMOE_TEST_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("models/build/emoe-untrained.onnx"));
    assert!(
        model.is_file(),
        "no model at {}: in the venv, `cd models && python -m emoe.export --out \
         build/emoe-untrained.onnx --seed 0` (or set EMOE_TEST_MODEL)",
        model.display()
    );
    model
}

fn all_finite(t: &sim::Trajectory) -> bool {
    t.points.iter().all(|p| {
        [p.x_m, p.y_m, p.heading_rad, p.speed_mps]
            .iter()
            .all(|v| v.is_finite())
    })
}

#[test]
fn emoe_drives_a_real_scenario_to_the_end() {
    let model = model_and_ort();
    let world = real_world();
    let mut planner =
        EmoePlanner::new(EmoePlannerConfig::new(&model)).expect("the exported model loads");
    assert!(!planner.model_version().is_empty());
    let cfg = SimConfig {
        record_plans: true,
        ..SimConfig::default()
    };
    let (record, result) =
        run_one(&world, &mut planner, &cfg, &MetricConfig::default()).expect("simulation runs");
    // the simulation completed: one ego state per scenario step
    assert_eq!(result.history.ego.len(), world.num_steps);
    let planned_steps = world.num_steps - 1;
    let c = planner.counters();
    assert_eq!(c.steps as usize, planned_steps, "planned at every step");
    assert_eq!(c.errors, 0, "no stage failed");
    assert_eq!(result.planner_failures, 0);
    assert_eq!(c.candidates + c.fallbacks, c.steps);
    assert_eq!(result.plans.len(), planned_steps);
    for (i, plan) in &result.plans {
        assert_eq!(plan.trajectory.points.len(), 80, "plan at {i}");
        assert!(all_finite(&plan.trajectory), "non-finite plan at {i}");
        assert!(plan.candidates.iter().all(all_finite));
    }
    assert!(
        result
            .history
            .ego
            .iter()
            .all(|e| e.pose.x_m.is_finite() && e.pose.y_m.is_finite() && e.speed_mps.is_finite())
    );
    let score = 100.0 * record.report.score;
    assert!((0.0..=100.0).contains(&score), "score {score}");
    assert_eq!(record.planner, "emoe");
}

#[test]
fn emoe_with_the_scoring_post_processor_plans_the_last_three_seconds() {
    let model = model_and_ort();
    let world = real_world();
    let mut config = EmoePlannerConfig::new(&model);
    config.name = "emoe_pp".into();
    config.post_processor = "scoring".into();
    let mut planner = EmoePlanner::new(config).expect("the exported model loads");
    let cfg = SimConfig {
        start_step: world.num_steps - 31,
        ..SimConfig::default()
    };
    let (record, result) =
        run_one(&world, &mut planner, &cfg, &MetricConfig::default()).expect("simulation runs");
    assert_eq!(result.history.ego.len(), 31);
    assert_eq!(planner.counters().steps, 30);
    assert_eq!(planner.counters().errors, 0);
    let out = planner.last_safe_trajectory();
    assert!(out.points.iter().flatten().all(|v| v.is_finite()));
    assert!((0.0..=1.0).contains(&record.report.score));
}

#[test]
fn a_missing_model_is_refused_with_how_to_install_it() {
    let missing = workspace_root().join("models/build/no-such-model.onnx");
    let err = EmoePlanner::new(EmoePlannerConfig::new(&missing)).expect_err("no model");
    assert!(
        matches!(err, EmoePlannerError::ModelMissing { .. }),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(text.contains("no-such-model.onnx"), "{text}");
    assert!(text.contains("scripts/setup.sh"), "{text}");
}

#[test]
fn the_closed_loop_ego_reaches_the_model_at_the_logged_point() {
    // At the start the simulated ego is the log's state moved to the rear axle; handed back to
    // the frame builder it must be where the log (and so the training data) has it.
    let world = real_world();
    let params = SimConfig::default().params;
    for t in [0, 10, 50] {
        let ego = logged_ego_state(&world, t, &params).expect("logged ego");
        let m = logged_point_state(&ego, &params);
        let log = world.ego_log.state(t).expect("logged ego");
        assert!((m.x - log.x_m).abs() < 1e-9, "step {t}: {m:?} vs {log:?}");
        assert!((m.y - log.y_m).abs() < 1e-9, "step {t}: {m:?} vs {log:?}");
        assert!(sim::wrap_angle(m.heading - log.heading_rad).abs() < 1e-9);
    }
}

#[test]
fn the_trace_holds_every_step_of_the_drive_beside_the_log() {
    // log_replay drives the logged ego: its trace runs beside the logged one step for step
    let dir = std::env::temp_dir().join(format!("emoe-trace-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scenario = workspace_root().join(
        "../shared/data/real/argoverse2-motion-forecasting__0a1e6f0a-1817-4a98-b02e-db8c9327d151.json",
    );
    let options = learned_planner::EvalOptions {
        threads: 1,
        trace_dir: Some(dir.clone()),
        ..Default::default()
    };
    let outcome = learned_planner::evaluate_set(
        &[learned_planner::PlannerSpec::Baseline("log_replay".into())],
        std::slice::from_ref(&scenario),
        &options,
    )
    .expect("evaluation");
    let record = &outcome.records[0];
    let file = dir.join(format!(
        "{}__log_replay.json",
        learned_planner::safe_name(&record.scenario_id)
    ));
    let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let trace: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let ego = trace["ego"].as_array().expect("ego");
    let logged = trace["logged"].as_array().expect("logged");
    let dt = trace["dt_s"].as_f64().expect("dt_s");
    assert_eq!(ego.len(), logged.len());
    assert_eq!(
        ego.len(),
        (record.simulated_s / dt).round() as usize + 1,
        "one entry per simulated step"
    );
    // the logged entries are the scenario's own ego track from the first simulated step on
    let raw: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scenario).expect("scenario")).expect("JSON");
    let track = &raw["agents"][raw["ego_index"].as_u64().expect("ego_index") as usize];
    let start = trace["start_step"].as_u64().expect("start_step") as usize;
    let mut speed_gap = 0.0;
    for (i, (e, l)) in ego.iter().zip(logged).enumerate() {
        let l = l.as_array().expect("the real ego is logged throughout");
        let x = track["x"][start + i].as_f64().expect("x");
        let y = track["y"][start + i].as_f64().expect("y");
        assert!(
            (l[0].as_f64().expect("x") - x).abs() < 1e-9
                && (l[1].as_f64().expect("y") - y).abs() < 1e-9,
            "step {i}"
        );
        // the drive is the rear axle's, about 1.4 m behind the logged box centre
        let e = e.as_array().expect("ego state");
        let gap = (e[0].as_f64().expect("x") - x).hypot(e[1].as_f64().expect("y") - y);
        assert!(gap < 3.0, "step {i}: log replay {gap} m from the log");
        speed_gap += (e[3].as_f64().expect("speed") - l[3].as_f64().expect("speed")).abs();
    }
    assert!(
        speed_gap / (ego.len() as f64) < 0.6,
        "log replay's speed off the log's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
