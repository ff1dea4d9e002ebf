//! `Tensorizer::tensorize`: PerceptionFrame (map frame) -> FeatureTensors (ego frame).

use crate::config::TensorizerConfig;
use crate::error::TensorizeError;
use crate::frames::{map_from_ego_pose, to_ego_frame};
use crate::polyline::{
    P2, SegmentIndex, cumulative_length, distance_to_origin, resample, window_in_disc,
};
use crate::reference::ReferenceBuilder;
use ipc_types::{
    FRAME_AGENTS, FRAME_CROSSWALKS, FRAME_LANES, FRAME_STATICS, FeatureTensors, L_P, LANE_POINTS,
    N_A, N_M, N_S, PerceptionFrame, T_H, agent_type, flags, lane_kind, static_kind, traffic_light,
    tristate, validate_feature_tensors, validate_perception_frame,
};
use nalgebra::{Isometry2, Point2};

/// What one call kept and dropped; `truncated` is what set `flags::TRUNCATED`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TensorizeStats {
    /// Agents valid at the current step and inside `agent_radius_m`.
    pub agents_in_range: u32,
    /// Agents written (`min(agents_in_range, max_agents)`).
    pub agents_kept: u32,
    /// Static objects inside `static_radius_m`.
    pub statics_in_range: u32,
    pub statics_kept: u32,
    /// Lanes and crosswalks reaching into `map_radius_m`.
    pub map_in_range: u32,
    /// Lanes written.
    pub lanes_kept: u32,
    /// Crosswalks written.
    pub crosswalks_kept: u32,
    /// Something in range did not fit its capacity (agents, statics or polylines).
    pub truncated: bool,
    /// Lanes chained into the reference line (0: straight ahead, no lane near the ego).
    pub reference_lanes: u32,
}

/// A selection candidate; the derived order is the selection order. Every key ends with the
/// index in the frame, so the order is total and an unstable (allocation-free) sort is
/// deterministic even when a feed repeats a track id.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
struct Candidate {
    /// 0 for route lanes, 1 for everything else (only polylines use it).
    group: u8,
    distance_m: f64,
    /// 0 lane, 1 crosswalk: a lane wins a tie at equal distance.
    kind: u8,
    id: u64,
    index: u32,
}

impl Candidate {
    fn cmp_key(&self, other: &Self) -> core::cmp::Ordering {
        self.group
            .cmp(&other.group)
            .then(self.distance_m.total_cmp(&other.distance_m))
            .then(self.kind.cmp(&other.kind))
            .then(self.id.cmp(&other.id))
            .then(self.index.cmp(&other.index))
    }
}

/// Buffers reused by every call so the hot path does not allocate after construction.
struct Scratch {
    agents: Vec<Candidate>,
    statics: Vec<Candidate>,
    map: Vec<Candidate>,
    /// one polyline in the ego frame (a closed crosswalk needs one point more)
    points: Vec<P2>,
    cum: Vec<f64>,
    left: Vec<P2>,
    right: Vec<P2>,
    left_index: SegmentIndex,
    right_index: SegmentIndex,
}

impl Scratch {
    fn new() -> Self {
        let poly = LANE_POINTS.max(ipc_types::CROSSWALK_POINTS + 1);
        Self {
            agents: Vec::with_capacity(FRAME_AGENTS),
            statics: Vec::with_capacity(FRAME_STATICS),
            map: Vec::with_capacity(FRAME_LANES + FRAME_CROSSWALKS),
            points: Vec::with_capacity(poly),
            cum: Vec::with_capacity(poly),
            left: Vec::with_capacity(LANE_POINTS),
            right: Vec::with_capacity(LANE_POINTS),
            left_index: SegmentIndex::with_capacity(LANE_POINTS),
            right_index: SegmentIndex::with_capacity(LANE_POINTS),
        }
    }
}

/// Turns PerceptionFrames into FeatureTensors. Holds its config and scratch buffers; one per
/// thread (it is `Send`, and `tensorize` takes `&mut self`).
pub struct Tensorizer {
    config: TensorizerConfig,
    scratch: Scratch,
    reference: ReferenceBuilder,
}

/// Writes `points` (map frame, f32) in the ego frame into `out`; `close` repeats the first point
/// at the end so a polygon's last edge is part of the polyline.
fn load_ego_frame(
    ego_from_map: &Isometry2<f64>,
    points: &[[f32; 2]],
    close: bool,
    out: &mut Vec<P2>,
) {
    out.clear();
    for p in points {
        let q = ego_from_map * Point2::new(f64::from(p[0]), f64::from(p[1]));
        out.push([q.x, q.y]);
    }
    if close && points.len() >= 3 && points.first() != points.last() {
        let first = out[0];
        out.push(first);
    }
}

fn count_of(count: u32, capacity: usize) -> usize {
    (count as usize).min(capacity)
}

fn polyline_points<const N: usize>(p: &ipc_types::Polyline<N>) -> &[[f32; 2]] {
    &p.points[..count_of(p.count, N)]
}

impl Tensorizer {
    pub fn new(config: TensorizerConfig) -> Self {
        Self {
            config,
            scratch: Scratch::new(),
            reference: ReferenceBuilder::new(),
        }
    }

    pub fn config(&self) -> &TensorizerConfig {
        &self.config
    }

    /// Writes `out` completely (every byte, padding zeroed) from `frame`; deterministic: the
    /// same frame gives the same bytes. `out.header` is copied from `frame.header` (stamps
    /// included: the caller sets the tensorizer's own), with `flags::TRUNCATED` added when
    /// something in range did not fit.
    ///
    /// Selection (all distances from the ego reference point at the current step):
    /// - agents: only those valid at the current step (a track not seen now has no current
    ///   position to rank it by and nothing for the planner to react to; its past is dropped
    ///   with it), within `agent_radius_m`, nearest first, ties by track id;
    /// - static objects: within `static_radius_m`, nearest first, ties by track id;
    /// - polylines: lanes and crosswalks reaching into `map_radius_m`; route lanes first, then
    ///   by distance (lanes before crosswalks at equal distance, then by lane id / index); each
    ///   clipped to its stretch inside the disc and resampled to L_P points by arc length.
    ///   Degenerate polylines (zero length) are skipped: they have no direction.
    pub fn tensorize(
        &mut self,
        frame: &PerceptionFrame,
        out: &mut FeatureTensors,
    ) -> Result<TensorizeStats, TensorizeError> {
        clear(out, frame);
        if self.config.validate_input {
            validate_perception_frame(frame, None).map_err(TensorizeError::InvalidFrame)?;
        }
        let stats = self.fill(frame, out);
        if stats.truncated {
            out.header.flags |= flags::TRUNCATED;
            tracing::debug!(
                frame_id = frame.header.frame_id,
                ?stats,
                "tensorize truncated"
            );
        }
        if let Err(e) = validate_feature_tensors(out, None) {
            clear(out, frame);
            return Err(TensorizeError::InvalidOutput(e));
        }
        Ok(stats)
    }

    fn fill(&mut self, frame: &PerceptionFrame, out: &mut FeatureTensors) -> TensorizeStats {
        let mut stats = TensorizeStats::default();
        let ego = &frame.ego;
        let now = ego.history[T_H - 1];
        let map_from_ego = map_from_ego_pose(now.x, now.y, now.heading);
        let ego_from_map = map_from_ego.inverse();
        out.map_from_ego = [now.x, now.y, now.heading];

        let v = ego_from_map.rotation * nalgebra::Vector2::new(now.vx, now.vy);
        out.ego_state = [
            v.x as f32,
            v.y as f32,
            ego.ax_mps2 as f32,
            ego.ay_mps2 as f32,
            ego.yaw_rate_radps as f32,
            ego.steering_rad as f32,
            ego.length_m as f32,
            ego.width_m as f32,
        ];

        self.fill_agents(frame, &ego_from_map, out, &mut stats);
        self.fill_statics(frame, &ego_from_map, out, &mut stats);
        self.fill_map(frame, &ego_from_map, out, &mut stats);
        stats.reference_lanes = self
            .reference
            .build(frame, &ego_from_map, self.config.lane_change_m, out)
            .lanes;
        stats
    }

    fn fill_agents(
        &mut self,
        frame: &PerceptionFrame,
        ego_from_map: &Isometry2<f64>,
        out: &mut FeatureTensors,
        stats: &mut TensorizeStats,
    ) {
        let r = self.config.agent_radius_m;
        let cands = &mut self.scratch.agents;
        cands.clear();
        for (i, a) in frame.agents[..count_of(frame.agent_count, FRAME_AGENTS)]
            .iter()
            .enumerate()
        {
            if a.history_valid[T_H - 1] != 1 {
                continue;
            }
            let now = &a.history[T_H - 1];
            let d = (ego_from_map * Point2::new(now.x, now.y)).coords.norm();
            if d <= r {
                cands.push(Candidate {
                    group: 0,
                    distance_m: d,
                    kind: 0,
                    id: a.track_id,
                    index: i as u32,
                });
            }
        }
        cands.sort_unstable_by(Candidate::cmp_key);
        stats.agents_in_range = cands.len() as u32;
        stats.truncated |= cands.len() > N_A;
        for (slot, c) in cands
            .iter()
            .take(self.config.max_agents.min(N_A))
            .enumerate()
        {
            let a = &frame.agents[c.index as usize];
            out.agent_track_ids[slot] = a.track_id;
            let one_hot = match a.agent_type {
                agent_type::PEDESTRIAN => [0.0, 1.0, 0.0],
                agent_type::CYCLIST => [0.0, 0.0, 1.0],
                // AGENT_CHANNELS: "vehicle (and other)"
                _ => [1.0, 0.0, 0.0],
            };
            for t in 0..T_H {
                if a.history_valid[t] != 1 {
                    continue;
                }
                let e = to_ego_frame(ego_from_map, &a.history[t]);
                out.agents[slot][t] = [
                    e.x_m as f32,
                    e.y_m as f32,
                    e.heading_rad.cos() as f32,
                    e.heading_rad.sin() as f32,
                    e.vx_mps as f32,
                    e.vy_mps as f32,
                    a.length_m,
                    a.width_m,
                    one_hot[0],
                    one_hot[1],
                    one_hot[2],
                ];
                out.agents_mask[slot][t] = 1;
            }
            stats.agents_kept += 1;
        }
        out.agent_count = stats.agents_kept;
    }

    fn fill_statics(
        &mut self,
        frame: &PerceptionFrame,
        ego_from_map: &Isometry2<f64>,
        out: &mut FeatureTensors,
        stats: &mut TensorizeStats,
    ) {
        let r = self.config.static_radius_m;
        let cands = &mut self.scratch.statics;
        cands.clear();
        for (i, s) in frame.statics[..count_of(frame.static_count, FRAME_STATICS)]
            .iter()
            .enumerate()
        {
            let d = (ego_from_map * Point2::new(s.x, s.y)).coords.norm();
            if d <= r {
                cands.push(Candidate {
                    group: 0,
                    distance_m: d,
                    kind: 0,
                    id: s.track_id,
                    index: i as u32,
                });
            }
        }
        cands.sort_unstable_by(Candidate::cmp_key);
        stats.statics_in_range = cands.len() as u32;
        stats.truncated |= cands.len() > N_S;
        for (slot, c) in cands
            .iter()
            .take(self.config.max_static_objects.min(N_S))
            .enumerate()
        {
            let s = &frame.statics[c.index as usize];
            let e = to_ego_frame(
                ego_from_map,
                &ipc_types::MapState {
                    x: s.x,
                    y: s.y,
                    heading: s.heading,
                    vx: 0.0,
                    vy: 0.0,
                },
            );
            let one_hot = match s.kind {
                static_kind::BARRIER => [1.0, 0.0, 0.0],
                static_kind::PARKED_VEHICLE => [0.0, 1.0, 0.0],
                _ => [0.0, 0.0, 1.0],
            };
            out.static_objects[slot] = [
                e.x_m as f32,
                e.y_m as f32,
                e.heading_rad.cos() as f32,
                e.heading_rad.sin() as f32,
                s.length_m,
                s.width_m,
                one_hot[0],
                one_hot[1],
                one_hot[2],
            ];
            out.static_mask[slot] = 1;
            stats.statics_kept += 1;
        }
        out.static_count = stats.statics_kept;
    }

    fn fill_map(
        &mut self,
        frame: &PerceptionFrame,
        ego_from_map: &Isometry2<f64>,
        out: &mut FeatureTensors,
        stats: &mut TensorizeStats,
    ) {
        let r = self.config.map_radius_m;
        let sc = &mut self.scratch;
        sc.map.clear();
        // pass 1: which polylines reach into the disc, and how near they come
        for (i, lane) in frame.lanes[..count_of(frame.lane_count, FRAME_LANES)]
            .iter()
            .enumerate()
        {
            load_ego_frame(
                ego_from_map,
                polyline_points(&lane.centerline),
                false,
                &mut sc.points,
            );
            if cumulative_length(&sc.points, &mut sc.cum) <= 0.0
                || window_in_disc(&sc.points, &sc.cum, r).is_none()
            {
                continue;
            }
            sc.map.push(Candidate {
                group: if lane.on_route == 1 { 0 } else { 1 },
                distance_m: distance_to_origin(&sc.points),
                kind: 0,
                id: lane.lane_id,
                index: i as u32,
            });
        }
        for (i, cw) in frame.crosswalks[..count_of(frame.crosswalk_count, FRAME_CROSSWALKS)]
            .iter()
            .enumerate()
        {
            load_ego_frame(ego_from_map, polyline_points(cw), true, &mut sc.points);
            if cumulative_length(&sc.points, &mut sc.cum) <= 0.0
                || window_in_disc(&sc.points, &sc.cum, r).is_none()
            {
                continue;
            }
            sc.map.push(Candidate {
                group: 1,
                distance_m: distance_to_origin(&sc.points),
                kind: 1,
                id: i as u64,
                index: i as u32,
            });
        }
        sc.map.sort_unstable_by(Candidate::cmp_key);
        stats.map_in_range = sc.map.len() as u32;
        stats.truncated |= sc.map.len() > N_M;

        // pass 2: resample the kept ones
        let mut pos = [[0.0f64; 2]; L_P];
        let mut dir = [[0.0f64; 2]; L_P];
        for slot in 0..sc.map.len().min(self.config.max_map_polylines.min(N_M)) {
            let c = sc.map[slot];
            let idx = c.index as usize;
            let is_crosswalk = c.kind == 1;
            if is_crosswalk {
                load_ego_frame(
                    ego_from_map,
                    polyline_points(&frame.crosswalks[idx]),
                    true,
                    &mut sc.points,
                );
                sc.left.clear();
                sc.right.clear();
            } else {
                let lane = &frame.lanes[idx];
                load_ego_frame(
                    ego_from_map,
                    polyline_points(&lane.centerline),
                    false,
                    &mut sc.points,
                );
                load_ego_frame(
                    ego_from_map,
                    polyline_points(&lane.left_boundary),
                    false,
                    &mut sc.left,
                );
                load_ego_frame(
                    ego_from_map,
                    polyline_points(&lane.right_boundary),
                    false,
                    &mut sc.right,
                );
            }
            sc.left_index.rebuild(&sc.left);
            sc.right_index.rebuild(&sc.right);
            cumulative_length(&sc.points, &mut sc.cum);
            // pass 1 found this window with the same arithmetic on the same points
            let (s0, s1) = window_in_disc(&sc.points, &sc.cum, r).unwrap_or((0.0, 0.0));
            resample(&sc.points, &sc.cum, s0, s1, &mut pos, &mut dir);
            let (mut left_hint, mut right_hint) = (0usize, 0usize);
            for k in 0..L_P {
                let offset = |index: &SegmentIndex, b: &[P2], hint: &mut usize| match index
                    .nearest(pos[k], b, hint)
                {
                    Some(n) => [(n[0] - pos[k][0]) as f32, (n[1] - pos[k][1]) as f32],
                    None => [0.0, 0.0],
                };
                let (l, rt) = (
                    offset(&sc.left_index, &sc.left, &mut left_hint),
                    offset(&sc.right_index, &sc.right, &mut right_hint),
                );
                out.map_points[slot][k] = [
                    pos[k][0] as f32,
                    pos[k][1] as f32,
                    dir[k][0] as f32,
                    dir[k][1] as f32,
                    l[0],
                    l[1],
                    rt[0],
                    rt[1],
                ];
                out.map_points_mask[slot][k] = 1;
            }
            out.map_attrs[slot] = if is_crosswalk {
                stats.crosswalks_kept += 1;
                // is_crosswalk, and "traffic light unknown or none"
                [0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0.]
            } else {
                stats.lanes_kept += 1;
                lane_attrs(&frame.lanes[idx])
            };
            out.map_mask[slot] = 1;
        }
        out.map_count = stats.lanes_kept + stats.crosswalks_kept;
    }
}

/// `MAP_ATTR_CHANNELS` of one lane.
fn lane_attrs(lane: &ipc_types::FrameLane) -> [f32; ipc_types::MAP_ATTR_CH] {
    let mut a = [0.0f32; ipc_types::MAP_ATTR_CH];
    match lane.kind {
        lane_kind::BIKE => a[1] = 1.0,
        lane_kind::BUS => a[2] = 1.0,
        _ => a[0] = 1.0,
    }
    a[4] = f32::from(lane.on_route == 1);
    if lane.has_speed_limit == 1 {
        a[5] = lane.speed_limit_mps;
        a[6] = 1.0;
    }
    // unknown counts as "not known to be in a junction": the channel is a fact, not a guess
    a[7] = f32::from(lane.is_intersection == tristate::YES);
    match lane.traffic_light {
        traffic_light::GREEN => a[9] = 1.0,
        traffic_light::YELLOW => a[10] = 1.0,
        traffic_light::RED => a[11] = 1.0,
        _ => a[8] = 1.0,
    }
    a
}

/// Zeroes every byte of `out`, copies the frame's header and writes the straight reference line
/// (so a refused frame leaves an empty but valid output).
fn clear(out: &mut FeatureTensors, frame: &PerceptionFrame) {
    // SAFETY: FeatureTensors is repr(C) plain data (integers, floats, arrays of them) for which
    // all-zero bytes are a valid value (ipc_types::Zeroable); writing bytes also clears the
    // implicit padding, which field assignments would leave as it was.
    unsafe { core::ptr::write_bytes(out as *mut FeatureTensors, 0, 1) };
    out.header = frame.header;
    out.set_straight_reference();
}
