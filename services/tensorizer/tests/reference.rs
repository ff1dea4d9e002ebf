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
