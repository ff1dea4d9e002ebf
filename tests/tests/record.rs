//! `launcher run --record FILE.mcap` on a real scenario, four real processes and the recorder:
//! the file reads back with the `mcap` crate, every link has exactly one message per frame, in
//! order, each the contract's raw bytes; every frame has its Foxglove scene, transform and
//! status; the run file and the stages' log lines are attached.

use std::collections::BTreeMap;
use std::time::Duration;

use ipc_link::PlannerConfig;
use ipc_types::{FeatureTensors, PerceptionFrame, PlanCandidates, SafeTrajectory};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, real_scenario, replayed_steps,
    repo_root, require_model_and_ort, unique_prefix,
};

#[test]
fn a_recorded_run_has_every_frame_on_every_link_and_a_scene_per_frame() {
    require_model_and_ort();
    // the recorder beside the stage binaries
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut build = std::process::Command::new(cargo);
    build
        .current_dir(repo_root())
        .args(["build", "-p", "recorder", "--bins"]);
    if bin_dir().file_name().is_some_and(|n| n == "release") {
        build.arg("--release");
    }
    assert!(
        build.status().expect("cargo build -p recorder").success(),
        "building the recorder failed"
    );

    let prefix = unique_prefix("rec");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario_path = real_scenario("0a1e6f0a");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario");
    let frames = replayed_steps(&scenario, planner.adapter.start_step).len() as u64;
    let out = config.dir.join("run.mcap");
    let scenario_arg = scenario_path.display().to_string();
    let out_arg = out.display().to_string();
    let run_file = config.dir.join("run.jsonl");
    let run_arg = run_file.display().to_string();
    let launcher = LauncherProcess::start(
        &config,
        &[
            "--scenario",
            &scenario_arg,
            "--record",
            &out_arg,
            "--run-file",
            &run_arg,
        ],
    );
    let (status, output) = launcher.wait(Duration::from_secs(300));
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);

    let bytes = std::fs::read(&out).unwrap_or_else(|e| panic!("{}: {e}\n{output}", out.display()));
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut ids: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut sizes: BTreeMap<String, usize> = BTreeMap::new();
    let mut scene_entities = 0usize;
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a readable message");
        let topic = m.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        if m.channel.message_encoding == "emoe-raw" {
            // every message starts with its Header: frame_id first
            let id = u64::from_le_bytes(m.data[..8].try_into().expect("8 bytes"));
            ids.entry(topic.clone()).or_default().push(id);
            sizes.insert(topic, m.data.len());
        } else if topic == "/scene" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).expect("scene JSON");
            scene_entities = v["entities"].as_array().map_or(0, Vec::len);
        }
    }
    let names = &planner.services;
    let expected: Vec<u64> = (1..=frames).collect();
    for (topic, size) in [
        (&names.perception_frame, size_of::<PerceptionFrame>()),
        (&names.feature_tensors, size_of::<FeatureTensors>()),
        (&names.plan_candidates, size_of::<PlanCandidates>()),
        (&names.safe_trajectory, size_of::<SafeTrajectory>()),
    ] {
        assert_eq!(
            ids.get(topic),
            Some(&expected),
            "{topic}: one message per frame, in order"
        );
        assert_eq!(
            sizes.get(topic),
            Some(&size),
            "{topic}: the contract's bytes"
        );
    }
    for topic in ["/scene", "/tf", "/emoe/status"] {
        assert_eq!(counts.get(topic), Some(&frames), "{topic}: one per frame");
    }
    assert_eq!(scene_entities, 5, "map, objects, ego, candidates, plan");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("the file has a summary");
    let mut attached: Vec<&str> = summary
        .attachment_indexes
        .iter()
        .map(|a| a.name.as_str())
        .collect();
    attached.sort_unstable();
    assert_eq!(
        attached,
        ["run.jsonl", "stages.log"],
        "the run file and the stages' log"
    );
    let log = std::fs::read_to_string(format!("{out_arg}.stages.log")).expect("stage log");
    for stage in ["perception_adapter", "tensorizer", "inference", "safety"] {
        assert!(
            log.contains(stage),
            "no line of {stage} in the stage log:\n{log}"
        );
    }
    let run = launcher::read_run(&run_file).expect("run file");
    assert_eq!(run.len() as u64, frames, "the run file has every frame too");
}
