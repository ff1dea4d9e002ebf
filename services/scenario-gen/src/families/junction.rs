//! Junctions: 3-way (T or Y) and 4-way at varied angles, signalised or priority-controlled,
//! with the ego turning left, going straight or turning right.

use crate::build::{Actor, Ctx, Scene, length_of, order, red};
use crate::geom::{self, TAU, add, dir, left, scale};
use crate::map::{LaneFlags, MapBuilder, Road};
use scenario::{SceneType, wrap_angle};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Movement {
    Left,
    Straight,
    Right,
}

fn movement_of(theta_in: f64, theta_out: f64) -> Movement {
    // Inbound traffic heads to the centre (theta_in + pi) and leaves along theta_out.
    let turn = wrap_angle(theta_out - theta_in - PI);
    if turn > 35f64.to_radians() {
        Movement::Left
    } else if turn < -35f64.to_radians() {
        Movement::Right
    } else {
        Movement::Straight
    }
}

struct Arm {
    theta: f64,
    road: Road,
}

/// Builds a junction scene whose ego makes the movement of `family` (one of the three
/// junction types).
pub fn build(ctx: &mut Ctx<'_>, family: SceneType) -> Option<Scene> {
    let want = match family {
        SceneType::LeftTurnJunction => Movement::Left,
        SceneType::RightTurnJunction => Movement::Right,
        _ => Movement::Straight,
    };
    let four_way = ctx.chance(0.6);
    let rot = ctx.uniform(-PI, PI);
    let mut thetas: Vec<f64> = if four_way {
        (0..4).map(|i| i as f64 * PI / 2.0).collect()
    } else if ctx.chance(0.6) {
        vec![0.0, PI / 2.0, PI]
    } else {
        vec![0.0, 2.0 * PI / 3.0, 4.0 * PI / 3.0]
    };
    for t in thetas.iter_mut() {
        *t += rot + ctx.uniform(-0.22, 0.22);
    }
    let mut min_sep = TAU;
    for i in 0..thetas.len() {
        let j = (i + 1) % thetas.len();
        min_sep = min_sep.min(wrap_angle(thetas[j] - thetas[i]).rem_euclid(TAU));
    }
    let n_lanes = if ctx.chance(0.45) { 2 } else { 1 };
    let width = ctx.uniform(3.5, 3.8);
    let limit = ctx.uniform(11.1, 15.3);
    // Kerb radii of 6-12 m as in urban junctions; tighter corners than that make a 5 m car
    // sweep out of its lane.
    let radius = (n_lanes as f64 * width + 2.5) / (0.5 * min_sep).tan() + ctx.uniform(4.0, 9.0);
    let arm_len = 120.0;
    let mut map = MapBuilder::default();
    let mut arms = Vec::new();
    for (a, &theta) in thetas.iter().enumerate() {
        let far = scale(dir(theta), arm_len + radius);
        let near = scale(dir(theta), radius);
        let reference = geom::line(far, near, 2.0);
        let road = map.add_road(
            &format!("arm{a}"),
            &reference,
            n_lanes,
            n_lanes,
            width,
            0.0,
            limit,
            0.6,
        );
        // Crosswalk across the arm just outside the junction box.
        let half = n_lanes as f64 * width + 0.5;
        let (c0, c1) = (
            scale(dir(theta), radius + 0.8),
            scale(dir(theta), radius + 4.0),
        );
        let l = left(theta);
        map.crosswalks.push(vec![
            add(c0, scale(l, half)),
            add(c1, scale(l, half)),
            add(c1, scale(l, -half)),
            add(c0, scale(l, -half)),
        ]);
        arms.push(Arm { theta, road });
    }
    // Connectors for every movement.
    let mut connectors: Vec<(usize, usize, usize, usize, Movement, String)> = Vec::new();
    for (a, arm_a) in arms.iter().enumerate() {
        for (b, arm_b) in arms.iter().enumerate() {
            if a == b {
                continue;
            }
            let m = movement_of(arm_a.theta, arm_b.theta);
            let pairs: Vec<(usize, usize)> = match m {
                Movement::Right => vec![(n_lanes - 1, n_lanes - 1)],
                Movement::Left => vec![(0, 0)],
                Movement::Straight => (0..n_lanes).map(|i| (i, i)).collect(),
            };
            for (i, j) in pairs {
                let from = arm_a.road.forward[i].clone();
                let to = arm_b.road.backward[j].clone();
                let p0 = *map.centerline(&from).last()?;
                let h0 = arm_a.theta + PI;
                let p1 = *map.centerline(&to).first()?;
                let h1 = arm_b.theta;
                let id = format!("c{a}_{b}_{i}");
                // Connectors are drawn wider than the lanes, most on the inside of a turn: the
                // junction's paved area, which has no layer of its own in the format, is the
                // union of its lanes.
                let (extra_left, extra_right) = match m {
                    Movement::Left => (2.0, 0.5),
                    Movement::Right => (0.5, 2.0),
                    Movement::Straight => (0.5, 0.5),
                };
                map.add_lane_asym(
                    &id,
                    geom::bezier(p0, h0, p1, h1, 1.0),
                    0.5 * width + extra_left,
                    0.5 * width + extra_right,
                    limit,
                    LaneFlags {
                        intersection: true,
                        roundabout: false,
                    },
                );
                map.link(&from, &id);
                map.link(&id, &to);
                connectors.push((a, i, b, j, m, id));
            }
        }
    }
    let ego_options: Vec<&(usize, usize, usize, usize, Movement, String)> =
        connectors.iter().filter(|c| c.4 == want).collect();
    let &(ego_arm, ego_lane, ego_out_arm, ego_out_lane, _, ref ego_conn) =
        *ctx.pick(&ego_options)?;
    // Traffic control.
    let signal = ctx.chance(0.5);
    let partner = connectors
        .iter()
        .find(|c| c.0 == ego_arm && c.4 == Movement::Straight)
        .map(|c| c.2);
    let in_phase_a = |arm: usize| arm == ego_arm || Some(arm) == partner;
    let ego_waits = signal && ctx.chance(0.35);
    let switch_step = ctx.int(20, 45);
    let major_is_ego = ctx.chance(0.5);
    let stops_for = |arm: usize, stop_s: f64| -> Vec<crate::drive::Stop> {
        if !signal {
            return Vec::new();
        }
        match (in_phase_a(arm), ego_waits) {
            (true, true) => vec![red(stop_s, 0, switch_step)],
            (true, false) => Vec::new(),
            (false, true) => vec![red(stop_s, switch_step.saturating_sub(20), 150)],
            (false, false) => vec![red(stop_s, 0, 150)],
        }
    };
    let class_for = |arm: usize, m: Movement| -> f64 {
        let major = if signal {
            true
        } else {
            in_phase_a(arm) == major_is_ego
        };
        match (major, m) {
            (true, Movement::Left) => order::YIELDING,
            (true, _) => order::PRIORITY,
            (false, _) => order::STOPPED,
        }
    };
    // The ego.
    let ego_in = arms[ego_arm].road.forward[ego_lane].clone();
    let ego_out = arms[ego_out_arm].road.backward[ego_out_lane].clone();
    let route = vec![ego_in.clone(), ego_conn.clone(), ego_out.clone()];
    let pieces = map.pieces(&route);
    let in_len = length_of(&pieces, 1);
    let d0 = ctx.uniform(8.0, 32.0);
    let mut v0 = ctx.uniform(5.0, 10.5);
    if ego_waits {
        v0 = v0.min((2.0 * 1.5 * (d0 - 4.0).max(0.0)).sqrt());
    }
    let mut ego = ctx.ego(&pieces, in_len - d0, v0);
    ego.stops = stops_for(ego_arm, in_len);
    let ego_order = order::rank(class_for(ego_arm, want), d0);
    let mut actors: Vec<(f64, Actor)> = Vec::new();
    // Vehicles approaching on every inbound lane.
    for (a, arm) in arms.iter().enumerate() {
        for i in 0..n_lanes {
            let lane_id = arm.road.forward[i].clone();
            let moves: Vec<&(usize, usize, usize, usize, Movement, String)> =
                connectors.iter().filter(|c| c.0 == a && c.1 == i).collect();
            if moves.is_empty() {
                continue;
            }
            let count = ctx.int(0, 2);
            let mut d = ctx.uniform(3.0, 25.0);
            // One class per lane, so followers are always driven after their leaders; in the
            // ego's lane the ego's class, so it sees those ahead and those behind see it.
            let ego_lane_here = a == ego_arm && i == ego_lane;
            let mut lane_class: Option<f64> = ego_lane_here.then(|| class_for(ego_arm, want));
            for _ in 0..count {
                let &(_, _, b, j, m, ref conn) = *ctx.pick(&moves)?;
                let out = arms[b].road.backward[j].clone();
                let ids = vec![lane_id.clone(), conn.clone(), out];
                let pieces = map.pieces(&ids);
                let in_len = length_of(&pieces, 1);
                let mut spec = ctx.vehicle(&pieces, 0.0, 0.0);
                let clear = 0.5 * (spec.length_m + crate::build::EGO_LENGTH_M) + 6.0;
                if a == ego_arm && i == ego_lane && (d - d0).abs() < clear {
                    d = d0 + clear;
                }
                if d > 100.0 {
                    break;
                }
                spec.start_s_m = in_len - d;
                spec.start_speed_mps = (limit * ctx.uniform(0.4, 0.8)).min((2.0 * 2.0 * d).sqrt());
                spec.stops = stops_for(a, in_len);
                let class = *lane_class.get_or_insert(class_for(a, m));
                d += spec.length_m + ctx.uniform(8.0, 25.0);
                actors.push((
                    order::rank(class, in_len - spec.start_s_m),
                    Actor::Moving(Box::new(spec)),
                ));
            }
        }
        // Some traffic leaving the junction on this arm.
        if ctx.chance(0.4) {
            let out = arm.road.backward[ctx.int(0, n_lanes - 1)].clone();
            let pieces = map.pieces(std::slice::from_ref(&out));
            let s0 = ctx.uniform(2.0, 30.0);
            let v = ctx.uniform(5.0, 10.0);
            let spec = ctx.vehicle(&pieces, s0, v);
            actors.push((
                order::rank(order::LEAVING, 100.0 - s0),
                Actor::Moving(Box::new(spec)),
            ));
        }
    }
    // Pedestrians on crosswalks, starting after a walk along the kerb so they arrive later.
    for _ in 0..ctx.int(0, 2) {
        let a = ctx.int(0, arms.len() - 1);
        let theta = arms[a].theta;
        let half = n_lanes as f64 * width + 1.5;
        let c = scale(dir(theta), radius + 2.4);
        let side = if ctx.chance(0.5) { 1.0 } else { -1.0 };
        let start = add(c, scale(left(theta), side * half));
        let end = add(c, scale(left(theta), -side * half));
        let delay_m = ctx.uniform(0.0, 9.0);
        let before = add(start, scale(dir(theta), delay_m));
        let beyond = add(end, scale(dir(theta), 3.0));
        let spec = ctx.pedestrian(
            geom::concat(&[
                &geom::line(before, start, 1.0),
                &geom::line(start, end, 1.0),
                &geom::line(end, beyond, 1.0),
            ]),
            0.0,
        );
        actors.push((order::PEDESTRIAN, Actor::Moving(Box::new(spec))));
    }
    // A cyclist riding straight through at the kerb.
    if ctx.chance(0.3)
        && let Some(&(a, i, b, j, _, ref conn)) = connectors
            .iter()
            .find(|c| c.4 == Movement::Straight && c.1 == n_lanes - 1 && c.0 != ego_arm)
    {
        let ids = vec![
            arms[a].road.forward[i].clone(),
            conn.clone(),
            arms[b].road.backward[j].clone(),
        ];
        let pts = geom::concat(
            &map.pieces(&ids)
                .iter()
                .map(|p| p.0.as_slice())
                .collect::<Vec<_>>(),
        );
        let pts = geom::offset(&pts, -(0.5 * width - 0.6));
        let in_len = length_of(&map.pieces(&ids), 1);
        let d = ctx.uniform(5.0, 50.0);
        let mut spec = ctx.cyclist(pts, (in_len - d).max(0.0));
        spec.stops = stops_for(a, in_len);
        actors.push((
            order::rank(order::CYCLIST, d),
            Actor::Moving(Box::new(spec)),
        ));
    }
    // The lights the drivers obey, on the connector lanes they govern: red while the stop
    // line at their entry holds, green otherwise (no amber phase: the drivers have none).
    let mut lights = Vec::new();
    if signal {
        for c in &connectors {
            let mut state = vec![scenario::LightState::Green; crate::build::NUM_STEPS];
            for stop in stops_for(c.0, 0.0) {
                let to = stop.to_step.min(state.len());
                for s in &mut state[stop.from_step.min(to)..to] {
                    *s = scenario::LightState::Red;
                }
            }
            lights.push(scenario::TrafficLight {
                lane_id: c.5.clone(),
                state,
            });
        }
    }
    let control = if signal { "signal" } else { "priority" };
    let mv = match want {
        Movement::Left => "left",
        Movement::Straight => "straight",
        Movement::Right => "right",
    };
    Some(Scene {
        family,
        variant: format!("{}-way {control} {mv}", arms.len()),
        map,
        ego,
        ego_order,
        route,
        actors,
        lights,
    })
}
