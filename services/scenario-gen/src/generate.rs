//! From a seed to a finished scenario: build a scene of a family, drive every actor in
//! priority order (the ego among them, with privileged futures), drop actors that still
//! collide, check the expert's comfort, and write the tracks into a [`Scenario`].

use crate::build::{Actor, Ctx, DT_S, NUM_STEPS, Scene};
use crate::drive::{self, Track};
use crate::families;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scenario::{Agent, LabelConfig, Scenario, SceneLabel, SceneLabeller, SceneType};

/// Why no scenario came out of a seed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    #[error(
        "seed {seed}, {family}: no valid scenario in {attempts} attempts (last problem: {last})"
    )]
    Exhausted {
        seed: u64,
        family: SceneType,
        attempts: usize,
        last: String,
    },
}

/// Comfort figures of a track from finite differences of its logged speed and heading.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Comfort {
    pub min_lon_accel_mps2: f64,
    pub max_lon_accel_mps2: f64,
    pub max_abs_lon_jerk_mps3: f64,
    pub max_abs_lat_accel_mps2: f64,
    pub max_abs_yaw_rate_radps: f64,
    pub max_abs_yaw_accel_radps2: f64,
}

/// nuPlan's comfort bounds (longitudinal acceleration -4.05..2.40, |lateral| 4.89,
/// |longitudinal jerk| 4.13, |yaw rate| 0.95, |yaw acceleration| 1.93).
pub fn within_nuplan_comfort(c: &Comfort) -> bool {
    use kinematics::nuplan;
    c.min_lon_accel_mps2 >= nuplan::MIN_LON_ACCEL_MPS2
        && c.max_lon_accel_mps2 <= nuplan::MAX_LON_ACCEL_MPS2
        && c.max_abs_lat_accel_mps2 <= nuplan::MAX_ABS_LAT_ACCEL_MPS2
        && c.max_abs_lon_jerk_mps3 <= nuplan::MAX_ABS_LON_JERK_MPS3
        && c.max_abs_yaw_rate_radps <= nuplan::MAX_ABS_YAW_RATE_RADPS
        && c.max_abs_yaw_accel_radps2 <= nuplan::MAX_ABS_YAW_ACCEL_RADPS2
}

/// Comfort of an agent's logged track (valid steps only, central differences).
pub fn comfort_of(agent: &Agent, dt_s: f64) -> Comfort {
    let n = agent.valid.len();
    let speed: Vec<Option<f64>> = (0..n).map(|t| agent.speed_mps(t)).collect();
    let heading: Vec<Option<f64>> = (0..n)
        .map(|t| agent.is_valid(t).then(|| agent.heading[t]))
        .collect();
    let diff = |v: &[Option<f64>], wrap: bool| -> Vec<Option<f64>> {
        (0..n)
            .map(|t| {
                if t == 0 || t + 1 >= n {
                    return None;
                }
                let (a, b) = (v[t - 1]?, v[t + 1]?);
                let d = if wrap {
                    scenario::wrap_angle(b - a)
                } else {
                    b - a
                };
                Some(d / (2.0 * dt_s))
            })
            .collect()
    };
    let acc = diff(&speed, false);
    let jerk = diff(&acc, false);
    let yaw = diff(&heading, true);
    let yaw_acc = diff(&yaw, false);
    let mut c = Comfort::default();
    for t in 0..n {
        if let Some(a) = acc[t] {
            c.min_lon_accel_mps2 = c.min_lon_accel_mps2.min(a);
            c.max_lon_accel_mps2 = c.max_lon_accel_mps2.max(a);
        }
        if let Some(j) = jerk[t] {
            c.max_abs_lon_jerk_mps3 = c.max_abs_lon_jerk_mps3.max(j.abs());
        }
        if let (Some(w), Some(v)) = (yaw[t], speed[t]) {
            c.max_abs_yaw_rate_radps = c.max_abs_yaw_rate_radps.max(w.abs());
            c.max_abs_lat_accel_mps2 = c.max_abs_lat_accel_mps2.max((w * v).abs());
        }
        if let Some(w) = yaw_acc[t] {
            c.max_abs_yaw_accel_radps2 = c.max_abs_yaw_accel_radps2.max(w.abs());
        }
    }
    c
}

/// One generated scenario with what the generator knows about it.
#[derive(Debug, Clone)]
pub struct Generated {
    pub scenario: Scenario,
    /// The family the scene was built as.
    pub family: SceneType,
    pub variant: String,
    /// What the labeller says (at [`scenario::SCENARIO_LABEL_STEP`]).
    pub label: SceneLabel,
    pub attempts: usize,
    /// Actors dropped because they still collided after driving.
    pub dropped_actors: usize,
    pub ego_comfort: Comfort,
}

fn mix(seed: u64, salt: u64) -> u64 {
    // splitmix64: independent streams from (seed, index) without correlation.
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The scenario seed of candidate `index` of a run with master seed `seed`.
pub fn candidate_seed(seed: u64, index: u64) -> u64 {
    mix(seed, index.wrapping_add(1))
}

fn build(ctx: &mut Ctx<'_>, family: SceneType) -> Option<Scene> {
    match family {
        SceneType::LeftTurnJunction
        | SceneType::StraightJunction
        | SceneType::RightTurnJunction => families::junction::build(ctx, family),
        SceneType::Straight => families::road::straight(ctx),
        SceneType::Roundabout => families::roundabout::build(ctx),
        SceneType::UTurn => families::road::u_turn(ctx),
        SceneType::Other => families::road::other(ctx),
    }
}

const MAX_ATTEMPTS: usize = 12;

/// Generates one scenario of `family` from `seed`; the same inputs give the same scenario.
pub fn generate(seed: u64, family: SceneType) -> Result<Generated, GenerateError> {
    let mut last = String::from("none");
    for attempt in 0..MAX_ATTEMPTS {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 1000 + attempt as u64));
        let mut ctx = Ctx::new(&mut rng);
        let Some(scene) = build(&mut ctx, family) else {
            last = "layout had no such movement".into();
            continue;
        };
        match simulate(scene, seed) {
            Ok(mut g) => {
                g.attempts = attempt + 1;
                return Ok(g);
            }
            Err(e) => last = e,
        }
    }
    Err(GenerateError::Exhausted {
        seed,
        family,
        attempts: MAX_ATTEMPTS,
        last,
    })
}

fn simulate(scene: Scene, seed: u64) -> Result<Generated, String> {
    let Scene {
        family,
        variant,
        map,
        ego,
        ego_order,
        route,
        actors,
        lights,
    } = scene;
    // Driving order; the ego is entry `None`.
    let mut order: Vec<(f64, Option<usize>)> = actors
        .iter()
        .enumerate()
        .map(|(i, (o, _))| (*o, Some(i)))
        .collect();
    order.push((ego_order, None));
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut tracks: Vec<(Option<usize>, Track)> = Vec::with_capacity(order.len());
    for (_, who) in &order {
        let track = {
            let obstacles: Vec<&Track> = tracks.iter().map(|(_, t)| t).collect();
            match who {
                None => drive::drive(&ego, &obstacles, NUM_STEPS, DT_S),
                Some(i) => match &actors[*i].1 {
                    Actor::Static(t) => t.clone(),
                    Actor::Moving(spec) => drive::drive(spec, &obstacles, NUM_STEPS, DT_S),
                },
            }
        };
        tracks.push((*who, track));
    }
    // Drop every actor that hits one driven before it; the ego hitting one is a failure.
    let mut keep = vec![true; tracks.len()];
    for j in 0..tracks.len() {
        for i in 0..j {
            if !keep[i] {
                continue;
            }
            if let Some(step) = drive::first_collision(&tracks[i].1, &tracks[j].1) {
                if tracks[j].0.is_none() {
                    return Err(format!("ego hits {} at step {step}", tracks[i].1.id));
                }
                keep[j] = false;
                break;
            }
        }
    }
    let dropped_actors = keep.iter().filter(|k| !**k).count();
    let Some(ego_track) = tracks
        .iter()
        .find(|(w, _)| w.is_none())
        .map(|(_, t)| t.clone())
    else {
        return Err("no ego track".into());
    };
    let mut agents = vec![to_agent(&ego_track)];
    for ((who, t), k) in tracks.iter().zip(&keep) {
        if *k && who.is_some() && t.states.iter().any(|s| s.is_some()) {
            agents.push(to_agent(t));
        }
    }
    let ego_comfort = comfort_of(&agents[0], DT_S);
    if !within_nuplan_comfort(&ego_comfort) {
        return Err(format!("expert outside comfort bounds: {ego_comfort:?}"));
    }
    let moved: f64 = {
        let a = &agents[0];
        let first = a.position(0);
        let last = a.position(NUM_STEPS - 1);
        match (first, last) {
            (Some(p), Some(q)) => (q[0] - p[0]).hypot(q[1] - p[1]),
            _ => 0.0,
        }
    };
    let scenario = Scenario {
        format: scenario::FORMAT_NAME.to_string(),
        version: scenario::FORMAT_VERSION,
        id: format!("gen-{seed:016x}"),
        source: "scenario-gen".to_string(),
        license: "Apache-2.0".to_string(),
        dt_s: DT_S,
        num_steps: NUM_STEPS,
        ego_index: 0,
        agents,
        lanes: map.lanes,
        road_edges: map.road_edges,
        drivable_areas: map.drivable_areas,
        crosswalks: map.crosswalks,
        route: Some(route),
        traffic_lights: lights,
    };
    scenario
        .validate()
        .map_err(|e| format!("invalid scenario: {e}"))?;
    if moved < 1.0 && family != SceneType::Other {
        return Err("ego never moved".into());
    }
    check_expert_on_drivable_area(&scenario)?;
    let label = SceneLabeller::new(&scenario, LabelConfig::default()).label_scenario();
    Ok(Generated {
        scenario,
        family,
        variant,
        label,
        attempts: 0,
        dropped_actors,
        ego_comfort,
    })
}

/// How far a corner of the logged expert's box may be outside the drivable area: well inside
/// nuPlan's 0.3 m tolerance, so that log replay's small tracking error keeps it compliant.
pub const EXPERT_MAX_OUTSIDE_M: f64 = 0.1;

/// Refuses an attempt whose logged expert leaves the drivable area, measured as the
/// simulator's drivable-area metric measures it (the same map index, footprint and corners).
fn check_expert_on_drivable_area(scenario: &Scenario) -> Result<(), String> {
    let world = sim::World::new(scenario.clone()).map_err(|e| format!("world: {e}"))?;
    let params = sim::VehicleParams::pacifica();
    for t in 0..scenario.num_steps {
        let Some(s) = world.ego_log.state(t) else {
            continue;
        };
        let b = sim::OrientedBox::new(
            sim::Pose2::new(s.x_m, s.y_m, s.heading_rad),
            params.length_m(),
            params.width_m,
        );
        let out = b
            .corners()
            .iter()
            .map(|p| world.map.distance_outside_drivable_m(*p))
            .fold(0.0, f64::max);
        if out > EXPERT_MAX_OUTSIDE_M {
            return Err(format!(
                "expert {out:.2} m outside the drivable area at step {t}"
            ));
        }
    }
    Ok(())
}

fn to_agent(t: &Track) -> Agent {
    let n = t.states.len();
    let mut a = Agent {
        id: t.id.clone(),
        agent_type: t.agent_type,
        length_m: t.length_m,
        width_m: t.width_m,
        size_is_default: false,
        x: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        heading: Vec::with_capacity(n),
        vx: Vec::with_capacity(n),
        vy: Vec::with_capacity(n),
        valid: Vec::with_capacity(n),
    };
    for s in &t.states {
        match s {
            Some(s) => {
                // Round to the millimetre: the files stay small and nothing downstream needs more.
                let r = |v: f64| (v * 1000.0).round() / 1000.0;
                a.x.push(r(s.pos[0]));
                a.y.push(r(s.pos[1]));
                a.heading
                    .push(scenario::wrap_angle(r(scenario::wrap_angle(s.heading_rad))));
                a.vx.push(r(s.speed_mps * s.heading_rad.cos()));
                a.vy.push(r(s.speed_mps * s.heading_rad.sin()));
                a.valid.push(true);
            }
            None => {
                a.x.push(f64::NAN);
                a.y.push(f64::NAN);
                a.heading.push(f64::NAN);
                a.vx.push(f64::NAN);
                a.vy.push(f64::NAN);
                a.valid.push(false);
            }
        }
    }
    a
}
