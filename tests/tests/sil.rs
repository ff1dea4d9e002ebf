//! Software in the loop: the closed-loop simulator driving the four real processes
//! (`sil::PipelinePlanner`, `eval-planners --planners emoe_ipc`) plans exactly what the
//! in-process `emoe` planner plans: on every real scenario, every step's trajectory is equal
//! bit for bit, so the closed-loop scores are equal too. Real processes, real iceoryx2, real
//! ONNX Runtime, the trained default model.

use std::sync::{Arc, Mutex};

use learned_planner::{EmoePlanner, EmoePlannerConfig};
use process_tests::{bin_dir, real_scenarios, repo_root, require_model_and_ort};
use scenario::Scenario;
use sil::{PipelinePlanner, PipelinePlannerConfig, SilStats};
use sim::{MetricConfig, SimConfig, World, run_one};

#[test]
fn the_pipeline_in_the_loop_plans_what_the_in_process_planner_plans() {
    // ORT_DYLIB_PATH and the exports are there (the trained default is installed beside them)
    require_model_and_ort();
    let model = repo_root().join("models/build/emoe.onnx");
    assert!(
        model.is_file(),
        "{} missing: `bash scripts/setup.sh` installs the trained default model",
        model.display()
    );
    let mut inproc = EmoePlanner::new(EmoePlannerConfig::new(&model)).expect("in-process planner");
    let stats = Arc::new(Mutex::new(SilStats::default()));
    let mut config = PipelinePlannerConfig::new(&model);
    config.config_path = repo_root().join("config/planner.toml");
    config.bin_dir = Some(bin_dir().to_path_buf());
    let mut ipc = PipelinePlanner::new(config, Arc::clone(&stats)).expect("pipeline planner");
    let sim_config = SimConfig {
        record_plans: true,
        ..SimConfig::default()
    };
    let metrics = MetricConfig::default();
    let mut steps = 0usize;
    for path in real_scenarios() {
        let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let world = World::new(scenario).expect("world");
        let (a, ra) = run_one(&world, &mut inproc, &sim_config, &metrics).expect("in process");
        let (b, rb) = run_one(&world, &mut ipc, &sim_config, &metrics).expect("through processes");
        assert_eq!(
            rb.planner_failures,
            0,
            "{}: steps without a plan through the processes",
            path.display()
        );
        assert_eq!(ra.plans.len(), rb.plans.len(), "{}: plans", path.display());
        assert!(!ra.plans.is_empty());
        for ((ka, pa), (kb, pb)) in ra.plans.iter().zip(&rb.plans) {
            assert_eq!(ka, kb);
            assert_eq!(
                pa.trajectory,
                pb.trajectory,
                "{}: the plan at history index {ka} differs",
                path.display()
            );
        }
        assert_eq!(a.report.score, b.report.score, "{}: CLS-NR", path.display());
        steps += rb.plans.len();
    }
    let st = stats.lock().expect("stats").clone();
    assert_eq!(st.sessions, 5, "one pipeline per real scenario");
    assert_eq!(st.failed_sessions, 0);
    assert_eq!(
        st.steps as usize, steps,
        "every step answered by the pipeline"
    );
}
