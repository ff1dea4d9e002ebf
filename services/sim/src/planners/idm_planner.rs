//! IDM lane follower: the route's centreline at the IDM speed behind the nearest object on it.

use super::{HORIZON_STEPS, RouteCursor, nearer_leader, red_light_leader, target_speed_mps};
use crate::idm::{IdmParams, idm_trajectory, leader_on_path_predictive};
use crate::planner::{Plan, PlanError, Planner, PlannerInput};
use crate::world::World;

/// How far ahead leaders are looked for.
const LOOKAHEAD_M: f64 = 60.0;
/// Moving objects are also placed where they will be this far ahead (constant velocity), so
/// the follower yields to traffic about to cross or cut in.
const PREDICT_S: [f64; 3] = [0.5, 1.0, 1.5];

#[derive(Debug, Clone, Default)]
pub struct IdmPlanner {
    pub idm: IdmParams,
    cursor: RouteCursor,
}

impl Planner for IdmPlanner {
    fn name(&self) -> &str {
        "idm"
    }

    fn reset(&mut self, _world: &World) {
        self.cursor.reset();
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        let world = input.world;
        let ego = input.ego();
        let pr = self.cursor.locate(world, ego).ok_or(PlanError::NoRoute)?;
        let front = pr.s_m + input.params.front_length_m;
        let half_width = 0.5 * input.params.width_m + 0.2;
        let leader = leader_on_path_predictive(
            &world.route_line,
            front,
            0.0,
            LOOKAHEAD_M,
            half_width,
            input.objects(),
            None,
            &PREDICT_S,
        );
        let red = red_light_leader(world, input.step, front, ego.speed_mps, LOOKAHEAD_M);
        let leader = nearer_leader(leader, red);
        let target = target_speed_mps(world, ego, input.params);
        let trajectory = idm_trajectory(
            &world.route_line,
            pr.s_m,
            0.0,
            ego.speed_mps,
            target,
            leader,
            &self.idm,
            HORIZON_STEPS,
            world.dt_s,
        );
        Ok(Plan {
            trajectory,
            candidates: Vec::new(),
            reference: Vec::new(),
        })
    }
}
