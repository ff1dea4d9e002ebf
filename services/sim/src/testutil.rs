//! Hand-built scenarios for the tests: a straight two-lane road along +x.

use scenario::{Agent, AgentType, Lane, LaneKind, Scenario};

pub const LANE_WIDTH_M: f64 = 3.6;

/// A lane along +x at lateral `y`, from `x0` to `x1`.
pub fn straight_lane(id: &str, y: f64, x0: f64, x1: f64, limit: Option<f64>) -> Lane {
    let n = ((x1 - x0) / 5.0).ceil() as usize;
    let line = |off: f64| {
        (0..=n)
            .map(|i| [x0 + (x1 - x0) * i as f64 / n as f64, y + off])
            .collect::<Vec<_>>()
    };
    Lane {
        id: id.to_string(),
        kind: LaneKind::Vehicle,
        centerline: line(0.0),
        left_boundary: Some(line(0.5 * LANE_WIDTH_M)),
        right_boundary: Some(line(-0.5 * LANE_WIDTH_M)),
        successors: vec![],
        predecessors: vec![],
        left_neighbors: vec![],
        right_neighbors: vec![],
        speed_limit_mps: limit,
        is_intersection: Some(false),
        is_roundabout: None,
    }
}

/// An agent track from per-step (x, y, heading, speed) with velocity along the heading.
pub fn agent(
    id: &str,
    kind: AgentType,
    length: f64,
    width: f64,
    states: &[(f64, f64, f64, f64)],
) -> Agent {
    Agent {
        id: id.to_string(),
        agent_type: kind,
        length_m: length,
        width_m: width,
        size_is_default: false,
        x: states.iter().map(|s| s.0).collect(),
        y: states.iter().map(|s| s.1).collect(),
        heading: states.iter().map(|s| s.2).collect(),
        vx: states.iter().map(|s| s.3 * s.2.cos()).collect(),
        vy: states.iter().map(|s| s.3 * s.2.sin()).collect(),
        valid: vec![true; states.len()],
    }
}

/// Two lanes (right "r" at y = 0, left "l" at y = 3.6) from x = -50 to 600, the ego logged at
/// `ego_speed` along y = 0 from x = 0 (box centre), plus `others`.
pub fn two_lane_road(
    steps: usize,
    ego_speed: f64,
    limit: Option<f64>,
    others: Vec<Agent>,
) -> Scenario {
    let mut right = straight_lane("r", 0.0, -50.0, 600.0, limit);
    let mut left = straight_lane("l", LANE_WIDTH_M, -50.0, 600.0, limit);
    right.left_neighbors = vec!["l".into()];
    left.right_neighbors = vec!["r".into()];
    let ego_states: Vec<_> = (0..steps)
        .map(|t| (ego_speed * 0.1 * t as f64, 0.0, 0.0, ego_speed))
        .collect();
    let mut agents = vec![agent("ego", AgentType::Vehicle, 5.176, 2.297, &ego_states)];
    agents.extend(others);
    Scenario {
        format: scenario::FORMAT_NAME.into(),
        version: scenario::FORMAT_VERSION,
        id: "test-road".into(),
        source: "test".into(),
        license: String::new(),
        dt_s: 0.1,
        num_steps: steps,
        ego_index: 0,
        agents,
        lanes: vec![right, left],
        road_edges: vec![],
        drivable_areas: vec![],
        crosswalks: vec![],
        route: Some(vec!["r".into()]),
        traffic_lights: Vec::new(),
    }
}
