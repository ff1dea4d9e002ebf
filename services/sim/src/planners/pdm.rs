//! A PDM-Closed-style planner (Dauner et al., "Parting with Misconceptions about Learning-based
//! Vehicle Motion Planning"): IDM proposals along the route's centreline shifted laterally,
//! each forward-simulated with the same LQR tracker and bicycle model as the ego, scored with
//! nuPlan-like rules against constant-velocity forecasts, the best one driven.

use super::{HORIZON_STEPS, RouteCursor, nearer_leader, red_light_leader, target_speed_mps};
use crate::idm::{Forecast, IdmParams, idm_trajectory, leader_on_path_predictive};
use crate::metrics::{CollisionType, MetricConfig, classify_collision};
use crate::planner::{Plan, PlanError, Planner, PlannerInput};
use crate::world::{TrackedObject, World};
use kinematics::score::{
    ComfortRules, Contact, Pending, Progress, RolloutScore, Rules, Scene, Weights, progress_ratio,
    score_rollout,
};
use kinematics::{Controller, LqrTracker, OrientedBox, Trajectory};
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

/// One proposal's score: its rollout's parts and the total, 0..1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProposalScore {
    pub rollout: RolloutScore,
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

/// The simulator's world as PDM-Closed scores a proposal in it (a [`Scene`] of the shared
/// scorer, [`kinematics::score::score_rollout`]): the objects at their constant-velocity
/// forecasts (at-fault collisions by nuPlan's classification, lateral contacts included, each
/// track once; the time-to-collision projection every 0.4 s), the map's drivable area every
/// 0.5 s, progress along the route from station `s0_m`; no lane terms.
#[derive(Debug)]
pub struct ForecastScene<'a> {
    world: &'a World,
    forecast: &'a Forecast,
    params: &'a VehicleParams,
    ttc_horizon_s: f64,
    s0_m: f64,
    metric: MetricConfig,
    /// Objects whose swept area meets the rollout's (with the TTC reach): the broad phase.
    active: Vec<usize>,
    /// Tracks already collided with: each counts once.
    collided: Vec<usize>,
}

impl<'a> ForecastScene<'a> {
    /// Step k of `forecast` is the rollout's state k - 1 (its step 0 the current state).
    pub fn new(
        world: &'a World,
        forecast: &'a Forecast,
        params: &'a VehicleParams,
        config: &PdmConfig,
        s0_m: f64,
    ) -> Self {
        Self {
            world,
            forecast,
            params,
            ttc_horizon_s: config.ttc_horizon_s,
            s0_m,
            metric: MetricConfig::default(),
            active: Vec::new(),
            collided: Vec::new(),
        }
    }

    /// PDM-Closed's rules: the forecast's step, acceleration and yaw-rate comfort only,
    /// progress along the route measured by the scene.
    pub fn rules(&self) -> Rules {
        Rules {
            comfort: ComfortRules::ACCEL_AND_YAW_RATE,
            progress: Progress::Scene,
            ..Rules::along_route(self.forecast.dt_s)
        }
    }
}

impl Scene for ForecastScene<'_> {
    fn prepare(&mut self, start: &EgoState, states: &[EgoState]) {
        // Broad phase: only objects whose swept area meets the rollout's (with the TTC reach).
        let mut bb = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for e in std::iter::once(start).chain(states) {
            let b = e.footprint(self.params);
            let r = b.radius_m() + e.speed_mps.abs() * self.ttc_horizon_s;
            bb[0] = bb[0].min(b.center.x_m - r);
            bb[1] = bb[1].min(b.center.y_m - r);
            bb[2] = bb[2].max(b.center.x_m + r);
            bb[3] = bb[3].max(b.center.y_m + r);
        }
        let swept = &self.forecast.swept_aabb;
        self.active.clear();
        self.active
            .extend((0..self.forecast.objects.len()).filter(|&i| {
                let o = &swept[i];
                o[0] <= bb[2] && o[2] >= bb[0] && o[1] <= bb[3] && o[3] >= bb[1]
            }));
        self.collided.clear();
    }

    fn contacts(
        &mut self,
        t: usize,
        ego: &EgoState,
        ego_box: &OrientedBox,
        pending: Pending,
    ) -> Contact {
        let k = t + 1;
        let objects = &self.forecast.objects;
        let mut contact = Contact::NONE;
        let boxes = self.forecast.at(k);
        for &i in &self.active {
            let (o, b) = (&objects[i], &boxes[i]);
            if self.collided.contains(&o.track) || !ego_box.intersects(b) {
                continue;
            }
            self.collided.push(o.track);
            let mut moved = *o;
            moved.state.x_m = b.center.x_m;
            moved.state.y_m = b.center.y_m;
            let ctype = classify_collision(
                ego,
                self.params,
                &moved,
                self.metric.stopped_speed_threshold_mps,
            );
            // Lateral contacts count too: the forecast cannot tell who drifted.
            if !matches!(ctype, CollisionType::StoppedEgo | CollisionType::ActiveRear) {
                contact.collision_factor *= match o.kind {
                    AgentType::Static | AgentType::Other => 0.5,
                    _ => 0.0,
                };
            }
        }
        // TTC: the ego carried on at its current velocity for up to `ttc_horizon_s`.
        // Every 0.4 s: enough to catch a closing object within the projection horizon.
        let dt_s = self.forecast.dt_s;
        if pending.ttc
            && k.is_multiple_of(4)
            && ego.speed_mps > self.metric.ttc_stopped_speed_threshold_mps
        {
            let h = ego.pose.heading_rad;
            for ahead in [3usize, 6, 9]
                .into_iter()
                .filter(|a| *a as f64 * dt_s <= self.ttc_horizon_s + 1e-9)
            {
                let tau = ahead as f64 * dt_s;
                let mut e: OrientedBox = *ego_box;
                e.center.x_m += h.cos() * ego.speed_mps * tau;
                e.center.y_m += h.sin() * ego.speed_mps * tau;
                let future = self.forecast.at(k + ahead);
                if self.active.iter().any(|&i| {
                    !self.collided.contains(&objects[i].track) && e.intersects(&future[i])
                }) {
                    contact.ttc_violated = true;
                    break;
                }
            }
        }
        contact
    }

    fn off_road(&mut self, _start: &EgoState, states: &[EgoState]) -> bool {
        // Drivable area every half second.
        let margin = self.metric.drivable_area_max_violation_m;
        states.iter().enumerate().any(|(t, s)| {
            (t + 1).is_multiple_of(5)
                && s.footprint(self.params)
                    .corners()
                    .iter()
                    .any(|c| self.world.map.outside_drivable_by_more_than(*c, margin))
        })
    }

    fn progress_m(&mut self, start: &EgoState, states: &[EgoState]) -> f64 {
        // Every 10th state is enough for the along-route distance.
        let rear_axles: Vec<[f64; 2]> = std::iter::once(start)
            .chain(states)
            .step_by(10)
            .chain(states.last())
            .map(|s| [s.pose.x_m, s.pose.y_m])
            .collect();
        crate::metrics::route_progress_from(self.world, &rear_axles, self.s0_m)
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
        let mut scene = ForecastScene::new(world, &forecast, params, &self.config, pr.s_m);
        let rules = scene.rules();
        let mut proposals: Vec<Trajectory> = Vec::new();
        let mut scores: Vec<ProposalScore> = Vec::new();
        let red = red_light_leader(
            world,
            input.step,
            front,
            ego.speed_mps,
            self.config.lookahead_m,
        );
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
            // a red light is a standing leader at its stop line, as tuplan_garage's PDM-Closed
            // closes red lane connectors
            let leader = nearer_leader(leader, red);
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
                let rollout = score_rollout(&mut scene, &ego, &rollout, params, &rules);
                proposals.push(traj);
                scores.push(ProposalScore {
                    rollout,
                    total: 0.0,
                });
            }
        }
        if proposals.is_empty() {
            return Err(PlanError::Failed("no proposal could be simulated".into()));
        }
        let max_progress = scores
            .iter()
            .map(|s| s.rollout.progress_m)
            .fold(0.0, f64::max);
        let thr = MetricConfig::default().progress_score_threshold_m;
        let c = &self.config;
        // PDM-Closed's terms: no speed-limit term
        let weights = Weights {
            progress: c.weight_progress,
            ttc: c.weight_ttc,
            speed_limit: 0.0,
            comfort: c.weight_comfort,
        };
        let mut weighted = Vec::with_capacity(scores.len());
        for s in &mut scores {
            let progress = progress_ratio(s.rollout.progress_m, max_progress, thr);
            let w = s.rollout.weighted(&weights, progress);
            s.total = s.rollout.multiplier() * w;
            weighted.push(w);
        }
        // Best total; among equal totals (all zero when every proposal fails a multiplier) the
        // best weighted part, then the first in grid order.
        let key = |i: usize| (scores[i].total, scores[i].rollout.multiplier(), weighted[i]);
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
