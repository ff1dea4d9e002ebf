//! FrameBuilder on hand-built scenarios (hand-computed values) and on every step of every real
//! scenario in `../shared/data/real/` (every frame must validate).

use ipc_types::prelude::*;
use perception_adapter::{
    BuildError, EgoDynamics, EgoInput, FrameBuilder, FrameBuilderConfig, lane_id_of, track_id_of,
};
use scenario::{Agent, AgentType, Lane, LaneKind, Scenario};

const N: usize = 40;

fn agent(id: &str, t: AgentType, f: impl Fn(usize) -> Option<[f64; 5]>) -> Agent {
    let mut a = Agent {
        id: id.into(),
        agent_type: t,
        length_m: 4.0,
        width_m: 1.8,
        size_is_default: false,
        x: vec![f64::NAN; N],
        y: vec![f64::NAN; N],
        heading: vec![f64::NAN; N],
        vx: vec![f64::NAN; N],
        vy: vec![f64::NAN; N],
        valid: vec![false; N],
    };
    for k in 0..N {
        if let Some([x, y, h, vx, vy]) = f(k) {
            (a.x[k], a.y[k], a.heading[k], a.vx[k], a.vy[k], a.valid[k]) = (x, y, h, vx, vy, true);
        }
    }
    a
}

fn lane(id: &str, points: Vec<[f64; 2]>) -> Lane {
    Lane {
        id: id.into(),
        kind: LaneKind::Vehicle,
        centerline: points,
        left_boundary: None,
        right_boundary: None,
        successors: vec![],
        predecessors: vec![],
        left_neighbors: vec![],
        right_neighbors: vec![],
        speed_limit_mps: Some(13.4),
        is_intersection: Some(false),
        is_roundabout: None,
    }
}

/// The ego drives along +x at 10 m/s from x = 0 and speeds up at 1 m/s^2 from step 20.
fn straight_scenario() -> Scenario {
    let ego = agent("ego", AgentType::Vehicle, |k| {
        let (v, x) = if k <= 20 {
            (10.0, k as f64)
        } else {
            let s = (k - 20) as f64 * 0.1;
            (10.0 + s, 20.0 + 10.0 * s + 0.5 * s * s)
        };
        Some([x, 0.0, 0.0, v, 0.0])
    });
    Scenario {
        format: scenario::FORMAT_NAME.into(),
        version: scenario::FORMAT_VERSION,
        id: "hand".into(),
        source: "test".into(),
        license: String::new(),
        dt_s: 0.1,
        num_steps: N,
        ego_index: 0,
        agents: vec![ego],
        lanes: vec![lane(
            "101",
            (0..=200).map(|k| [k as f64 - 50.0, 0.0]).collect(),
        )],
        road_edges: vec![(0..150).map(|k| [k as f64 - 50.0, 5.0]).collect()],
        drivable_areas: vec![],
        crosswalks: vec![vec![[30.0, -4.0], [33.0, -4.0], [33.0, 4.0], [30.0, 4.0]]],
        route: None,
        traffic_lights: Vec::new(),
    }
}

fn built(s: &Scenario, t: usize) -> (Box<PerceptionFrame>, perception_adapter::FrameStats) {
    let mut b = FrameBuilder::new(s, FrameBuilderConfig::default()).expect("valid scenario");
    let mut f = PerceptionFrame::boxed_zeroed();
    let stats = b.build_logged(t, t as u64 + 1, &mut f).expect("frame");
    validate_perception_frame(&f, None).expect("validates");
    (f, stats)
}

#[test]
fn ego_history_validity_and_header() {
    let s = straight_scenario();
    let (f, _) = built(&s, 5);
    // steps 5-19 back do not exist yet: 14 invalid slots, then steps 0..=5
    assert_eq!(f.ego.history_valid[..T_H - 6], [0; T_H - 6]);
    assert_eq!(f.ego.history_valid[T_H - 6..], [1; 6]);
    assert_eq!(f.ego.history[T_H - 1].x, 5.0);
    assert_eq!(f.ego.history[T_H - 6].x, 0.0);
    assert_eq!(f.header.frame_id, 6);
    assert_eq!(f.header.scenario_time_us, 500_000);
    assert_eq!(f.header.contract_hash, contract_hash());
    assert_ne!(
        f.header.flags & flags::ROUTE_DERIVED,
        0,
        "no route in the file"
    );
    assert_eq!((f.ego.length_m, f.ego.width_m), (4.0, 1.8));
}

#[test]
fn acceleration_by_backward_differences() {
    let s = straight_scenario();
    let (f, _) = built(&s, 30);
    assert!((f.ego.ax_mps2 - 1.0).abs() < 1e-9, "ax {}", f.ego.ax_mps2);
    assert_eq!(f.ego.ay_mps2, 0.0);
    assert_eq!(f.ego.yaw_rate_radps, 0.0);
    assert_eq!(f.ego.steering_rad, 0.0);
    // causal: at step 20 the speed-up has not happened yet
    let (g, _) = built(&s, 20);
    assert_eq!(g.ego.ax_mps2, 0.0);
}

#[test]
fn yaw_rate_and_bicycle_steering_on_a_circle() {
    // 10 m/s on a circle of radius 50 m: yaw rate 0.2 rad/s, steering atan(3.089 / 50)
    let mut s = straight_scenario();
    let w = 0.2;
    s.agents[0] = agent("ego", AgentType::Vehicle, |k| {
        let th = w * k as f64 * 0.1;
        let h = th + core::f64::consts::FRAC_PI_2;
        Some([
            50.0 * th.cos(),
            50.0 * th.sin(),
            h,
            10.0 * h.cos(),
            10.0 * h.sin(),
        ])
    });
    let (f, _) = built(&s, 25);
    assert!(
        (f.ego.yaw_rate_radps - 0.2).abs() < 1e-9,
        "{}",
        f.ego.yaw_rate_radps
    );
    let want = (3.089f64 / 50.0).atan();
    assert!(
        (f.ego.steering_rad - want).abs() < 1e-9,
        "{} vs {want}",
        f.ego.steering_rad
    );
    // velocity turns at 0.2 rad/s: centripetal 2 m/s^2 to the left, none along the heading
    assert!((f.ego.ay_mps2 - 2.0).abs() < 0.01, "ay {}", f.ego.ay_mps2);
    assert!(f.ego.ax_mps2.abs() < 1e-9, "ax {}", f.ego.ax_mps2);
}

#[test]
fn route_lanes_carry_their_place_in_the_route() {
    // lanes 102 (beside, 3.5 m left) and 101 in that order, 103 off the route: a lane change
    // from 102 to 101 as the tensorizer reads it (route_index 1, 2; 0 off the route)
    let mut s = straight_scenario();
    let shifted = |id: &str, dy: f64| {
        let mut l = s.lanes[0].clone();
        l.id = id.into();
        l.centerline.iter_mut().for_each(|p| p[1] += dy);
        l
    };
    let (left, far) = (shifted("102", 3.5), shifted("103", -3.5));
    s.lanes.push(left);
    s.lanes.push(far);
    s.route = Some(vec!["102".into(), "101".into()]);
    let (f, _) = built(&s, 10);
    let mut got: Vec<(u64, u8, u8)> = f.lanes[..f.lane_count as usize]
        .iter()
        .map(|l| (l.lane_id, l.on_route, l.route_index))
        .collect();
    got.sort_unstable();
    assert_eq!(got, vec![(101, 1, 2), (102, 1, 1), (103, 0, 0)]);
}

#[test]
fn map_content_route_resampling_and_chunks() {
    let s = straight_scenario();
    let (f, stats) = built(&s, 10);
    // the 201-point lane is resampled to 64 points, ends kept
    assert_eq!(f.lane_count, 1);
    let l = &f.lanes[0];
    assert_eq!(l.lane_id, 101);
    assert_eq!(l.centerline.count as usize, LANE_POINTS);
    assert_eq!(l.centerline.points[0], [-50.0, 0.0]);
    assert_eq!(l.centerline.points[LANE_POINTS - 1], [150.0, 0.0]);
    assert_eq!(l.left_boundary.count, 0);
    assert_eq!(l.on_route, 1, "derived route follows the ego");
    assert_eq!(l.route_index, 1, "the derived route's first lane");
    assert_eq!((l.has_speed_limit, l.speed_limit_mps), (1, 13.4));
    assert_eq!(l.is_intersection, tristate::NO);
    // the road edge (150 points) in chunks of 64 sharing ends: 0-63, 63-126, 126-149
    assert_eq!(stats.road_edges_sent, 3);
    assert_eq!(f.crosswalk_count, 1);
    assert_eq!(f.crosswalks[0].count, 4);
    assert!(!stats.truncated);
}

#[test]
fn agents_statics_and_parked_vehicles() {
    let mut s = straight_scenario();
    // a cone, a car parked 4 m off the lane, a car stopped in the lane, a pedestrian seen late
    s.agents.push(agent("cone", AgentType::Static, |_| {
        Some([15.0, 3.0, 0.0, 0.0, 0.0])
    }));
    s.agents.push(agent("parked", AgentType::Vehicle, |_| {
        Some([25.0, -4.0, 0.0, 0.0, 0.0])
    }));
    s.agents.push(agent("queue", AgentType::Vehicle, |_| {
        Some([40.0, 0.2, 0.0, 0.0, 0.0])
    }));
    s.agents.push(agent("ped", AgentType::Pedestrian, |k| {
        (k >= 8).then_some([12.0, 6.0, 0.0, 0.0, 1.0])
    }));
    s.agents.push(agent("gone", AgentType::Cyclist, |k| {
        (k < 5).then_some([1.0, 1.0, 0.0, 0.0, 0.0])
    }));
    let (f, stats) = built(&s, 10);
    assert_eq!(stats.parked_vehicles, 1);
    assert_eq!(f.static_count, 2);
    // nearest first from the ego at x = 10: cone (5.8 m), parked car (15.5 m)
    assert_eq!(f.statics[0].track_id, track_id_of(1));
    assert_eq!(f.statics[0].kind, static_kind::BARRIER);
    assert_eq!(f.statics[1].kind, static_kind::PARKED_VEHICLE);
    // agents: pedestrian (6.3 m), queued car (30 m); the cyclist is not observed now
    assert_eq!(f.agent_count, 2);
    assert_eq!(f.agents[0].track_id, track_id_of(4));
    assert_eq!(f.agents[0].agent_type, agent_type::PEDESTRIAN);
    assert_eq!(f.agents[0].history_valid[T_H - 3..], [1, 1, 1]);
    assert_eq!(f.agents[0].history_valid[..T_H - 3], [0; T_H - 3]);
    assert_eq!(f.agents[1].track_id, track_id_of(3));
}

#[test]
fn more_agents_than_capacity_keeps_the_nearest_and_flags_truncated() {
    let mut s = straight_scenario();
    for k in 0..(FRAME_AGENTS + 10) {
        let x = 10.0 + 1.0 + k as f64 * 0.5;
        s.agents
            .push(agent(&format!("a{k}"), AgentType::Vehicle, move |_| {
                Some([x, 0.0, 0.0, 5.0, 0.0])
            }));
    }
    let (f, stats) = built(&s, 10);
    assert!(stats.truncated);
    assert_ne!(f.header.flags & flags::TRUNCATED, 0);
    assert_eq!(f.agent_count as usize, FRAME_AGENTS);
    assert_eq!(stats.agents_observed as usize, FRAME_AGENTS + 10);
    assert_eq!(
        f.agents[FRAME_AGENTS - 1].track_id,
        track_id_of(FRAME_AGENTS)
    );
}

#[test]
fn external_ego_history_replaces_the_log() {
    let s = straight_scenario();
    let mut b = FrameBuilder::new(&s, FrameBuilderConfig::default()).expect("valid");
    let mut f = PerceptionFrame::boxed_zeroed();
    // a simulated ego 3 m left of the logged one, 3 states known
    let hist: Vec<MapState> = (0..3)
        .map(|k| MapState {
            x: 8.0 + k as f64,
            y: 3.0,
            heading: 0.0,
            vx: 10.0,
            vy: 0.0,
        })
        .collect();
    let input = EgoInput {
        history: &hist,
        dynamics: None,
    };
    b.build(10, 1, &input, &mut f).expect("frame");
    validate_perception_frame(&f, None).expect("validates");
    assert_eq!(f.ego.history[T_H - 1].y, 3.0);
    assert_eq!(f.ego.history_valid[T_H - 4..], [0, 1, 1, 1]);
    let dyn_in = EgoInput {
        history: &hist,
        dynamics: Some(EgoDynamics {
            ax_mps2: -2.0,
            ay_mps2: 0.0,
            yaw_rate_radps: 0.1,
            steering_rad: 0.03,
        }),
    };
    b.build(10, 2, &dyn_in, &mut f).expect("frame");
    assert_eq!((f.ego.ax_mps2, f.ego.steering_rad), (-2.0, 0.03));
    let bad = [MapState {
        x: f64::NAN,
        ..MapState::default()
    }];
    assert!(matches!(
        b.build(
            10,
            3,
            &EgoInput {
                history: &bad,
                dynamics: None
            },
            &mut f
        ),
        Err(BuildError::BadEgoHistory(_))
    ));
    assert!(matches!(
        b.build_logged(N, 4, &mut f),
        Err(BuildError::StepOutOfRange { .. })
    ));
}

#[test]
fn each_lane_carries_its_light_of_the_step() {
    let mut s = straight_scenario();
    s.lanes
        .push(lane("102", (0..=20).map(|k| [k as f64, 3.5]).collect()));
    // lane 102 red for the first 10 steps, then green; lane 101 has no light
    s.traffic_lights = vec![scenario::TrafficLight {
        lane_id: "102".into(),
        state: (0..N)
            .map(|t| {
                if t < 10 {
                    scenario::LightState::Red
                } else {
                    scenario::LightState::Green
                }
            })
            .collect(),
    }];
    let light_of = |f: &PerceptionFrame, id: &str| {
        f.lanes[..f.lane_count as usize]
            .iter()
            .find(|l| l.lane_id == lane_id_of(id))
            .map(|l| l.traffic_light)
    };
    let (f, _) = built(&s, 5);
    assert_eq!(light_of(&f, "102"), Some(traffic_light::RED));
    assert_eq!(light_of(&f, "101"), Some(traffic_light::UNKNOWN));
    let (f, _) = built(&s, 25);
    assert_eq!(light_of(&f, "102"), Some(traffic_light::GREEN));
    // a light on a lane the map does not have is refused with the field named
    s.traffic_lights[0].lane_id = "999".into();
    match FrameBuilder::new(&s, FrameBuilderConfig::default()) {
        Err(e) => assert!(e.to_string().contains("traffic_lights[0].lane_id"), "{e}"),
        Ok(_) => panic!("a light on an unknown lane was accepted"),
    }
}

#[test]
fn ids() {
    assert_eq!(lane_id_of("56224135"), 56224135);
    assert_ne!(lane_id_of("lane-a"), lane_id_of("lane-b"));
    assert_ne!(lane_id_of("0"), 0);
    assert_eq!(track_id_of(0), 1);
    assert_eq!(
        perception_adapter::agent_index_of(track_id_of(41)),
        Some(41)
    );
    assert_eq!(perception_adapter::agent_index_of(0), None);
}

#[test]
fn every_frame_of_every_real_scenario_validates() {
    let paths = test_support::real_scenarios();
    let mut frame = PerceptionFrame::boxed_zeroed();
    for p in &paths {
        let s = Scenario::load(p).expect("loads");
        let mut b = FrameBuilder::new(&s, FrameBuilderConfig::default()).expect("valid");
        let mut prev: Option<Header> = None;
        let mut on_route_frames = 0;
        for t in 0..s.num_steps {
            let stats = b
                .build_logged(t, t as u64 + 1, &mut frame)
                .expect("frame builds");
            validate_perception_frame(&frame, prev.as_ref())
                .unwrap_or_else(|e| panic!("{} step {t}: {e}", p.display()));
            assert!(
                stats.lanes_sent > 0,
                "{} step {t}: lanes around the ego",
                p.display()
            );
            if frame.lanes[..frame.lane_count as usize]
                .iter()
                .any(|l| l.on_route == 1)
            {
                on_route_frames += 1;
            }
            prev = Some(frame.header);
        }
        // the derived route lies under the ego for most of the log
        assert!(
            on_route_frames * 10 >= s.num_steps * 9,
            "{}: {on_route_frames}",
            p.display()
        );
    }
}
