//! The dataset builder on the real scenarios: shards and manifest agree, and every stored
//! sample's model inputs are bit-identical to FrameBuilder + Tensorizer run in-process for that
//! frame (the service's path).

use dataset::{DatasetConfig, Split, build_dataset, sample_tensor_specs};
use ipc_types::prelude::*;
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use safetensors::SafeTensors;
use tensorizer::{Tensorizer, TensorizerConfig};

use test_support::real_scenario_dir as real_dir;

fn le_f32(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn real_scenarios_to_shards_bit_identical_to_the_service_path() {
    let out = std::env::temp_dir().join(format!("emoe-dataset-test-{}", std::process::id()));
    let config = DatasetConfig {
        stride_steps: 10,
        shard_samples: 16,
        force_split: Some(Split::Test),
        ..DatasetConfig::default()
    };
    let manifest = build_dataset(&[real_dir()], &out, &config, |_, _| {}).expect("dataset builds");
    assert_eq!(manifest.contract_hash, contract_hash_hex());
    assert_eq!(manifest.scenarios.len(), 5);
    let test = &manifest.splits[&Split::Test];
    assert_eq!(manifest.splits[&Split::Train].samples, 0);
    // steps 19, 29, ... with t + 80 < num_steps: 6 per 156-step log, 2 for the 110-step one
    let per_scenario: Vec<usize> = manifest.scenarios.iter().map(|s| s.samples).collect();
    assert_eq!(per_scenario.iter().sum::<usize>(), test.samples);
    assert_eq!(test.per_scene.values().sum::<usize>(), test.samples);
    assert_eq!(
        test.shards.iter().map(|s| s.samples).sum::<usize>(),
        test.samples
    );
    assert!(test.samples >= 20, "{per_scenario:?}");
    assert_eq!(manifest.dropped.frame_errors, 0);

    // read the shards back and compare each sample with the in-process path
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut want = FeatureTensors::boxed_zeroed();
    let mut tensorizer = Tensorizer::new(TensorizerConfig::default());
    let scenarios: Vec<scenario::Scenario> = manifest
        .scenarios
        .iter()
        .map(|e| scenario::Scenario::load(&e.path).expect("loads"))
        .collect();
    let mut builders: Vec<FrameBuilder<'_>> = scenarios
        .iter()
        .map(|s| FrameBuilder::new(s, FrameBuilderConfig::default()).expect("valid"))
        .collect();
    let mut checked = 0;
    for shard in &test.shards {
        let bytes = std::fs::read(out.join(&shard.file)).expect("shard file");
        let st = SafeTensors::deserialize(&bytes).expect("safetensors");
        for (name, _, shape) in sample_tensor_specs() {
            let t = st.tensor(name).expect("every tensor present");
            assert_eq!(t.shape()[0], shard.samples, "{name}");
            assert_eq!(&t.shape()[1..], &shape[..], "{name}");
        }
        let sc = st.tensor("scenario_index").expect("scenario_index");
        let steps = st.tensor("step").expect("step");
        let agents = st.tensor("agents").expect("agents");
        let map_points = st.tensor("map_points").expect("map_points");
        let map_mask = st.tensor("map_mask").expect("map_mask");
        let ego_future = st.tensor("ego_future").expect("ego_future");
        let ego_future_mask = st.tensor("ego_future_mask").expect("mask");
        for i in 0..shard.samples {
            let si = i32::from_le_bytes(sc.data()[4 * i..4 * i + 4].try_into().expect("4 bytes"));
            let t = i32::from_le_bytes(steps.data()[4 * i..4 * i + 4].try_into().expect("4 bytes"));
            builders[si as usize]
                .build_logged(t as usize, t as u64 + 1, &mut frame)
                .expect("frame");
            tensorizer.tensorize(&frame, &mut want).expect("tensorize");
            let a_len = 4 * N_A * T_H * AGENT_CH;
            let got_agents = le_f32(&agents.data()[a_len * i..a_len * (i + 1)]);
            assert_eq!(
                got_agents.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.agents
                    .as_flattened()
                    .as_flattened()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>(),
                "agents of scenario {si} step {t}"
            );
            let m_len = 4 * N_M * L_P * MAP_POINT_CH;
            let got_map = le_f32(&map_points.data()[m_len * i..m_len * (i + 1)]);
            assert_eq!(
                got_map.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.map_points
                    .as_flattened()
                    .as_flattened()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>(),
            );
            assert_eq!(&map_mask.data()[N_M * i..N_M * (i + 1)], &want.map_mask[..]);
            // the full ego future is required, and its first point lies ahead of the ego
            assert_eq!(
                &ego_future_mask.data()[T_F * i..T_F * (i + 1)],
                &[1u8; T_F][..]
            );
            let f_len = 4 * T_F * TRAJ_CH;
            let fut = le_f32(&ego_future.data()[f_len * i..f_len * (i + 1)]);
            let speed = want.ego_state[0];
            assert!(
                (fut[0] - speed * 0.1).abs() < 0.3,
                "first future x {} vs speed {speed} * 0.1 s",
                fut[0]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, test.samples);

    // a second build, on one thread, gives the same files byte for byte
    let again = out.with_extension("again");
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
        .install(|| build_dataset(&[real_dir()], &again, &config, |_, _| {}))
        .expect("dataset builds");
    for shard in &test.shards {
        let a = std::fs::read(out.join(&shard.file)).expect("first");
        let b = std::fs::read(again.join(&shard.file)).expect("second");
        assert!(a == b, "{} differs between runs", shard.file);
    }
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&again);
}

#[test]
fn split_by_scenario_is_stable_and_covers_the_fractions() {
    let config = DatasetConfig::default();
    let mut counts = [0usize; 3];
    for k in 0..2000 {
        let split = dataset::split_of(&format!("scenario-{k}"), &config);
        assert_eq!(split, dataset::split_of(&format!("scenario-{k}"), &config));
        counts[split as usize] += 1;
    }
    // 80 / 10 / 10 within a few percent
    assert!((1500..1700).contains(&counts[0]), "{counts:?}");
    assert!((140..260).contains(&counts[1]), "{counts:?}");
    assert!((140..260).contains(&counts[2]), "{counts:?}");
}
