//! Log replay: the logged ego's future as the plan (the tracker still drives it, as in nuPlan).

use super::HORIZON_STEPS;
use crate::planner::{Plan, PlanError, Planner, PlannerInput};
use kinematics::{Trajectory, TrajectoryPoint};

#[derive(Debug, Clone, Copy, Default)]
pub struct LogReplay;

impl Planner for LogReplay {
    fn name(&self) -> &str {
        "log_replay"
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        let world = input.world;
        let dt = world.dt_s;
        let mut points = Vec::with_capacity(HORIZON_STEPS);
        // Last logged state seen, to carry on at constant velocity past gaps and the log's end.
        let mut last: Option<(crate::world::AgentState, usize)> = None;
        for k in 1..=HORIZON_STEPS {
            let t = input.step + k;
            let s = match world.ego_log.state(t) {
                Some(s) => {
                    last = Some((s, t));
                    s
                }
                None => {
                    let (mut s, t0) = match last {
                        Some(v) => v,
                        None => (
                            world
                                .ego_log
                                .state(input.step)
                                .ok_or_else(|| PlanError::Failed("no logged ego".into()))?,
                            input.step,
                        ),
                    };
                    let ahead = (t - t0) as f64 * dt;
                    s.x_m += s.vx_mps * ahead;
                    s.y_m += s.vy_mps * ahead;
                    s
                }
            };
            let (sn, cs) = s.heading_rad.sin_cos();
            let speed_mps = s.vx_mps * cs + s.vy_mps * sn;
            points.push(TrajectoryPoint::from_center(
                [s.x_m, s.y_m, s.heading_rad, speed_mps],
                input.params,
            ));
        }
        Ok(Plan {
            trajectory: Trajectory { dt_s: dt, points },
            candidates: Vec::new(),
            reference: Vec::new(),
        })
    }
}
