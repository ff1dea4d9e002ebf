//! A PDM-Closed-style planner (Dauner et al., "Parting with Misconceptions about Learning-based
//! Vehicle Motion Planning"): IDM proposals along the route's centreline shifted laterally,
//! each forward-simulated with the same LQR tracker and bicycle model as the ego, scored with
//! nuPlan-like rules against constant-velocity forecasts, the best one driven.

use super::{HORIZON_STEPS, RouteCursor, target_speed_mps};
use crate::idm::{Forecast, IdmParams, idm_trajectory, leader_on_path_predictive};
use crate::metrics::{CollisionType, MetricConfig, classify_collision};
use crate::planner::{Plan, PlanError, Planner, PlannerInput};
use crate::world::{TrackedObject, World};
use kinematics::OrientedBox;
use kinematics::{Controller, LqrTracker, Trajectory};
use kinematics::{EgoState, VehicleParams};
use scenario::AgentType;
use serde::{Deserialize, Serialize};

/// Proposal grid, horizons and scoring weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PdmConfig {
    pub lateral_offsets_m: Vec<f64>,
    /// Fractions of the speed limit used as IDM target speeds.
    pub speed_fractions: Vec<f64>,
    pub idm: IdmParams,
    /// Steps each proposal is simulated and scored over (4 s).
    pub simulation_steps: usize,
    pub lookahead_m: f64,
    pub weight_progress: f64,
    pub weight_ttc: f64,
    pub weight_comfort: f64,
    /// Time horizon of the TTC projection.
    pub ttc_horizon_s: f64,
    /// Look-ahead times at which moving objects also count as leaders (see
    /// [`crate::leader_on_path_predictive`]).
    pub predict_s: Vec<f64>,
}

impl Default for PdmConfig {
    fn default() -> Self {
        Self {
            lateral_offsets_m: vec![-1.0, 0.0, 1.0],
            speed_fractions: vec![0.2, 0.4, 0.6, 0.8, 1.0],
            idm: IdmParams {
                accel_max_mps2: 1.5,
                ..IdmParams::default()
            },
            simulation_steps: 40,
            lookahead_m: 60.0,
            weight_progress: 5.0,
            weight_ttc: 5.0,
            weight_comfort: 2.0,
            ttc_horizon_s: 1.0,
            predict_s: vec![0.5, 1.0, 1.5],
        }
    }
}

/// One proposal's score, 0..1, and its parts.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ProposalScore {
    pub multiplier: f64,
    pub progress_m: f64,
    pub ttc: f64,
    pub comfort: f64,
    pub total: f64,
}

#[derive(Debug, Clone, Default)]
pub struct PdmClosed {
    pub config: PdmConfig,
    pub controller: Controller,
    cursor: RouteCursor,
    /// Scores of the last step's proposals, in proposal order (for inspection).
    pub last_scores: Vec<ProposalScore>,
}

impl PdmClosed {
    pub fn new(config: PdmConfig, controller: Controller) -> Self {
        Self {
            config,
            controller,
            cursor: RouteCursor::default(),
            last_scores: Vec::new(),
        }
    }
}

/// Scores a forward-simulated ego (`states[k]` at step k of `forecast`, `states[0]` the
/// current state) against the forecast objects: multiplier from at-fault collisions (nuPlan's
/// classification) and the drivable area, then TTC and comfort; progress is left to the
/// caller, who knows the route (see [`crate::route_progress`]).
pub fn score_rollout(
    world: &World,
    states: &[EgoState],
    forecast: &Forecast,
    params: &VehicleParams,
    config: &PdmConfig,
) -> ProposalScore {
    let dt_s = forecast.dt_s;
    // Broad phase: only objects whose swept area meets the rollout's (with the TTC reach).
    let mut bb = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for e in states {
        let b = e.footprint(params);
        let r = b.radius_m() + e.speed_mps.abs() * config.ttc_horizon_s;
        bb[0] = bb[0].min(b.center.x_m - r);
        bb[1] = bb[1].min(b.center.y_m - r);
        bb[2] = bb[2].max(b.center.x_m + r);
        bb[3] = bb[3].max(b.center.y_m + r);
    }
    let active: Vec<usize> = (0..forecast.objects.len())
        .filter(|&i| {
            let o = &forecast.swept_aabb[i];
            o[0] <= bb[2] && o[2] >= bb[0] && o[1] <= bb[3] && o[3] >= bb[1]
        })
        .collect();
    let objects = &forecast.objects;
    let metric = MetricConfig::default();
    let mut multiplier: f64 = 1.0;
    let mut ttc = 1.0;
    let mut comfort = 1.0;
    let mut collided: Vec<usize> = Vec::new();
    for (k, ego) in states.iter().enumerate().skip(1) {
        let ego_box = ego.footprint(params);
        let boxes = forecast.at(k);
        for &i in &active {
            let (o, b) = (&objects[i], &boxes[i]);
            if collided.contains(&o.track) || !ego_box.intersects(b) {
                continue;
            }
            collided.push(o.track);
            let mut moved = *o;
            moved.state.x_m = b.center.x_m;
            moved.state.y_m = b.center.y_m;
            let ctype = classify_collision(ego, params, &moved, metric.stopped_speed_threshold_mps);
            // Lateral contacts count too: the forecast cannot tell who drifted.
            if !matches!(ctype, CollisionType::StoppedEgo | CollisionType::ActiveRear) {
                multiplier *= match o.kind {
                    AgentType::Static | AgentType::Other => 0.5,
                    _ => 0.0,
                };
            }
        }
        // Drivable area every half second.
        if k % 5 == 0 {
            let margin = metric.drivable_area_max_violation_m;
            if ego_box
                .corners()
                .iter()
                .any(|c| world.map.outside_drivable_by_more_than(*c, margin))
            {
                multiplier = 0.0;
            }
        }
        // TTC: the ego carried on at its current velocity for up to `ttc_horizon_s`.
        // Every 0.4 s: enough to catch a closing object within the projection horizon.
        if ttc > 0.0 && k % 4 == 0 && ego.speed_mps > metric.ttc_stopped_speed_threshold_mps {
            let h = ego.pose.heading_rad;
            for ahead in [3usize, 6, 9]
                .into_iter()
                .filter(|a| *a as f64 * dt_s <= config.ttc_horizon_s + 1e-9)
            {
                let tau = ahead as f64 * dt_s;
                let mut e: OrientedBox = ego_box;
                e.center.x_m += h.cos() * ego.speed_mps * tau;
                e.center.y_m += h.sin() * ego.speed_mps * tau;
                let future = forecast.at(k + ahead);
                if active
                    .iter()
                    .any(|&i| !collided.contains(&objects[i].track) && e.intersects(&future[i]))
                {
                    ttc = 0.0;
                    break;
                }
            }
        }
        let lat = ego.speed_mps * ego.yaw_rate_radps;
        if ego.accel_mps2 < metric.min_lon_accel_mps2
            || ego.accel_mps2 > metric.max_lon_accel_mps2
            || lat.abs() > metric.max_abs_lat_accel_mps2
            || ego.yaw_rate_radps.abs() > metric.max_abs_yaw_rate_radps
        {
            comfort = 0.0;
        }
    }
    ProposalScore {
        multiplier,
        progress_m: 0.0,
        ttc,
        comfort,
        total: 0.0,
    }
}

impl Planner for PdmClosed {
    fn name(&self) -> &str {
        "pdm_closed"
    }

    fn reset(&mut self, _world: &World) {
        self.cursor.reset();
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        let world = input.world;
        let params = input.params;
        let ego = *input.ego();
        let dt = world.dt_s;
        let pr = self.cursor.locate(world, &ego).ok_or(PlanError::NoRoute)?;
        let limit = target_speed_mps(world, &ego, params);
        let front = pr.s_m + params.front_length_m;
        let half_width = 0.5 * params.width_m + 0.2;
        // Only objects that can matter within the horizon.
        let reach = ego.speed_mps.abs() * 4.0 + 20.0;
        let objects: Vec<TrackedObject> = input
            .objects()
            .iter()
            .filter(|o| {
                let (dx, dy) = (o.state.x_m - ego.pose.x_m, o.state.y_m - ego.pose.y_m);
                let d = (dx * dx + dy * dy).sqrt();
                d < reach + o.state.speed_mps() * 4.0
            })
            .copied()
            .collect();
        let controller = Controller::new(LqrTracker::new(self.controller.tracker.config, *params));
        let forecast =
            Forecast::constant_velocity(objects.clone(), self.config.simulation_steps + 10, dt);
        let mut proposals: Vec<Trajectory> = Vec::new();
        let mut scores: Vec<ProposalScore> = Vec::new();
        for &offset in &self.config.lateral_offsets_m {
            let leader = leader_on_path_predictive(
                &world.route_line,
                front,
                offset,
                self.config.lookahead_m,
                half_width,
                &objects,
                None,
                &self.config.predict_s,
            );
            for &fraction in &self.config.speed_fractions {
                let traj = idm_trajectory(
                    &world.route_line,
                    pr.s_m,
                    offset,
                    ego.speed_mps,
                    fraction * limit,
                    leader,
                    &self.config.idm,
                    HORIZON_STEPS,
                    dt,
                );
                let Ok(rollout) =
                    controller.simulate(&ego, &traj, self.config.simulation_steps, dt)
                else {
                    continue;
                };
                let mut states = Vec::with_capacity(rollout.len() + 1);
                states.push(ego);
                states.extend(rollout);
                let mut score = score_rollout(world, &states, &forecast, params, &self.config);
                // Every 10th state is enough for the along-route distance.
                let rear_axles: Vec<[f64; 2]> = states
                    .iter()
                    .step_by(10)
                    .chain(states.last())
                    .map(|s| [s.pose.x_m, s.pose.y_m])
                    .collect();
                score.progress_m = crate::metrics::route_progress_from(world, &rear_axles, pr.s_m);
                proposals.push(traj);
                scores.push(score);
            }
        }
        if proposals.is_empty() {
            return Err(PlanError::Failed("no proposal could be simulated".into()));
        }
        let max_progress = scores.iter().map(|s| s.progress_m).fold(0.0, f64::max);
        let thr = MetricConfig::default().progress_score_threshold_m;
        let c = &self.config;
        let weights = c.weight_progress + c.weight_ttc + c.weight_comfort;
        let mut weighted = Vec::with_capacity(scores.len());
        for s in &mut scores {
            let progress = if max_progress > thr {
                (s.progress_m / max_progress).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let w = (c.weight_progress * progress
                + c.weight_ttc * s.ttc
                + c.weight_comfort * s.comfort)
                / weights;
            s.total = s.multiplier * w;
            weighted.push(w);
        }
        // Best total; among equal totals (all zero when every proposal fails a multiplier) the
        // best weighted part, then the first in grid order.
        let key = |i: usize| (scores[i].total, scores[i].multiplier, weighted[i]);
        let best = (1..scores.len()).fold(0usize, |b, i| {
            let (ti, mi, wi) = key(i);
            let (tb, mb, wb) = key(b);
            let better = ti > tb + 1e-12
                || ((ti - tb).abs() <= 1e-12
                    && (mi > mb + 1e-12 || ((mi - mb).abs() <= 1e-12 && wi > wb + 1e-12)));
            if better { i } else { b }
        });
        self.last_scores = scores;
        let trajectory = proposals[best].clone();
        Ok(Plan {
            trajectory,
            candidates: proposals,
            reference: Vec::new(),
        })
    }
}
