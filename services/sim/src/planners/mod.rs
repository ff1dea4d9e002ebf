//! The rule-based baselines behind [`crate::Planner`]: log replay, an IDM lane follower and a
//! PDM-Closed-style planner.

mod expert;
mod idm_planner;
mod log_replay;
pub mod pdm;

pub use expert::{ExpertConfig, ExpertPlanner};
pub use idm_planner::IdmPlanner;
pub use log_replay::LogReplay;
pub use pdm::{PdmClosed, PdmConfig};

use crate::planner::Planner;
use crate::world::World;
use kinematics::PolylineProjection;
use kinematics::{EgoState, VehicleParams};

/// Planning horizon of the baselines: the model's T_F.
pub const HORIZON_STEPS: usize = 80;
/// Target speed where the map has no speed limit (25 mph, a common urban limit).
pub const DEFAULT_SPEED_LIMIT_MPS: f64 = 11.2;

/// The baseline names the CLI accepts (`expert` is privileged: it reads the logged futures).
pub const BASELINES: [&str; 4] = ["log_replay", "expert", "idm", "pdm_closed"];

/// A baseline by name.
pub fn baseline(name: &str) -> Option<Box<dyn Planner>> {
    match name {
        "log_replay" => Some(Box::new(LogReplay)),
        "expert" => Some(Box::new(ExpertPlanner::default())),
        "idm" => Some(Box::new(IdmPlanner::default())),
        "pdm_closed" => Some(Box::new(PdmClosed::default())),
        _ => None,
    }
}

/// Keeps a planner's place on the route line between steps, so projections follow the route
/// through folds (U-turns) instead of jumping to the nearest leg.
#[derive(Debug, Clone, Copy, Default)]
pub struct RouteCursor {
    s_m: Option<f64>,
}

impl RouteCursor {
    pub fn reset(&mut self) {
        self.s_m = None;
    }

    /// The ego's rear axle projected on the route line.
    pub fn locate(&mut self, world: &World, ego: &EgoState) -> Option<PolylineProjection> {
        self.locate_on(&world.route_line, ego)
    }

    /// The ego's rear axle projected on `line` near the last place (any line a planner keeps
    /// its place on: the route, the expert's logged path).
    pub fn locate_on(
        &mut self,
        line: &kinematics::Polyline,
        ego: &EgoState,
    ) -> Option<PolylineProjection> {
        let p = [ego.pose.x_m, ego.pose.y_m];
        let pr = match self.s_m {
            None => line.project(p),
            Some(s) => line
                .project_window(p, s - 5.0, s + ego.speed_mps.abs() * 0.2 + 10.0)
                .or_else(|| line.project(p)),
        }?;
        self.s_m = Some(pr.s_m);
        Some(pr)
    }
}

/// The deceleration up to which the baselines stop for a red light (the world's drivers stop
/// where 0.8 x their 3.8 m/s^2 does and go on past it, as the safety stage's default
/// `red_light_max_decel_mps2`).
pub const RED_LIGHT_MAX_DECEL_MPS2: f64 = 3.0;

/// The red light the ego meets next on its route, as a standing leader for the baselines' IDM:
/// `(bumper gap, 0 m/s)` from the ego's front at `front_s_m` on the route line to the entry of
/// the first route lane within `lookahead_m` whose light is red at `step`, where the ego at
/// `speed_mps` can still stop before it at [`RED_LIGHT_MAX_DECEL_MPS2`]. `None` where none is.
pub fn red_light_leader(
    world: &World,
    step: usize,
    front_s_m: f64,
    speed_mps: f64,
    lookahead_m: f64,
) -> Option<(f64, f64)> {
    let sc = &world.scenario;
    if sc.traffic_lights.is_empty() {
        return None;
    }
    let mut best: Option<f64> = None;
    for &i in &world.route_lanes {
        let lane = &sc.lanes[i];
        if sc.light_state(&lane.id, step) != scenario::LightState::Red {
            continue;
        }
        let Some(&entry) = lane.centerline.first() else {
            continue;
        };
        let Some(pr) =
            world
                .route_line
                .project_window(entry, front_s_m - 5.0, front_s_m + lookahead_m)
        else {
            continue;
        };
        let gap = pr.s_m - front_s_m;
        if gap <= 0.0 || speed_mps * speed_mps > 2.0 * RED_LIGHT_MAX_DECEL_MPS2 * gap {
            continue;
        }
        best = Some(best.map_or(gap, |b: f64| b.min(gap)));
    }
    best.map(|gap| (gap, 0.0))
}

/// The nearer of two IDM leaders `(gap, speed)`.
pub fn nearer_leader(a: Option<(f64, f64)>, b: Option<(f64, f64)>) -> Option<(f64, f64)> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
        (x, y) => x.or(y),
    }
}

/// The speed limit where the ego is (or of the route's lanes nearby), else the default.
pub fn target_speed_mps(world: &World, ego: &EgoState, params: &VehicleParams) -> f64 {
    let lanes = world.map.car_lanes_at(ego.center(params));
    world
        .map
        .speed_limit_at(&lanes)
        .or_else(|| {
            lanes
                .iter()
                .find_map(|&l| world.map.lanes[l].speed_limit_mps)
        })
        .unwrap_or(DEFAULT_SPEED_LIMIT_MPS)
}
