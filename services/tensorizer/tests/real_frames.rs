//! Every frame of every real scenario, through the replay path (FrameBuilder::build_logged)
//! and the tensorizer: each output validates and a second run gives the same bytes.

mod common;

use ipc_types::prelude::*;
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use tensorizer::{Tensorizer, TensorizerConfig};

#[test]
fn every_real_frame_tensorizes_validly_and_deterministically() {
    let paths = test_support::real_scenarios();
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut a = FeatureTensors::boxed_zeroed();
    let mut b = FeatureTensors::boxed_zeroed();
    let mut t1 = Tensorizer::new(TensorizerConfig::default());
    let mut t2 = Tensorizer::new(TensorizerConfig::default());
    let (mut frames, mut with_agents, mut with_crosswalks) = (0, 0, 0);
    for p in &paths {
        let s = scenario::Scenario::load(p).expect("loads");
        let mut builder = FrameBuilder::new(&s, FrameBuilderConfig::default()).expect("valid");
        let mut prev: Option<Header> = None;
        for t in 0..s.num_steps {
            builder
                .build_logged(t, t as u64 + 1, &mut frame)
                .expect("frame");
            let stats = t1.tensorize(&frame, &mut a).expect("tensorize");
            validate_feature_tensors(&a, prev.as_ref())
                .unwrap_or_else(|e| panic!("{} step {t}: {e}", p.display()));
            t2.tensorize(&frame, &mut b).expect("tensorize");
            assert_eq!(
                common::bytes(&a),
                common::bytes(&b),
                "{} step {t}",
                p.display()
            );
            assert!(a.map_count > 0, "{} step {t}: no map", p.display());
            // the ego's own lane is on the route in a recorded drive
            assert!(
                (0..a.map_count as usize).any(|m| a.map_attrs[m][4] == 1.0) || t < 3,
                "{} step {t}: no route polyline",
                p.display()
            );
            with_agents += usize::from(stats.agents_kept > 0);
            with_crosswalks += usize::from(stats.crosswalks_kept > 0);
            frames += 1;
            prev = Some(a.header);
        }
    }
    assert_eq!(frames, 110 + 157 + 156 * 3);
    assert!(
        with_agents * 10 > frames * 9,
        "agents around in most frames"
    );
    assert!(with_crosswalks > 0, "crosswalks reach the tensors");
}
