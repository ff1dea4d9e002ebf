//! DAgger rounds (issue 12): run a planner in closed loop, record the states it reaches, and
//! label each with what the privileged `expert` (`sim::planners::ExpertPlanner`) would drive
//! from there. The records (`dataset::VisitedState`, JSON lines) go to
//! `build-dataset` (`visited` in its config), which cuts samples from them with the same frame
//! builder and tensorizer the closed loop used to reach them.

use crate::convert::logged_point_state;
use dataset::VisitedState;
use ipc_types::{T_F, T_H};
use sim::planners::ExpertPlanner;
use sim::{Plan, PlanError, Planner, PlannerInput, Pose2, World};

/// A label whose first point is farther than this from one step of the ego's travel, or
/// turned more than [`MAX_LABEL_START_HEADING_RAD`] from its heading, is not recorded.
pub const MAX_LABEL_START_M: f64 = 1.0;
pub const MAX_LABEL_START_HEADING_RAD: f64 = 0.5;

/// Wraps the planner being corrected: at every `every`-th step it asks the expert for its plan
/// from the same input and records (history, label); then it lets the inner planner drive.
pub struct Recorder<'p> {
    inner: &'p mut dyn Planner,
    expert: ExpertPlanner,
    every: usize,
    scenario: String,
    pub records: Vec<VisitedState>,
    /// Steps where the expert had no plan (no path): not recorded.
    pub expert_failures: usize,
}

impl<'p> Recorder<'p> {
    pub fn new(inner: &'p mut dyn Planner, every: usize, scenario: impl Into<String>) -> Self {
        Self {
            inner,
            expert: ExpertPlanner::default(),
            every: every.max(1),
            scenario: scenario.into(),
            records: Vec::new(),
            expert_failures: 0,
        }
    }

    fn record(&mut self, input: &PlannerInput<'_>) {
        let world = input.world;
        // a full 8 s label and the same history window the network sees
        if !input.step.is_multiple_of(self.every) || input.step + T_F >= world.num_steps {
            return;
        }
        let label = match self.expert.plan(input) {
            Ok(p) => p.trajectory,
            Err(e) => {
                tracing::debug!(step = input.step, error = %e, "expert has no plan");
                self.expert_failures += 1;
                return;
            }
        };
        // the label must start where the ego is: the first point about one step of travel ahead,
        // in about its heading (a projection onto another leg of a folded path would not)
        let ego = input.ego();
        if let Some(p) = label.points.first() {
            let (s, c) = ego.pose.heading_rad.sin_cos();
            let ahead = ego.speed_mps * world.dt_s;
            let d = (p.x_m - ego.pose.x_m - c * ahead).hypot(p.y_m - ego.pose.y_m - s * ahead);
            let dh = sim::wrap_angle(p.heading_rad - ego.pose.heading_rad).abs();
            if d > MAX_LABEL_START_M || dh > MAX_LABEL_START_HEADING_RAD {
                self.expert_failures += 1;
                return;
            }
        }
        let from = input.ego_history.len().saturating_sub(T_H);
        let history = input.ego_history[from..]
            .iter()
            .map(|e| {
                let m = logged_point_state(e, input.params);
                [m.x, m.y, m.heading, m.vx, m.vy]
            })
            .collect();
        let label = label
            .points
            .iter()
            .take(T_F)
            .map(|p| {
                let c = input
                    .params
                    .center_from_rear_axle(Pose2::new(p.x_m, p.y_m, p.heading_rad));
                let (s, co) = c.heading_rad.sin_cos();
                [
                    c.x_m,
                    c.y_m,
                    c.heading_rad,
                    p.speed_mps * co,
                    p.speed_mps * s,
                ]
            })
            .collect();
        self.records.push(VisitedState {
            scenario: self.scenario.clone(),
            scenario_id: world.scenario.id.clone(),
            step: input.step,
            history,
            label,
        });
    }
}

impl Planner for Recorder<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn reset(&mut self, world: &World) {
        self.inner.reset(world);
        self.expert.reset(world);
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        self.record(input);
        self.inner.plan(input)
    }
}
