//! Hand-built scenarios for the label tests.
#![allow(dead_code)]

use scenario::{Agent, AgentType, Lane, LaneKind, Point2, Scenario};

pub const DT_S: f64 = 0.1;

pub fn lane(id: &str, centerline: Vec<Point2>, succ: &[&str], pred: &[&str]) -> Lane {
    Lane {
        id: id.to_string(),
        kind: LaneKind::Vehicle,
        centerline,
        left_boundary: None,
        right_boundary: None,
        successors: succ.iter().map(|s| s.to_string()).collect(),
        predecessors: pred.iter().map(|s| s.to_string()).collect(),
        left_neighbors: Vec::new(),
        right_neighbors: Vec::new(),
        speed_limit_mps: Some(13.9),
        is_intersection: Some(false),
        is_roundabout: None,
    }
}

/// Points of a circular arc around `c` from angle `a0` to `a1` (radians), `n` segments.
pub fn arc(c: Point2, r: f64, a0: f64, a1: f64, n: usize) -> Vec<Point2> {
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect()
}

pub fn line(a: Point2, b: Point2, n: usize) -> Vec<Point2> {
    (0..=n)
        .map(|i| {
            let f = i as f64 / n as f64;
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect()
}

/// An agent following `path` at constant `speed_mps` from arc length 0, valid everywhere.
pub fn agent_on_path(
    id: &str,
    t: AgentType,
    path: &[Point2],
    speed_mps: f64,
    steps: usize,
) -> Agent {
    let mut a = Agent {
        id: id.to_string(),
        agent_type: t,
        length_m: 4.5,
        width_m: 2.0,
        size_is_default: false,
        x: Vec::new(),
        y: Vec::new(),
        heading: Vec::new(),
        vx: Vec::new(),
        vy: Vec::new(),
        valid: Vec::new(),
    };
    for k in 0..steps {
        let s = speed_mps * k as f64 * DT_S;
        let (p, h) = scenario::polyline_point_at(path, s).expect("path has points");
        a.x.push(p[0]);
        a.y.push(p[1]);
        a.heading.push(h);
        a.vx.push(speed_mps * h.cos());
        a.vy.push(speed_mps * h.sin());
        a.valid.push(true);
    }
    a
}

pub fn scenario(agents: Vec<Agent>, lanes: Vec<Lane>, route: Option<Vec<&str>>) -> Scenario {
    let num_steps = agents[0].valid.len();
    let s = Scenario {
        format: scenario::FORMAT_NAME.to_string(),
        version: scenario::FORMAT_VERSION,
        id: "test".to_string(),
        source: "test".to_string(),
        license: "none".to_string(),
        dt_s: DT_S,
        num_steps,
        ego_index: 0,
        agents,
        lanes,
        road_edges: Vec::new(),
        drivable_areas: vec![],
        crosswalks: Vec::new(),
        route: route.map(|r| r.iter().map(|s| s.to_string()).collect()),
        traffic_lights: Vec::new(),
    };
    s.validate().expect("hand-built scenario is valid");
    s
}

/// A four-way-like junction: approach lane `in` along +x ending at (0, 0), connectors `left`
/// (quarter circle r=12 to (12, 12) heading +y), `straight` (to (24, 0)) and `right` (quarter
/// circle to (12, -12) heading -y), each flagged `is_intersection`, and exit lanes.
pub fn junction_lanes(flag: Option<bool>) -> Vec<Lane> {
    let mut v = vec![
        lane(
            "in",
            line([-60.0, 0.0], [0.0, 0.0], 12),
            &["left", "straight", "right"],
            &[],
        ),
        lane(
            "left",
            arc([0.0, 12.0], 12.0, -std::f64::consts::FRAC_PI_2, 0.0, 12),
            &["out_left"],
            &["in"],
        ),
        lane(
            "straight",
            line([0.0, 0.0], [24.0, 0.0], 8),
            &["out_straight"],
            &["in"],
        ),
        lane(
            "right",
            arc([0.0, -12.0], 12.0, std::f64::consts::FRAC_PI_2, 0.0, 12),
            &["out_right"],
            &["in"],
        ),
        lane(
            "out_left",
            line([12.0, 12.0], [12.0, 80.0], 10),
            &[],
            &["left", "cross"],
        ),
        lane(
            "out_straight",
            line([24.0, 0.0], [90.0, 0.0], 10),
            &[],
            &["straight"],
        ),
        lane(
            "out_right",
            line([12.0, -12.0], [12.0, -80.0], 10),
            &[],
            &["right"],
        ),
        // A crossing road (south to north) whose connector crosses all three movements.
        lane(
            "cross_in",
            line([12.0, -60.0], [12.0, -14.0], 8),
            &["cross"],
            &[],
        ),
        lane(
            "cross",
            line([12.0, -14.0], [12.0, 12.0], 8),
            &["out_left"],
            &["cross_in"],
        ),
    ];
    for l in v.iter_mut() {
        if ["left", "straight", "right", "cross"].contains(&l.id.as_str()) {
            l.is_intersection = flag.or(Some(true));
        } else if flag.is_none() {
            l.is_intersection = None;
        }
    }
    v
}

/// Concatenates lane centrelines by id into one path.
pub fn path_of(lanes: &[Lane], ids: &[&str]) -> Vec<Point2> {
    let mut out: Vec<Point2> = Vec::new();
    for id in ids {
        let l = lanes.iter().find(|l| l.id == *id).expect("lane exists");
        for p in &l.centerline {
            if out
                .last()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-6)
            {
                out.push(*p);
            }
        }
    }
    out
}
