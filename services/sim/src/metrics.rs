//! nuPlan's closed-loop score (CLS-NR) and the metrics it is made of, computed on a simulated
//! history the way nuPlan's metric builders compute them (thresholds from its
//! `closed_loop_reactive_agents`/`non_reactive` metric configs):
//!
//! score = no_at_fault_collisions x drivable_area x driving_direction x making_progress
//!       x (5 progress + 5 ttc + 4 speed_limit + 2 comfort) / 16.

use crate::world::{TrackedObject, World};
use kinematics::score::Weights;
use kinematics::{EgoState, VehicleParams};
use kinematics::{Pose2, nuplan, wrap_angle};
use scenario::AgentType;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// What the ego did and saw over a simulation, one entry per 0.1 s step.
#[derive(Debug, Clone, Default)]
pub struct SimHistory {
    pub dt_s: f64,
    /// Scenario step of `ego[0]`.
    pub start_step: usize,
    pub ego: Vec<EgoState>,
    /// Objects around the ego at each step (same length as `ego`).
    pub objects: Vec<Vec<TrackedObject>>,
}

/// Thresholds and weights, nuPlan's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricConfig {
    pub stopped_speed_threshold_mps: f64,
    pub ttc_stopped_speed_threshold_mps: f64,
    pub max_violation_vru: usize,
    pub max_violation_vehicle: usize,
    pub max_violation_object: usize,
    pub drivable_area_max_violation_m: f64,
    pub driving_direction_compliance_m: f64,
    pub driving_direction_violation_m: f64,
    pub driving_direction_horizon_s: f64,
    pub making_progress_min_ratio: f64,
    pub progress_score_threshold_m: f64,
    pub ttc_least_min_s: f64,
    pub ttc_time_step_s: f64,
    pub ttc_horizon_s: f64,
    pub max_overspeed_mps: f64,
    pub min_lon_accel_mps2: f64,
    pub max_lon_accel_mps2: f64,
    pub max_abs_lat_accel_mps2: f64,
    pub max_abs_jerk_mps3: f64,
    pub max_abs_lon_jerk_mps3: f64,
    pub max_abs_yaw_rate_radps: f64,
    pub max_abs_yaw_accel_radps2: f64,
    pub weight_progress: f64,
    pub weight_ttc: f64,
    pub weight_speed_limit: f64,
    pub weight_comfort: f64,
}

impl MetricConfig {
    /// The weighted terms' weights (the shared aggregate, [`kinematics::score::Weights`]).
    pub fn weights(&self) -> Weights {
        Weights {
            progress: self.weight_progress,
            ttc: self.weight_ttc,
            speed_limit: self.weight_speed_limit,
            comfort: self.weight_comfort,
        }
    }
}

impl Default for MetricConfig {
    fn default() -> Self {
        Self {
            stopped_speed_threshold_mps: 5e-2,
            ttc_stopped_speed_threshold_mps: 5e-3,
            max_violation_vru: 0,
            max_violation_vehicle: 0,
            max_violation_object: 1,
            drivable_area_max_violation_m: nuplan::MAX_DRIVABLE_VIOLATION_M,
            driving_direction_compliance_m: nuplan::DRIVING_DIRECTION_COMPLIANCE_M,
            driving_direction_violation_m: nuplan::DRIVING_DIRECTION_VIOLATION_M,
            driving_direction_horizon_s: nuplan::DRIVING_DIRECTION_HORIZON_S,
            making_progress_min_ratio: 0.2,
            progress_score_threshold_m: 2.0,
            ttc_least_min_s: nuplan::TTC_LEAST_MIN_S,
            ttc_time_step_s: 0.1,
            ttc_horizon_s: 3.0,
            max_overspeed_mps: nuplan::MAX_OVERSPEED_MPS,
            min_lon_accel_mps2: nuplan::MIN_LON_ACCEL_MPS2,
            max_lon_accel_mps2: nuplan::MAX_LON_ACCEL_MPS2,
            max_abs_lat_accel_mps2: nuplan::MAX_ABS_LAT_ACCEL_MPS2,
            max_abs_jerk_mps3: nuplan::MAX_ABS_JERK_MPS3,
            max_abs_lon_jerk_mps3: nuplan::MAX_ABS_LON_JERK_MPS3,
            max_abs_yaw_rate_radps: nuplan::MAX_ABS_YAW_RATE_RADPS,
            max_abs_yaw_accel_radps2: nuplan::MAX_ABS_YAW_ACCEL_RADPS2,
            weight_progress: Weights::NUPLAN.progress,
            weight_ttc: Weights::NUPLAN.ttc,
            weight_speed_limit: Weights::NUPLAN.speed_limit,
            weight_comfort: Weights::NUPLAN.comfort,
        }
    }
}

/// nuPlan's collision classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionType {
    StoppedEgo,
    StoppedTrack,
    ActiveFront,
    ActiveRear,
    ActiveLateral,
}

/// One first contact between the ego and a track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollisionEvent {
    /// Index into the history.
    pub index: usize,
    pub track_id: String,
    pub track_kind: String,
    pub collision_type: CollisionType,
    pub at_fault: bool,
}

/// Scores (0..1) and the figures behind them.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MetricReport {
    pub no_at_fault_collisions: f64,
    pub drivable_area_compliance: f64,
    pub driving_direction_compliance: f64,
    pub making_progress: f64,
    pub progress: f64,
    pub time_to_collision: f64,
    pub speed_limit: f64,
    pub comfort: f64,
    /// The CLS-NR score of this scenario, 0..1.
    pub score: f64,
    pub collisions: Vec<CollisionEvent>,
    pub ego_progress_m: f64,
    pub expert_progress_m: f64,
    pub min_ttc_s: f64,
    pub max_drivable_violation_m: f64,
    pub max_backward_m: f64,
    pub overspeed_integral_m: f64,
    pub comfort_detail: ComfortDetail,
}

/// Extremes of the comfort signals.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ComfortDetail {
    pub min_lon_accel_mps2: f64,
    pub max_lon_accel_mps2: f64,
    pub max_abs_lat_accel_mps2: f64,
    pub max_abs_jerk_mps3: f64,
    pub max_abs_lon_jerk_mps3: f64,
    pub max_abs_yaw_rate_radps: f64,
    pub max_abs_yaw_accel_radps2: f64,
}

/// nuPlan's `is_agent_ahead`: the bearing to the point is within 30 degrees of the heading.
pub fn is_ahead(pose: &Pose2, p: [f64; 2]) -> bool {
    bearing_offset_rad(pose, p) < 30f64.to_radians()
}

/// nuPlan's `is_agent_behind`: the bearing is more than 150 degrees off the heading.
pub fn is_behind(pose: &Pose2, p: [f64; 2]) -> bool {
    bearing_offset_rad(pose, p) > 150f64.to_radians()
}

fn bearing_offset_rad(pose: &Pose2, p: [f64; 2]) -> f64 {
    wrap_angle(pose.heading_rad - (p[1] - pose.y_m).atan2(p[0] - pose.x_m)).abs()
}

/// Classifies a contact as nuPlan's `_get_collision_type`.
pub fn classify_collision(
    ego: &EgoState,
    params: &VehicleParams,
    object: &TrackedObject,
    stopped_speed_threshold_mps: f64,
) -> CollisionType {
    if ego.center_speed_mps(params) <= stopped_speed_threshold_mps {
        return CollisionType::StoppedEgo;
    }
    // nuPlan's `is_track_stopped`: static objects always are.
    if !object.is_agent() || object.state.speed_mps() <= stopped_speed_threshold_mps {
        return CollisionType::StoppedTrack;
    }
    if is_behind(&ego.pose, [object.state.x_m, object.state.y_m]) {
        return CollisionType::ActiveRear;
    }
    let corners = ego.footprint(params).corners();
    if object
        .oriented_box()
        .intersects_segment(corners[0], corners[3])
    {
        return CollisionType::ActiveFront;
    }
    CollisionType::ActiveLateral
}

/// Collision categories nuPlan scores separately.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CollisionCategory {
    Vru,
    Vehicle,
    Object,
}

fn category(kind: AgentType) -> CollisionCategory {
    match kind {
        AgentType::Pedestrian | AgentType::Cyclist => CollisionCategory::Vru,
        AgentType::Vehicle => CollisionCategory::Vehicle,
        AgentType::Static | AgentType::Other => CollisionCategory::Object,
    }
}

/// Per step: are the ego's corners within one lane or two connected lanes (nuPlan's
/// `timestamps_in_common_or_connected_route_objs`)? False when a corner is off the lanes.
pub fn in_common_or_connected_lanes(world: &World, ego: &EgoState, params: &VehicleParams) -> bool {
    let corners = ego.footprint(params).corners();
    let sets: Vec<Vec<usize>> = corners.iter().map(|c| world.map.car_lanes_at(*c)).collect();
    if sets.iter().any(Vec::is_empty) {
        return false;
    }
    let common = |a: &[usize], b: &[usize]| -> Vec<usize> {
        a.iter().copied().filter(|x| b.contains(x)).collect()
    };
    let all = common(&common(&sets[0], &sets[1]), &common(&sets[2], &sets[3]));
    if !all.is_empty() {
        return true;
    }
    // Front corners (0: front-left, 3: front-right) in one lane, rear corners in a lane
    // connected to it: the ego is crossing from one lane into its successor.
    let front = common(&sets[0], &sets[3]);
    let rear = common(&sets[1], &sets[2]);
    front
        .iter()
        .any(|&f| rear.iter().any(|&r| world.map.connected(f, r)))
}

/// Computes every metric and the score.
pub fn evaluate(
    world: &World,
    history: &SimHistory,
    params: &VehicleParams,
    cfg: &MetricConfig,
) -> MetricReport {
    let n = history.ego.len();
    let mut report = MetricReport {
        min_ttc_s: f64::INFINITY,
        ..Default::default()
    };
    if n == 0 {
        return report;
    }
    let in_lanes: Vec<bool> = history
        .ego
        .iter()
        .map(|e| in_common_or_connected_lanes(world, e, params))
        .collect();

    // No at-fault collisions.
    let mut collided: HashSet<usize> = HashSet::new();
    let mut at_fault_steps: HashSet<usize> = HashSet::new();
    let mut collided_by_step: Vec<Vec<usize>> = vec![Vec::new(); n];
    let (mut n_vru, mut n_vehicle, mut n_object) = (0usize, 0usize, 0usize);
    for (i, (ego, objects)) in history.ego.iter().zip(&history.objects).enumerate() {
        let ego_box = ego.footprint(params);
        for obj in objects {
            if collided.contains(&obj.track) || !ego_box.intersects(&obj.oriented_box()) {
                continue;
            }
            collided.insert(obj.track);
            collided_by_step[i].push(obj.track);
            let ctype = classify_collision(ego, params, obj, cfg.stopped_speed_threshold_mps);
            let at_fault = matches!(
                ctype,
                CollisionType::ActiveFront | CollisionType::StoppedTrack
            ) || (ctype == CollisionType::ActiveLateral && !in_lanes[i]);
            if at_fault {
                at_fault_steps.insert(i);
                match category(obj.kind) {
                    CollisionCategory::Vru => n_vru += 1,
                    CollisionCategory::Vehicle => n_vehicle += 1,
                    CollisionCategory::Object => n_object += 1,
                }
            }
            report.collisions.push(CollisionEvent {
                index: i,
                track_id: world
                    .agents
                    .get(obj.track)
                    .map(|a| a.id.clone())
                    .unwrap_or_default(),
                track_kind: obj.kind.as_str().to_string(),
                collision_type: ctype,
                at_fault,
            });
        }
    }
    let part = |count: usize, max: usize| (1.0 - count as f64 / (max as f64 + 1.0)).max(0.0);
    report.no_at_fault_collisions = part(n_vru, cfg.max_violation_vru)
        * part(n_vehicle, cfg.max_violation_vehicle)
        * part(n_object, cfg.max_violation_object);

    // Drivable area compliance: the farthest corner outside the lanes.
    let mut max_violation: f64 = 0.0;
    for ego in &history.ego {
        for c in ego.footprint(params).corners() {
            max_violation = max_violation.max(world.map.distance_outside_drivable_m(c));
        }
    }
    report.max_drivable_violation_m = max_violation;
    report.drivable_area_compliance = if max_violation > cfg.drivable_area_max_violation_m {
        0.0
    } else {
        1.0
    };

    // Driving direction compliance.
    let n_horizon = (cfg.driving_direction_horizon_s / history.dt_s).round() as usize;
    let centers: Vec<[f64; 2]> = history.ego.iter().map(|e| e.center(params)).collect();
    let mut per_step = Vec::with_capacity(n);
    let mut prev_lane: Option<usize> = None;
    let mut prev_dist: Option<f64> = None;
    for (c, ego) in centers.iter().zip(&history.ego) {
        let Some(lane) = world.map.driven_lane(*c, ego.pose.heading_rad, prev_lane) else {
            per_step.push(0.0);
            continue;
        };
        if prev_lane == Some(lane) {
            let line = &world.map.lanes[lane].centerline;
            let d = line
                .project(*c)
                .map(|p| p.s_m.clamp(0.0, line.len_m()))
                .unwrap_or(0.0);
            // As nuPlan: no progress is counted when the projection sits at the lane start.
            let progress = match prev_dist {
                Some(pd) if d != 0.0 => d - pd,
                _ => 0.0,
            };
            per_step.push(progress);
            prev_dist = Some(d);
        } else {
            prev_dist = None;
            per_step.push(0.0);
            prev_lane = Some(lane);
        }
    }
    let mut min_window: f64 = 0.0;
    for i in 0..n {
        let s: f64 = per_step[i.saturating_sub(n_horizon)..=i].iter().sum();
        min_window = min_window.min(s);
    }
    report.max_backward_m = -min_window;
    report.driving_direction_compliance = if -min_window < cfg.driving_direction_compliance_m {
        1.0
    } else if -min_window < cfg.driving_direction_violation_m {
        0.5
    } else {
        0.0
    };

    // Progress along the expert's route, against the expert over the same steps.
    report.ego_progress_m = route_progress(world, &centers);
    let expert: Vec<[f64; 2]> = (history.start_step..history.start_step + n)
        .filter_map(|t| world.ego_log.state(t).map(|s| [s.x_m, s.y_m]))
        .collect();
    report.expert_progress_m = route_progress(world, &expert);
    // nuPlan: driving backwards over the whole run scores 0; otherwise both progresses are
    // floored at the threshold, so an expert that stands still gives everyone full marks.
    let thr = cfg.progress_score_threshold_m;
    report.progress = if report.ego_progress_m < -thr {
        0.0
    } else {
        (report.ego_progress_m.max(thr) / report.expert_progress_m.max(thr)).min(1.0)
    };
    report.making_progress = if report.progress >= cfg.making_progress_min_ratio {
        1.0
    } else {
        0.0
    };

    // Time to collision.
    let mut excluded: HashSet<usize> = HashSet::new();
    for i in 0..n {
        excluded.extend(collided_by_step[i].iter().copied());
        let ttc = ttc_at_step(
            world,
            history,
            i,
            &excluded,
            at_fault_steps.contains(&i),
            in_lanes[i],
            params,
            cfg,
        );
        report.min_ttc_s = report.min_ttc_s.min(ttc);
    }
    report.time_to_collision = if report.min_ttc_s > cfg.ttc_least_min_s {
        1.0
    } else {
        0.0
    };

    // Speed limit compliance.
    let mut overspeed_sum = 0.0;
    for (ego, c) in history.ego.iter().zip(&centers) {
        let lanes = world.map.car_lanes_at(*c);
        if lanes.is_empty() {
            continue;
        }
        if let Some(limit) = world.map.speed_limit_at(&lanes) {
            overspeed_sum += (ego.center_speed_mps(params) - limit).max(0.0);
        }
    }
    report.overspeed_integral_m = overspeed_sum * history.dt_s;
    let duration_s = (n as f64 - 1.0) * history.dt_s;
    report.speed_limit = if overspeed_sum <= 0.0 || duration_s <= 0.0 {
        1.0
    } else {
        (1.0 - report.overspeed_integral_m / (cfg.max_overspeed_mps.max(1e-3) * duration_s))
            .max(0.0)
    };

    // Comfort.
    let (comfortable, detail) = comfort(&history.ego, history.dt_s, params, cfg);
    report.comfort = if comfortable { 1.0 } else { 0.0 };
    report.comfort_detail = detail;

    let multipliers = report.no_at_fault_collisions
        * report.drivable_area_compliance
        * report.driving_direction_compliance
        * report.making_progress;
    let weighted = cfg.weights().mean(
        report.progress,
        report.time_to_collision,
        report.speed_limit,
        report.comfort,
    );
    report.score = multipliers * weighted;
    report
}

/// Distance travelled along the route line, following the projection continuously so a
/// folded route (U-turn) does not make it jump between legs.
pub fn route_progress(world: &World, points: &[[f64; 2]]) -> f64 {
    let Some(p0) = points.first().and_then(|p| world.route_line.project(*p)) else {
        return 0.0;
    };
    route_progress_from(world, points, p0.s_m)
}

/// [`route_progress`] for points whose first one is known to lie near arc length `s0_m`.
pub fn route_progress_from(world: &World, points: &[[f64; 2]], s0_m: f64) -> f64 {
    let line = &world.route_line;
    let Some(first) = points.first() else {
        return 0.0;
    };
    let Some(p0) = line.project_window(*first, s0_m - 5.0, s0_m + 5.0) else {
        return 0.0;
    };
    let mut s = p0.s_m;
    let mut prev = *first;
    for p in &points[1..] {
        let (dx, dy) = (p[0] - prev[0], p[1] - prev[1]);
        let step = (dx * dx + dy * dy).sqrt();
        let window = step + 2.0;
        if let Some(pr) = line.project_window(*p, s - window, s + window) {
            s = pr.s_m;
        }
        prev = *p;
    }
    s - p0.s_m
}

#[allow(clippy::too_many_arguments)]
fn ttc_at_step(
    world: &World,
    history: &SimHistory,
    i: usize,
    excluded: &HashSet<usize>,
    in_at_fault_collision: bool,
    in_lanes: bool,
    params: &VehicleParams,
    cfg: &MetricConfig,
) -> f64 {
    if in_at_fault_collision {
        return 0.0;
    }
    let ego = &history.ego[i];
    let ego_speed = ego.center_speed_mps(params);
    let rear = ego.pose;
    let in_intersection = world
        .map
        .car_lanes_at([rear.x_m, rear.y_m])
        .iter()
        .any(|&l| world.map.lanes[l].is_intersection);
    // Lead and crossing tracks; lateral ones too when the ego straddles lanes, is off them or
    // is in an intersection; never those behind.
    // A history with fewer object lists than ego states sees no objects at the missing steps.
    let tracks: Vec<&TrackedObject> = history
        .objects
        .get(i)
        .map(Vec::as_slice)
        .unwrap_or(&[])
        .iter()
        .filter(|o| {
            let c = [o.state.x_m, o.state.y_m];
            !excluded.contains(&o.track)
                && (is_ahead(&rear, c) || ((!in_lanes || in_intersection) && !is_behind(&rear, c)))
        })
        .collect();
    if tracks.is_empty() || ego_speed <= cfg.ttc_stopped_speed_threshold_mps {
        return f64::INFINITY;
    }
    let step = cfg.ttc_time_step_s;
    let ego_box = ego.footprint(params);
    let h = ego.pose.heading_rad;
    let ego_d = [h.cos() * ego_speed * step, h.sin() * ego_speed * step];
    let n_steps = cfg.ttc_horizon_s / step;
    let elongated = |b: &kinematics::OrientedBox, d: [f64; 2]| {
        let c = b.center;
        kinematics::OrientedBox::new(
            Pose2::new(
                c.x_m + 0.5 * n_steps * d[0],
                c.y_m + 0.5 * n_steps * d[1],
                c.heading_rad,
            ),
            b.length_m + (d[0] * n_steps).hypot(d[1] * n_steps),
            b.width_m,
        )
    };
    let ego_long = elongated(&ego_box, ego_d);
    // Tracks move along their heading at their speed, as nuPlan assumes.
    let relevant: Vec<(kinematics::OrientedBox, [f64; 2])> = tracks
        .iter()
        .filter_map(|o| {
            let b = o.oriented_box();
            let v = o.speed_mps();
            let th = o.state.heading_rad;
            let d = [th.cos() * v * step, th.sin() * v * step];
            ego_long.intersects(&elongated(&b, d)).then_some((b, d))
        })
        .collect();
    if relevant.is_empty() {
        return f64::INFINITY;
    }
    // nuPlan's np.arange(step, horizon, step): 0.1 .. 2.9 s.
    let k_max = ((cfg.ttc_horizon_s / step) - 1e-9).floor() as usize;
    for k in 1..=k_max {
        let kf = k as f64;
        let mut e = ego_box;
        e.center.x_m += kf * ego_d[0];
        e.center.y_m += kf * ego_d[1];
        for (b, d) in &relevant {
            let mut t = *b;
            t.center.x_m += kf * d[0];
            t.center.y_m += kf * d[1];
            if e.intersects(&t) {
                return kf * step;
            }
        }
    }
    f64::INFINITY
}

/// Savitzky-Golay filter (nuPlan smooths with scipy's `savgol_filter`, mode "interp"): at each
/// sample a polynomial of `poly_order` is least-squares fitted to `window` samples around it
/// (the first/last full window at the ends) and its `deriv`-th derivative taken there. For
/// even windows the sample sits just left of the window's middle.
pub fn savgol(
    y: &[f64],
    window: usize,
    poly_order: usize,
    deriv: usize,
    dt_s: f64,
) -> Option<Vec<f64>> {
    let n = y.len();
    let window = window.min(n);
    if poly_order >= window || deriv > poly_order {
        return None;
    }
    let m = poly_order + 1;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let start = i.saturating_sub((window - 1) / 2).min(n - window);
        // Normal equations in u = (j - i): (V^T V) c = V^T y.
        let mut ata = [[0.0f64; 4]; 4];
        let mut aty = [0.0f64; 4];
        for (j, &yj) in y.iter().enumerate().skip(start).take(window) {
            let u = j as f64 - i as f64;
            let mut pw = [1.0f64; 4];
            for k in 1..m {
                pw[k] = pw[k - 1] * u;
            }
            for r in 0..m {
                aty[r] += pw[r] * yj;
                for c in 0..m {
                    ata[r][c] += pw[r] * pw[c];
                }
            }
        }
        let c = solve_small(&mut ata, &mut aty, m)?;
        let factorial: f64 = (1..=deriv).map(|v| v as f64).product();
        out.push(c[deriv] * factorial / dt_s.powi(deriv as i32));
    }
    Some(out)
}

// Gaussian elimination reads best with explicit row/column indices.
#[allow(clippy::needless_range_loop)]
fn solve_small(a: &mut [[f64; 4]; 4], b: &mut [f64; 4], m: usize) -> Option<[f64; 4]> {
    for col in 0..m {
        let pivot = (col..m).max_by(|&r1, &r2| a[r1][col].abs().total_cmp(&a[r2][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for r in 0..m {
            if r != col {
                let f = a[r][col] / a[col][col];
                for c in col..m {
                    a[r][c] -= f * a[col][c];
                }
                b[r] -= f * b[col];
            }
        }
    }
    let mut x = [0.0; 4];
    for r in 0..m {
        x[r] = b[r] / a[r][r];
    }
    Some(x)
}

fn unwrap(angles: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(angles.len());
    let mut acc = 0.0;
    for (i, a) in angles.iter().enumerate() {
        if i == 0 {
            acc = *a;
        } else {
            acc += wrap_angle(a - angles[i - 1]);
        }
        out.push(acc);
    }
    out
}

/// nuPlan's `ego_is_comfortable` on the ego's states: smoothed centre accelerations (window 8)
/// and their derivatives (window 15), yaw rate and acceleration from the unwrapped heading
/// (window 5), all within bounds.
pub fn comfort(
    ego: &[EgoState],
    dt_s: f64,
    params: &VehicleParams,
    cfg: &MetricConfig,
) -> (bool, ComfortDetail) {
    let mut d = ComfortDetail::default();
    if ego.len() < 3 {
        return (true, d);
    }
    let acc: Vec<[f64; 2]> = ego.iter().map(|e| e.center_accel_body(params)).collect();
    let lon_raw: Vec<f64> = acc.iter().map(|a| a[0]).collect();
    let lat_raw: Vec<f64> = acc.iter().map(|a| a[1]).collect();
    let mag_raw: Vec<f64> = acc.iter().map(|a| a[0].hypot(a[1])).collect();
    let headings = unwrap(&ego.iter().map(|e| e.pose.heading_rad).collect::<Vec<_>>());
    let smooth = |v: &[f64]| savgol(v, 8, 2, 0, dt_s).unwrap_or_else(|| v.to_vec());
    let lon = smooth(&lon_raw);
    let lat = smooth(&lat_raw);
    let mag = smooth(&mag_raw);
    let jerk = savgol(&mag, 15, 2, 1, dt_s).unwrap_or_default();
    let lon_jerk = savgol(&lon, 15, 2, 1, dt_s).unwrap_or_default();
    let yaw_rate = savgol(&headings, 5, 2, 1, dt_s).unwrap_or_default();
    let yaw_accel = savgol(&headings, 5, 3, 2, dt_s).unwrap_or_default();
    let max_abs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    d.min_lon_accel_mps2 = lon.iter().copied().fold(f64::INFINITY, f64::min);
    d.max_lon_accel_mps2 = lon.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    d.max_abs_lat_accel_mps2 = max_abs(&lat);
    d.max_abs_jerk_mps3 = max_abs(&jerk);
    d.max_abs_lon_jerk_mps3 = max_abs(&lon_jerk);
    d.max_abs_yaw_rate_radps = max_abs(&yaw_rate);
    d.max_abs_yaw_accel_radps2 = max_abs(&yaw_accel);
    let ok = d.min_lon_accel_mps2 >= cfg.min_lon_accel_mps2
        && d.max_lon_accel_mps2 <= cfg.max_lon_accel_mps2
        && d.max_abs_lat_accel_mps2 <= cfg.max_abs_lat_accel_mps2
        && d.max_abs_jerk_mps3 <= cfg.max_abs_jerk_mps3
        && d.max_abs_lon_jerk_mps3 <= cfg.max_abs_lon_jerk_mps3
        && d.max_abs_yaw_rate_radps <= cfg.max_abs_yaw_rate_radps
        && d.max_abs_yaw_accel_radps2 <= cfg.max_abs_yaw_accel_radps2;
    (ok, d)
}
