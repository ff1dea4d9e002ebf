//! Cost of one `Supervisor::on_candidates` call per post-processor, on a hand-built frame: a
//! straight lane with boundaries, 16 agents driving along it, 24 candidates at 8-12 m/s.
//!
//! `cargo run --release -p safety --example postproc_bench [FRAMES]`

use ipc_types::prelude::*;
use safety::{SafetyConfig, Supervisor};
use std::time::Instant;

fn scene() -> (Box<PlanCandidates>, Box<PerceptionFrame>) {
    let mut f = PerceptionFrame::boxed_zeroed();
    f.header.contract_hash = contract_hash();
    f.header.frame_id = 1;
    f.ego.history_valid[T_H - 1] = 1;
    f.ego.history[T_H - 1] = MapState {
        x: 0.0,
        y: 0.0,
        heading: 0.0,
        vx: 10.0,
        vy: 0.0,
    };
    f.lane_count = 1;
    let lane = &mut f.lanes[0];
    for (line, y) in [
        (&mut lane.centerline, 0.0f32),
        (&mut lane.left_boundary, 1.75),
        (&mut lane.right_boundary, -1.75),
    ] {
        line.count = LANE_POINTS as u32;
        for (i, p) in line.points.iter_mut().enumerate() {
            *p = [-20.0 + 5.0 * i as f32, y];
        }
    }
    lane.has_speed_limit = 1;
    lane.speed_limit_mps = 15.0;
    f.agent_count = 16;
    for (i, a) in f.agents[..16].iter_mut().enumerate() {
        a.track_id = i as u64 + 1;
        a.history_valid = [1; T_H];
        a.history[T_H - 1] = MapState {
            x: 30.0 + 12.0 * i as f64,
            y: if i % 2 == 0 { 0.0 } else { 3.5 },
            heading: 0.0,
            vx: 9.0,
            vy: 0.0,
        };
        a.length_m = 4.5;
        a.width_m = 2.0;
    }
    let mut c = PlanCandidates::boxed_zeroed();
    c.header = f.header;
    c.candidate_count = K_A as u32;
    for k in 0..K_A {
        let v = 8.0 + 4.0 * k as f32 / K_A as f32;
        for (t, p) in c.trajectories[k].iter_mut().enumerate() {
            *p = [v * 0.1 * (t + 1) as f32, 0.0, 0.0, v];
        }
        c.probabilities[k] = 1.0 / K_A as f32;
    }
    c.scene_probabilities = [1.0 / N_SCENE as f32; N_SCENE];
    (c, f)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::args().nth(1).map_or(Ok(500), |s| s.parse())?;
    let (mut c, mut f) = scene();
    for name in safety::POST_PROCESSORS {
        let config = SafetyConfig {
            post_processor: name.into(),
            ..Default::default()
        };
        let mut s = Supervisor::new(config)?;
        let mut out = SafeTrajectory::boxed_zeroed();
        let mut us = Vec::with_capacity(frames);
        let mut last = None;
        for i in 0..frames {
            // a new frame id each call, as a running stage sees them
            c.header.frame_id = i as u64 + 1;
            f.header.frame_id = i as u64 + 1;
            let t = Instant::now();
            let o = s.on_candidates(&c, Some(&f), 0, &mut out);
            us.push(t.elapsed().as_micros() as u64);
            last = Some(o);
        }
        us.sort_unstable();
        // nearest rank, the project's one percentile (`ipc_types::latency`)
        let p = |q: f64| ipc_types::latency::nearest_rank(&us, q).unwrap_or(0);
        println!(
            "{name:>8}: p50 {} us  p99 {} us  max {} us  ({frames} frames; last outcome {:?})",
            p(0.5),
            p(0.99),
            us[us.len() - 1],
            last
        );
    }
    Ok(())
}
