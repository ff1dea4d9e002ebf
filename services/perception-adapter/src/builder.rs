//! `FrameBuilder`: a scenario at step `t` -> PerceptionFrame, written in place.

use crate::config::FrameBuilderConfig;
use crate::error::BuildError;
use crate::resample::{chunks, fill_polyline};
use ipc_types::{
    CROSSWALK_POINTS, FRAME_AGENTS, FRAME_CROSSWALKS, FRAME_LANES, FRAME_ROAD_EDGES, FRAME_STATICS,
    FrameAgent, FrameEgo, FrameLane, FrameStatic, MapState, PerceptionFrame, Polyline,
    ROAD_EDGE_POINTS, T_H, agent_type, contract_hash, flags, lane_kind, static_kind, traffic_light,
    tristate, validate_perception_frame,
};
use scenario::{
    Agent, AgentType, BoxGrid, Lane, LaneGraph, LaneIndex, LaneKind, LightState, Scenario, aabb_of,
};
use std::collections::HashMap;
use std::sync::Arc;

/// Grid cells of the frame's map elements: a 120 m radius is about ten cells across.
const MAP_CELL_M: f64 = 25.0;

/// The `track_id` a scenario agent gets in every frame: its index in `scenario.agents` plus
/// one (0 marks padding in FeatureTensors). Stable over the frames of one scenario.
pub fn track_id_of(agent_index: usize) -> u64 {
    agent_index as u64 + 1
}

/// The scenario agent index of a `track_id` from [`track_id_of`] (`None` for 0, the padding).
pub fn agent_index_of(track_id: u64) -> Option<usize> {
    usize::try_from(track_id.checked_sub(1)?).ok()
}

/// The `lane_id` a scenario lane gets: its id when that is a non-zero integer (the real maps'
/// ids are), else a 64-bit FNV-1a hash of the id text, so ids stay stable and readable.
pub fn lane_id_of(id: &str) -> u64 {
    if let Ok(n) = id.parse::<u64>()
        && n != 0
    {
        return n;
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in id.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h | 1
}

/// The ego's dynamics where the source knows them (the simulator's bicycle model).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoDynamics {
    /// ego frame
    pub ax_mps2: f64,
    /// ego frame
    pub ay_mps2: f64,
    pub yaw_rate_radps: f64,
    /// front wheel
    pub steering_rad: f64,
}

/// An ego history from outside the log (closed loop): reference-point states in the map
/// frame, oldest first, the last one the current state; the last `T_H` are used and slots
/// before the first are sent invalid.
#[derive(Debug, Clone, Copy)]
pub struct EgoInput<'h> {
    pub history: &'h [MapState],
    /// `None`: derived from `history` by the same finite differences as for the log.
    pub dynamics: Option<EgoDynamics>,
}

/// What one frame holds and what did not fit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Moving agents (not the ego, not static) observed at the step.
    pub agents_observed: u32,
    pub agents_sent: u32,
    /// Static objects sent, parked vehicles included.
    pub statics_sent: u32,
    /// Vehicles sent as parked static objects.
    pub parked_vehicles: u32,
    pub lanes_in_range: u32,
    pub lanes_sent: u32,
    pub crosswalks_sent: u32,
    pub road_edges_sent: u32,
    /// Something in range did not fit (what sets `flags::TRUNCATED`).
    pub truncated: bool,
}

fn state_at(a: &Agent, t: usize) -> Option<MapState> {
    if !a.is_valid(t) {
        return None;
    }
    let s = MapState {
        x: *a.x.get(t)?,
        y: *a.y.get(t)?,
        heading: scenario::wrap_angle(*a.heading.get(t)?),
        vx: *a.vx.get(t)?,
        vy: *a.vy.get(t)?,
    };
    // a valid step with a non-finite value is treated as not observed rather than poisoning
    // the frame
    [s.x, s.y, s.heading, s.vx, s.vy]
        .iter()
        .all(|v| v.is_finite())
        .then_some(s)
}

/// The agents and static objects of one frame at its current step: the scenario's log
/// (replay, [`LogTracks`]) or the live feed's tracks (`crate::live`). Both go through the same
/// [`BuilderCore::finish`], so a live frame is built exactly as a replayed one. Entries are in
/// ascending track-id order, which breaks distance ties.
pub(crate) trait TrackSource {
    fn len(&self) -> usize;
    /// The ego's own entry, skipped (the log has the ego among its agents).
    fn is_ego(&self, i: usize) -> bool;
    fn track_id(&self, i: usize) -> u64;
    fn agent_type(&self, i: usize) -> AgentType;
    /// Box length and width, m.
    fn size(&self, i: usize) -> (f32, f32);
    fn size_is_default(&self, i: usize) -> bool;
    /// The state `back` steps before the frame's current step (0: now), `None` where not
    /// observed. Headings wrapped.
    fn state(&self, i: usize, back: usize) -> Option<MapState>;
    /// The [`traffic_light`] code of map lane `lane` (scenario order) now; unknown by default
    /// (the live feed has no light input yet).
    fn light(&self, _lane: usize) -> u8 {
        traffic_light::UNKNOWN
    }
}

/// The scenario's agents at step `t`: replay and the simulator.
struct LogTracks<'s> {
    scenario: &'s Scenario,
    t: usize,
    /// Per map lane, its entry in the scenario's `traffic_lights` ([`PreparedMap`]'s).
    light_of: &'s [Option<usize>],
}

impl TrackSource for LogTracks<'_> {
    fn light(&self, lane: usize) -> u8 {
        let state = self
            .light_of
            .get(lane)
            .copied()
            .flatten()
            .and_then(|k| self.scenario.traffic_lights.get(k))
            .and_then(|l| l.state.get(self.t).copied())
            .unwrap_or_default();
        light_code(state)
    }
    fn len(&self) -> usize {
        self.scenario.agents.len()
    }
    fn is_ego(&self, i: usize) -> bool {
        i == self.scenario.ego_index
    }
    fn track_id(&self, i: usize) -> u64 {
        track_id_of(i)
    }
    fn agent_type(&self, i: usize) -> AgentType {
        self.scenario.agents[i].agent_type
    }
    fn size(&self, i: usize) -> (f32, f32) {
        let a = &self.scenario.agents[i];
        (a.length_m as f32, a.width_m as f32)
    }
    fn size_is_default(&self, i: usize) -> bool {
        self.scenario.agents[i].size_is_default
    }
    fn state(&self, i: usize, back: usize) -> Option<MapState> {
        let k = self.t.checked_sub(back)?;
        state_at(&self.scenario.agents[i], k)
    }
}

/// What the header of a frame gets, and the ego's box.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameMeta {
    pub frame_id: u64,
    pub time_us: i64,
    pub ego_length_m: f64,
    pub ego_width_m: f64,
    /// Header flags the source adds (live: `STALE_INPUT`, `TRUNCATED` from the inputs).
    pub flags: u32,
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Distance from `p` to a polyline (f32 points); a closed polygon adds its last edge.
fn distance_to<const N: usize>(p: [f64; 2], line: &Polyline<N>, closed: bool) -> f64 {
    let n = (line.count as usize).min(N);
    let pts = &line.points[..n];
    let at = |i: usize| [f64::from(pts[i][0]), f64::from(pts[i][1])];
    if n == 0 {
        return f64::INFINITY;
    }
    let mut best = dist2(p, at(0));
    let seg = |a: [f64; 2], b: [f64; 2]| {
        let d = [b[0] - a[0], b[1] - a[1]];
        let l2 = d[0] * d[0] + d[1] * d[1];
        let u = if l2 > 0.0 {
            (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        dist2(p, [a[0] + u * d[0], a[1] + u * d[1]])
    };
    for i in 1..n {
        best = best.min(seg(at(i - 1), at(i)));
    }
    if closed && n >= 3 {
        best = best.min(seg(at(n - 1), at(0)));
    }
    best.sqrt()
}

fn sort_picks(picks: &mut [(f64, usize)]) {
    picks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
}

/// The per-scenario part of a [`FrameBuilder`], done once: validation, route, junction flags
/// and the lane index, lanes resampled to `LANE_POINTS`, road edges cut into chunks, and a grid
/// over each kind of map element so that a frame looks only at what is near the ego. Owned, so
/// it is kept across steps and shared (`Arc`) by every builder of the same scenario
/// ([`FrameBuilder::from_prepared`]); a frame then costs what is near, not what is on the map.
#[derive(Debug)]
pub struct PreparedMap {
    config: FrameBuilderConfig,
    /// What the scenario it was made from looks like, to refuse another one.
    fingerprint: Fingerprint,
    lane_index: Arc<LaneIndex>,
    /// Per scenario lane, in scenario order, ready to copy.
    lanes: Vec<FrameLane>,
    lane_grid: BoxGrid,
    crosswalks: Vec<Polyline<CROSSWALK_POINTS>>,
    crosswalk_grid: BoxGrid,
    road_edges: Vec<Polyline<ROAD_EDGE_POINTS>>,
    road_edge_grid: BoxGrid,
    route_derived: bool,
    /// Per scenario lane, its entry in the scenario's `traffic_lights`, if it has a light.
    light_of: Vec<Option<usize>>,
}

/// The frame's [`traffic_light`] code of a scenario light state.
pub fn light_code(state: LightState) -> u8 {
    match state {
        LightState::Unknown => traffic_light::UNKNOWN,
        LightState::Green => traffic_light::GREEN,
        LightState::Yellow => traffic_light::YELLOW,
        LightState::Red => traffic_light::RED,
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Fingerprint {
    id: String,
    num_steps: usize,
    agents: usize,
    lanes: usize,
    crosswalks: usize,
    road_edges: usize,
}

impl Fingerprint {
    fn of(s: &Scenario) -> Self {
        Fingerprint {
            id: s.id.clone(),
            num_steps: s.num_steps,
            agents: s.agents.len(),
            lanes: s.lanes.len(),
            crosswalks: s.crosswalks.len(),
            road_edges: s.road_edges.len(),
        }
    }
}

fn grid_of<'p, const N: usize>(lines: impl Iterator<Item = &'p Polyline<N>>) -> BoxGrid {
    let boxes = lines
        .map(|l| {
            let n = (l.count as usize).min(N);
            aabb_of(
                l.points[..n]
                    .iter()
                    .map(|p| [f64::from(p[0]), f64::from(p[1])]),
            )
        })
        .collect();
    BoxGrid::new(boxes, MAP_CELL_M)
}

impl PreparedMap {
    /// Prepares `scenario`'s map for fast frames. Fails on a scenario that breaks the format.
    pub fn new(scenario: &Scenario, config: FrameBuilderConfig) -> Result<Self, BuildError> {
        scenario.validate()?;
        let graph = LaneGraph::new(scenario);
        Self::build(scenario, config, &graph)
    }

    /// [`PreparedMap::new`] with the lane index of `scenario` made elsewhere (the simulator's),
    /// so its junction flags are derived once. `None` when the index is of other lanes.
    pub fn with_lane_index(
        scenario: &Scenario,
        config: FrameBuilderConfig,
        lane_index: Arc<LaneIndex>,
    ) -> Result<Self, BuildError> {
        scenario.validate()?;
        let Some(graph) = LaneGraph::with_index(&scenario.lanes, lane_index) else {
            return Err(BuildError::OtherScenario {
                prepared: "a lane index of another map".into(),
                given: scenario.id.clone(),
            });
        };
        Self::build(scenario, config, &graph)
    }

    fn build(
        scenario: &Scenario,
        config: FrameBuilderConfig,
        graph: &LaneGraph<'_>,
    ) -> Result<Self, BuildError> {
        let route_derived = scenario.route.as_ref().is_none_or(|r| r.is_empty());
        // each route lane's place in the route, from 1 in driving order (the first place where a
        // route passes a lane twice)
        let mut route_index: HashMap<String, u8> = HashMap::new();
        for (k, id) in scenario
            .route_or_derived_with(graph)
            .into_iter()
            .enumerate()
        {
            route_index
                .entry(id)
                .or_insert(u8::try_from(k + 1).unwrap_or(u8::MAX));
        }
        let mut lanes = Vec::with_capacity(scenario.lanes.len());
        for (i, l) in scenario.lanes.iter().enumerate() {
            let mut fl = FrameLane {
                lane_id: lane_id_of(&l.id),
                centerline: empty_polyline(),
                left_boundary: empty_polyline(),
                right_boundary: empty_polyline(),
                speed_limit_mps: 0.0,
                has_speed_limit: 0,
                kind: match l.kind {
                    LaneKind::Vehicle => lane_kind::VEHICLE,
                    LaneKind::Bike => lane_kind::BIKE,
                    LaneKind::Bus => lane_kind::BUS,
                },
                is_intersection: match l.is_intersection {
                    Some(true) => tristate::YES,
                    Some(false) => tristate::NO,
                    None if config.derive_intersection => {
                        if graph.is_intersection(i) {
                            tristate::YES
                        } else {
                            tristate::NO
                        }
                    }
                    None => tristate::UNKNOWN,
                },
                on_route: u8::from(route_index.contains_key(l.id.as_str())),
                traffic_light: traffic_light::UNKNOWN,
                route_index: route_index.get(l.id.as_str()).copied().unwrap_or(0),
                _pad: [0; 6],
            };
            fill_polyline(&l.centerline, &mut fl.centerline);
            if let Some(b) = &l.left_boundary {
                fill_polyline(b, &mut fl.left_boundary);
            }
            if let Some(b) = &l.right_boundary {
                fill_polyline(b, &mut fl.right_boundary);
            }
            if let Some(v) = l.speed_limit_mps.filter(|v| v.is_finite()) {
                fl.speed_limit_mps = v as f32;
                fl.has_speed_limit = 1;
            }
            lanes.push(fl);
        }
        let crosswalks: Vec<Polyline<CROSSWALK_POINTS>> = scenario
            .crosswalks
            .iter()
            .map(|c| {
                let mut p = empty_polyline();
                fill_polyline(c, &mut p);
                p
            })
            .collect();
        let mut road_edges = Vec::new();
        for e in &scenario.road_edges {
            chunks(e, &mut road_edges);
        }
        let mut light_of = vec![None; scenario.lanes.len()];
        for (k, light) in scenario.traffic_lights.iter().enumerate() {
            if let Some(i) = scenario.lanes.iter().position(|l| l.id == light.lane_id) {
                light_of[i] = Some(k);
            }
        }
        Ok(Self {
            config,
            fingerprint: Fingerprint::of(scenario),
            lane_index: Arc::clone(graph.index()),
            lane_grid: grid_of(lanes.iter().map(|l| &l.centerline)),
            lanes,
            crosswalk_grid: grid_of(crosswalks.iter()),
            crosswalks,
            road_edge_grid: grid_of(road_edges.iter()),
            road_edges,
            route_derived,
            light_of,
        })
    }

    /// Whether this was prepared from `scenario` (same id, steps, agents and map sizes).
    pub fn is_of(&self, scenario: &Scenario) -> bool {
        self.fingerprint == Fingerprint::of(scenario)
    }

    pub fn config(&self) -> &FrameBuilderConfig {
        &self.config
    }

    /// The lane index (junction flags, nearest lanes), to share.
    pub fn lane_index(&self) -> &Arc<LaneIndex> {
        &self.lane_index
    }
}

/// Builds PerceptionFrames from one scenario over its [`PreparedMap`]; a frame costs distance
/// checks on the map elements near the ego and copies.
pub struct FrameBuilder<'a> {
    scenario: &'a Scenario,
    core: BuilderCore,
}

/// The part of a frame builder that does not depend on where the agents come from: the
/// prepared map and the reused selection buffers. Replay ([`FrameBuilder`]) and the live feed
/// both end in [`BuilderCore::finish`].
pub(crate) struct BuilderCore {
    pub(crate) map: Arc<PreparedMap>,
    /// Scan every map element instead of the grids' candidates: the definition, for the tests
    /// and benchmarks that hold the grids to it.
    scan_all: bool,
    /// (distance, index) selection buffer, reused
    picks: Vec<(f64, usize)>,
    statics: Vec<(f64, usize, bool)>,
    /// grid candidates, reused
    near: Vec<usize>,
}

impl<'a> FrameBuilder<'a> {
    /// Prepares the scenario's map for fast frames. Fails on a scenario that breaks the format.
    pub fn new(scenario: &'a Scenario, config: FrameBuilderConfig) -> Result<Self, BuildError> {
        Self::from_prepared(scenario, Arc::new(PreparedMap::new(scenario, config)?))
    }

    /// A builder over a map prepared earlier from the same scenario (no per-map work). Fails
    /// when `map` was prepared from another scenario.
    pub fn from_prepared(
        scenario: &'a Scenario,
        map: Arc<PreparedMap>,
    ) -> Result<Self, BuildError> {
        if !map.is_of(scenario) {
            return Err(BuildError::OtherScenario {
                prepared: map.fingerprint.id.clone(),
                given: scenario.id.clone(),
            });
        }
        Ok(Self {
            scenario,
            core: BuilderCore::new(map, scenario.agents.len()),
        })
    }

    /// With `true`, every frame scans all lanes, crosswalks and road edges (and the parked-car
    /// check all lanes) as the definition says, instead of the grids' candidates: the frames
    /// must not differ. For tests and benchmarks.
    pub fn scan_every_map_element(mut self, yes: bool) -> Self {
        self.core.scan_all = yes;
        self
    }

    pub fn scenario(&self) -> &'a Scenario {
        self.scenario
    }

    pub fn config(&self) -> &FrameBuilderConfig {
        &self.core.map.config
    }

    /// The per-map preparation, to keep for later builders of the same scenario.
    pub fn prepared(&self) -> &Arc<PreparedMap> {
        &self.core.map
    }

    /// Whether the route was derived from the ego's logged path (the file had none).
    pub fn route_derived(&self) -> bool {
        self.core.map.route_derived
    }

    /// The ego's acceleration, yaw rate and steering at step `t` as replay derives them from
    /// the logged history (what [`FrameBuilder::build_logged`] puts in the frame): what a
    /// replay publisher sends as the vehicle's measured dynamics, so a frame built live
    /// equals the replayed one.
    pub fn logged_ego_dynamics(&self, t: usize) -> Result<EgoDynamics, BuildError> {
        self.check_step(t)?;
        let ego = self.scenario.ego();
        if state_at(ego, t).is_none() {
            return Err(BuildError::NoEgoState { step: t });
        }
        let mut e = empty_frame_ego();
        fill_logged_history(ego, t, &mut e);
        derive_dynamics(&mut e, self.scenario.dt_s, &self.core.map.config);
        Ok(EgoDynamics {
            ax_mps2: e.ax_mps2,
            ay_mps2: e.ay_mps2,
            yaw_rate_radps: e.yaw_rate_radps,
            steering_rad: e.steering_rad,
        })
    }

    /// The frame at step `t` with the ego as logged (replay). `frame_id` goes into the header.
    pub fn build_logged(
        &mut self,
        t: usize,
        frame_id: u64,
        out: &mut PerceptionFrame,
    ) -> Result<FrameStats, BuildError> {
        self.check_step(t)?;
        let ego = self.scenario.ego();
        if state_at(ego, t).is_none() {
            return Err(BuildError::NoEgoState { step: t });
        }
        clear(out);
        fill_logged_history(ego, t, &mut out.ego);
        derive_dynamics(&mut out.ego, self.scenario.dt_s, &self.core.map.config);
        self.finish(t, frame_id, out)
    }

    /// The frame at step `t` with the ego from `ego` (closed loop: the simulated ego), the rest
    /// of the world from the log at `t`.
    pub fn build(
        &mut self,
        t: usize,
        frame_id: u64,
        ego: &EgoInput<'_>,
        out: &mut PerceptionFrame,
    ) -> Result<FrameStats, BuildError> {
        self.check_step(t)?;
        let used = usable_history(ego.history)?;
        clear(out);
        fill_closed_loop_history(used, &mut out.ego);
        match ego.dynamics {
            Some(d) => {
                out.ego.ax_mps2 = d.ax_mps2;
                out.ego.ay_mps2 = d.ay_mps2;
                out.ego.yaw_rate_radps = d.yaw_rate_radps;
                out.ego.steering_rad = d.steering_rad;
            }
            None => derive_dynamics(&mut out.ego, self.scenario.dt_s, &self.core.map.config),
        }
        self.finish(t, frame_id, out)
    }

    fn check_step(&self, t: usize) -> Result<(), BuildError> {
        if t >= self.scenario.num_steps {
            return Err(BuildError::StepOutOfRange {
                step: t,
                num_steps: self.scenario.num_steps,
            });
        }
        Ok(())
    }

    /// Agents, statics, map and header around the ego already written to `out.ego`.
    fn finish(
        &mut self,
        t: usize,
        frame_id: u64,
        out: &mut PerceptionFrame,
    ) -> Result<FrameStats, BuildError> {
        let sc = self.scenario;
        let ego = sc.ego();
        let meta = FrameMeta {
            frame_id,
            time_us: step_time_us(t, sc.dt_s),
            ego_length_m: ego.length_m,
            ego_width_m: ego.width_m,
            flags: 0,
        };
        let map = Arc::clone(&self.core.map);
        let tracks = LogTracks {
            scenario: sc,
            t,
            light_of: &map.light_of,
        };
        self.core.finish(&sc.lanes, &tracks, meta, out)
    }
}

impl BuilderCore {
    /// Buffers sized for `agents_hint` agents and every element of the map, so that frames do
    /// not grow them (a grid query may hold an element once per cell before it dedups: room
    /// for a few per element).
    pub(crate) fn new(map: Arc<PreparedMap>, agents_hint: usize) -> Self {
        let most = map
            .lanes
            .len()
            .max(map.crosswalks.len())
            .max(map.road_edges.len());
        Self {
            picks: Vec::with_capacity(agents_hint.max(most).max(FRAME_LANES)),
            statics: Vec::with_capacity(agents_hint),
            near: Vec::with_capacity(4 * most + 64),
            map,
            scan_all: false,
        }
    }

    /// Whether a vehicle observed at `t` is parked: still over its history window and off the
    /// centre of every vehicle lane (a car waiting in its lane is traffic, not parked).
    fn is_parked<S: TrackSource>(
        &mut self,
        lanes: &[Lane],
        tracks: &S,
        i: usize,
        pos: [f64; 2],
    ) -> bool {
        let config = &self.map.config;
        if !config.detect_parked_vehicles || tracks.agent_type(i) != AgentType::Vehicle {
            return false;
        }
        let still = (0..T_H)
            .filter_map(|back| tracks.state(i, back))
            .all(|s| s.vx.hypot(s.vy) < config.parked_max_speed_mps);
        if !still {
            return false;
        }
        let kinds = [LaneKind::Vehicle, LaneKind::Bus];
        let (pi, offset) = (core::f64::consts::PI, config.parked_min_lane_offset_m);
        let index = &self.map.lane_index;
        if self.scan_all {
            index.nearest_lane_brute_force(lanes, pos, None, pi, offset, &kinds)
        } else {
            index.nearest_lane_with(lanes, pos, None, pi, offset, &kinds, &mut self.near)
        }
        .is_none()
    }

    /// The map elements of `grid` to test against the ego at `p` within `radius_m`, ascending.
    fn near(scan_all: bool, grid: &BoxGrid, p: [f64; 2], radius_m: f64, out: &mut Vec<usize>) {
        if scan_all {
            out.clear();
            out.extend(0..grid.len());
        } else {
            grid.query_near(p, radius_m, out);
        }
    }

    /// Agents, statics, map and header around the ego already written to `out.ego` (history
    /// and dynamics): the one path of every frame, replayed or live.
    pub(crate) fn finish<S: TrackSource>(
        &mut self,
        lanes: &[Lane],
        tracks: &S,
        meta: FrameMeta,
        out: &mut PerceptionFrame,
    ) -> Result<FrameStats, BuildError> {
        let mut stats = FrameStats::default();
        let map = Arc::clone(&self.map);
        out.ego.length_m = meta.ego_length_m;
        out.ego.width_m = meta.ego_width_m;
        let now = out.ego.history[T_H - 1];
        let ego_p = [now.x, now.y];

        // agents and statics
        self.picks.clear();
        self.statics.clear();
        for i in 0..tracks.len() {
            if tracks.is_ego(i) {
                continue;
            }
            let Some(s) = tracks.state(i, 0) else {
                continue;
            };
            let p = [s.x, s.y];
            let d = dist2(p, ego_p).sqrt();
            if tracks.agent_type(i) == AgentType::Static {
                self.statics.push((d, i, false));
            } else if self.is_parked(lanes, tracks, i, p) {
                self.statics.push((d, i, true));
            } else {
                stats.agents_observed += 1;
                self.picks.push((d, i));
            }
        }
        sort_picks(&mut self.picks);
        stats.truncated |= self.picks.len() > FRAME_AGENTS;
        for (slot, &(_, i)) in self.picks.iter().take(FRAME_AGENTS).enumerate() {
            let fa: &mut FrameAgent = &mut out.agents[slot];
            fa.track_id = tracks.track_id(i);
            for h in 0..T_H {
                if let Some(s) = tracks.state(i, T_H - 1 - h) {
                    fa.history[h] = s;
                    fa.history_valid[h] = 1;
                }
            }
            fa.agent_type = match tracks.agent_type(i) {
                AgentType::Pedestrian => agent_type::PEDESTRIAN,
                AgentType::Cyclist => agent_type::CYCLIST,
                AgentType::Vehicle => agent_type::VEHICLE,
                _ => agent_type::OTHER,
            };
            fa.size_is_default = u8::from(tracks.size_is_default(i));
            (fa.length_m, fa.width_m) = tracks.size(i);
            stats.agents_sent += 1;
        }
        out.agent_count = stats.agents_sent;

        self.statics
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        stats.truncated |= self.statics.len() > FRAME_STATICS;
        for (slot, &(_, i, parked)) in self.statics.iter().take(FRAME_STATICS).enumerate() {
            let Some(s) = tracks.state(i, 0) else {
                continue;
            };
            let (length_m, width_m) = tracks.size(i);
            out.statics[slot] = FrameStatic {
                track_id: tracks.track_id(i),
                x: s.x,
                y: s.y,
                heading: s.heading,
                length_m,
                width_m,
                kind: if parked {
                    static_kind::PARKED_VEHICLE
                } else {
                    static_kind::BARRIER
                },
                _pad: [0; 7],
            };
            stats.statics_sent += 1;
            stats.parked_vehicles += u32::from(parked);
        }
        out.static_count = stats.statics_sent;

        // lanes
        self.picks.clear();
        let r = map.config.lane_radius_m;
        Self::near(self.scan_all, &map.lane_grid, ego_p, r, &mut self.near);
        for &i in &self.near {
            let l = &map.lanes[i];
            let d = distance_to(ego_p, &l.centerline, false);
            if d <= r && l.centerline.count >= 2 {
                self.picks.push((d, i));
            }
        }
        sort_picks(&mut self.picks);
        stats.lanes_in_range = self.picks.len() as u32;
        stats.truncated |= self.picks.len() > FRAME_LANES;
        for (slot, &(_, i)) in self.picks.iter().take(FRAME_LANES).enumerate() {
            out.lanes[slot] = map.lanes[i];
            out.lanes[slot].traffic_light = tracks.light(i);
            stats.lanes_sent += 1;
        }
        out.lane_count = stats.lanes_sent;

        // crosswalks and road edges
        let r = map.config.map_object_radius_m;
        self.picks.clear();
        Self::near(self.scan_all, &map.crosswalk_grid, ego_p, r, &mut self.near);
        for &i in &self.near {
            let c = &map.crosswalks[i];
            let d = distance_to(ego_p, c, true);
            if d <= r && c.count >= 1 {
                self.picks.push((d, i));
            }
        }
        sort_picks(&mut self.picks);
        stats.truncated |= self.picks.len() > FRAME_CROSSWALKS;
        for (slot, &(_, i)) in self.picks.iter().take(FRAME_CROSSWALKS).enumerate() {
            out.crosswalks[slot] = map.crosswalks[i];
            stats.crosswalks_sent += 1;
        }
        out.crosswalk_count = stats.crosswalks_sent;

        self.picks.clear();
        Self::near(self.scan_all, &map.road_edge_grid, ego_p, r, &mut self.near);
        for &i in &self.near {
            let e = &map.road_edges[i];
            let d = distance_to(ego_p, e, false);
            if d <= r {
                self.picks.push((d, i));
            }
        }
        sort_picks(&mut self.picks);
        stats.truncated |= self.picks.len() > FRAME_ROAD_EDGES;
        for (slot, &(_, i)) in self.picks.iter().take(FRAME_ROAD_EDGES).enumerate() {
            out.road_edges[slot] = map.road_edges[i];
            stats.road_edges_sent += 1;
        }
        out.road_edge_count = stats.road_edges_sent;

        // header
        let h = &mut out.header;
        h.frame_id = meta.frame_id;
        h.scenario_time_us = meta.time_us;
        h.contract_hash = contract_hash();
        h.flags = meta.flags;
        if map.route_derived {
            h.flags |= flags::ROUTE_DERIVED;
        }
        if stats.truncated {
            h.flags |= flags::TRUNCATED;
            tracing::debug!(
                frame_id = meta.frame_id,
                time_us = meta.time_us,
                ?stats,
                "perception frame truncated"
            );
        }
        validate_perception_frame(out, None)?;
        Ok(stats)
    }
}

/// Acceleration, yaw rate (backward differences over `diff_steps`, fewer where the history
/// is short) and steering from yaw rate and speed: a bicycle with wheelbase L turning at
/// yaw rate w at speed v has tan(steering) = L w / v.
fn derive_dynamics(e: &mut FrameEgo, dt: f64, config: &FrameBuilderConfig) {
    let now = e.history[T_H - 1];
    let k_max = config.diff_steps.clamp(1, T_H - 1);
    let past = (1..=k_max)
        .rev()
        .find(|&k| e.history_valid[T_H - 1 - k] == 1)
        .map(|k| (k, e.history[T_H - 1 - k]));
    let (ax_map, ay_map, turn) = match past {
        Some((k, p)) if dt > 0.0 => {
            let span = k as f64 * dt;
            (
                (now.vx - p.vx) / span,
                (now.vy - p.vy) / span,
                Some((scenario::wrap_angle(now.heading - p.heading), span)),
            )
        }
        _ => (0.0, 0.0, None),
    };
    let yaw_rate = turn.map_or(0.0, |(dh, span)| dh / span);
    // the difference quotient is the acceleration half a span back: resolve it against the
    // heading of that moment, so a steady turn reads as purely lateral
    let mid_heading = now.heading - turn.map_or(0.0, |(dh, _)| dh / 2.0);
    let (s, c) = mid_heading.sin_cos();
    e.ax_mps2 = c * ax_map + s * ay_map;
    e.ay_mps2 = -s * ax_map + c * ay_map;
    let (s, c) = now.heading.sin_cos();
    e.yaw_rate_radps = yaw_rate;
    let v = now.vx * c + now.vy * s;
    e.steering_rad = if v.abs() >= config.steering_min_speed_mps {
        (config.wheelbase_m * yaw_rate / v)
            .atan()
            .clamp(-config.max_steering_rad, config.max_steering_rad)
    } else {
        0.0
    };
}

/// The scenario time of step `t`, microseconds: what a frame of that step carries in its
/// header (replay, closed loop, and the live inputs a scenario is played as).
pub fn step_time_us(t: usize, dt_s: f64) -> i64 {
    (t as f64 * dt_s * 1e6).round() as i64
}

/// The last `T_H` states of a closed-loop ego history, refused when empty or not finite.
fn usable_history(history: &[MapState]) -> Result<&[MapState], BuildError> {
    if history.is_empty() {
        return Err(BuildError::BadEgoHistory("empty"));
    }
    let used = &history[history.len().saturating_sub(T_H)..];
    if used.iter().any(|s| {
        ![s.x, s.y, s.heading, s.vx, s.vy]
            .iter()
            .all(|v| v.is_finite())
    }) {
        return Err(BuildError::BadEgoHistory("non-finite state"));
    }
    Ok(used)
}

/// A closed-loop history (at most `T_H` states, the last one now) into the last slots of `e`,
/// headings wrapped; the slots before its first state stay invalid.
fn fill_closed_loop_history(used: &[MapState], e: &mut FrameEgo) {
    let first = T_H - used.len();
    for (k, s) in used.iter().enumerate() {
        e.history[first + k] = MapState {
            heading: scenario::wrap_angle(s.heading),
            ..*s
        };
        e.history_valid[first + k] = 1;
    }
}

/// The ego's acceleration, yaw rate and steering that [`FrameBuilder::build`] derives from a
/// closed-loop `history` when the source gives none (`EgoInput::dynamics = None`): what a
/// closed-loop client of the live feed (the simulator driving the processes) sends as the
/// measured dynamics, so that the live frame equals the in-process one bit for bit.
pub fn derive_ego_dynamics(
    history: &[MapState],
    dt_s: f64,
    config: &FrameBuilderConfig,
) -> Result<EgoDynamics, BuildError> {
    let used = usable_history(history)?;
    let mut e = empty_frame_ego();
    fill_closed_loop_history(used, &mut e);
    derive_dynamics(&mut e, dt_s, config);
    Ok(EgoDynamics {
        ax_mps2: e.ax_mps2,
        ay_mps2: e.ay_mps2,
        yaw_rate_radps: e.yaw_rate_radps,
        steering_rad: e.steering_rad,
    })
}

fn empty_frame_ego() -> FrameEgo {
    FrameEgo {
        history: [MapState::default(); T_H],
        history_valid: [0; T_H],
        _pad: [0; 4],
        ax_mps2: 0.0,
        ay_mps2: 0.0,
        yaw_rate_radps: 0.0,
        steering_rad: 0.0,
        length_m: 0.0,
        width_m: 0.0,
    }
}

/// The ego's logged history up to step `t` into `e` (slots before the log's start invalid).
fn fill_logged_history(ego: &Agent, t: usize, e: &mut FrameEgo) {
    for slot in 0..T_H {
        let back = T_H - 1 - slot;
        if let Some(s) = t.checked_sub(back).and_then(|k| state_at(ego, k)) {
            e.history[slot] = s;
            e.history_valid[slot] = 1;
        }
    }
}

fn empty_polyline<const N: usize>() -> Polyline<N> {
    Polyline {
        count: 0,
        _pad: 0,
        points: [[0.0; 2]; N],
    }
}

/// Zeroes every byte of the frame (counts, masks, padding) before it is filled.
pub(crate) fn clear(out: &mut PerceptionFrame) {
    // SAFETY: PerceptionFrame is repr(C) plain data for which all-zero bytes are a valid value
    // (ipc_types::Zeroable); byte writes also clear implicit padding.
    unsafe { core::ptr::write_bytes(out as *mut PerceptionFrame, 0, 1) };
}
