//! The "basic" post-processor, the default: the most probable candidate that passes every
//! check a vehicle needs before it drives a plan (see [`BasicPostProcessor`]).

use crate::checks::{
    AgentFutures, CheckConfig, DrivableArea, EgoShape, Obstacles, constant_motion,
};
use crate::limits::{KinematicLimits, check_candidate};
use crate::stop::{StartState, StopProfile, comfortable_stop};
use crate::transform::ego_to_map;
use crate::{Choice, NoCandidate, PostProcessor};
use ipc_types::prelude::*;

/// Ranks candidates by learned probability (ties: lower index first) and takes the first that
/// passes, in this order:
///
/// 1. the kinematic limits ([`check_candidate`]; reason `kinematic_limit` or `non_finite`),
/// 2. no at-fault collision within [`CheckConfig::collision_horizon_s`] with the other agents
///    (the model's predicted future where the candidates carry one for the track, else the
///    frame's track at constant velocity) or the static objects, as oriented boxes (parry2d);
///    reason `collision_risk`,
/// 3. every corner of the ego's box on the drivable area, every
///    [`CheckConfig::drivable_interval_s`] within [`CheckConfig::drivable_horizon_s`]: on one of
///    the frame's lanes, or, where the frame has road edges, not beyond one (lane polygons
///    leave drivable gaps); reason `off_road` (not checked when the frame has no lanes).
///
/// The chosen candidate is published transformed into the map frame. When none passes and the
/// ego, moving on at its current speed and yaw rate, would hit an obstacle within
/// [`CheckConfig::emergency_ttc_s`], it writes an emergency brake (status `EMERGENCY_STOP`,
/// reason `collision_risk`) along the most probable kinematically valid candidate's path, as
/// PDM-Closed does; otherwise it returns [`NoCandidate`] and the supervisor falls back (the last
/// safe plan shifted, else a comfortable stop).
///
/// Memory: the obstacles and the lane index are sized in [`BasicPostProcessor::new`]; a frame
/// allocates nothing (`tests/no_alloc.rs`).
#[derive(Debug, Clone)]
pub struct BasicPostProcessor {
    limits: KinematicLimits,
    checks: CheckConfig,
    obstacles: Obstacles,
    lanes: DrivableArea,
    /// The lane the drivable-area test found a point on last (where it looks first).
    lane_hint: usize,
}

impl BasicPostProcessor {
    pub fn new(limits: KinematicLimits, checks: CheckConfig) -> Self {
        BasicPostProcessor {
            limits,
            checks,
            obstacles: Obstacles::with_capacity(CheckConfig::steps(checks.collision_horizon_s)),
            lanes: DrivableArea::new(),
            lane_hint: 0,
        }
    }

    /// Why candidate `points` (map frame) would not be published: the reason bit and the step.
    fn refuse(
        &mut self,
        ego: &EgoShape,
        points: &[[f64; TRAJ_CH]; T_F],
        frame: Option<&PerceptionFrame>,
    ) -> Option<(u32, usize)> {
        let c = &self.checks;
        if let Some(t) =
            self.obstacles
                .first_collision(ego, points, CheckConfig::steps(c.collision_horizon_s))
        {
            return Some((reason::COLLISION_RISK, t));
        }
        let f = frame?;
        let e = &f.ego.history[T_H - 1];
        let t = self.lanes.first_off_road(
            ego,
            [e.x, e.y],
            points,
            CheckConfig::steps(c.drivable_horizon_s),
            CheckConfig::steps(c.drivable_interval_s),
            f,
            &mut self.lane_hint,
        )?;
        Some((reason::OFF_ROAD, t))
    }
}

/// Writes the indices of the candidates into `order`, most probable first, and returns how many
/// there are. Stable (equal probabilities keep index order, so the choice is deterministic), and
/// an insertion sort: 24 entries, and no scratch memory, so no allocation per frame.
pub(crate) fn rank_by_probability(candidates: &PlanCandidates, order: &mut [usize; K_A]) -> usize {
    let n = (candidates.candidate_count as usize).min(K_A);
    let p = &candidates.probabilities;
    for i in 0..n {
        order[i] = i;
        let mut j = i;
        while j > 0 && p[order[j - 1]].total_cmp(&p[order[j]]).is_lt() {
            order.swap(j - 1, j);
            j -= 1;
        }
    }
    n
}

/// The ego's current speed along its heading from a perception frame.
pub(crate) fn ego_speed_mps(frame: &PerceptionFrame) -> f64 {
    let s = &frame.ego.history[T_H - 1];
    s.vx * s.heading.cos() + s.vy * s.heading.sin()
}

impl PostProcessor for BasicPostProcessor {
    fn name(&self) -> &'static str {
        "basic"
    }

    fn process(
        &mut self,
        candidates: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        out: &mut SafeTrajectory,
    ) -> Result<Choice, NoCandidate> {
        let mut order = [0usize; K_A];
        let n = rank_by_probability(candidates, &mut order);
        let order = &order[..n];
        let v0 = frame.map(ego_speed_mps);
        let ego = EgoShape::of(frame);
        let horizon = CheckConfig::steps(self.checks.collision_horizon_s);
        self.obstacles.fill(
            candidates,
            frame,
            horizon,
            AgentFutures::PredictedElseConstantVelocity,
            self.checks.red_light_max_decel_mps2,
        );
        match frame {
            Some(f) => self.lanes.build(f),
            None => self.lanes.clear(),
        }
        let mut reasons = reason::NONE;
        // the most probable candidate a car can drive: the emergency brake follows its path
        let mut drivable: Option<usize> = None;
        let mut points = [[0.0f64; TRAJ_CH]; T_F];
        for &k in order.iter() {
            if let Err(v) = check_candidate(&candidates.trajectories[k], v0, &self.limits) {
                tracing::debug!(candidate = k, "candidate refused: {v}");
                reasons |= v.reason();
                continue;
            }
            drivable.get_or_insert(k);
            for (dst, src) in points.iter_mut().zip(&candidates.trajectories[k]) {
                *dst = ego_to_map(candidates.map_from_ego, *src);
            }
            if let Some((bit, step)) = self.refuse(&ego, &points, frame) {
                tracing::debug!(
                    candidate = k,
                    step,
                    reason = reason::name(bit),
                    "candidate refused"
                );
                reasons |= bit;
                continue;
            }
            out.points = points;
            return Ok(Choice {
                status: plan_status::CANDIDATE,
                candidate_index: k as i32,
                probability: candidates.probabilities[k],
                reasons,
            });
        }
        if n == 0 {
            reasons |= reason::NO_CANDIDATES;
        }
        if let Some(f) = frame
            && self.checks.emergency_ttc_s > 0.0
        {
            constant_motion(f, &mut points);
            let within = CheckConfig::steps(self.checks.emergency_ttc_s);
            if let Some(step) = self.obstacles.first_collision(&ego, &points, within) {
                tracing::debug!(step, "collision imminent: emergency brake");
                if let Some(k) = drivable {
                    for (dst, src) in points.iter_mut().zip(&candidates.trajectories[k]) {
                        *dst = ego_to_map(candidates.map_from_ego, *src);
                    }
                }
                let path = drivable.map(|_| &points[..]);
                let s = &f.ego.history[T_H - 1];
                let start = StartState {
                    x: s.x,
                    y: s.y,
                    heading: s.heading,
                    v_mps: ego_speed_mps(f),
                    a_mps2: f.ego.ax_mps2,
                };
                let hard = StopProfile {
                    decel_mps2: self.checks.emergency_decel_mps2,
                    jerk_mps3: 30.0,
                    max_path_offset_m: 2.0,
                };
                let mut brake = [[0.0f64; TRAJ_CH]; T_F];
                comfortable_stop(&start, path, &hard, &mut brake);
                out.points = brake;
                return Ok(Choice {
                    status: plan_status::EMERGENCY_STOP,
                    candidate_index: -1,
                    probability: 0.0,
                    reasons: reasons | reason::COLLISION_RISK,
                });
            }
        }
        Err(NoCandidate { reasons })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::limits::straight;
    use crate::limits::tests_fixtures::{candidates, frame, left_curve_100m};
    use crate::{SafetyConfig, Supervisor};

    /// A car standing in the lane `x` m ahead, as a tracked agent (speed 0).
    fn stopped_car(f: &mut PerceptionFrame, x: f64) {
        let a = &mut f.agents[f.agent_count as usize];
        f.agent_count += 1;
        a.track_id = 42;
        a.history_valid = [1; T_H];
        a.history = [MapState {
            x,
            y: 0.0,
            heading: 0.0,
            vx: 0.0,
            vy: 0.0,
        }; T_H];
        a.agent_type = agent_type::VEHICLE;
        a.length_m = 4.5;
        a.width_m = 2.0;
    }

    fn run(c: &PlanCandidates, f: Option<&PerceptionFrame>) -> Result<Choice, NoCandidate> {
        let mut p = BasicPostProcessor::new(KinematicLimits::default(), CheckConfig::default());
        let mut out = SafeTrajectory::boxed_zeroed();
        p.process(c, f, &mut out)
    }

    #[test]
    fn a_clean_candidate_passes() {
        let choice = run(&candidates(), Some(&frame())).expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index, choice.reasons),
            (plan_status::CANDIDATE, 0, reason::NONE)
        );
    }

    #[test]
    fn driving_through_a_stopped_vehicle_is_refused_as_a_collision_risk() {
        // 30 m ahead: the cruising candidates reach it after 2.6 s; the braking one stops at
        // 16.7 m and is taken
        let mut f = frame();
        stopped_car(&mut f, 30.0);
        let choice = run(&candidates(), Some(&f)).expect("the braking candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 1)
        );
        assert_eq!(choice.reasons, reason::COLLISION_RISK);
        // the same as a parked static object
        let mut f = frame();
        f.static_count = 1;
        f.statics[0] = FrameStatic {
            track_id: 7,
            x: 30.0,
            y: 0.0,
            heading: 0.0,
            length_m: 4.5,
            width_m: 2.0,
            kind: static_kind::PARKED_VEHICLE,
            _pad: [0; 7],
        };
        let choice = run(&candidates(), Some(&f)).expect("the braking candidate");
        assert_eq!(
            (choice.candidate_index, choice.reasons),
            (1, reason::COLLISION_RISK)
        );
    }

    #[test]
    fn with_every_candidate_colliding_the_supervisor_falls_back() {
        // 25 m ahead and every candidate cruising: each hits it (after 2.0 s), but moving on at
        // 10 m/s is not within the emergency time (1.5 s)
        let mut f = frame();
        stopped_car(&mut f, 25.0);
        let mut c = candidates();
        c.trajectories[1] = straight(10.0, 0.0);
        let r = run(&c, Some(&f));
        assert_eq!(
            r,
            Err(NoCandidate {
                reasons: reason::COLLISION_RISK
            })
        );
        // the supervisor: the last safe plan of the frame before (frame 1, clean), shifted
        let mut s = Supervisor::new(SafetyConfig::default()).expect("basic");
        let mut out = SafeTrajectory::boxed_zeroed();
        let clean = frame();
        let o = s.on_candidates(&candidates(), Some(&clean), 0, &mut out);
        assert_eq!(o.status, plan_status::CANDIDATE);
        f.header.frame_id = 2;
        f.header.scenario_time_us = 100_000;
        f.ego.history[T_H - 1].x = 1.0;
        c.header = f.header;
        let o = s.on_candidates(&c, Some(&f), 0, &mut out);
        assert_eq!(o.status, plan_status::LAST_VALID);
        assert_ne!(o.reasons & reason::COLLISION_RISK, 0);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
        // nothing safe known before: a comfortable stop
        let mut s = Supervisor::new(SafetyConfig::default()).expect("basic");
        let o = s.on_candidates(&c, Some(&f), 0, &mut out);
        assert_eq!(o.status, plan_status::STOP);
        assert_ne!(o.reasons & reason::COLLISION_RISK, 0);
    }

    #[test]
    fn an_imminent_collision_brakes_hard() {
        // 9 m ahead at 10 m/s: the fronts meet after 0.2 s; every candidate collides
        let mut f = frame();
        stopped_car(&mut f, 9.0);
        let mut p = BasicPostProcessor::new(KinematicLimits::default(), CheckConfig::default());
        let mut out = SafeTrajectory::boxed_zeroed();
        let choice = p
            .process(&candidates(), Some(&f), &mut out)
            .expect("an emergency stop");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::EMERGENCY_STOP, -1)
        );
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
        // harder than the comfortable 3 m/s^2: under 10 - 3 m/s after 1 s, stopped at the end
        assert!(out.points[9][3] < 7.0, "{}", out.points[9][3]);
        assert_eq!(out.points[T_F - 1][3], 0.0);
        // the supervisor publishes it flagged as a fallback
        let mut s = Supervisor::new(SafetyConfig::default()).expect("basic");
        let o = s.on_candidates(&candidates(), Some(&f), 0, &mut out);
        assert_eq!(o.status, plan_status::EMERGENCY_STOP);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
        // switched off: the supervisor's comfortable fallback
        let checks = CheckConfig {
            emergency_ttc_s: 0.0,
            ..Default::default()
        };
        let mut p = BasicPostProcessor::new(KinematicLimits::default(), checks);
        assert!(p.process(&candidates(), Some(&f), &mut out).is_err());
    }

    #[test]
    fn leaving_the_road_is_refused_as_off_road() {
        let mut c = candidates();
        // candidate 0: a 100 m radius left curve, out of the 3.5 m lane within 2 s
        c.trajectories[0] = left_curve_100m();
        let choice = run(&c, Some(&frame())).expect("a candidate");
        assert_eq!(choice.candidate_index, 1);
        assert_eq!(choice.reasons, reason::OFF_ROAD);
        // a frame without lanes cannot tell: the curve passes
        let mut f = frame();
        f.lane_count = 0;
        assert_eq!(run(&c, Some(&f)).expect("a candidate").candidate_index, 0);
    }

    #[test]
    fn a_predicted_future_replaces_the_constant_velocity_one() {
        // a car 20 m ahead driving at 10 m/s is no risk at constant velocity; the model predicts
        // it stops where it is: then the cruisers would hit it
        let mut f = frame();
        stopped_car(&mut f, 20.0);
        f.agents[0].history[T_H - 1].vx = 10.0;
        let mut c = candidates();
        c.trajectories[1] = straight(10.0, 0.0);
        assert_eq!(run(&c, Some(&f)).expect("clear").candidate_index, 0);
        c.prediction_mask[0] = 1;
        c.agent_track_ids[0] = 42;
        c.predictions[0] = [[20.0, 0.0, 0.0]; T_F];
        let r = run(&c, Some(&f));
        assert_eq!(
            r,
            Err(NoCandidate {
                reasons: reason::COLLISION_RISK
            })
        );
    }

    #[test]
    fn kinematic_refusals_keep_their_reason() {
        let mut c = candidates();
        for k in 0..K_A {
            c.trajectories[k] = straight(45.0, 0.0);
        }
        let r = run(&c, Some(&frame()));
        assert_eq!(
            r,
            Err(NoCandidate {
                reasons: reason::KINEMATIC_LIMIT
            })
        );
    }
}
