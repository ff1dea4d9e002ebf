//! Boundaries derived for lanes a map draws without them (centreline-only maps): side by side
//! lanes meet halfway, kerb-side edges and lone lanes get the documented default, drawn
//! boundaries are kept as they are.

mod common;
use common::*;
use scenario::{DEFAULT_HALF_LANE_WIDTH_M, LaneGraph, LaneKind, SHARED_BOUNDARY_MAX_SPACING_M};

/// Lateral offset of every point of `b` from the line y = `y0` (all lanes here run along x).
fn offsets(b: &[[f64; 2]], y0: f64) -> Vec<f64> {
    b.iter().map(|p| p[1] - y0).collect()
}

fn assert_all_near(values: &[f64], expected: f64, what: &str) {
    for (k, v) in values.iter().enumerate() {
        assert!(
            (v - expected).abs() < 1e-9,
            "{what}: point {k} at {v:.3} m, expected {expected:.3} m"
        );
    }
}

#[test]
fn side_by_side_lanes_meet_halfway_and_kerb_sides_get_the_default() {
    // Two eastbound lanes 4.4 m apart, a westbound one 4.0 m left of the upper one, and a
    // lone lane 12 m further (beyond the shared-boundary spacing).
    let lanes = vec![
        lane("a", line([0.0, 0.0], [60.0, 0.0], 12), &[], &[]),
        lane("b", line([0.0, 4.4], [60.0, 4.4], 12), &[], &[]),
        lane("c", line([60.0, 8.4], [0.0, 8.4], 12), &[], &[]),
        lane("d", line([0.0, 20.4], [60.0, 20.4], 12), &[], &[]),
    ];
    let graph = LaneGraph::from_lanes(&lanes);
    let (al, ar) = graph.boundaries(0);
    assert_all_near(&offsets(&al, 0.0), 2.2, "a left (halfway to b)");
    assert_all_near(
        &offsets(&ar, 0.0),
        -DEFAULT_HALF_LANE_WIDTH_M,
        "a right (kerb)",
    );
    let (bl, br) = graph.boundaries(1);
    assert_all_near(
        &offsets(&bl, 4.4),
        2.0,
        "b left (halfway to the opposite lane c)",
    );
    assert_all_near(&offsets(&br, 4.4), -2.2, "b right (halfway to a)");
    // c runs west: its left is south (towards b), its right north (towards d, too far).
    let (cl, cr) = graph.boundaries(2);
    assert_all_near(&offsets(&cl, 8.4), -2.0, "c left (halfway to b)");
    assert_all_near(
        &offsets(&cr, 8.4),
        DEFAULT_HALF_LANE_WIDTH_M,
        "c right (d is 12 m away)",
    );
    const { assert!(12.0 > SHARED_BOUNDARY_MAX_SPACING_M) };
    let (dl, dr) = graph.boundaries(3);
    assert_all_near(&offsets(&dl, 20.4), DEFAULT_HALF_LANE_WIDTH_M, "d left");
    assert_all_near(&offsets(&dr, 20.4), -DEFAULT_HALF_LANE_WIDTH_M, "d right");
}

#[test]
fn close_lanes_other_kinds_crossing_and_drawn_boundaries_are_left_alone() {
    let mut bike = lane("bike", line([0.0, 3.0], [60.0, 3.0], 12), &[], &[]);
    bike.kind = LaneKind::Bike;
    let mut drawn = lane("drawn", line([0.0, -4.0], [60.0, -4.0], 12), &[], &[]);
    drawn.left_boundary = Some(line([0.0, -2.5], [60.0, -2.5], 2));
    drawn.right_boundary = Some(line([0.0, -5.5], [60.0, -5.5], 2));
    let lanes = vec![
        lane("a", line([0.0, 0.0], [60.0, 0.0], 12), &[], &[]),
        bike,
        // A crossing lane (90 degrees) and a merging one 1 m away: neither shares a boundary.
        lane("cross", line([30.0, -30.0], [30.0, 30.0], 12), &[], &[]),
        lane("merge", line([0.0, 1.0], [20.0, 1.0], 4), &[], &[]),
        drawn,
    ];
    let graph = LaneGraph::from_lanes(&lanes);
    let (al, ar) = graph.boundaries(0);
    assert_all_near(&offsets(&al, 0.0), DEFAULT_HALF_LANE_WIDTH_M, "a left");
    // a's right neighbour is the drawn lane's centreline, 4 m away: halfway is 2 m.
    assert_all_near(
        &offsets(&ar, 0.0),
        -2.0,
        "a right (halfway to the drawn lane)",
    );
    let (dl, dr) = graph.boundaries(4);
    assert_eq!(Some(dl), lanes[4].left_boundary.clone());
    assert_eq!(Some(dr), lanes[4].right_boundary.clone());
}
