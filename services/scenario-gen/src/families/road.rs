//! Roads without junctions: straight multi-lane roads (parked and slow vehicles, lane
//! changes), U-turns through a median opening, and the "other" family (merges, splits,
//! lane drops, pulling over, starting from the kerb).

use crate::build::{Actor, Ctx, Scene, order};
use crate::drive::DriverSpec;
use crate::geom::{self, left, scale};
use crate::map::{LaneFlags, MapBuilder, Road};
use scenario::{Point2, SceneType};
use std::f64::consts::PI;

/// A lateral move from the path to `offset_m` (left positive) between arc lengths `s0` and
/// `s1`, with a smoothstep profile so the lateral acceleration is gentle.
fn shift(points: &[Point2], s0: f64, s1: f64, offset_m: f64, start_offset_m: f64) -> Vec<Point2> {
    let pts = geom::resample(points, 1.0);
    let h = geom::headings(&pts);
    let mut s = 0.0;
    let mut out = Vec::with_capacity(pts.len());
    for (i, p) in pts.iter().enumerate() {
        if i > 0 {
            s += geom::dist(pts[i - 1], *p);
        }
        let f = ((s - s0) / (s1 - s0)).clamp(0.0, 1.0);
        let w = f * f * (3.0 - 2.0 * f);
        let off = start_offset_m + (offset_m - start_offset_m) * w;
        out.push(geom::add(*p, scale(left(h[i]), off)));
    }
    out
}

/// The reference line of a road: straight or a gentle arc, through the origin along +x
/// (then rotated).
fn reference(ctx: &mut Ctx<'_>, x0: f64, x1: f64, rot: f64) -> Vec<Point2> {
    let pts: Vec<Point2> = if ctx.chance(0.4) {
        let r = ctx.uniform(500.0, 1500.0) * if ctx.chance(0.5) { 1.0 } else { -1.0 };
        // Circle through the origin tangent to +x: centre (0, r).
        let (a0, a1) = (x0 / r, x1 / r);
        let n = ((x1 - x0) / 2.0).ceil() as usize;
        (0..=n)
            .map(|i| {
                let a = a0 + (a1 - a0) * i as f64 / n as f64;
                [r * a.sin(), r - r * a.cos()]
            })
            .collect()
    } else {
        geom::line([x0, 0.0], [x1, 0.0], 2.0)
    };
    pts.into_iter().map(|p| geom::rotate(p, rot)).collect()
}

/// Vehicles along `lane` at spacings, skipping the stretch `keep_clear` (s range); those ahead
/// of `ego_s` are driven before the ego, the others after it.
#[allow(clippy::too_many_arguments)]
fn traffic_on_lane(
    ctx: &mut Ctx<'_>,
    map: &MapBuilder,
    lane: &str,
    count: usize,
    ego_s: Option<f64>,
    ego_order: f64,
    speed_factor: (f64, f64),
    top_s: Option<f64>,
    change_offsets_m: &[f64],
    actors: &mut Vec<(f64, Actor)>,
) {
    let pieces = map.pieces(&[lane.to_string()]);
    let len = scenario::polyline_length_m(&pieces[0].0);
    let limit = map.limit(lane);
    let mut s = (len - ctx.uniform(60.0, 120.0)).min(top_s.unwrap_or(f64::INFINITY));
    for _ in 0..count {
        let mut spec = ctx.vehicle(&pieces, 0.0, 0.0);
        let clear = 0.5 * (spec.length_m + crate::build::EGO_LENGTH_M) + 8.0;
        if let Some(e) = ego_s
            && (s - e).abs() < clear
        {
            s = e - clear;
        }
        if s < 5.0 {
            break;
        }
        // Some change lanes on the way (a planned shift; drivers in the target lane that
        // come earlier in the driving order are yielded to, later ones react to it).
        if !change_offsets_m.is_empty() && ctx.chance(0.25) {
            let off = *ctx.pick(change_offsets_m).unwrap_or(&0.0);
            let s0 = s + ctx.uniform(15.0, 70.0);
            let s1 = s0 + ctx.uniform(50.0, 80.0);
            let shifted = shift(&pieces[0].0, s0, s1, off, 0.0);
            spec.path = crate::drive::Path::new(&[(shifted, limit)], true);
        }
        spec.speed_factor = ctx.uniform(speed_factor.0, speed_factor.1);
        spec.start_s_m = s;
        spec.start_speed_mps = limit * spec.speed_factor * ctx.uniform(0.85, 1.0);
        let ahead = ego_s.is_none_or(|e| s > e);
        let o = if ahead {
            ego_order - 0.5 + (len - s) / 10_000.0
        } else {
            ego_order + 0.1 + (len - s) / 10_000.0
        };
        s -= spec.length_m + ctx.uniform(12.0, 40.0);
        actors.push((o, Actor::Moving(Box::new(spec))));
    }
}

fn parked_and_cones(
    ctx: &mut Ctx<'_>,
    map: &MapBuilder,
    kerb_lane: &str,
    ego_s: f64,
    actors: &mut Vec<(f64, Actor)>,
) {
    let line = map.centerline(kerb_lane).to_vec();
    let w = map.width(kerb_lane);
    let len = scenario::polyline_length_m(&line);
    let mut s = ego_s + ctx.uniform(-30.0, 30.0);
    for _ in 0..ctx.int(0, 5) {
        s += ctx.uniform(7.0, 30.0);
        if s > len - 5.0 {
            break;
        }
        let Some((p, h)) = scenario::polyline_point_at(&line, s) else {
            break;
        };
        let (l, wd) = (ctx.uniform(4.2, 5.0), ctx.uniform(1.75, 1.95));
        // Parked on the shoulder, clear of the lane.
        let off = -(0.5 * w + 0.25 + 0.5 * wd);
        let a = ctx.static_object("parked", geom::add(p, scale(left(h), off)), h, l, wd);
        actors.push((order::STATIC, a));
    }
    if ctx.chance(0.35) {
        let s0 = ego_s + ctx.uniform(20.0, 80.0);
        for k in 0..ctx.int(3, 7) {
            let Some((p, h)) = scenario::polyline_point_at(&line, s0 + 4.0 * k as f64) else {
                break;
            };
            let a = ctx.static_object(
                "cone",
                geom::add(p, scale(left(h), -(0.5 * w + 0.3))),
                h,
                0.4,
                0.4,
            );
            actors.push((order::STATIC, a));
        }
    }
}

fn sidewalk_pedestrians(
    ctx: &mut Ctx<'_>,
    reference: &[Point2],
    offset_m: f64,
    actors: &mut Vec<(f64, Actor)>,
) {
    for _ in 0..ctx.int(0, 2) {
        let side = if ctx.chance(0.5) { 1.0 } else { -1.0 };
        let walk = geom::offset(reference, side * offset_m);
        let walk = if ctx.chance(0.5) {
            walk.into_iter().rev().collect()
        } else {
            walk
        };
        let len = scenario::polyline_length_m(&walk);
        let s0 = ctx.uniform(0.0, len * 0.8);
        let spec = ctx.pedestrian(walk, s0);
        actors.push((order::PEDESTRIAN, Actor::Moving(Box::new(spec))));
    }
}

/// Straight multi-lane roads.
pub fn straight(ctx: &mut Ctx<'_>) -> Option<Scene> {
    let rot = ctx.uniform(-PI, PI);
    let reference = reference(ctx, -150.0, 350.0, rot);
    let n_fwd = ctx.int(1, 3);
    let n_back = ctx.int(0, 2);
    let width = ctx.uniform(3.5, 3.9);
    let limit = ctx.uniform(11.1, 22.2);
    let mut map = MapBuilder::default();
    let road = map.add_road("road", &reference, n_fwd, n_back, width, 0.0, limit, 2.5);
    let ego_lane = ctx.int(0, n_fwd - 1);
    let ego_s = ctx.uniform(60.0, 110.0);
    let slow_ahead = ctx.chance(0.5);
    let change_to = if n_fwd > 1 && (slow_ahead || ctx.chance(0.25)) {
        if ego_lane == 0 {
            Some(1)
        } else if ego_lane + 1 == n_fwd || ctx.chance(0.5) {
            Some(ego_lane - 1)
        } else {
            Some(ego_lane + 1)
        }
    } else {
        None
    };
    let from = road.forward[ego_lane].clone();
    let (pieces, route, variant) = match change_to {
        Some(j) => {
            let to = road.forward[j].clone();
            let dir_sign = if j < ego_lane { 1.0 } else { -1.0 };
            let s0 = ego_s + ctx.uniform(15.0, 45.0);
            let s1 = s0 + ctx.uniform(45.0, 70.0);
            let pts = shift(map.centerline(&from), s0, s1, dir_sign * width, 0.0);
            (vec![(pts, limit)], vec![from.clone(), to], "lane change")
        }
        None => (
            map.pieces(std::slice::from_ref(&from)),
            vec![from.clone()],
            "lane follow",
        ),
    };
    let v0 = limit * ctx.uniform(0.6, 0.95);
    let ego = ctx.ego(&pieces, ego_s, v0);
    let ego_order = order::rank(order::YIELDING, 500.0);
    let mut actors = Vec::new();
    if slow_ahead {
        let lane_pieces = map.pieces(std::slice::from_ref(&from));
        let s = ego_s + ctx.uniform(25.0, 50.0);
        let mut spec: DriverSpec = ctx.vehicle(&lane_pieces, s, 0.0);
        spec.speed_factor = ctx.uniform(0.3, 0.55);
        spec.start_speed_mps = limit * spec.speed_factor;
        actors.push((ego_order - 0.6, Actor::Moving(Box::new(spec))));
    }
    // Lateral offsets to the lanes beside lane `i` of `n` (index 0 is the leftmost).
    let beside = |i: usize, n: usize| -> Vec<f64> {
        let mut v = Vec::new();
        if i > 0 {
            v.push(width);
        }
        if i + 1 < n {
            v.push(-width);
        }
        v
    };
    for (i, lane) in road.forward.iter().enumerate() {
        let n = ctx.int(0, 3);
        // Behind the slow vehicle only, so faster traffic does not start on top of it.
        let top = (i == ego_lane && slow_ahead).then_some(ego_s);
        let offsets = beside(i, n_fwd);
        traffic_on_lane(
            ctx,
            &map,
            lane,
            n,
            Some(ego_s),
            ego_order,
            (0.8, 1.05),
            top,
            &offsets,
            &mut actors,
        );
    }
    for (i, lane) in road.backward.iter().enumerate() {
        let n = ctx.int(0, 3);
        let offsets = beside(i, n_back);
        traffic_on_lane(
            ctx,
            &map,
            lane,
            n,
            None,
            order::PRIORITY,
            (0.8, 1.05),
            None,
            &offsets,
            &mut actors,
        );
    }
    let kerb = road.forward[n_fwd - 1].clone();
    parked_and_cones(ctx, &map, &kerb, ego_s, &mut actors);
    if ctx.chance(0.3) {
        let pts = geom::offset(map.centerline(&kerb), -(0.5 * width - 0.6));
        let s0 = ego_s + ctx.uniform(20.0, 80.0);
        let spec = ctx.cyclist(pts, s0);
        actors.push((order::CYCLIST, Actor::Moving(Box::new(spec))));
    }
    sidewalk_pedestrians(
        ctx,
        &reference,
        (n_fwd.max(n_back) as f64) * width + 4.0,
        &mut actors,
    );
    Some(Scene {
        family: SceneType::Straight,
        variant: format!(
            "{n_fwd}+{n_back} lanes {variant}{}",
            if slow_ahead { " slow lead" } else { "" }
        ),
        map,
        ego,
        ego_order,
        route,
        actors,
        lights: Vec::new(),
    })
}

/// U-turns through an opening in a median.
pub fn u_turn(ctx: &mut Ctx<'_>) -> Option<Scene> {
    let rot = ctx.uniform(-PI, PI);
    let n = ctx.int(1, 2);
    let width = ctx.uniform(3.5, 3.8);
    let r = ctx.uniform(6.5, 10.0);
    let limit = ctx.uniform(11.1, 16.7);
    // Inner lane centres sit at +-r, so the turn is a half circle of radius r.
    let median = r - 0.5 * width;
    let x_u = 0.0;
    let rotp = |p: Point2| geom::rotate(p, rot);
    let mut map = MapBuilder::default();
    let before: Vec<Point2> = geom::line([-160.0, 0.0], [x_u, 0.0], 2.0)
        .into_iter()
        .map(rotp)
        .collect();
    let after: Vec<Point2> = geom::line([x_u, 0.0], [200.0, 0.0], 2.0)
        .into_iter()
        .map(rotp)
        .collect();
    let road_a: Road = map.add_road("west", &before, n, n, width, median, limit, 0.6);
    let road_b: Road = map.add_road("east", &after, n, n, width, median, limit, 0.6);
    for i in 0..n {
        map.link(&road_a.forward[i], &road_b.forward[i]);
        map.link(&road_b.backward[i], &road_a.backward[i]);
    }
    // The U-turn: from the inner forward lane to the inner backward lane.
    let uturn: Vec<Point2> = geom::arc([x_u, 0.0], r, -PI / 2.0, PI / 2.0, 1.0)
        .into_iter()
        .map(rotp)
        .collect();
    let at_junction = ctx.chance(0.3);
    // A U-turn bay: wider than a lane (most on the inside), as a 5 m car sweeps wide on a
    // tight half circle.
    map.add_lane_asym(
        "uturn",
        uturn,
        0.5 * width + 2.0,
        0.5 * width + 0.75,
        limit.min(8.0),
        LaneFlags {
            intersection: at_junction,
            roundabout: false,
        },
    );
    map.link(&road_a.forward[0], "uturn");
    map.link("uturn", &road_a.backward[0]);
    let route = vec![
        road_a.forward[0].clone(),
        "uturn".to_string(),
        road_a.backward[0].clone(),
    ];
    let pieces = map.pieces(&route);
    let in_len = crate::build::length_of(&pieces, 1);
    let v0 = ctx.uniform(4.0, 7.0);
    let d0 = v0 * 2.0 + ctx.uniform(0.0, 6.0);
    let ego = ctx.ego(&pieces, in_len - d0, v0);
    let ego_order = order::rank(order::YIELDING, d0);
    let mut actors = Vec::new();
    // Oncoming traffic the ego must give way to when it joins the far side.
    for (k, lane) in road_b.backward.iter().enumerate() {
        let ids = vec![lane.clone(), road_a.backward[k].clone()];
        let p = map.pieces(&ids);
        let mut s = ctx.uniform(5.0, 60.0);
        for _ in 0..ctx.int(0, 3) {
            let mut spec = ctx.vehicle(&p, s, 0.0);
            spec.start_speed_mps = limit * ctx.uniform(0.6, 0.9);
            actors.push((
                order::rank(order::PRIORITY, 200.0 - s),
                Actor::Moving(Box::new(spec)),
            ));
            s -= ctx.uniform(20.0, 50.0) + 5.0;
            if s < 0.0 {
                break;
            }
        }
    }
    // Traffic in the ego's direction, ahead and behind.
    for (k, lane) in road_a.forward.iter().enumerate() {
        let ids = vec![lane.clone(), road_b.forward[k].clone()];
        let p = map.pieces(&ids);
        let ego_s = if k == 0 { Some(in_len - d0) } else { None };
        let mut s = in_len - ctx.uniform(-20.0, 40.0);
        for _ in 0..ctx.int(0, 2) {
            let mut spec = ctx.vehicle(&p, s, 0.0);
            if let Some(e) = ego_s
                && (s - e).abs() < 12.0
            {
                s = e - 12.0 - spec.length_m;
                spec.start_s_m = s;
            }
            if s < 0.0 {
                break;
            }
            spec.start_speed_mps = limit * ctx.uniform(0.5, 0.9);
            let o = if ego_s.is_some_and(|e| s < e) {
                ego_order + 0.1 + (in_len - s) / 10_000.0
            } else {
                ego_order - 0.5
            };
            actors.push((o, Actor::Moving(Box::new(spec))));
            s -= ctx.uniform(25.0, 50.0);
        }
    }
    let mut full_ref = before.clone();
    full_ref.extend(after.iter().skip(1));
    sidewalk_pedestrians(ctx, &full_ref, median + n as f64 * width + 4.0, &mut actors);
    Some(Scene {
        family: SceneType::UTurn,
        variant: format!(
            "{n}-lane r{r:.1}{}",
            if at_junction { " junction" } else { "" }
        ),
        map,
        ego,
        ego_order,
        route,
        actors,
        lights: Vec::new(),
    })
}

/// The ego's part of an "other" scene: route, path pieces, start arc length and speed,
/// whether it stops at the path's end, and the variant's name.
type OtherEgo = (
    Vec<String>,
    Vec<(Vec<Point2>, f64)>,
    f64,
    f64,
    bool,
    &'static str,
);

/// The "other" family: merges, splits, lane drops, pulling over, starting from the kerb.
pub fn other(ctx: &mut Ctx<'_>) -> Option<Scene> {
    let kind = ctx.int(0, 4);
    let rot = ctx.uniform(-PI, PI);
    let rotp = |p: Point2| geom::rotate(p, rot);
    let width = ctx.uniform(3.3, 3.7);
    let limit = ctx.uniform(11.1, 22.2);
    let mut map = MapBuilder::default();
    let mut actors = Vec::new();
    let ego_order = order::rank(order::YIELDING, 500.0);
    let (route, pieces, ego_s, v0, stop_at_end, variant): OtherEgo = match kind {
        0 | 1 => {
            // On-ramp merge (0) or off-ramp split (1) at x = 0 on a 1- or 2-lane road.
            let n = ctx.int(1, 2);
            let a: Vec<Point2> = geom::line([-200.0, 0.0], [0.0, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let b: Vec<Point2> = geom::line([0.0, 0.0], [250.0, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let ra = map.add_road("up", &a, n, 0, width, 0.0, limit, 0.6);
            let rb = map.add_road("down", &b, n, 0, width, 0.0, limit, 0.6);
            for i in 0..n {
                map.link(&ra.forward[i], &rb.forward[i]);
            }
            let kerb_y = -(n as f64 - 0.5) * width;
            let ramp_off = ctx.uniform(18.0, 35.0);
            let ramp_len = ctx.uniform(90.0, 140.0);
            let ramp_angle = (ramp_off / ramp_len).atan() * 1.2;
            let ramp_limit = limit.min(ctx.uniform(11.0, 16.0));
            if kind == 0 {
                let pts: Vec<Point2> = geom::bezier(
                    [-ramp_len, kerb_y - ramp_off],
                    ramp_angle,
                    [0.0, kerb_y],
                    0.0,
                    1.0,
                )
                .into_iter()
                .map(rotp)
                .collect();
                let lead: Vec<Point2> = geom::line(
                    [
                        -ramp_len - 60.0 * ramp_angle.cos(),
                        kerb_y - ramp_off - 60.0 * ramp_angle.sin(),
                    ],
                    [-ramp_len, kerb_y - ramp_off],
                    2.0,
                )
                .into_iter()
                .map(rotp)
                .collect();
                map.add_lane(
                    "ramp",
                    geom::concat(&[&lead, &pts]),
                    width,
                    ramp_limit,
                    LaneFlags::default(),
                );
                map.link("ramp", &rb.forward[n - 1]);
                map.add_lane_edges("ramp", 0.6);
                let ego_on_ramp = ctx.chance(0.6);
                let mainline = ra.forward[n - 1].clone();
                let (route, ego_s) = if ego_on_ramp {
                    let len = scenario::polyline_length_m(map.centerline("ramp"));
                    (
                        vec!["ramp".to_string(), rb.forward[n - 1].clone()],
                        len - ctx.uniform(40.0, 90.0),
                    )
                } else {
                    (
                        vec![mainline.clone(), rb.forward[n - 1].clone()],
                        200.0 - ctx.uniform(40.0, 90.0),
                    )
                };
                let other_first = if ego_on_ramp {
                    mainline
                } else {
                    "ramp".to_string()
                };
                // Traffic on the other branch has priority (main road) or comes after (ramp).
                let p = map.pieces(&[other_first.clone(), rb.forward[n - 1].clone()]);
                let len = scenario::polyline_length_m(&p[0].0);
                let mut s = len - ctx.uniform(10.0, 80.0);
                for _ in 0..ctx.int(0, 2) {
                    if s < 0.0 {
                        break;
                    }
                    let mut spec = ctx.vehicle(&p, s, 0.0);
                    spec.start_speed_mps = limit * ctx.uniform(0.6, 0.9);
                    let o = if ego_on_ramp {
                        order::rank(order::PRIORITY, len - s)
                    } else {
                        ego_order + 0.2 + (len - s) / 10_000.0
                    };
                    actors.push((o, Actor::Moving(Box::new(spec))));
                    s -= ctx.uniform(30.0, 60.0);
                }
                let pieces = map.pieces(&route);
                (
                    route,
                    pieces,
                    ego_s,
                    limit * ctx.uniform(0.5, 0.8),
                    false,
                    "merge",
                )
            } else {
                let pts: Vec<Point2> = geom::bezier(
                    [0.0, kerb_y],
                    0.0,
                    [ramp_len, kerb_y - ramp_off],
                    -ramp_angle,
                    1.0,
                )
                .into_iter()
                .map(rotp)
                .collect();
                map.add_lane("exit", pts, width, ramp_limit, LaneFlags::default());
                map.add_lane_edges("exit", 0.6);
                map.link(&ra.forward[n - 1], "exit");
                let take_exit = ctx.chance(0.6);
                let next = if take_exit {
                    "exit".to_string()
                } else {
                    rb.forward[n - 1].clone()
                };
                let route = vec![ra.forward[n - 1].clone(), next];
                let pieces = map.pieces(&route);
                (
                    route,
                    pieces,
                    200.0 - ctx.uniform(35.0, 80.0),
                    limit * ctx.uniform(0.6, 0.9),
                    false,
                    "split",
                )
            }
        }
        2 => {
            // Lane drop: two lanes become one; the ego is in the ending lane and merges.
            let a: Vec<Point2> = geom::line([-200.0, 0.0], [0.0, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let taper_len = ctx.uniform(40.0, 70.0);
            let b0: Vec<Point2> = geom::line([0.0, 0.0], [taper_len, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let b1: Vec<Point2> = geom::line([taper_len, 0.0], [250.0, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let ra = map.add_road("two", &a, 2, 0, width, 0.0, limit, 0.6);
            let rb0 = map.add_road("taper_side", &b0, 1, 0, width, 0.0, limit, 0.6 + width);
            let rb = map.add_road("one", &b1, 1, 0, width, 0.0, limit, 0.6);
            map.link(&ra.forward[0], &rb0.forward[0]);
            map.link(&rb0.forward[0], &rb.forward[0]);
            // The ending lane tapers into the single lane where it continues alone.
            let p0 = *map.centerline(&ra.forward[1]).last()?;
            let p1 = *map.centerline(&rb.forward[0]).first()?;
            map.add_lane(
                "taper",
                geom::bezier(p0, rot, p1, rot, 1.0),
                width,
                limit,
                LaneFlags::default(),
            );
            map.link(&ra.forward[1], "taper");
            map.link("taper", &rb.forward[0]);
            let route = vec![
                ra.forward[1].clone(),
                "taper".to_string(),
                rb.forward[0].clone(),
            ];
            let other_lane = map.pieces(&[
                ra.forward[0].clone(),
                rb0.forward[0].clone(),
                rb.forward[0].clone(),
            ]);
            let mut s = 200.0 - ctx.uniform(0.0, 50.0);
            for _ in 0..ctx.int(0, 2) {
                let mut spec = ctx.vehicle(&other_lane, s, 0.0);
                spec.start_speed_mps = limit * ctx.uniform(0.6, 0.9);
                actors.push((
                    order::rank(order::PRIORITY, 250.0 - s),
                    Actor::Moving(Box::new(spec)),
                ));
                s -= ctx.uniform(35.0, 70.0);
            }
            let pieces = map.pieces(&route);
            (
                route,
                pieces,
                200.0 - ctx.uniform(30.0, 60.0),
                limit * ctx.uniform(0.5, 0.8),
                false,
                "lane drop",
            )
        }
        _ => {
            // Pull over onto the shoulder and stop (3), or start from the kerb (4).
            let reference: Vec<Point2> = geom::line([-150.0, 0.0], [250.0, 0.0], 2.0)
                .into_iter()
                .map(rotp)
                .collect();
            let n = ctx.int(1, 2);
            let road = map.add_road("road", &reference, n, ctx.int(0, 1), width, 0.0, limit, 3.5);
            let kerb = road.forward[n - 1].clone();
            let shoulder = 0.5 * width + 1.6;
            let ego_s = ctx.uniform(40.0, 80.0);
            let line = map.centerline(&kerb).to_vec();
            // The kerb strip the ego stops on is a bike lane: paved (drivable) but not a lane
            // for cars, so the labeller still sees the ego leave the car lanes.
            map.add_lane(
                "kerb_bike",
                geom::offset(&line, -shoulder),
                // Touching the kerb lane, so no unpaved gap lies between them.
                2.0 * (shoulder - 0.5 * width),
                limit,
                LaneFlags::default(),
            );
            map.set_kind("kerb_bike", scenario::LaneKind::Bike);
            map.side_by_side(&kerb, "kerb_bike");
            let (pts, v0, stop, variant) = if kind == 3 {
                let s0 = ego_s + ctx.uniform(10.0, 25.0);
                let s1 = s0 + ctx.uniform(30.0, 45.0);
                let mut pts = shift(&line, s0, s1, -shoulder, 0.0);
                // End the path where the car stops.
                let stop_s = s1 + ctx.uniform(5.0, 20.0);
                let mut acc = 0.0;
                let mut cut = pts.len();
                for i in 1..pts.len() {
                    acc += geom::dist(pts[i - 1], pts[i]);
                    if acc > stop_s {
                        cut = i;
                        break;
                    }
                }
                pts.truncate(cut);
                (pts, limit * ctx.uniform(0.4, 0.7), true, "pull over")
            } else {
                let s0 = ego_s + ctx.uniform(5.0, 15.0);
                let s1 = s0 + ctx.uniform(25.0, 40.0);
                (
                    shift(&line, s0, s1, 0.0, -shoulder),
                    0.0,
                    false,
                    "start from kerb",
                )
            };
            let route = vec![kerb.clone()];
            let count = ctx.int(0, 2);
            traffic_on_lane(
                ctx,
                &map,
                &kerb,
                count,
                Some(ego_s),
                ego_order,
                (0.8, 1.0),
                None,
                &[],
                &mut actors,
            );
            (route, vec![(pts, limit)], ego_s, v0, stop, variant)
        }
    };
    let mut ego = ctx.ego(&pieces, ego_s, v0);
    ego.stop_at_end = stop_at_end || ego.stop_at_end;
    Some(Scene {
        family: SceneType::Other,
        variant: variant.to_string(),
        map,
        ego,
        ego_order,
        route,
        actors,
        lights: Vec::new(),
    })
}
