//! Roundabouts: one or two ring lanes, several radii, 3 to 5 arms, counter-clockwise
//! (right-hand traffic); traffic on the ring has priority.

use crate::build::{Actor, Ctx, Scene, length_of, order};
use crate::geom::{self, TAU, dir, scale};
use crate::map::{LaneFlags, MapBuilder};
use scenario::{Point2, SceneType, wrap_angle};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
enum NodeKind {
    Exit(usize),
    Entry(usize),
}

pub fn build(ctx: &mut Ctx<'_>) -> Option<Scene> {
    let n_arms = ctx.int(3, 5);
    let ring_r = ctx.uniform(13.0, 30.0);
    let two_lanes = ctx.chance(0.4) && ring_r > 16.0;
    // Circulatory roadways are wider than road lanes (4.5-5.5 m for one lane in design
    // guides), so cars with their swept width keep inside them.
    let width = if two_lanes {
        ctx.uniform(4.0, 4.5)
    } else {
        ctx.uniform(4.6, 5.4)
    };
    let limit_arm = ctx.uniform(11.1, 15.3);
    let limit_ring = ctx.uniform(7.0, 9.7);
    let rot = ctx.uniform(-PI, PI);
    let thetas: Vec<f64> = (0..n_arms)
        .map(|i| rot + i as f64 * TAU / n_arms as f64 + ctx.uniform(-0.15, 0.15))
        .collect();
    // Entry and exit join the ring this far (angle) either side of the arm's axis.
    let alpha = ((width + 2.5) / ring_r).asin().min(0.5);
    let flags = LaneFlags {
        intersection: false,
        roundabout: true,
    };
    let mut map = MapBuilder::default();
    let mut roads = Vec::new();
    let approach_end = ring_r + 0.5 * width + 13.0;
    for (a, &theta) in thetas.iter().enumerate() {
        let reference = geom::line(
            scale(dir(theta), approach_end + 110.0),
            scale(dir(theta), approach_end),
            2.0,
        );
        roads.push(map.add_road(
            &format!("arm{a}"),
            &reference,
            1,
            1,
            3.5,
            0.6,
            limit_arm,
            0.6,
        ));
    }
    // Ring nodes in counter-clockwise order.
    let mut nodes: Vec<(f64, NodeKind)> = Vec::new();
    for (a, &theta) in thetas.iter().enumerate() {
        nodes.push((theta - alpha, NodeKind::Exit(a)));
        nodes.push((theta + alpha, NodeKind::Entry(a)));
    }
    let base = nodes[0].0;
    nodes.sort_by(|x, y| {
        (x.0 - base)
            .rem_euclid(TAU)
            .total_cmp(&(y.0 - base).rem_euclid(TAU))
    });
    let n = nodes.len();
    let ring_id = |lane: usize, i: usize| format!("ring{lane}_{i}");
    let lanes_on_ring = if two_lanes { 2 } else { 1 };
    for lane in 0..lanes_on_ring {
        let r = ring_r - lane as f64 * width;
        for i in 0..n {
            let a0 = nodes[i].0;
            let a1 = a0 + wrap_angle(nodes[(i + 1) % n].0 - a0).rem_euclid(TAU);
            map.add_lane(
                &ring_id(lane, i),
                geom::arc([0.0, 0.0], r, a0, a1, 1.0),
                width,
                limit_ring,
                flags,
            );
        }
        for i in 0..n {
            map.link(&ring_id(lane, i), &ring_id(lane, (i + 1) % n));
        }
    }
    if two_lanes {
        for i in 0..n {
            map.side_by_side(&ring_id(1, i), &ring_id(0, i));
        }
    }
    // Entry and exit connectors on the outer ring lane.
    let mut entry_of = vec![String::new(); n_arms];
    let mut exit_of = vec![String::new(); n_arms];
    let mut ring_after_entry = vec![0usize; n_arms];
    let mut ring_before_exit = vec![0usize; n_arms];
    for (i, &(angle, kind)) in nodes.iter().enumerate() {
        let on_ring: Point2 = scale(dir(angle), ring_r);
        let tangent = angle + PI / 2.0;
        match kind {
            NodeKind::Entry(a) => {
                let from = roads[a].forward[0].clone();
                let p0 = *map.centerline(&from).last()?;
                let id = format!("entry{a}");
                // Both connectors turn right: paved wider on the right (inside).
                map.add_lane_asym(
                    &id,
                    geom::bezier(p0, thetas[a] + PI, on_ring, tangent, 1.0),
                    0.5 * width + 0.5,
                    0.5 * width + 2.5,
                    limit_ring,
                    flags,
                );
                map.link(&from, &id);
                map.link(&id, &ring_id(0, i));
                entry_of[a] = id;
                ring_after_entry[a] = i;
            }
            NodeKind::Exit(a) => {
                let to = roads[a].backward[0].clone();
                let p1 = *map.centerline(&to).first()?;
                let id = format!("exit{a}");
                map.add_lane_asym(
                    &id,
                    geom::bezier(on_ring, tangent, p1, thetas[a], 1.0),
                    0.5 * width + 0.5,
                    0.5 * width + 2.5,
                    limit_ring,
                    flags,
                );
                map.link(&ring_id(0, (i + n - 1) % n), &id);
                map.link(&id, &to);
                exit_of[a] = id;
                ring_before_exit[a] = (i + n - 1) % n;
            }
        }
    }
    // the circulatory roadway between the island's kerb and the outer kerb, in sectors (a
    // polygon has no hole for the island)
    let r_outer = ring_r + 0.5 * width + 0.5;
    let r_island = ring_r - (lanes_on_ring as f64 - 0.5) * width - 0.5;
    let sectors = 24;
    for k in 0..sectors {
        let a0 = TAU * k as f64 / sectors as f64;
        let a1 = TAU * (k + 1) as f64 / sectors as f64;
        let mut poly = geom::arc([0.0, 0.0], r_outer, a0, a1, 1.0);
        poly.extend(geom::arc([0.0, 0.0], r_island, a1, a0, 1.0));
        poly.push(poly[0]);
        map.drivable_areas.push(poly);
    }
    map.road_edges
        .push(geom::arc([0.0, 0.0], r_outer, 0.0, TAU, 2.0));
    map.road_edges
        .push(geom::arc([0.0, 0.0], r_island, 0.0, TAU, 2.0));
    // Lane ids from entering at arm `a` to leaving at arm `b`.
    let route_between = |a: usize, b: usize| -> Vec<String> {
        let mut ids = vec![roads[a].forward[0].clone(), entry_of[a].clone()];
        let mut i = ring_after_entry[a];
        for _ in 0..n {
            ids.push(ring_id(0, i));
            if i == ring_before_exit[b] {
                break;
            }
            i = (i + 1) % n;
        }
        ids.push(exit_of[b].clone());
        ids.push(roads[b].backward[0].clone());
        ids
    };
    let ego_arm = 0;
    let ego_exit = ctx.int(1, n_arms - 1);
    let route = route_between(ego_arm, ego_exit);
    let pieces = map.pieces(&route);
    let in_len = length_of(&pieces, 1);
    let d0 = ctx.uniform(6.0, 25.0);
    let v0 = ctx.uniform(5.0, 9.0);
    let ego = ctx.ego(&pieces, in_len - d0, v0);
    let ego_order = order::rank(order::YIELDING, d0);
    let mut actors: Vec<(f64, Actor)> = Vec::new();
    // Vehicles on the ring (priority), continuing to a random exit.
    for _ in 0..ctx.int(0, 3) {
        let start_node = ctx.int(0, n - 1);
        let b = ctx.int(0, n_arms - 1);
        let lane = if two_lanes && ctx.chance(0.4) { 1 } else { 0 };
        let mut ids = Vec::new();
        let mut i = start_node;
        for _ in 0..n {
            ids.push(ring_id(lane, i));
            if lane == 0 && i == ring_before_exit[b] {
                break;
            }
            i = (i + 1) % n;
        }
        if lane == 0 {
            ids.push(exit_of[b].clone());
            ids.push(roads[b].backward[0].clone());
        } else {
            // The inner lane circles once more.
            let again = ids.clone();
            ids.extend(again);
        }
        let pieces = map.pieces(&ids);
        let s0 = ctx.uniform(0.0, 5.0);
        let v = ctx.uniform(5.0, 8.0);
        let spec = ctx.vehicle(&pieces, s0, v);
        actors.push((
            order::rank(order::PRIORITY, 0.0) + 0.01 * actors.len() as f64,
            Actor::Moving(Box::new(spec)),
        ));
    }
    // Vehicles approaching every arm (in the ego's arm some ahead, some behind the ego).
    for a in 0..n_arms {
        let mut d = ctx.uniform(3.0, 20.0);
        for _ in 0..ctx.int(0, 2) {
            let b = (a + ctx.int(1, n_arms - 1)) % n_arms;
            let pieces = map.pieces(&route_between(a, b));
            let in_len = length_of(&pieces, 1);
            let mut spec = ctx.vehicle(&pieces, 0.0, 0.0);
            let clear = 0.5 * (spec.length_m + crate::build::EGO_LENGTH_M) + 6.0;
            if a == ego_arm && (d - d0).abs() < clear {
                d = d0 + clear;
            }
            if d > 100.0 {
                break;
            }
            spec.start_s_m = in_len - d;
            spec.start_speed_mps = (limit_arm * ctx.uniform(0.4, 0.7)).min((4.0 * d).sqrt());
            actors.push((
                order::rank(order::YIELDING, d),
                Actor::Moving(Box::new(spec)),
            ));
            d += spec_len_gap(ctx);
        }
    }
    // Pedestrians crossing an arm near the ring.
    for _ in 0..ctx.int(0, 2) {
        let a = ctx.int(0, n_arms - 1);
        let theta = thetas[a];
        let c = scale(dir(theta), approach_end + 6.0);
        let side = if ctx.chance(0.5) { 1.0 } else { -1.0 };
        let l = geom::left(theta);
        let start = geom::add(c, scale(l, side * 5.5));
        let end = geom::add(c, scale(l, -side * 5.5));
        let before = geom::add(start, scale(dir(theta), ctx.uniform(0.0, 8.0)));
        let spec = ctx.pedestrian(
            geom::concat(&[
                &geom::line(before, start, 1.0),
                &geom::line(start, end, 1.0),
            ]),
            0.0,
        );
        map.crosswalks.push(vec![
            geom::add(geom::add(c, scale(dir(theta), -1.5)), scale(l, 5.0)),
            geom::add(geom::add(c, scale(dir(theta), 1.5)), scale(l, 5.0)),
            geom::add(geom::add(c, scale(dir(theta), 1.5)), scale(l, -5.0)),
            geom::add(geom::add(c, scale(dir(theta), -1.5)), scale(l, -5.0)),
        ]);
        actors.push((order::PEDESTRIAN, Actor::Moving(Box::new(spec))));
    }
    Some(Scene {
        family: SceneType::Roundabout,
        variant: format!(
            "{n_arms}-arm r{:.0} {}-lane exit{ego_exit}",
            ring_r, lanes_on_ring
        ),
        map,
        ego,
        ego_order,
        route,
        actors,
        lights: Vec::new(),
    })
}

fn spec_len_gap(ctx: &mut Ctx<'_>) -> f64 {
    ctx.uniform(12.0, 30.0)
}
