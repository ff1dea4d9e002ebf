//! Real frames and plausible candidates for the safety stage's tests and benchmarks, without a
//! model: the PerceptionFrame is the perception adapter's (`FrameBuilder::build_logged`) on a
//! real Argoverse 2 scenario; the candidates are the logged ego future in the ego frame (box
//! centre, as the contract), time-warped (0.8 to 1.1 x the logged pace) and shifted sideways
//! (up to 1 m) into 24 modes, and the predictions are the logged futures of the frame's agents.
//! What the stage sees is then shaped like a trained model's answer on a real scene.

#![allow(dead_code)] // each test binary or example uses a part

use ipc_types::prelude::*;
use perception_adapter::{FrameBuilder, FrameBuilderConfig, agent_index_of};
use scenario::{Agent, Scenario};
use std::path::Path;

pub use test_support::real_scenarios;

pub fn load(path: &Path) -> Scenario {
    Scenario::load(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const PACE: [f64; 4] = [1.0, 0.9, 1.1, 0.8];
const SHIFT_M: [f64; 6] = [0.0, 0.3, -0.3, 0.6, -0.6, 1.0];

/// One scenario's frames, built one step at a time into the same boxes.
pub struct RealFrames<'a> {
    builder: FrameBuilder<'a>,
    scenario: &'a Scenario,
    pub frame: Box<PerceptionFrame>,
    pub candidates: Box<PlanCandidates>,
}

impl<'a> RealFrames<'a> {
    pub fn new(scenario: &'a Scenario) -> Self {
        RealFrames {
            builder: FrameBuilder::new(scenario, FrameBuilderConfig::default())
                .expect("the real scenario prepares"),
            scenario,
            frame: PerceptionFrame::boxed_zeroed(),
            candidates: PlanCandidates::boxed_zeroed(),
        }
    }

    /// The steps with a full ego history (the first T_H - 1 are skipped).
    pub fn steps(&self) -> std::ops::Range<usize> {
        T_H - 1..self.scenario.num_steps
    }

    /// Builds the frame and the candidates of step `t` (frame id `t + 1`). False when the
    /// logged ego is missing there.
    pub fn build(&mut self, t: usize) -> bool {
        let id = t as u64 + 1;
        if self.builder.build_logged(t, id, &mut self.frame).is_err() {
            return false;
        }
        fill_candidates(self.scenario, t, &self.frame, &mut self.candidates);
        true
    }
}

/// The agent's (x, y, heading, speed) at fractional step `s`: interpolated between observed
/// steps, carried on at the last observed velocity past the last one; `None` if never observed
/// from `t` on.
fn state_at(a: &Agent, t: usize, s: f64) -> Option<[f64; 4]> {
    let at = |k: usize| {
        a.is_valid(k).then(|| {
            let v = a.vx[k].hypot(a.vy[k]);
            [a.x[k], a.y[k], a.heading[k], v, a.vx[k], a.vy[k]]
        })
    };
    let k0 = s.floor() as usize;
    let f = s - k0 as f64;
    if let (Some(p), Some(q)) = (at(k0), at(k0 + 1)) {
        let dh = scenario::wrap_angle(q[2] - p[2]);
        return Some([
            p[0] + f * (q[0] - p[0]),
            p[1] + f * (q[1] - p[1]),
            p[2] + f * dh,
            p[3] + f * (q[3] - p[3]),
        ]);
    }
    // the last observed step at or before s (from t on), carried on at its velocity
    let last = (t..=k0.min(a.valid.len().saturating_sub(1)))
        .rev()
        .find(|&k| a.is_valid(k))?;
    let p = at(last)?;
    let dt = (s - last as f64) * 0.1;
    Some([p[0] + p[4] * dt, p[1] + p[5] * dt, p[2], p[3]])
}

fn to_ego(map_from_ego: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let [ox, oy, oh] = map_from_ego;
    let (s, c) = oh.sin_cos();
    let (dx, dy) = (p[0] - ox, p[1] - oy);
    [
        c * dx + s * dy,
        -s * dx + c * dy,
        scenario::wrap_angle(p[2] - oh),
    ]
}

fn fill_candidates(scn: &Scenario, t: usize, frame: &PerceptionFrame, c: &mut PlanCandidates) {
    let e = frame.ego.history[T_H - 1];
    let map_from_ego = [e.x, e.y, e.heading];
    c.header = frame.header;
    c.map_from_ego = map_from_ego;
    c.candidate_count = K_A as u32;
    let ego = scn.ego();
    let mut total = 0.0f32;
    for k in 0..K_A {
        let (pace, shift) = (PACE[k % PACE.len()], SHIFT_M[k / PACE.len()]);
        for (i, out) in c.trajectories[k].iter_mut().enumerate() {
            let step = (i + 1) as f64;
            let Some(p) = state_at(ego, t, t as f64 + pace * step) else {
                *out = [0.0; TRAJ_CH];
                continue;
            };
            // sideways by `shift`, eased in over 3 s (smoothstep)
            let u = (step / 30.0).min(1.0);
            let lateral = shift * u * u * (3.0 - 2.0 * u);
            let (s, co) = p[2].sin_cos();
            let q = to_ego(
                map_from_ego,
                [p[0] - s * lateral, p[1] + co * lateral, p[2]],
            );
            *out = [q[0] as f32, q[1] as f32, q[2] as f32, (pace * p[3]) as f32];
        }
        let prior = (-(5.0 * (pace - 1.0).abs() + 2.0 * shift.abs())).exp() as f32;
        c.probabilities[k] = prior;
        total += prior;
    }
    for p in &mut c.probabilities {
        *p /= total;
    }
    c.scene_probabilities = [1.0 / N_SCENE as f32; N_SCENE];
    c.routed_scene = 0;
    c.prediction_mask = [0; N_A];
    c.agent_track_ids = [0; N_A];
    c.predictions = [[[0.0; PRED_CH - 1]; T_F]; N_A];
    let agents = &frame.agents[..(frame.agent_count as usize).min(FRAME_AGENTS)];
    for (slot, a) in agents.iter().take(N_A).enumerate() {
        let Some(agent) = agent_index_of(a.track_id).and_then(|i| scn.agents.get(i)) else {
            continue;
        };
        c.agent_track_ids[slot] = a.track_id;
        c.prediction_mask[slot] = 1;
        let track = &mut c.predictions[slot];
        for i in 0..T_F {
            if let Some(p) = state_at(agent, t, (t + i + 1) as f64) {
                let q = to_ego(map_from_ego, [p[0], p[1], p[2]]);
                track[i] = [q[0] as f32, q[1] as f32, q[2] as f32];
            } else if i > 0 {
                track[i] = track[i - 1];
            }
        }
    }
}
