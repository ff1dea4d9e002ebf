//! The route reference line (`FeatureTensors::reference_line`): chained from the ego's
//! projection, route lanes first, resampled by arc length, straight where no lane is.

mod common;

use common::*;
use core::f64::consts::FRAC_PI_2;
use ipc_types::prelude::*;

fn s_of(r: usize) -> f32 {
    (r as f64 - REF_ORIGIN_INDEX as f64) as f32 * REF_SPACING_M as f32
}

#[test]
fn no_lane_gives_the_straight_line_ahead() {
    let f = frame_with_ego(10.0, -3.0, 0.7, 5.0, 0.0);
    let (out, stats) = run(&f);
    assert_eq!(stats.reference_lanes, 0);
    for (r, p) in out.reference_line.iter().enumerate() {
        assert_eq!(*p, [s_of(r), 0.0, 1.0, 0.0], "point {r}");
    }
    assert_eq!(out.reference_mask, [0; N_R]);
}

#[test]
fn two_chained_route_lanes_from_the_ego_projection_then_straight() {
    // ego at (0, 1) heading +x; lanes along y = 0 from x -20 to 30 and 30 to 80, then nothing
    let mut f = frame_with_ego(0.0, 1.0, 0.0, 5.0, 0.0);
    let a = push_lane(&mut f, 1, [-20.0, 0.0], [30.0, 0.0], 6, 1.75);
    let b = push_lane(&mut f, 2, [30.0, 0.0], [80.0, 0.0], 6, 1.75);
    f.lanes[a].on_route = 1;
    f.lanes[b].on_route = 1;
    let (out, stats) = run(&f);
    assert_eq!(stats.reference_lanes, 2);
    for (r, p) in out.reference_line.iter().enumerate() {
        // ego frame: the lane is 1 m to the right
        assert!(
            close(p[0], s_of(r), 1e-4) && close(p[1], -1.0, 1e-4),
            "point {r}: {p:?}"
        );
        assert_eq!((p[2], p[3]), (1.0, 0.0));
        let on_lane = (0.0..=80.0).contains(&s_of(r));
        assert_eq!(
            out.reference_mask[r],
            u8::from(on_lane),
            "point {r} at s {}",
            s_of(r)
        );
    }
    assert_eq!(
        out.reference_mask[REF_ORIGIN_INDEX], 1,
        "the projection is on the lane"
    );
}

#[test]
fn the_route_branch_wins_at_a_split_and_the_line_turns_with_it() {
    // ego heading +x on a lane ending at x = 10; two successors: straight on (not route) and a
    // branch turning left 40 degrees (route)
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 5.0, 0.0);
    let a = push_lane(&mut f, 1, [-20.0, 0.0], [10.0, 0.0], 4, 1.75);
    push_lane(&mut f, 2, [10.0, 0.0], [60.0, 0.0], 4, 1.75);
    let ang = 40f32.to_radians();
    let end = [10.0 + 50.0 * ang.cos(), 50.0 * ang.sin()];
    let c = push_lane(&mut f, 3, [10.0, 0.0], end, 4, 1.75);
    f.lanes[a].on_route = 1;
    f.lanes[c].on_route = 1;
    let (out, stats) = run(&f);
    assert_eq!(stats.reference_lanes, 2);
    // 30 m ahead of the ego: 20 m along the branch
    let r = REF_ORIGIN_INDEX + 15;
    let p = out.reference_line[r];
    let want = [10.0 + 20.0 * ang.cos(), 20.0 * ang.sin()];
    assert!(
        close(p[0], want[0], 1e-3) && close(p[1], want[1], 1e-3),
        "{p:?} want {want:?}"
    );
    assert!(close(p[2], ang.cos(), 1e-5) && close(p[3], ang.sin(), 1e-5));
}

#[test]
fn a_lane_against_the_ego_heading_never_starts_the_line() {
    // the only route lane runs the other way; the ego's own lane (not route) starts the line
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 5.0, 0.0);
    let wrong = push_lane(&mut f, 1, [50.0, 3.5], [-50.0, 3.5], 6, 1.75);
    f.lanes[wrong].on_route = 1;
    push_lane(&mut f, 2, [-50.0, 0.0], [50.0, 0.0], 6, 1.75);
    let (out, stats) = run(&f);
    assert_eq!(stats.reference_lanes, 1);
    let p = out.reference_line[REF_ORIGIN_INDEX + 10];
    assert!(close(p[0], 20.0, 1e-4) && close(p[1], 0.0, 1e-4), "{p:?}");
}

#[test]
fn the_route_lane_beside_the_ego_starts_the_line_with_the_offset_kept() {
    // the ego is in the right lane, the route runs in the left one: the line starts on the
    // route, 3.5 m to the ego's left, so a plan along it changes lane
    let mut f = frame_with_ego(0.0, 0.0, FRAC_PI_2, 0.0, 5.0);
    push_lane(&mut f, 1, [0.0, -50.0], [0.0, 150.0], 8, 1.75);
    let left = push_lane(&mut f, 2, [-3.5, -50.0], [-3.5, 150.0], 8, 1.75);
    f.lanes[left].on_route = 1;
    let (out, _) = run(&f);
    let p = out.reference_line[REF_ORIGIN_INDEX];
    assert!(close(p[0], 0.0, 1e-4) && close(p[1], 3.5, 1e-4), "{p:?}");
}

#[test]
fn a_curve_is_sampled_by_arc_length() {
    // a quarter circle of radius 30 m turning left from the ego, as a 64-point polyline
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 5.0, 0.0);
    let n = LANE_POINTS;
    let pts: Vec<[f32; 2]> = (0..n)
        .map(|k| {
            let t = FRAC_PI_2 * k as f64 / (n - 1) as f64;
            [(30.0 * t.sin()) as f32, (30.0 - 30.0 * t.cos()) as f32]
        })
        .collect();
    let i = f.lane_count as usize;
    set_polyline(&mut f.lanes[i].centerline, &pts);
    f.lanes[i].lane_id = 9;
    f.lanes[i].on_route = 1;
    f.lane_count += 1;
    let (out, _) = run(&f);
    let arc = 30.0 * FRAC_PI_2;
    for r in REF_ORIGIN_INDEX..N_R {
        let s = f64::from(s_of(r));
        if s > arc - 1.0 {
            break;
        }
        // the polyline's chords are 1.5 % shorter than the arc at most
        let p = out.reference_line[r];
        let dist = (f64::from(p[0]).powi(2) + (f64::from(p[1]) - 30.0).powi(2)).sqrt();
        assert!(
            (dist - 30.0).abs() < 0.02,
            "point {r} off the circle: {dist}"
        );
        let t = (f64::from(p[0]) / 30.0).asin();
        assert!(
            (30.0 * t - s).abs() < 0.05 * s.max(1.0),
            "point {r}: arc {} vs {s}",
            30.0 * t
        );
    }
}

/// Two parallel lanes along +x from x = -50 to 250: lane 1 at y = 0, lane 2 at y = 3.5, with
/// route indices `k1` and `k2` (both on the route where given); the ego heading +x.
fn two_lanes_side_by_side(ego: [f64; 2], k1: u8, k2: u8) -> Box<PerceptionFrame> {
    two_lanes_side_by_side_heading(ego, 0.0, k1, k2)
}

fn two_lanes_side_by_side_heading(
    ego: [f64; 2],
    heading: f64,
    k1: u8,
    k2: u8,
) -> Box<PerceptionFrame> {
    let mut f = frame_with_ego(ego[0], ego[1], heading, 10.0, 0.0);
    let a = push_lane(&mut f, 1, [-50.0, 0.0], [250.0, 0.0], 31, 1.75);
    let b = push_lane(&mut f, 2, [-50.0, 3.5], [250.0, 3.5], 31, 1.75);
    for (i, k) in [(a, k1), (b, k2)] {
        f.lanes[i].on_route = 1;
        f.lanes[i].route_index = k;
    }
    f
}

/// The line's point `s` metres along (a multiple of the spacing), in the map frame (the ego at
/// `ego`, heading +x).
fn map_point(out: &FeatureTensors, ego: [f64; 2], s: f64) -> [f64; 2] {
    map_point_heading(out, ego, 0.0, s)
}

fn map_point_heading(out: &FeatureTensors, ego: [f64; 2], heading: f64, s: f64) -> [f64; 2] {
    let r = REF_ORIGIN_INDEX + (s / REF_SPACING_M).round() as usize;
    let p = out.reference_line[r];
    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
    let (sin, cos) = heading.sin_cos();
    [ego[0] + cos * x - sin * y, ego[1] + sin * x + cos * y]
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

#[test]
fn the_line_changes_lanes_where_the_route_goes_on_in_the_lane_beside() {
    let ego = [0.0, 0.0];
    let (out, _) = run(&two_lanes_side_by_side(ego, 1, 2));
    let len = tensorizer::TensorizerConfig::default().lane_change_m;
    // a smoothstep from y = 0 at the ego to y = 3.5 at x = `len`, then on lane 2; resampled by
    // its own arc length, a little shorter in x than along the lanes
    for s in [0.0, 10.0, 24.0, 40.0, 60.0, 90.0] {
        let p = map_point(&out, ego, s);
        let want = 3.5 * smoothstep(p[0] / len);
        assert!(p[0] <= s + 1e-3 && p[0] > s - 0.2, "at s {s}: {p:?}");
        assert!((p[1] - want).abs() < 1e-3, "at s {s}: {p:?}, want y {want}");
    }
    // consecutive points one spacing apart along the curve, as the contract asks
    for r in 1..N_R {
        let (a, b) = (out.reference_line[r - 1], out.reference_line[r]);
        let d = f64::from((b[0] - a[0]).hypot(b[1] - a[1]));
        assert!((d - REF_SPACING_M).abs() < 1e-3, "points {r}: {d}");
    }
    // the direction turns towards lane 2 mid-way (slope 1.5 * 3.5 / len) and back along +x
    let mid = out.reference_line[REF_ORIGIN_INDEX + (0.5 * len / REF_SPACING_M) as usize];
    let slope = f64::from(mid[3] / mid[2]);
    assert!((slope - 1.5 * 3.5 / len).abs() < 2e-3, "slope {slope}");
    let after = out.reference_line[REF_ORIGIN_INDEX + ((len + 10.0) / REF_SPACING_M) as usize];
    assert!(
        after[3].abs() < 1e-6 && (after[2] - 1.0).abs() < 1e-6,
        "{after:?}"
    );
    assert!(
        out.reference_mask[REF_ORIGIN_INDEX..]
            .iter()
            .take(100)
            .all(|&m| m == 1)
    );
}

#[test]
fn a_lane_change_is_the_same_curve_from_where_the_ego_has_got_to() {
    let len = tensorizer::TensorizerConfig::default().lane_change_m;
    // the ego 20 m on, on the curve (u = 20 / len), and at the mirrored place nearer lane 2
    // (u = 1 - 20 / len): the line from there is the rest of the smoothstep from its phase
    let y = 3.5 * smoothstep(20.0 / len);
    for (ego, u0) in [([20.0, y], 20.0 / len), ([20.0, 3.5 - y], 1.0 - 20.0 / len)] {
        let (out, _) = run(&two_lanes_side_by_side(ego, 1, 2));
        assert!(
            (map_point(&out, ego, 0.0)[1] - ego[1]).abs() < 1e-3,
            "the line starts at the ego"
        );
        for s in [10.0, 20.0, len] {
            let p = map_point(&out, ego, s);
            let want = 3.5 * smoothstep(u0 + (p[0] - ego[0]) / len);
            assert!(
                (p[1] - want).abs() < 1e-3,
                "from {ego:?}, s {s}: {p:?} want y {want}"
            );
        }
    }
}

#[test]
fn a_lane_change_holds_with_the_ego_heading_well_off_the_lanes() {
    // mid-change, the ego turned 0.45 rad (26 degrees) towards lane 2 or away from it: the foot
    // on lane 2 lies 1.3 m ahead or behind along the ego's heading, yet the line is still the rest
    // of the curve
    let len = tensorizer::TensorizerConfig::default().lane_change_m;
    let u0 = 0.25;
    let ego = [u0 * len, 3.5 * smoothstep(u0)];
    for heading in [0.45, -0.45] {
        let (out, _) = run(&two_lanes_side_by_side_heading(ego, heading, 1, 2));
        let end = map_point_heading(&out, ego, heading, 1.2 * len);
        assert!(
            (end[1] - 3.5).abs() < 0.05,
            "heading {heading}: the line ends on lane 2, got {end:?}"
        );
        let p = map_point_heading(&out, ego, heading, 10.0);
        let want = 3.5 * smoothstep(u0 + (p[0] - ego[0]) / len);
        assert!(
            (p[1] - want).abs() < 0.05,
            "heading {heading}: {p:?} want y {want}"
        );
    }
}

#[test]
fn no_lane_change_without_the_route_order_or_against_it_or_when_switched_off() {
    let ego = [0.0, 0.0];
    // the order unknown (route_index 0), the route coming from lane 2 (the ego is on its later
    // lane already), or lane changes switched off: the line stays on the ego's lane
    let cases: [(u8, u8, f64); 3] = [(0, 0, 50.0), (2, 1, 50.0), (1, 2, 0.0)];
    for (k1, k2, len) in cases {
        let f = two_lanes_side_by_side(ego, k1, k2);
        let mut out = FeatureTensors::boxed_zeroed();
        let config = tensorizer::TensorizerConfig {
            lane_change_m: len,
            ..Default::default()
        };
        tensorizer::Tensorizer::new(config)
            .tensorize(&f, &mut out)
            .expect("valid frame");
        for s in [0.0, 30.0, 80.0] {
            let p = map_point(&out, ego, s);
            assert!(
                p[1].abs() < 1e-4,
                "route {k1}, {k2}, length {len}: at s {s} {p:?}"
            );
        }
    }
}
