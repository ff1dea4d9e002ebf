//! Reactive agents: logged vehicles that follow their own logged path with IDM, yielding to
//! the simulated ego and to each other; everything else is replayed.

use crate::idm::{IdmParams, leader_on_path};
use crate::world::{AgentState, TrackedObject, World};
use kinematics::Polyline;
use kinematics::{EgoState, VehicleParams};
use scenario::AgentType;

/// Below this peak logged speed a vehicle is parked and replayed.
const MIN_MOVING_SPEED_MPS: f64 = 1.0;
const LOOKAHEAD_M: f64 = 50.0;

#[derive(Debug, Clone)]
struct Driven {
    path: Polyline,
    target_mps: f64,
    /// (arc length of the box centre, speed) once the agent has appeared.
    state: Option<(f64, f64)>,
}

/// The reactive agents of one simulation.
#[derive(Debug, Clone)]
pub struct ReactiveAgents {
    driven: Vec<Option<Driven>>,
    idm: IdmParams,
}

impl ReactiveAgents {
    pub fn new(world: &World, start_step: usize) -> Self {
        let driven = world
            .agents
            .iter()
            .map(|a| {
                if a.kind != AgentType::Vehicle {
                    return None;
                }
                let peak = a
                    .states
                    .iter()
                    .flatten()
                    .map(AgentState::speed_mps)
                    .fold(0.0, f64::max);
                if peak < MIN_MOVING_SPEED_MPS {
                    return None;
                }
                let path = Polyline::new(a.states.iter().flatten().map(|s| [s.x_m, s.y_m]));
                if path.is_empty() {
                    return None;
                }
                let state = a
                    .state(start_step)
                    .and_then(|s| path.project([s.x_m, s.y_m]).map(|p| (p.s_m, s.speed_mps())));
                Some(Driven {
                    path,
                    target_mps: peak,
                    state,
                })
            })
            .collect();
        Self {
            driven,
            idm: IdmParams::default(),
        }
    }

    /// Objects at step `t`: driven agents where the log has them, the rest replayed.
    pub fn objects(&self, world: &World, t: usize) -> Vec<TrackedObject> {
        let mut out = world.logged_objects(t);
        for o in &mut out {
            if let Some(Some(d)) = self.driven.get(o.track)
                && let Some((s, v)) = d.state
                && let Some(pose) = d.path.pose_at(s)
            {
                o.state = AgentState {
                    x_m: pose.x_m,
                    y_m: pose.y_m,
                    heading_rad: pose.heading_rad,
                    vx_mps: v * pose.heading_rad.cos(),
                    vy_mps: v * pose.heading_rad.sin(),
                };
            }
        }
        out
    }

    /// Advances the driven agents from step `t` to `t + 1`, reacting to the ego's new state.
    pub fn step(&mut self, world: &World, t: usize, ego_next: &EgoState, params: &VehicleParams) {
        let dt = world.dt_s;
        let mut others = self.objects(world, t);
        let ego_box = ego_next.footprint(params);
        others.push(TrackedObject {
            track: usize::MAX,
            kind: AgentType::Vehicle,
            state: AgentState {
                x_m: ego_box.center.x_m,
                y_m: ego_box.center.y_m,
                heading_rad: ego_box.center.heading_rad,
                vx_mps: ego_next.speed_mps * ego_box.center.heading_rad.cos(),
                vy_mps: ego_next.speed_mps * ego_box.center.heading_rad.sin(),
            },
            length_m: ego_box.length_m,
            width_m: ego_box.width_m,
        });
        for (i, slot) in self.driven.iter_mut().enumerate() {
            let Some(d) = slot.as_mut() else { continue };
            let agent = &world.agents[i];
            match d.state {
                None => {
                    // Appears where and when the log first has it.
                    if let Some(s) = agent.state(t + 1) {
                        d.state = d
                            .path
                            .project([s.x_m, s.y_m])
                            .map(|p| (p.s_m, s.speed_mps()));
                    }
                }
                Some((s, v)) => {
                    let front = s + 0.5 * agent.length_m;
                    let leader = leader_on_path(
                        &d.path,
                        front,
                        0.0,
                        LOOKAHEAD_M,
                        0.5 * agent.width_m + 0.2,
                        &others,
                        Some(i),
                    );
                    let a = self.idm.accel(v, d.target_mps, leader);
                    let v_next = (v + a * dt).max(0.0);
                    d.state = Some((s + 0.5 * (v + v_next) * dt, v_next));
                }
            }
        }
    }
}
