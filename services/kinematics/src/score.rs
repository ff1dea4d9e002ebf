//! Rollout scoring, nuPlan-style: the one scorer of a forward-simulated ego, shared by the
//! simulator's PDM-Closed (`sim`, on its `World` and constant-velocity forecasts) and the
//! production scoring stage (`safety`, on a `PerceptionFrame`).
//!
//! [`score_rollout`] walks the rollout once. What it asks of the world it is scored in is the
//! [`Scene`] trait: the road users a step meets (at-fault collisions, the time-to-collision
//! projection), the lanes at a step (driving direction, speed limit, progress along the route),
//! the drivable area and, where the scene measures it itself, the progress. What it computes
//! itself, the same for every scene: nuPlan's comfort bounds on every state ([`ComfortRules`]),
//! the driving-direction multiplier over 1 s windows, the speed-limit score, the progress along
//! route lanes, and the aggregate ([`Weights::mean`], [`progress_ratio`],
//! [`RolloutScore::multiplier`]), which is also the aggregate of nuPlan's closed-loop score
//! itself (`sim::evaluate`).
//!
//! ```
//! use kinematics::score::{score_rollout, Contact, Pending, Rules, Scene};
//! use kinematics::{EgoState, OrientedBox, Pose2, VehicleParams};
//! /// An empty plane: nothing to meet, everything drivable.
//! struct Open;
//! impl Scene for Open {
//!     fn contacts(&mut self, _: usize, _: &EgoState, _: &OrientedBox, _: Pending) -> Contact {
//!         Contact::NONE
//!     }
//!     fn off_road(&mut self, _: &EgoState, _: &[EgoState]) -> bool {
//!         false
//!     }
//! }
//! let params = VehicleParams::pacifica();
//! let start = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 5.0);
//! let states: Vec<EgoState> = (1..=40)
//!     .map(|k| EgoState::at(Pose2::new(0.5 * k as f64, 0.0, 0.0), 5.0))
//!     .collect();
//! let r = score_rollout(&mut Open, &start, &states, &params, &Rules::path_length(0.1));
//! assert_eq!(r.multiplier(), 1.0);
//! assert!((r.progress_m - 20.0).abs() < 1e-9);
//! ```

use crate::nuplan;
use crate::{EgoState, OrientedBox, VehicleParams};

/// What the rollout meets at one step, as its scene sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The factor this step's new at-fault collisions put on the rollout's multiplier: 1 for
    /// none, nuPlan's 0 for a vehicle or a vulnerable road user and 0.5 for an object (the
    /// scene decides which collisions are new and at fault).
    pub collision_factor: f64,
    /// Whether the ego pushed ahead at its speed (nuPlan's time-to-collision projection) meets
    /// something from this step.
    pub ttc_violated: bool,
}

impl Contact {
    /// Nothing met.
    pub const NONE: Contact = Contact {
        collision_factor: 1.0,
        ttc_violated: false,
    };
}

/// What is still undecided when a step is checked, so that a scene can skip the tests whose
/// outcome is already known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pending {
    /// No at-fault collision yet.
    pub collision: bool,
    /// The time-to-collision projection has met nothing yet.
    pub ttc: bool,
}

/// The lane a step's box centre is on, as the scene's map has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneAt {
    /// Unit driving direction of the nearest lane there.
    pub direction: [f64; 2],
    /// Its speed limit, m/s, where it has one.
    pub speed_limit_mps: Option<f64>,
}

/// The lanes at a step's box centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LanesAt {
    /// The nearest lane (driving direction, speed limit).
    pub lane: Option<LaneAt>,
    /// The unit direction of the nearest route lane within the scene's reach (progress along
    /// the route, [`Progress::AlongRouteLanes`]).
    pub route_direction: Option<[f64; 2]>,
}

/// The world a rollout is scored in.
pub trait Scene {
    /// Called once per rollout, before its steps (to focus look-ups on the area it covers).
    fn prepare(&mut self, _start: &EgoState, _states: &[EgoState]) {}

    /// The road users met at step `t` of the rollout (`ego` the simulated rear-axle state,
    /// `ego_box` its footprint): new at-fault collisions and the time-to-collision projection.
    fn contacts(
        &mut self,
        t: usize,
        ego: &EgoState,
        ego_box: &OrientedBox,
        pending: Pending,
    ) -> Contact;

    /// The lanes at step `t`'s box centre `center` (none: no driving direction or speed-limit
    /// term, and no progress along route lanes).
    fn lanes_at(&mut self, _t: usize, _center: [f64; 2]) -> LanesAt {
        LanesAt::default()
    }

    /// Whether the rollout leaves the drivable area (by nuPlan's allowance).
    fn off_road(&mut self, start: &EgoState, states: &[EgoState]) -> bool;

    /// The rollout's progress, m, for scenes that measure it themselves
    /// ([`Progress::Scene`]).
    fn progress_m(&mut self, _start: &EgoState, _states: &[EgoState]) -> f64 {
        0.0
    }
}

/// How a rollout's progress is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Each step's displacement of the box centre along the nearest route lane's direction
    /// ([`LanesAt::route_direction`]), nothing where no route lane is near: nuPlan's progress is
    /// along the route, not the path.
    AlongRouteLanes,
    /// The box centre's path length (a scene without route lanes).
    PathLength,
    /// The scene's own measure ([`Scene::progress_m`]).
    Scene,
}

/// Which of nuPlan's comfort bounds (`ego_is_comfortable`) are checked on each state. The
/// longitudinal acceleration, lateral acceleration and yaw rate always are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ComfortRules {
    /// |Yaw acceleration| <= 1.93 rad/s^2.
    pub yaw_accel: bool,
    /// |Longitudinal jerk| <= 4.13 m/s^3, the acceleration's step difference.
    pub lon_jerk: bool,
}

impl ComfortRules {
    /// Every state bound this scorer knows.
    pub const ALL: ComfortRules = ComfortRules {
        yaw_accel: true,
        lon_jerk: true,
    };
    /// Acceleration (longitudinal, lateral) and yaw rate only.
    pub const ACCEL_AND_YAW_RATE: ComfortRules = ComfortRules {
        yaw_accel: false,
        lon_jerk: false,
    };

    /// Whether `s` (reached from a state with acceleration `prev_accel_mps2`, `dt_s` earlier)
    /// keeps the bounds.
    pub fn comfortable(&self, s: &EgoState, prev_accel_mps2: f64, dt_s: f64) -> bool {
        let lat = s.speed_mps * s.yaw_rate_radps;
        let jerk = (s.accel_mps2 - prev_accel_mps2) / dt_s;
        (nuplan::MIN_LON_ACCEL_MPS2..=nuplan::MAX_LON_ACCEL_MPS2).contains(&s.accel_mps2)
            && lat.abs() <= nuplan::MAX_ABS_LAT_ACCEL_MPS2
            && s.yaw_rate_radps.abs() <= nuplan::MAX_ABS_YAW_RATE_RADPS
            && !(self.yaw_accel && s.yaw_accel_radps2.abs() > nuplan::MAX_ABS_YAW_ACCEL_RADPS2)
            && !(self.lon_jerk && jerk.abs() > nuplan::MAX_ABS_LON_JERK_MPS3)
    }
}

/// How a scorer judges rollouts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    /// Step of the rollout, s.
    pub dt_s: f64,
    pub comfort: ComfortRules,
    pub progress: Progress,
    /// The overspeed at which the speed-limit score reaches 0, m/s.
    pub max_overspeed_mps: f64,
}

impl Rules {
    /// Every comfort bound, progress along route lanes, nuPlan's overspeed tolerance.
    pub fn along_route(dt_s: f64) -> Rules {
        Rules {
            dt_s,
            comfort: ComfortRules::ALL,
            progress: Progress::AlongRouteLanes,
            max_overspeed_mps: nuplan::MAX_OVERSPEED_MPS,
        }
    }

    /// [`Rules::along_route`] with the path length as progress.
    pub fn path_length(dt_s: f64) -> Rules {
        Rules {
            progress: Progress::PathLength,
            ..Rules::along_route(dt_s)
        }
    }
}

/// What one rollout scored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutScore {
    /// Step of the first at-fault collision (an index into the rollout's states).
    pub collision_step: Option<usize>,
    /// The product of the collisions' factors ([`Contact::collision_factor`]).
    pub collision_multiplier: f64,
    pub off_road: bool,
    /// Progress, m (see [`Progress`]).
    pub progress_m: f64,
    /// The time-to-collision projection met nothing.
    pub ttc_ok: bool,
    /// nuPlan's speed-limit score, 0..1, from the worst overspeed.
    pub speed_score: f64,
    pub comfortable: bool,
    /// nuPlan's driving-direction multiplier: 1, 0.5 or 0 by the distance driven against the
    /// lane direction within any 1 s ([`direction_multiplier`]).
    pub direction_multiplier: f64,
}

impl RolloutScore {
    /// No at-fault collision and on the drivable area.
    pub fn drivable(&self) -> bool {
        self.collision_step.is_none() && !self.off_road
    }

    /// nuPlan's multipliers: collisions, drivable area, driving direction.
    pub fn multiplier(&self) -> f64 {
        if self.off_road {
            0.0
        } else {
            self.collision_multiplier * self.direction_multiplier
        }
    }

    /// The weighted terms' mean by `weights`, progress as `progress_ratio` of the best.
    pub fn weighted(&self, weights: &Weights, progress_ratio: f64) -> f64 {
        weights.mean(
            progress_ratio,
            f64::from(u8::from(self.ttc_ok)),
            self.speed_score,
            f64::from(u8::from(self.comfortable)),
        )
    }
}

/// The weights of nuPlan's weighted terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub progress: f64,
    pub ttc: f64,
    pub speed_limit: f64,
    pub comfort: f64,
}

impl Weights {
    /// nuPlan's closed-loop score: progress 5, time to collision 5, speed limit 4, comfort 2.
    pub const NUPLAN: Weights = Weights {
        progress: 5.0,
        ttc: 5.0,
        speed_limit: 4.0,
        comfort: 2.0,
    };

    /// The weighted mean of the terms (each 0..1).
    pub fn mean(&self, progress: f64, ttc: f64, speed_limit: f64, comfort: f64) -> f64 {
        let sum = self.progress + self.ttc + self.speed_limit + self.comfort;
        (self.progress * progress
            + self.ttc * ttc
            + self.speed_limit * speed_limit
            + self.comfort * comfort)
            / sum
    }
}

/// Progress as a share of the best among the compared rollouts, 1 for all when the best is
/// within `threshold_m` (nobody can progress: no one is penalised).
pub fn progress_ratio(progress_m: f64, best_m: f64, threshold_m: f64) -> f64 {
    if best_m > threshold_m {
        (progress_m / best_m).clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// nuPlan's driving-direction multiplier (`driving_direction_compliance`) from the most metres
/// driven against the lane's direction within its window: 1 below 2 m, 0.5 below 6 m, else 0.
pub fn direction_multiplier(worst_against_m: f64) -> f64 {
    if worst_against_m < nuplan::DRIVING_DIRECTION_COMPLIANCE_M {
        1.0
    } else if worst_against_m < nuplan::DRIVING_DIRECTION_VIOLATION_M {
        0.5
    } else {
        0.0
    }
}

/// nuPlan's speed-limit score from the worst overspeed, m/s: 1 at none, 0 at `max_overspeed_mps`.
pub fn speed_limit_score(worst_overspeed_mps: f64, max_overspeed_mps: f64) -> f64 {
    (1.0 - worst_overspeed_mps.max(0.0) / max_overspeed_mps).max(0.0)
}

/// The longest driving-direction window this scorer keeps, steps (1 s at 0.1 s is 10).
const MAX_DIRECTION_WINDOW: usize = 64;

/// Scores the rear-axle `states` simulated from `start` (the current state, not among them) in
/// `scene`: footprints, lane look-ups, progress and the driving direction are about the box
/// (centre). Allocates nothing.
pub fn score_rollout<S: Scene + ?Sized>(
    scene: &mut S,
    start: &EgoState,
    states: &[EgoState],
    params: &VehicleParams,
    rules: &Rules,
) -> RolloutScore {
    let mut r = RolloutScore {
        collision_step: None,
        collision_multiplier: 1.0,
        off_road: false,
        progress_m: 0.0,
        ttc_ok: true,
        speed_score: 1.0,
        comfortable: true,
        direction_multiplier: 1.0,
    };
    scene.prepare(start, states);
    let window = ((nuplan::DRIVING_DIRECTION_HORIZON_S / rules.dt_s).round() as usize)
        .clamp(1, MAX_DIRECTION_WINDOW);
    // metres driven against the lane direction per step, the last window of them
    let mut against = [0.0f64; MAX_DIRECTION_WINDOW];
    let mut worst_against: f64 = 0.0;
    let mut worst_overspeed: f64 = 0.0;
    let mut prev_center = start.center(params);
    let mut prev_accel = start.accel_mps2;
    for (t, s) in states.iter().enumerate() {
        let ego = s.footprint(params);
        let center = [ego.center.x_m, ego.center.y_m];
        let pending = Pending {
            collision: r.collision_step.is_none(),
            ttc: r.ttc_ok,
        };
        let contact = scene.contacts(t, s, &ego, pending);
        if contact.collision_factor < 1.0 {
            r.collision_multiplier *= contact.collision_factor;
            r.collision_step.get_or_insert(t);
        }
        if contact.ttc_violated {
            r.ttc_ok = false;
        }
        let lanes = scene.lanes_at(t, center);
        let step = [center[0] - prev_center[0], center[1] - prev_center[1]];
        match rules.progress {
            Progress::AlongRouteLanes => {
                r.progress_m += lanes
                    .route_direction
                    .map_or(0.0, |d| step[0] * d[0] + step[1] * d[1]);
            }
            Progress::PathLength => r.progress_m += step[0].hypot(step[1]),
            Progress::Scene => {}
        }
        against[t % window] = 0.0;
        if let Some(lane) = lanes.lane {
            if let Some(limit) = lane.speed_limit_mps {
                worst_overspeed = worst_overspeed.max(s.speed_mps - limit);
            }
            let dir = lane.direction;
            let along = step[0] * dir[0] + step[1] * dir[1];
            against[t % window] = (-along).max(0.0);
            let from = (t + 1).saturating_sub(window);
            let in_window: f64 = (from..=t).map(|i| against[i % window]).sum();
            worst_against = worst_against.max(in_window);
        }
        if !rules.comfort.comfortable(s, prev_accel, rules.dt_s) {
            r.comfortable = false;
        }
        prev_accel = s.accel_mps2;
        prev_center = center;
    }
    r.off_road = scene.off_road(start, states);
    if rules.progress == Progress::Scene {
        r.progress_m = scene.progress_m(start, states);
    }
    r.speed_score = speed_limit_score(worst_overspeed, rules.max_overspeed_mps);
    r.direction_multiplier = direction_multiplier(worst_against);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Pose2;

    /// A plane with one lane direction everywhere, an optional speed limit, and a collision
    /// factor from a given step on.
    struct Plane {
        direction: [f64; 2],
        limit: Option<f64>,
        hit: Option<(usize, f64)>,
        ttc_from: Option<usize>,
    }

    impl Scene for Plane {
        fn contacts(&mut self, t: usize, _: &EgoState, _: &OrientedBox, p: Pending) -> Contact {
            Contact {
                collision_factor: match self.hit {
                    Some((from, f)) if t >= from && p.collision => f,
                    _ => 1.0,
                },
                ttc_violated: self.ttc_from.is_some_and(|from| t >= from),
            }
        }
        fn lanes_at(&mut self, _: usize, _: [f64; 2]) -> LanesAt {
            LanesAt {
                lane: Some(LaneAt {
                    direction: self.direction,
                    speed_limit_mps: self.limit,
                }),
                route_direction: Some(self.direction),
            }
        }
        fn off_road(&mut self, _: &EgoState, _: &[EgoState]) -> bool {
            false
        }
    }

    fn plane() -> Plane {
        Plane {
            direction: [1.0, 0.0],
            limit: None,
            hit: None,
            ttc_from: None,
        }
    }

    /// Straight along +x at `v` for `n` steps of 0.1 s.
    fn straight(v: f64, n: usize) -> (EgoState, Vec<EgoState>) {
        let start = EgoState::at(Pose2::new(0.0, 0.0, 0.0), v);
        let states = (1..=n)
            .map(|k| EgoState::at(Pose2::new(v * 0.1 * k as f64, 0.0, 0.0), v))
            .collect();
        (start, states)
    }

    fn score(scene: &mut Plane, start: &EgoState, states: &[EgoState]) -> RolloutScore {
        let params = VehicleParams::pacifica();
        score_rollout(scene, start, states, &params, &Rules::along_route(0.1))
    }

    #[test]
    fn progress_is_along_the_route_lanes() {
        let (start, states) = straight(5.0, 40);
        let r = score(&mut plane(), &start, &states);
        assert!((r.progress_m - 20.0).abs() < 1e-9, "{}", r.progress_m);
        let mut across = plane();
        across.direction = [0.0, 1.0];
        let r = score(&mut across, &start, &states);
        assert!(r.progress_m.abs() < 1e-9, "{}", r.progress_m);
    }

    #[test]
    fn driving_against_the_lane_costs_the_direction_multiplier() {
        let (start, states) = straight(5.0, 40);
        let mut against = plane();
        against.direction = [-1.0, 0.0];
        let r = score(&mut against, &start, &states);
        // 5 m in every 1 s window: between nuPlan's 2 m and 6 m
        assert_eq!(r.direction_multiplier, 0.5);
        assert_eq!(r.multiplier(), 0.5);
        let (start, states) = straight(10.0, 40);
        assert_eq!(score(&mut against, &start, &states).multiplier(), 0.0);
    }

    #[test]
    fn the_first_collision_step_and_the_factors_are_kept() {
        let (start, states) = straight(5.0, 40);
        let mut hit = plane();
        hit.hit = Some((12, 0.5));
        let r = score(&mut hit, &start, &states);
        assert_eq!(r.collision_step, Some(12));
        // the scene reports the factor only while no collision is pending
        assert_eq!(r.collision_multiplier, 0.5);
        assert!(!r.drivable());
        assert_eq!(r.multiplier(), 0.5);
        let mut ttc = plane();
        ttc.ttc_from = Some(30);
        let r = score(&mut ttc, &start, &states);
        assert!(!r.ttc_ok && r.drivable());
    }

    #[test]
    fn overspeed_lowers_the_speed_score_to_zero() {
        let (start, states) = straight(10.0, 40);
        let mut limited = plane();
        limited.limit = Some(9.0);
        let r = score(&mut limited, &start, &states);
        let expected = 1.0 - 1.0 / nuplan::MAX_OVERSPEED_MPS;
        assert!(
            (r.speed_score - expected).abs() < 1e-12,
            "{}",
            r.speed_score
        );
        limited.limit = Some(5.0);
        assert_eq!(score(&mut limited, &start, &states).speed_score, 0.0);
    }

    #[test]
    fn a_jerk_step_fails_comfort_only_where_the_rules_check_it() {
        let (start, mut states) = straight(5.0, 40);
        // 0 -> -2 m/s^2 in one step: 20 m/s^3, within the acceleration bounds
        for s in &mut states[10..] {
            s.accel_mps2 = -2.0;
        }
        let params = VehicleParams::pacifica();
        let mut rules = Rules::along_route(0.1);
        let r = score_rollout(&mut plane(), &start, &states, &params, &rules);
        assert!(!r.comfortable);
        rules.comfort = ComfortRules::ACCEL_AND_YAW_RATE;
        let r = score_rollout(&mut plane(), &start, &states, &params, &rules);
        assert!(r.comfortable);
        states[20].accel_mps2 = -4.5;
        let r = score_rollout(&mut plane(), &start, &states, &params, &rules);
        assert!(!r.comfortable);
    }

    #[test]
    fn the_aggregate_is_nuplans() {
        assert_eq!(Weights::NUPLAN.mean(1.0, 1.0, 1.0, 1.0), 1.0);
        assert_eq!(Weights::NUPLAN.mean(0.5, 1.0, 1.0, 0.0), 11.5 / 16.0);
        assert_eq!(progress_ratio(3.0, 4.0, 2.0), 0.75);
        assert_eq!(progress_ratio(-1.0, 4.0, 2.0), 0.0);
        assert_eq!(progress_ratio(0.5, 1.5, 2.0), 1.0);
        assert_eq!(direction_multiplier(1.99), 1.0);
        assert_eq!(direction_multiplier(2.0), 0.5);
        assert_eq!(direction_multiplier(6.0), 0.0);
    }
}
