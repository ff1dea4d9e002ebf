//! Closed-loop data for imitation (issue 12): the ego's start state perturbed and the scene
//! re-normalised around it (PlanTF's state perturbation), and other vehicles' logged tracks
//! used as extra ego demonstrations (Sonmez et al. 2025). Both go through the same
//! `FrameBuilder` and `Tensorizer::tensorize` the running service uses: a perturbed start is
//! fed to `FrameBuilder::build` exactly as the closed loop feeds the simulated ego.
//!
//! Randomness is a splitmix64 stream seeded by a stable hash of (scenario id, step, demo
//! agent), so a dataset does not depend on thread count or build order.

use ipc_types::{MapState, T_F, TRAJ_CH};
use perception_adapter::EgoDynamics;
use scenario::{AgentType, Scenario};

/// What the builder adds to the logged samples. Every switch is recorded in the manifest
/// (it is part of `DatasetConfig`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Probability that a sample's ego start is perturbed (PlanTF: 0.5; 0 disables).
    pub perturb_probability: f64,
    /// Uniform half-ranges of the perturbation in the ego frame at the sample's step
    /// (PlanTF's: x 1.0 m, y 0.75 m, yaw 0.35 rad, v 1 m/s, a 0.5 m/s^2, steering 0.2 rad,
    /// yaw rate 0.1 rad/s).
    pub perturb_x_m: f64,
    pub perturb_y_m: f64,
    pub perturb_yaw_rad: f64,
    pub perturb_speed_mps: f64,
    pub perturb_accel_mps2: f64,
    pub perturb_steering_rad: f64,
    pub perturb_yaw_rate_radps: f64,
    /// Perturb only when the logged speed is at least this (Diffusion-Planner: 2 m/s): a
    /// standing car moved sideways has no feasible way back onto its own pose.
    pub perturb_min_speed_mps: f64,
    /// Seconds of the target refitted from the perturbed start onto the expert future by a
    /// quintic per axis (position, velocity and acceleration matched at both ends;
    /// Diffusion-Planner refits 2 s). 0 keeps PlanTF's target: the expert's original future
    /// in the perturbed frame.
    pub refit_s: f64,
    /// Clearance kept between the perturbed ego box and every other current box; a
    /// perturbation that would overlap one is not applied (the sample stays logged).
    pub collision_margin_m: f64,
    /// Extra samples per step from other vehicles' tracks used as the ego (0 disables).
    pub agent_demos_per_step: usize,
    /// A demonstrator's box length range (cars and vans; trucks turn differently).
    pub agent_demo_length_m: [f64; 2],
    /// A demonstrator must reach this speed somewhere in its 8 s future (parked and queued
    /// vehicles teach nothing about driving).
    pub agent_demo_min_speed_mps: f64,
    /// Probability that a sample's map gets distractor content ([`Clutter`]): real city maps
    /// put 5x the lanes and 25x the static objects of the generated world around the ego, and
    /// a model trained on the sparse world chose its slowest modes there (0 disables).
    pub clutter_probability: f64,
    /// With clutter: at most this many lanes added, copies of the frame's own lanes moved by
    /// a rigid motion (beside the ego's road, parallel or against it, or anywhere around).
    pub clutter_lanes: usize,
    /// With clutter: at most this many parked vehicles added beside the lanes.
    pub clutter_statics: usize,
    /// With clutter: the share of the parked vehicles that are tracked road users standing
    /// still (vehicle agents at 0 m/s, as real perception logs them: 17.8 standing agents per
    /// frame on the five Argoverse 2 scenarios, 0.2 in the generated world) instead of static
    /// objects.
    pub clutter_parked_as_agents: f64,
    /// With clutter: a parked vehicle's centre and both ends stay this far from the ego's path
    /// and the route lanes (default 2.6 m: at the kerb of the ego's own lane).
    pub clutter_parked_clearance_m: f64,
    /// With clutter: at most this many road users added, copies of the frame's own (history
    /// and all) moved with the lane copies, kept only where their history and 8 s at constant
    /// velocity stay clear of the ego's path and the route (their futures are not targets).
    pub clutter_agents: usize,
    /// With clutter: nothing added comes closer than this to the ego's logged 8-s path or a
    /// route lane's centreline (centre to centre; a lane beside the ego's is ~3.5 m away).
    pub clutter_clearance_m: f64,
    /// With clutter: at most this many synthetic road users scattered anywhere within
    /// `clutter_scatter_radius_m` of the ego (vehicles, pedestrians and cyclists, half of them
    /// standing, on no lane in particular), kept only where their history and 8 s at constant
    /// velocity stay `clutter_clearance_m` clear of the ego's path and the route. The five
    /// Argoverse 2 scenarios carry 28 road users beyond 30 m per frame, the generated world
    /// 2.5, and such a crowd alone pulled the release's choice from 7.2 to 3.4 m/s on
    /// generated frames (session 18, `docs/results/map-density.md`).
    pub clutter_scatter_agents: usize,
    /// With clutter: at most this many synthetic lane segments scattered within
    /// `clutter_scatter_radius_m` (5-40 m long, gently curved, any heading, a third of them in
    /// a junction): the short, many-directioned segments of a real city map. They may cross
    /// the route, as a junction's lanes do; lanes are context, never a target.
    pub clutter_scatter_lanes: usize,
    /// The radius of the scattered road users and lanes around the ego (m).
    pub clutter_scatter_radius_m: f64,
    /// Probability that a sample's lanes lose their speed limits (`has_speed_limit` 0: the
    /// Argoverse 2 maps have none, the generated world always has them; 0 disables).
    pub drop_speed_limit_probability: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            perturb_probability: 0.0,
            perturb_x_m: 1.0,
            perturb_y_m: 0.75,
            perturb_yaw_rad: 0.35,
            perturb_speed_mps: 1.0,
            perturb_accel_mps2: 0.5,
            perturb_steering_rad: 0.2,
            perturb_yaw_rate_radps: 0.1,
            perturb_min_speed_mps: 2.0,
            refit_s: 2.0,
            collision_margin_m: 0.2,
            agent_demos_per_step: 0,
            agent_demo_length_m: [3.5, 6.5],
            agent_demo_min_speed_mps: 2.0,
            clutter_probability: 0.0,
            clutter_lanes: 64,
            clutter_statics: 12,
            clutter_parked_as_agents: 0.0,
            clutter_parked_clearance_m: 2.6,
            clutter_agents: 32,
            clutter_clearance_m: 3.5,
            clutter_scatter_agents: 0,
            clutter_scatter_lanes: 0,
            clutter_scatter_radius_m: 100.0,
            drop_speed_limit_probability: 0.0,
        }
    }
}

impl AugmentConfig {
    /// PlanTF's perturbation (p = 0.5) with a 2 s refit, and up to two demonstrators a step.
    pub fn closed_loop() -> Self {
        Self {
            perturb_probability: 0.5,
            agent_demos_per_step: 2,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        let nonneg = [
            ("perturb_x_m", self.perturb_x_m),
            ("perturb_y_m", self.perturb_y_m),
            ("perturb_yaw_rad", self.perturb_yaw_rad),
            ("perturb_speed_mps", self.perturb_speed_mps),
            ("perturb_accel_mps2", self.perturb_accel_mps2),
            ("perturb_steering_rad", self.perturb_steering_rad),
            ("perturb_yaw_rate_radps", self.perturb_yaw_rate_radps),
            ("perturb_min_speed_mps", self.perturb_min_speed_mps),
            ("refit_s", self.refit_s),
            ("collision_margin_m", self.collision_margin_m),
            ("agent_demo_min_speed_mps", self.agent_demo_min_speed_mps),
            ("clutter_clearance_m", self.clutter_clearance_m),
            ("clutter_scatter_radius_m", self.clutter_scatter_radius_m),
            (
                "clutter_parked_clearance_m",
                self.clutter_parked_clearance_m,
            ),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("augment.{name} = {v}: must be finite and >= 0"));
            }
        }
        for (name, p) in [
            ("perturb_probability", self.perturb_probability),
            ("clutter_probability", self.clutter_probability),
            ("clutter_parked_as_agents", self.clutter_parked_as_agents),
            (
                "drop_speed_limit_probability",
                self.drop_speed_limit_probability,
            ),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("augment.{name} = {p}: must be in [0, 1]"));
            }
        }
        for (name, n, cap) in [
            ("clutter_lanes", self.clutter_lanes, ipc_types::FRAME_LANES),
            (
                "clutter_statics",
                self.clutter_statics,
                ipc_types::FRAME_STATICS,
            ),
            (
                "clutter_agents",
                self.clutter_agents,
                ipc_types::FRAME_AGENTS,
            ),
            (
                "clutter_scatter_agents",
                self.clutter_scatter_agents,
                ipc_types::FRAME_AGENTS,
            ),
            (
                "clutter_scatter_lanes",
                self.clutter_scatter_lanes,
                ipc_types::FRAME_LANES,
            ),
        ] {
            if n > cap {
                return Err(format!("augment.{name} = {n}: at most the frame's {cap}"));
            }
        }
        if self.perturb_yaw_rad > 1.0 {
            return Err(format!(
                "augment.perturb_yaw_rad = {}: more than 1 rad is not a recoverable start",
                self.perturb_yaw_rad
            ));
        }
        let max_refit = T_F as f64 * ipc_types::DT_S - 0.5;
        if self.refit_s > max_refit {
            return Err(format!(
                "augment.refit_s = {}: at most {max_refit} s (the target horizon)",
                self.refit_s
            ));
        }
        let [lo, hi] = self.agent_demo_length_m;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
            return Err(format!(
                "augment.agent_demo_length_m = {lo}..{hi}: not a range"
            ));
        }
        Ok(())
    }
}

/// A stable random stream (splitmix64).
pub(crate) struct Stream(u64);

impl Stream {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-half, half].
    pub(crate) fn symmetric(&mut self, half: f64) -> f64 {
        (2.0 * self.unit() - 1.0) * half
    }
}

/// Distractor map content for one sample, drawn from its stream: what a real city map has
/// around the ego and the generated world lacks (neighbouring and crossing roads, parked
/// cars), kept clear of everything the ego's own drive depends on, so the expert's future
/// stays the right answer. The copies are the frame's own lanes moved by rigid motions: beside
/// the ego's road (parallel or against it, 3.5-15 m aside), or turned anywhere around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clutter {
    seed: u64,
    lanes: usize,
    statics: usize,
    agents: usize,
    scatter_agents: usize,
    scatter_lanes: usize,
    scatter_radius_m: f64,
    clearance_m: f64,
    parked_clearance_m: f64,
    parked_as_agents: f64,
    drop_speed_limits: bool,
}

/// Motions tried per sample (each copies every source lane once, the clear ones kept).
const CLUTTER_MOTIONS: usize = 6;
/// Lane ids (and track ids) of copies start here. A map's hashed text ids
/// (`perception_adapter::lane_id_of`) can fall in this range too; nothing downstream needs lane
/// ids to be unique (the tensorizer orders ties by the frame's index).
const CLUTTER_LANE_ID_BASE: u64 = 1 << 60;

impl Clutter {
    /// Draws one from `stream`, or `None` when this sample gets neither clutter nor dropped
    /// speed limits.
    pub(crate) fn draw(cfg: &AugmentConfig, stream: &mut Stream) -> Option<Self> {
        let clutter = cfg.clutter_probability > 0.0 && stream.unit() < cfg.clutter_probability;
        let drop = cfg.drop_speed_limit_probability > 0.0
            && stream.unit() < cfg.drop_speed_limit_probability;
        if !clutter && !drop {
            return None;
        }
        let (lanes, statics, agents, scatter_agents, scatter_lanes) = if clutter {
            // between a quarter and all of the configured counts
            let share = 0.25 + 0.75 * stream.unit();
            let of = |n: usize| (n as f64 * share).round() as usize;
            let statics = (cfg.clutter_statics as f64 * stream.unit()).round() as usize;
            // the scattered crowd has its own share: a quiet suburb to a busy centre
            let crowd = stream.unit();
            let crowd_of = |n: usize| (n as f64 * crowd).round() as usize;
            (
                of(cfg.clutter_lanes),
                statics,
                of(cfg.clutter_agents),
                crowd_of(cfg.clutter_scatter_agents),
                crowd_of(cfg.clutter_scatter_lanes),
            )
        } else {
            (0, 0, 0, 0, 0)
        };
        Some(Self {
            seed: stream.next_u64(),
            lanes,
            statics,
            agents,
            scatter_agents,
            scatter_lanes,
            scatter_radius_m: cfg.clutter_scatter_radius_m,
            clearance_m: cfg.clutter_clearance_m,
            parked_clearance_m: cfg.clutter_parked_clearance_m,
            parked_as_agents: cfg.clutter_parked_as_agents,
            drop_speed_limits: drop,
        })
    }

    /// Adds the distractors to `frame` (map frame), keeping clear of `protected` (the ego's
    /// logged path; the route lanes' centrelines are added here). Returns (lanes, statics,
    /// agents) added.
    pub fn apply(
        &self,
        frame: &mut ipc_types::PerceptionFrame,
        protected: &[[f64; 2]],
    ) -> (usize, usize, usize) {
        use ipc_types::{FRAME_AGENTS, FRAME_LANES, FRAME_STATICS, FrameStatic, T_H, static_kind};
        let mut rng = Stream::new(self.seed);
        if self.drop_speed_limits {
            let n = (frame.lane_count as usize).min(FRAME_LANES);
            for lane in &mut frame.lanes[..n] {
                lane.has_speed_limit = 0;
                lane.speed_limit_mps = 0.0;
            }
        }
        let source = (frame.lane_count as usize).min(FRAME_LANES);
        if source == 0
            || (self.lanes == 0
                && self.statics == 0
                && self.agents == 0
                && self.scatter_agents == 0
                && self.scatter_lanes == 0)
        {
            return (0, 0, 0);
        }
        let source_agents = (frame.agent_count as usize).min(FRAME_AGENTS);
        // polylines nothing may come near: the ego's path and the route lanes' centrelines
        let mut keep_out: Vec<Vec<[f64; 2]>> = vec![protected.to_vec()];
        for lane in &frame.lanes[..source] {
            if lane.on_route == 1 {
                let c = &lane.centerline;
                let n = (c.count as usize).min(c.points.len());
                keep_out.push(
                    c.points[..n]
                        .iter()
                        .map(|p| [f64::from(p[0]), f64::from(p[1])])
                        .collect(),
                );
            }
        }
        let Some(&[ex, ey]) = protected.first() else {
            return (0, 0, 0);
        };
        // the ego's heading from its path (the motions beside its road are relative to it)
        let heading = protected
            .iter()
            .find(|p| (p[0] - ex).hypot(p[1] - ey) > 2.0)
            .map_or(0.0, |p| (p[1] - ey).atan2(p[0] - ex));
        let clear = |x: f64, y: f64, r: f64| {
            let r2 = r * r;
            keep_out.iter().all(|line| match line.as_slice() {
                [] => true,
                [p] => (p[0] - x).powi(2) + (p[1] - y).powi(2) >= r2,
                _ => line
                    .windows(2)
                    .all(|w| kinematics::point_segment_distance2([x, y], w[0], w[1]).0 >= r2),
            })
        };
        let mut added_lanes = 0;
        let mut added_agents = 0;
        let target = self.lanes.min(FRAME_LANES - source);
        let target_agents = self.agents.min(FRAME_AGENTS - source_agents);
        for m in 0..CLUTTER_MOTIONS {
            if added_lanes >= target && added_agents >= target_agents {
                break;
            }
            // a rigid motion about the ego: beside its road (parallel or against it) or anywhere
            let (turn, shift) = if m % 2 == 0 {
                let side = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
                let aside = side * (3.5 + 11.5 * rng.unit());
                let along = rng.symmetric(20.0);
                let against = rng.unit() < 0.5;
                let (s, c) = heading.sin_cos();
                (
                    if against { std::f64::consts::PI } else { 0.0 },
                    [along * c - aside * s, along * s + aside * c],
                )
            } else {
                let r = 10.0 + 40.0 * rng.unit();
                let a = rng.symmetric(std::f64::consts::PI);
                (
                    rng.symmetric(std::f64::consts::PI),
                    [r * a.cos(), r * a.sin()],
                )
            };
            let (s, c) = turn.sin_cos();
            let turned = |x: f64, y: f64| [c * x - s * y, s * x + c * y];
            let moved = |x: f64, y: f64| -> [f64; 2] {
                let d = turned(x - ex, y - ey);
                [ex + d[0] + shift[0], ey + d[1] + shift[1]]
            };
            for k in 0..source {
                if added_lanes >= target {
                    break;
                }
                let lane = frame.lanes[k];
                let n = (lane.centerline.count as usize).min(lane.centerline.points.len());
                if n < 2
                    || !lane.centerline.points[..n].iter().all(|&p| {
                        let q = moved(f64::from(p[0]), f64::from(p[1]));
                        clear(q[0], q[1], self.clearance_m)
                    })
                {
                    continue;
                }
                let mut copy = lane;
                for poly in [
                    &mut copy.centerline,
                    &mut copy.left_boundary,
                    &mut copy.right_boundary,
                ] {
                    let n = (poly.count as usize).min(poly.points.len());
                    for p in &mut poly.points[..n] {
                        let q = moved(f64::from(p[0]), f64::from(p[1]));
                        *p = [q[0] as f32, q[1] as f32];
                    }
                }
                copy.lane_id = CLUTTER_LANE_ID_BASE + (m * FRAME_LANES + k) as u64;
                copy.on_route = 0;
                copy.route_index = 0;
                frame.lanes[source + added_lanes] = copy;
                added_lanes += 1;
            }
            // the road users moved with the lanes: traffic on the distractor roads
            for k in 0..source_agents {
                if added_agents >= target_agents {
                    break;
                }
                let mut a = frame.agents[k];
                let now = a.history[T_H - 1];
                if a.history_valid[T_H - 1] != 1 {
                    continue;
                }
                let [vx, vy] = turned(now.vx, now.vy);
                let q = moved(now.x, now.y);
                // clear over its history and 8 s ahead at constant velocity, body included
                let r = self.clearance_m + 0.5 * f64::from(a.length_m.max(a.width_m));
                let ahead_clear = (0..=16).all(|i| {
                    let t = 0.5 * f64::from(i);
                    clear(q[0] + vx * t, q[1] + vy * t, r)
                });
                let history_clear = (0..T_H).filter(|&i| a.history_valid[i] == 1).all(|i| {
                    let h = moved(a.history[i].x, a.history[i].y);
                    clear(h[0], h[1], r)
                });
                if !(ahead_clear && history_clear) {
                    continue;
                }
                for (h, &valid) in a.history.iter_mut().zip(&a.history_valid) {
                    if valid != 1 {
                        continue;
                    }
                    let p = moved(h.x, h.y);
                    let v = turned(h.vx, h.vy);
                    *h = ipc_types::MapState {
                        x: p[0],
                        y: p[1],
                        heading: kinematics::wrap_angle(h.heading + turn),
                        vx: v[0],
                        vy: v[1],
                    };
                }
                // no scenario track has this id: its future is not a prediction target
                a.track_id = CLUTTER_LANE_ID_BASE + (m * FRAME_AGENTS + k) as u64;
                frame.agents[source_agents + added_agents] = a;
                added_agents += 1;
            }
        }
        frame.agent_count = (source_agents + added_agents) as u32;
        frame.lane_count = (source + added_lanes) as u32;
        // parked vehicles beside lanes (the frame's own or the copies), along their direction
        let lanes = source + added_lanes;
        let mut added_statics = 0;
        let mut tries = 0;
        while added_statics < self.statics && tries < 8 * self.statics {
            tries += 1;
            let lane = &frame.lanes[(rng.next_u64() % lanes as u64) as usize];
            let n = (lane.centerline.count as usize).min(lane.centerline.points.len());
            if n < 2 {
                continue;
            }
            let i = (rng.next_u64() % (n as u64 - 1)) as usize;
            let (a, b) = (lane.centerline.points[i], lane.centerline.points[i + 1]);
            let (dx, dy) = (f64::from(b[0] - a[0]), f64::from(b[1] - a[1]));
            let len = dx.hypot(dy);
            if len < 1e-3 {
                continue;
            }
            let side = if rng.unit() < 0.5 { 2.7 } else { -2.7 };
            let f = rng.unit();
            let x = f64::from(a[0]) + f * dx - side * dy / len;
            let y = f64::from(a[1]) + f * dy + side * dx / len;
            // the centre and both ends of the car (4.6 m long, along its lane) stay clear
            let (ux, uy) = (2.3 * dx / len, 2.3 * dy / len);
            let r = self.parked_clearance_m;
            if !(clear(x, y, r) && clear(x + ux, y + uy, r) && clear(x - ux, y - uy, r)) {
                continue;
            }
            let heading = dy.atan2(dx);
            let as_agent = self.parked_as_agents > 0.0 && rng.unit() < self.parked_as_agents;
            if as_agent && (frame.agent_count as usize) < FRAME_AGENTS {
                let k = frame.agent_count as usize;
                let mut a = frame.agents[0];
                a.track_id = CLUTTER_LANE_ID_BASE + (FRAME_AGENTS * CLUTTER_MOTIONS + k) as u64;
                let state = ipc_types::MapState {
                    x,
                    y,
                    heading,
                    vx: 0.0,
                    vy: 0.0,
                };
                a.history = [state; T_H];
                a.history_valid = [1; T_H];
                a.agent_type = ipc_types::agent_type::VEHICLE;
                a.size_is_default = 0;
                a.length_m = 4.6;
                a.width_m = 1.9;
                frame.agents[k] = a;
                frame.agent_count += 1;
            } else if !as_agent && (frame.static_count as usize) < FRAME_STATICS {
                let k = frame.static_count as usize;
                frame.statics[k] = FrameStatic {
                    track_id: CLUTTER_LANE_ID_BASE + k as u64,
                    x,
                    y,
                    heading,
                    length_m: 4.6,
                    width_m: 1.9,
                    kind: static_kind::PARKED_VEHICLE,
                    _pad: [0; 7],
                };
                frame.static_count += 1;
            } else {
                continue;
            }
            added_statics += 1;
        }
        let scattered_agents = self.scatter_agents(frame, &mut rng, [ex, ey], &clear);
        let scattered_lanes = self.scatter_lanes(frame, &mut rng, [ex, ey], source);
        (
            added_lanes + scattered_lanes,
            added_statics,
            added_agents + scattered_agents,
        )
    }

    /// Synthetic road users anywhere within the scatter radius (uniform over the annulus'
    /// area beyond [`SCATTER_MIN_RADIUS_M`]), each clear of the protected lines over its
    /// history and 8 s ahead at constant velocity. Returns how many were added.
    fn scatter_agents(
        &self,
        frame: &mut ipc_types::PerceptionFrame,
        rng: &mut Stream,
        [ex, ey]: [f64; 2],
        clear: &impl Fn(f64, f64, f64) -> bool,
    ) -> usize {
        use ipc_types::{FRAME_AGENTS, T_H, agent_type};
        let start = (frame.agent_count as usize).min(FRAME_AGENTS);
        let target = self.scatter_agents.min(FRAME_AGENTS - start);
        let (r0, r1) = (
            SCATTER_MIN_RADIUS_M,
            self.scatter_radius_m.max(SCATTER_MIN_RADIUS_M),
        );
        let mut added = 0;
        let mut tries = 0;
        while added < target && tries < 8 * target {
            tries += 1;
            let r = (r0 * r0 + (r1 * r1 - r0 * r0) * rng.unit()).sqrt();
            let bearing = rng.symmetric(std::f64::consts::PI);
            let (x, y) = (ex + r * bearing.cos(), ey + r * bearing.sin());
            let heading = rng.symmetric(std::f64::consts::PI);
            // the Argoverse 2 mix of the five real scenarios: 66 % vehicles, 28 % pedestrians
            let u = rng.unit();
            let (kind, length, width, top_speed) = if u < 0.66 {
                (
                    agent_type::VEHICLE,
                    4.0 + 1.5 * rng.unit(),
                    1.8 + 0.3 * rng.unit(),
                    12.0,
                )
            } else if u < 0.94 {
                (agent_type::PEDESTRIAN, 0.6, 0.6, 1.8)
            } else {
                (agent_type::CYCLIST, 1.8, 0.6, 6.0)
            };
            let speed = if rng.unit() < 0.5 {
                0.0
            } else {
                top_speed * (0.25 + 0.75 * rng.unit())
            };
            let (s, c) = heading.sin_cos();
            let (vx, vy) = (speed * c, speed * s);
            let reach = self.clearance_m + 0.5 * length.max(width);
            let at = |t: f64| (x + vx * t, y + vy * t);
            // its history and 8 s ahead, every 0.5 s
            let history_s = (T_H - 1) as f64 * ipc_types::DT_S;
            let path_clear = (0..=20).all(|i| {
                let (px, py) = at(-history_s + 0.5 * f64::from(i));
                clear(px, py, reach)
            });
            if !path_clear {
                continue;
            }
            let k = start + added;
            let mut history = [MapState::default(); T_H];
            for (i, h) in history.iter_mut().enumerate() {
                let (px, py) = at(-((T_H - 1 - i) as f64) * ipc_types::DT_S);
                *h = MapState {
                    x: px,
                    y: py,
                    heading,
                    vx,
                    vy,
                };
            }
            frame.agents[k] = ipc_types::FrameAgent {
                track_id: CLUTTER_LANE_ID_BASE + (FRAME_AGENTS * (CLUTTER_MOTIONS + 2) + k) as u64,
                history,
                history_valid: [1; T_H],
                agent_type: kind,
                size_is_default: 0,
                _pad: [0; 2],
                length_m: length as f32,
                width_m: width as f32,
            };
            added += 1;
        }
        frame.agent_count = (start + added) as u32;
        added
    }

    /// Synthetic lane segments within the scatter radius, their attributes (speed limit,
    /// traffic light) those of one of the frame's own `source` lanes. Returns how many.
    fn scatter_lanes(
        &self,
        frame: &mut ipc_types::PerceptionFrame,
        rng: &mut Stream,
        [ex, ey]: [f64; 2],
        source: usize,
    ) -> usize {
        use ipc_types::{FRAME_LANES, LANE_POINTS, lane_kind, tristate};
        let start = (frame.lane_count as usize).min(FRAME_LANES);
        let target = self.scatter_lanes.min(FRAME_LANES - start);
        if source == 0 {
            return 0;
        }
        let r1 = self.scatter_radius_m;
        for i in 0..target {
            let mut lane = frame.lanes[(rng.next_u64() % source as u64) as usize];
            let r = r1 * rng.unit().sqrt();
            let bearing = rng.symmetric(std::f64::consts::PI);
            let (mut x, mut y) = (ex + r * bearing.cos(), ey + r * bearing.sin());
            let mut heading = rng.symmetric(std::f64::consts::PI);
            let length = 5.0 + 35.0 * rng.unit();
            let curvature = rng.symmetric(0.03);
            let u = rng.unit();
            let (kind, half_width) = if u < 0.88 {
                (lane_kind::VEHICLE, 1.6 + 0.4 * rng.unit())
            } else if u < 0.95 {
                (lane_kind::BIKE, 0.9)
            } else {
                (lane_kind::BUS, 1.8)
            };
            let n = ((length / 2.0).ceil() as usize + 1).clamp(2, LANE_POINTS);
            let step = length / (n - 1) as f64;
            for k in 0..n {
                let (s, c) = heading.sin_cos();
                let (nx, ny) = (-s * half_width, c * half_width);
                lane.centerline.points[k] = [x as f32, y as f32];
                lane.left_boundary.points[k] = [(x + nx) as f32, (y + ny) as f32];
                lane.right_boundary.points[k] = [(x - nx) as f32, (y - ny) as f32];
                x += step * c;
                y += step * s;
                heading += curvature * step;
            }
            for poly in [
                &mut lane.centerline,
                &mut lane.left_boundary,
                &mut lane.right_boundary,
            ] {
                poly.count = n as u32;
            }
            lane.kind = kind;
            lane.is_intersection = if rng.unit() < 0.35 {
                tristate::YES
            } else {
                tristate::NO
            };
            lane.on_route = 0;
            lane.route_index = 0;
            lane.lane_id = CLUTTER_LANE_ID_BASE + ((CLUTTER_MOTIONS + 1) * FRAME_LANES + i) as u64;
            frame.lanes[start + i] = lane;
        }
        frame.lane_count = (start + target) as u32;
        target
    }
}

/// Scattered road users start this far from the ego (nearer ones are never clear of its path).
const SCATTER_MIN_RADIUS_M: f64 = 8.0;

/// One drawn perturbation, in the ego frame of the logged current state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Perturbation {
    pub dx_m: f64,
    pub dy_m: f64,
    pub dyaw_rad: f64,
    pub dspeed_mps: f64,
    pub daccel_mps2: f64,
    pub dsteering_rad: f64,
    pub dyaw_rate_radps: f64,
}

impl Perturbation {
    /// Draws one from `stream`, or `None` when this sample is not to be perturbed.
    pub(crate) fn draw(cfg: &AugmentConfig, stream: &mut Stream) -> Option<Self> {
        if cfg.perturb_probability <= 0.0 || stream.unit() >= cfg.perturb_probability {
            return None;
        }
        Some(Self {
            dx_m: stream.symmetric(cfg.perturb_x_m),
            dy_m: stream.symmetric(cfg.perturb_y_m),
            dyaw_rad: stream.symmetric(cfg.perturb_yaw_rad),
            dspeed_mps: stream.symmetric(cfg.perturb_speed_mps),
            daccel_mps2: stream.symmetric(cfg.perturb_accel_mps2),
            dsteering_rad: stream.symmetric(cfg.perturb_steering_rad),
            dyaw_rate_radps: stream.symmetric(cfg.perturb_yaw_rate_radps),
        })
    }

    /// The perturbed ego history: every valid state moved by the same rigid motion that
    /// takes the current pose to the perturbed one (so the history stays a consistent
    /// track), the current velocity set along the new heading with the new speed (clamped
    /// at 0). Returns the states oldest first from the first valid slot.
    pub fn apply_to_history(
        &self,
        history: &[MapState],
        valid: &[u8],
        out: &mut Vec<MapState>,
    ) -> bool {
        out.clear();
        let Some(&now) = history.last() else {
            return false;
        };
        let first = valid.iter().rposition(|&v| v == 0).map_or(0, |i| i + 1);
        if first >= history.len() {
            return false;
        }
        let (s, c) = now.heading.sin_cos();
        let new_x = now.x + c * self.dx_m - s * self.dy_m;
        let new_y = now.y + s * self.dx_m + c * self.dy_m;
        let (rs, rc) = self.dyaw_rad.sin_cos();
        for h in &history[first..] {
            // rotate about the current pose by dyaw, then translate to the new position
            let (px, py) = (h.x - now.x, h.y - now.y);
            let (vx, vy) = (h.vx, h.vy);
            out.push(MapState {
                x: new_x + rc * px - rs * py,
                y: new_y + rs * px + rc * py,
                heading: scenario::wrap_angle(h.heading + self.dyaw_rad),
                vx: rc * vx - rs * vy,
                vy: rs * vx + rc * vy,
            });
        }
        let Some(cur) = out.last_mut() else {
            return false;
        };
        let speed = (now.vx * c + now.vy * s + self.dspeed_mps).max(0.0);
        let (hs, hc) = cur.heading.sin_cos();
        cur.vx = speed * hc;
        cur.vy = speed * hs;
        true
    }

    pub fn apply_to_dynamics(&self, d: EgoDynamics) -> EgoDynamics {
        EgoDynamics {
            ax_mps2: d.ax_mps2 + self.daccel_mps2,
            ay_mps2: d.ay_mps2,
            yaw_rate_radps: d.yaw_rate_radps + self.dyaw_rate_radps,
            steering_rad: d.steering_rad + self.dsteering_rad,
        }
    }
}

/// Whether two boxes (centre, heading, length, width) overlap once each is grown by
/// `margin_m` on every side: `kinematics`'s oriented boxes, whose test is parry2d's.
pub fn boxes_overlap(a: [f64; 5], b: [f64; 5], margin_m: f64) -> bool {
    let grown = |bx: [f64; 5]| {
        kinematics::OrientedBox::new(
            kinematics::Pose2::new(bx[0], bx[1], bx[2]),
            bx[3] + 2.0 * margin_m,
            bx[4] + 2.0 * margin_m,
        )
    };
    grown(a).intersects(&grown(b))
}

/// Replaces the first `refit_steps` of `future` (ego frame of the perturbed start, steps
/// 1..=T_F at `dt_s`) by a quintic per axis from the start (origin, velocity `(v0, 0)`,
/// acceleration `(a0, v0 * yaw_rate0)`) to the target's position, velocity and acceleration at
/// step `refit_steps`; heading and speed follow the curve's velocity. Needs the target valid
/// up to two steps past the join; otherwise leaves it as it is and returns false.
pub fn refit_start(
    future: &mut [[f32; TRAJ_CH]; T_F],
    mask: &[u8; T_F],
    refit_steps: usize,
    dt_s: f64,
    start: [f64; 3],
) -> bool {
    let k = refit_steps;
    if k < 2 || k + 1 >= T_F || mask[..=k + 1].contains(&0) {
        return false;
    }
    // target sample j (0-based) is at time (j + 1) dt; the join is at index k - 1
    let j = k - 1;
    let target = *future;
    let p = |i: usize, ax: usize| f64::from(target[i][ax]);
    let tau = k as f64 * dt_s;
    let [v0, a0, yaw_rate0] = start;
    let mut coeffs = [[0.0; 6]; 2];
    for (ax, c) in coeffs.iter_mut().enumerate() {
        let pe = p(j, ax);
        let ve = (p(j + 1, ax) - p(j - 1, ax)) / (2.0 * dt_s);
        let ae = (p(j + 1, ax) - 2.0 * p(j, ax) + p(j - 1, ax)) / (dt_s * dt_s);
        let (p0, vs, as_) = if ax == 0 {
            (0.0, v0, a0)
        } else {
            (0.0, 0.0, v0 * yaw_rate0)
        };
        *c = quintic(p0, vs, as_, pe, ve, ae, tau);
    }
    for (i, row) in future.iter_mut().enumerate().take(j) {
        let t = (i + 1) as f64 * dt_s;
        let (x, vx) = eval_quintic(&coeffs[0], t);
        let (y, vy) = eval_quintic(&coeffs[1], t);
        let speed = vx.hypot(vy);
        let heading = if speed > 0.3 {
            vy.atan2(vx)
        } else {
            // nearly standing: blend the heading from the start (0) to the join's
            (t / tau) * p(j, 2)
        };
        *row = [x as f32, y as f32, heading as f32, speed as f32];
    }
    true
}

/// Coefficients c0..c5 of the quintic with the given position, velocity and acceleration at
/// t = 0 and t = tau.
fn quintic(p0: f64, v0: f64, a0: f64, p1: f64, v1: f64, a1: f64, tau: f64) -> [f64; 6] {
    let (t, t2) = (tau, tau * tau);
    let (t3, t4, t5) = (t2 * t, t2 * t2, t2 * t2 * t);
    let c0 = p0;
    let c1 = v0;
    let c2 = 0.5 * a0;
    // remaining conditions on c3, c4, c5
    let r0 = p1 - (c0 + c1 * t + c2 * t2);
    let r1 = v1 - (c1 + 2.0 * c2 * t);
    let r2 = a1 - 2.0 * c2;
    let c3 = (20.0 * r0 - 8.0 * r1 * t + r2 * t2) / (2.0 * t3);
    let c4 = (-30.0 * r0 + 14.0 * r1 * t - 2.0 * r2 * t2) / (2.0 * t4);
    let c5 = (12.0 * r0 - 6.0 * r1 * t + r2 * t2) / (2.0 * t5);
    [c0, c1, c2, c3, c4, c5]
}

fn eval_quintic(c: &[f64; 6], t: f64) -> (f64, f64) {
    let p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
    let v = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
    (p, v)
}

/// Agents of `s` that may stand in for the ego at step `t`: vehicles of a car's length,
/// observed over the whole history window and the 8 s future, reaching
/// `agent_demo_min_speed_mps` in that future.
pub fn demo_candidates(s: &Scenario, t: usize, cfg: &AugmentConfig) -> Vec<usize> {
    let first = (t + 1).saturating_sub(ipc_types::T_H);
    s.agents
        .iter()
        .enumerate()
        .filter(|&(i, a)| {
            i != s.ego_index
                && a.agent_type == AgentType::Vehicle
                && (cfg.agent_demo_length_m[0]..=cfg.agent_demo_length_m[1]).contains(&a.length_m)
                && t + T_F < s.num_steps
                && (first..=t + T_F).all(|k| a.is_valid(k))
                && (t..=t + T_F).any(|k| a.vx[k].hypot(a.vy[k]) >= cfg.agent_demo_min_speed_mps)
        })
        .map(|(i, _)| i)
        .collect()
}

/// `s` with agent `agent` as the ego and no route (derived from its logged path, as for
/// recorded data).
pub fn as_ego(s: &Scenario, agent: usize) -> Scenario {
    let mut v = s.clone();
    v.ego_index = agent;
    v.route = None;
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame with a straight route lane along +x through the ego and a crossing lane 30 m
    /// ahead (not on the route).
    fn two_lane_frame() -> Box<ipc_types::PerceptionFrame> {
        use ipc_types::Zeroable;
        let mut f = ipc_types::PerceptionFrame::boxed_zeroed();
        let zero = f.lanes[0];
        let lane = |id: u64, a: [f32; 2], b: [f32; 2], on_route: u8| {
            let mut l = zero;
            l.lane_id = id;
            l.centerline.count = 11;
            for i in 0..11 {
                let t = i as f32 / 10.0;
                l.centerline.points[i] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            }
            l.has_speed_limit = 1;
            l.speed_limit_mps = 13.4;
            l.on_route = on_route;
            l
        };
        f.lanes[0] = lane(1, [-20.0, 0.0], [80.0, 0.0], 1);
        f.lanes[1] = lane(2, [30.0, -40.0], [30.0, 40.0], 0);
        f.lane_count = 2;
        // a car ahead on the route and one on the crossing lane, 2 s of history at 5 m/s
        for (k, (x0, y0, vx, vy)) in [(20.0, 0.0, 5.0, 0.0), (30.0, -30.0, 0.0, 5.0)]
            .into_iter()
            .enumerate()
        {
            let a = &mut f.agents[k];
            a.track_id = k as u64 + 1;
            a.length_m = 4.5;
            a.width_m = 1.9;
            for i in 0..ipc_types::T_H {
                let back = (ipc_types::T_H - 1 - i) as f64 * 0.1;
                a.history[i] = ipc_types::MapState {
                    x: x0 - vx * back,
                    y: y0 - vy * back,
                    heading: vy.atan2(vx),
                    vx,
                    vy,
                };
                a.history_valid[i] = 1;
            }
        }
        f.agent_count = 2;
        f
    }

    #[test]
    fn clutter_adds_lanes_and_parked_cars_clear_of_the_ego_path_and_route() {
        let cfg = AugmentConfig {
            clutter_probability: 1.0,
            drop_speed_limit_probability: 1.0,
            clutter_lanes: 40,
            clutter_statics: 12,
            ..AugmentConfig::default()
        };
        cfg.validate().expect("valid");
        // the ego drives along the route lane: 0..40 m
        let path: Vec<[f64; 2]> = (0..=40).map(|i| [f64::from(i), 0.0]).collect();
        let mut total = (0, 0);
        let mut total_agents = 0;
        for seed in 0..20u64 {
            let mut f = two_lane_frame();
            let c = Clutter::draw(&cfg, &mut Stream::new(seed)).expect("p = 1");
            let (lanes, statics, agents) = c.apply(&mut f, &path);
            total = (total.0 + lanes, total.1 + statics);
            total_agents += agents;
            assert_eq!(f.agent_count as usize, 2 + agents);
            for a in &f.agents[2..f.agent_count as usize] {
                assert!(a.track_id >= CLUTTER_LANE_ID_BASE);
                let now = a.history[ipc_types::T_H - 1];
                // clear of the route line y = 0 over its history and 8 s ahead
                for t in 0..=16 {
                    let (x, y) = (
                        now.x + now.vx * 0.5 * f64::from(t),
                        now.y + now.vy * 0.5 * f64::from(t),
                    );
                    let dx = (x - x.clamp(-20.0, 80.0)).abs();
                    assert!(
                        dx.hypot(y) >= cfg.clutter_clearance_m + 2.25 - 1e-3,
                        "agent at ({x}, {y})"
                    );
                }
                assert!((now.vx.hypot(now.vy) - 5.0).abs() < 1e-9, "moved rigidly");
            }
            assert_eq!(f.lane_count as usize, 2 + lanes);
            assert_eq!(
                f.static_count as usize, statics,
                "parked cars are static objects at share 0"
            );
            // the originals are untouched but for the speed limits, which are gone everywhere
            assert_eq!((f.lanes[0].lane_id, f.lanes[0].on_route), (1, 1));
            assert!(
                f.lanes[..f.lane_count as usize]
                    .iter()
                    .all(|l| l.has_speed_limit == 0)
            );
            for l in &f.lanes[2..f.lane_count as usize] {
                assert_eq!(l.on_route, 0, "a copy is never on the route");
                assert!(l.lane_id >= CLUTTER_LANE_ID_BASE);
                for p in &l.centerline.points[..l.centerline.count as usize] {
                    // the ego path and the route lane both lie on y = 0, x in -20..80
                    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
                    let dx = (x - x.clamp(-20.0, 80.0)).abs();
                    assert!(dx.hypot(y) >= cfg.clutter_clearance_m - 1e-3, "({x}, {y})");
                }
            }
            for s in &f.statics[..f.static_count as usize] {
                let dx = (s.x - s.x.clamp(-20.0, 80.0)).abs();
                assert!(dx.hypot(s.y) >= cfg.clutter_parked_clearance_m - 1e-3);
                assert_eq!(s.kind, ipc_types::static_kind::PARKED_VEHICLE);
            }
        }
        assert!(
            total.0 > 20 && total.1 > 20,
            "clutter added {total:?} over 20 draws"
        );
        assert!(
            total_agents > 5,
            "{total_agents} road users copied over 20 draws"
        );
        // nothing drawn at p = 0
        let off = AugmentConfig::default();
        assert!(Clutter::draw(&off, &mut Stream::new(1)).is_none());
    }

    #[test]
    fn the_scattered_crowd_and_lanes_stay_in_the_radius_and_the_crowd_clear_of_the_path() {
        let cfg = AugmentConfig {
            clutter_probability: 1.0,
            clutter_lanes: 0,
            clutter_statics: 0,
            clutter_agents: 0,
            clutter_scatter_agents: 40,
            clutter_scatter_lanes: 60,
            clutter_scatter_radius_m: 90.0,
            ..AugmentConfig::default()
        };
        cfg.validate().expect("valid");
        let path: Vec<[f64; 2]> = (0..=40).map(|i| [f64::from(i), 0.0]).collect();
        let (mut agents, mut lanes, mut standing, mut pedestrians) = (0, 0, 0, 0);
        for seed in 0..20u64 {
            let mut f = two_lane_frame();
            let c = Clutter::draw(&cfg, &mut Stream::new(seed)).expect("p = 1");
            let (l, st, a) = c.apply(&mut f, &path);
            assert_eq!(st, 0, "no parked cars asked for");
            assert_eq!(
                (f.agent_count as usize, f.lane_count as usize),
                (2 + a, 2 + l)
            );
            agents += a;
            lanes += l;
            for ag in &f.agents[2..f.agent_count as usize] {
                assert!(
                    ag.track_id >= CLUTTER_LANE_ID_BASE,
                    "not a prediction target"
                );
                assert!(ag.history_valid.iter().all(|&v| v == 1));
                let now = ag.history[ipc_types::T_H - 1];
                assert!(now.x.hypot(now.y) <= 90.0 + 1e-9, "inside the radius");
                let speed = now.vx.hypot(now.vy);
                standing += usize::from(speed == 0.0);
                pedestrians += usize::from(ag.agent_type == ipc_types::agent_type::PEDESTRIAN);
                // clear of the ego's path (y = 0, x in 0..40) and the route lane (x in
                // -20..80) over its history and 8 s ahead, body included
                let reach = cfg.clutter_clearance_m + 0.5 * f64::from(ag.length_m.max(ag.width_m));
                for i in 0..=20 {
                    let t = -1.9 + 0.5 * f64::from(i);
                    let (x, y) = (now.x + now.vx * t, now.y + now.vy * t);
                    let dx = (x - x.clamp(-20.0, 80.0)).abs();
                    assert!(
                        dx.hypot(y) >= reach - 1e-6,
                        "road user at ({x}, {y}) at {t} s"
                    );
                }
            }
            for l in &f.lanes[2..f.lane_count as usize] {
                assert_eq!(l.on_route, 0, "a scattered lane is never on the route");
                let n = l.centerline.count as usize;
                assert!(
                    n >= 2
                        && l.left_boundary.count as usize == n
                        && l.right_boundary.count as usize == n
                );
                let p = l.centerline.points[0];
                assert!(f64::from(p[0]).hypot(f64::from(p[1])) <= 90.0 + 1e-3);
                let length: f64 = l.centerline.points[..n]
                    .windows(2)
                    .map(|w| f64::from(w[1][0] - w[0][0]).hypot(f64::from(w[1][1] - w[0][1])))
                    .sum();
                assert!(
                    (5.0 - 1e-3..=40.0 + 1e-3).contains(&length),
                    "length {length}"
                );
            }
        }
        assert!(
            agents > 200 && lanes > 300,
            "{agents} road users, {lanes} lanes over 20 draws"
        );
        // about half standing, about a quarter pedestrians
        assert!(
            standing * 10 > agents * 3 && standing * 10 < agents * 7,
            "{standing} of {agents} standing"
        );
        assert!(
            pedestrians * 10 > agents && pedestrians * 2 < agents,
            "{pedestrians} of {agents} pedestrians"
        );
    }

    #[test]
    fn quintic_meets_its_end_conditions() {
        let c = quintic(0.0, 5.0, 0.3, 12.0, 6.0, -0.2, 2.0);
        let (p0, v0) = eval_quintic(&c, 0.0);
        let (p1, v1) = eval_quintic(&c, 2.0);
        assert!((p0 - 0.0).abs() < 1e-12 && (v0 - 5.0).abs() < 1e-12);
        assert!((p1 - 12.0).abs() < 1e-9 && (v1 - 6.0).abs() < 1e-9);
        // second derivative at the end, by finite difference of the velocity
        let h = 1e-5;
        let a1 = (eval_quintic(&c, 2.0 + h).1 - eval_quintic(&c, 2.0 - h).1) / (2.0 * h);
        assert!((a1 + 0.2).abs() < 1e-4, "{a1}");
    }

    #[test]
    fn perturbation_moves_the_current_pose_in_its_own_frame() {
        let now = MapState {
            x: 10.0,
            y: 5.0,
            heading: std::f64::consts::FRAC_PI_2,
            vx: 0.0,
            vy: 8.0,
        };
        let past = MapState { y: 4.2, ..now };
        let p = Perturbation {
            dx_m: 1.0,
            dy_m: 0.5,
            dyaw_rad: 0.1,
            dspeed_mps: -1.0,
            ..Default::default()
        };
        let mut out = Vec::new();
        assert!(p.apply_to_history(&[past, now], &[1, 1], &mut out));
        let cur = out[1];
        // heading +y: forward 1 m is +y, left 0.5 m is -x
        assert!((cur.x - 9.5).abs() < 1e-12 && (cur.y - 6.0).abs() < 1e-12);
        assert!((cur.heading - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        assert!((cur.vx.hypot(cur.vy) - 7.0).abs() < 1e-12);
        // the past state keeps its distance to the current one
        let d0 = (past.x - now.x).hypot(past.y - now.y);
        let d1 = (out[0].x - cur.x).hypot(out[0].y - cur.y);
        assert!((d0 - d1).abs() < 1e-12);
        // an invalid slot is dropped from the front
        assert!(p.apply_to_history(&[past, now], &[0, 1], &mut out));
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn box_overlap_separates_and_touches() {
        let a = [0.0, 0.0, 0.0, 4.0, 2.0];
        assert!(boxes_overlap(a, [3.9, 0.0, 0.0, 4.0, 2.0], 0.0));
        assert!(!boxes_overlap(a, [4.1, 0.0, 0.0, 4.0, 2.0], 0.0));
        assert!(boxes_overlap(a, [4.1, 0.0, 0.0, 4.0, 2.0], 0.2));
        // rotated 45 deg, corner pointing at a's side
        let r = [0.0, 2.3, std::f64::consts::FRAC_PI_4, 2.0, 2.0];
        assert!(boxes_overlap(a, r, 0.0));
        assert!(!boxes_overlap(
            a,
            [0.0, 2.5, std::f64::consts::FRAC_PI_4, 2.0, 2.0],
            0.0
        ));
    }

    #[test]
    fn refit_starts_at_the_ego_and_joins_the_target() {
        let dt = 0.1;
        let mut fut = [[0.0f32; TRAJ_CH]; T_F];
        // target: 1 m to the left, straight at 8 m/s (a perturbed start 1 m right of the path)
        for (k, row) in fut.iter_mut().enumerate() {
            *row = [8.0 * (k + 1) as f32 * dt as f32, 1.0, 0.0, 8.0];
        }
        let mask = [1u8; T_F];
        let orig = fut;
        assert!(refit_start(&mut fut, &mask, 20, dt, [8.0, 0.0, 0.0]));
        // first step: about v dt ahead, barely sideways
        assert!(
            (fut[0][0] - 0.8).abs() < 0.05 && fut[0][1].abs() < 0.05,
            "{:?}",
            fut[0]
        );
        // join and after: the target
        assert_eq!(fut[19], orig[19]);
        assert_eq!(fut[40], orig[40]);
        // smooth in between: lateral offset monotone
        for k in 1..19 {
            assert!(fut[k][1] >= fut[k - 1][1] - 1e-6);
        }
        // a masked target is left alone
        let mut short = mask;
        short[5] = 0;
        let mut f2 = orig;
        assert!(!refit_start(&mut f2, &short, 20, dt, [8.0, 0.0, 0.0]));
        assert_eq!(f2, orig);
    }
}
