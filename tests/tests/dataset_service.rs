//! The training data is what the service sees: a real scenario replayed through the four stage
//! processes, and every FeatureTensors message the running tensorizer publishes for a frame
//! that the dataset builder also cut a sample from is bit-identical, tensor by tensor, to that
//! stored sample (every FeatureTensors field the shards hold: the model inputs, the ego-to-map
//! transform and the agents' track ids).

use std::collections::BTreeMap;
use std::time::Duration;

use dataset::{DatasetConfig, Split, build_dataset};
use ipc_link::{Ipc, LoopControl, PlannerConfig, run_event_loop};
use ipc_types::layouts;
use ipc_types::{FeatureTensors, PerceptionFrame, SafeTrajectory, Zeroable, monotonic_ns};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, real_scenarios, replayed_steps,
    require_model_and_ort, unique_prefix,
};
use safetensors::SafeTensors;

fn element_size(ty: &str) -> usize {
    match ty {
        "u8" | "i8" => 1,
        "u16" | "i16" => 2,
        "u32" | "i32" | "f32" => 4,
        "u64" | "i64" | "f64" => 8,
        other => panic!("FeatureTensors field of struct type {other}: not a tensor"),
    }
}

fn as_bytes(t: &FeatureTensors) -> &[u8] {
    // SAFETY: FeatureTensors is repr(C) plain data; reading its bytes is always defined (its
    // padding fields are explicit, zeroed by boxed_zeroed and copied byte for byte).
    unsafe {
        std::slice::from_raw_parts(
            t as *const FeatureTensors as *const u8,
            size_of::<FeatureTensors>(),
        )
    }
}

#[test]
fn published_feature_tensors_equal_the_dataset_samples_bit_for_bit() {
    require_model_and_ort();
    let _ = bin_dir();
    // the longest real log: the most samples
    let (scenario_path, scenario) = real_scenarios()
        .into_iter()
        .map(|p| {
            let s = scenario::Scenario::load(&p).expect("scenario loads");
            (p, s)
        })
        .max_by_key(|(_, s)| s.num_steps)
        .expect("a real scenario");

    // the dataset builder on this one scenario
    let out = std::env::temp_dir().join(format!("emoe-dataset-service-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let config = DatasetConfig {
        stride_steps: 10,
        force_split: Some(Split::Test),
        ..DatasetConfig::default()
    };
    let manifest = build_dataset(
        std::slice::from_ref(&scenario_path),
        &out,
        &config,
        |_, _| {},
    )
    .expect("dataset builds");
    let test = &manifest.splits[&Split::Test];
    assert!(test.samples >= 5, "{} samples", test.samples);

    // the pipeline on the same scenario, with an observer on the FeatureTensors link
    let prefix = unique_prefix("dsvc");
    let tc = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&tc.path).expect("config");
    let steps = replayed_steps(&scenario, planner.adapter.start_step);
    let mut published: BTreeMap<u64, Box<FeatureTensors>> = BTreeMap::new();
    let launcher_process;
    {
        let ipc = Ipc::open(&tc.settings, "observer").expect("observer node");
        let features = ipc
            .subscriber::<FeatureTensors>(&planner.services.feature_tensors)
            .expect("features");
        // `--extra-subscribers 1` makes the adapter wait for an observer on frames and plans
        let frames = ipc
            .subscriber::<PerceptionFrame>(&planner.services.perception_frame)
            .expect("frames");
        let plans = ipc
            .subscriber::<SafeTrajectory>(&planner.services.safe_trajectory)
            .expect("plans");
        let scenario_arg = scenario_path.display().to_string();
        launcher_process = LauncherProcess::start(
            &tc,
            &["--scenario", &scenario_arg, "--extra-subscribers", "1"],
        );
        let give_up_ns = monotonic_ns() + 300_000_000_000;
        run_event_loop(
            &[&features, &frames, &plans],
            || Some(give_up_ns),
            |wake| {
                if wake.deadline_passed {
                    return Ok(LoopControl::Stop);
                }
                frames.drain(|_| Ok(()))?;
                plans.drain(|_| Ok(()))?;
                features.drain(|f| {
                    let mut copy = FeatureTensors::boxed_zeroed();
                    // SAFETY: both point to one valid FeatureTensors; plain data, no overlap.
                    unsafe { std::ptr::copy_nonoverlapping(f, &mut *copy, 1) };
                    published.insert(f.header.frame_id, copy);
                    Ok(())
                })?;
                Ok(if published.len() >= steps.len() {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        )
        .expect("observer loop");
    }
    let (status, output) = launcher_process.wait(Duration::from_secs(120));
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&tc.settings);
    assert_eq!(
        published.len(),
        steps.len(),
        "every frame's FeatureTensors observed once"
    );

    // frame ids count the replayed steps from 1
    let frame_of_step: BTreeMap<usize, u64> = steps
        .iter()
        .enumerate()
        .map(|(i, &s)| (s, i as u64 + 1))
        .collect();
    let layout = layouts()
        .into_iter()
        .find(|l| l.name.ends_with("FeatureTensors"))
        .expect("FeatureTensors in the layout table");
    let mut compared_fields = 0;
    let mut compared_samples = 0;
    for shard in &test.shards {
        let bytes = std::fs::read(out.join(&shard.file)).expect("shard file");
        let st = SafeTensors::deserialize(&bytes).expect("safetensors");
        let step_t = st.tensor("step").expect("step");
        for i in 0..shard.samples {
            let step = i32::from_le_bytes(step_t.data()[4 * i..4 * i + 4].try_into().expect("4"));
            let frame_id = frame_of_step[&(step as usize)];
            let msg = as_bytes(&published[&frame_id]);
            for field in &layout.fields {
                let Ok(tensor) = st.tensor(field.name) else {
                    continue; // header, counts, padding: not stored per sample
                };
                let size = element_size(&field.ty) * field.shape.iter().product::<usize>();
                let stored = &tensor.data()[size * i..size * (i + 1)];
                assert_eq!(
                    &msg[field.offset..field.offset + size],
                    stored,
                    "{}: field {} of frame {frame_id} (step {step}) differs from the dataset sample",
                    scenario_path.display(),
                    field.name
                );
                compared_fields += 1;
            }
            compared_samples += 1;
        }
    }
    assert_eq!(compared_samples, test.samples);
    // ego_state, agents(+mask), statics(+mask), map points(+mask), attrs, map mask, transform, ids
    assert!(
        compared_fields >= 11 * compared_samples,
        "{compared_fields} fields compared"
    );
    let _ = std::fs::remove_dir_all(&out);
}
