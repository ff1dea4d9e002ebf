//! Live mode: a vehicle's inputs -> PerceptionFrame. The map (and route) come from a
//! scenario-format file loaded at start ([`LiveMap`]); the ego state ([`EgoStatus`]) and the
//! tracked objects ([`ObjectList`]) come each cycle. The feed keeps every history itself: the
//! last `T_H` cycles of the ego and of each track, tracks appearing, disappearing and coming
//! back under the same id. A cycle builds the frame from the latest inputs through the very
//! code replay uses ([`BuilderCore::finish`]), so a scenario played as inputs
//! ([`ReplayInputs`]) gives the replayed frames bit for bit.
//!
//! What makes a cycle is the [`LiveTrigger`]: each accepted EgoStatus (step-synchronous: the
//! frame of step k is built when the ego state of step k arrives, after every ObjectList sent
//! before it), or a 10 Hz timer (a vehicle whose inputs are not in step with each other). A
//! cycle without a fresh EgoStatus holds the last one; more than `stale_after_cycles` such
//! cycles in a row (or without an ObjectList) flag the frame [`flags::STALE_INPUT`], and the
//! safety stage answers it with its flagged fallback. A malformed input is refused with its
//! reason, counted and logged; it never reaches a frame.

use crate::builder::{BuilderCore, FrameMeta, TrackSource, clear};
use crate::config::FrameBuilderConfig;
use crate::error::BuildError;
use crate::{FrameBuilder, FrameStats, PreparedMap};
use core::str::FromStr;
use ipc_types::{
    EgoStatus, MapState, OBJECT_LIST_CAP, ObjectList, PerceptionFrame, T_H, TrackedObject,
    ValidationError, Zeroable, contract_hash, flags, object_type, validate_ego_status,
    validate_object_list,
};
use scenario::{AgentType, Scenario};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver};

/// Tracks the feed keeps at once: the objects of a full list plus as many that left less
/// than `T_H` cycles ago. Preallocated; a new track beyond it is dropped and counted.
pub const MAX_TRACKS: usize = 2 * OBJECT_LIST_CAP;

/// What makes a live cycle (`[adapter].live_trigger`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveTrigger {
    /// One cycle per accepted EgoStatus, after every ObjectList sent before it: the frame's
    /// step is the ego state's. Deterministic whatever the timing (the replay publisher, a
    /// simulator in the loop); an ego feed that stops stops the frames.
    EgoStatus,
    /// One cycle per period of the monotonic clock from the latest inputs: frames keep coming
    /// when an input stops (flagged stale), the vehicle's default.
    Timer,
}

/// A `live_trigger` that is neither `ego_status` nor `timer`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("live trigger {0:?}: expected `ego_status` or `timer`")]
pub struct LiveTriggerParseError(pub String);

impl FromStr for LiveTrigger {
    type Err = LiveTriggerParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "ego_status" | "ego-status" | "ego" => Ok(LiveTrigger::EgoStatus),
            "timer" | "realtime" | "real-time" => Ok(LiveTrigger::Timer),
            _ => Err(LiveTriggerParseError(s.to_owned())),
        }
    }
}

/// Settings of the live feed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveConfig {
    pub trigger: LiveTrigger,
    /// Cycle period of the timer trigger, and what a held frame's time advances by, ms.
    pub period_ms: u64,
    /// A frame is flagged stale after more than this many cycles in a row without a fresh
    /// EgoStatus (or ObjectList).
    pub stale_after_cycles: u32,
    /// The first this many cycles (from the first EgoStatus on) only fill the history; frames
    /// start after them. `[adapter].start_step`, so the first live frame has the history of
    /// the first replayed one.
    pub warmup_cycles: u64,
    pub builder: FrameBuilderConfig,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            trigger: LiveTrigger::Timer,
            period_ms: 100,
            stale_after_cycles: 2,
            warmup_cycles: (T_H - 1) as u64,
            builder: FrameBuilderConfig::default(),
        }
    }
}

/// Why a map (or route) file could not be used; the serving map stays.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiveMapError {
    #[error("map {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error("route {path}: {message}")]
    Route { path: PathBuf, message: String },
    #[error("map {path}: {source}")]
    Prepare { path: PathBuf, source: BuildError },
}

/// The map of the live feed: a scenario-format file (its agents are not used; its ego log only
/// where the route is derived from it, as in replay) and the frame builder's preparation.
#[derive(Debug)]
pub struct LiveMap {
    scenario: Scenario,
    prepared: Arc<PreparedMap>,
    path: PathBuf,
}

impl LiveMap {
    /// Loads and prepares the map file; `route`, where given, replaces the file's route: a
    /// JSON array of lane ids, or a scenario-format file whose `route` is taken.
    pub fn load(
        path: &Path,
        route: Option<&Path>,
        config: FrameBuilderConfig,
    ) -> Result<Self, LiveMapError> {
        let mut scenario = Scenario::load(path).map_err(|e| LiveMapError::Load {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if let Some(r) = route {
            scenario.route = Some(read_route(r)?);
        }
        let prepared =
            PreparedMap::new(&scenario, config).map_err(|source| LiveMapError::Prepare {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            scenario,
            prepared: Arc::new(prepared),
            path: path.to_path_buf(),
        })
    }

    /// A map from a scenario already in memory (tests, the simulator).
    pub fn from_scenario(
        scenario: Scenario,
        config: FrameBuilderConfig,
    ) -> Result<Self, BuildError> {
        let prepared = PreparedMap::new(&scenario, config)?;
        Ok(Self {
            scenario,
            prepared: Arc::new(prepared),
            path: PathBuf::new(),
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the route was derived from the file's ego log (neither the file nor `--route`
    /// gave one): frames are flagged ROUTE_DERIVED.
    pub fn route_derived(&self) -> bool {
        self.scenario.route.as_ref().is_none_or(|r| r.is_empty())
    }
}

fn read_route(path: &Path) -> Result<Vec<String>, LiveMapError> {
    let err = |message: String| LiveMapError::Route {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let list = match &value {
        serde_json::Value::Array(a) => a,
        serde_json::Value::Object(o) => match o.get("route") {
            Some(serde_json::Value::Array(a)) => a,
            _ => return Err(err("an object without a `route` array".into())),
        },
        _ => {
            return Err(err(
                "neither an array of lane ids nor an object with `route`".into(),
            ));
        }
    };
    list.iter()
        .enumerate()
        .map(|(i, v)| match v {
            serde_json::Value::String(s) => Ok(s.clone()),
            serde_json::Value::Number(n) => Ok(n.to_string()),
            _ => Err(err(format!("route[{i}] is not a lane id"))),
        })
        .collect()
}

/// An input the feed refused, with the validation's reason.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InputRefusal {
    #[error("EgoStatus (sequence {sequence}) refused: {reason}")]
    EgoStatus {
        sequence: u64,
        reason: ValidationError,
    },
    #[error("ObjectList (sequence {sequence}) refused: {reason}")]
    ObjectList {
        sequence: u64,
        reason: ValidationError,
    },
}

/// What the feed has seen since it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveCounters {
    pub ego_accepted: u64,
    pub ego_refused: u64,
    pub objects_accepted: u64,
    pub objects_refused: u64,
    /// Messages missing by the producers' sequence numbers (a jump of n counts n - 1).
    pub ego_lost: u64,
    pub objects_lost: u64,
    pub cycles: u64,
    pub frames: u64,
    pub stale_frames: u64,
    pub truncated_frames: u64,
    /// New tracks dropped because [`MAX_TRACKS`] were kept already.
    pub tracks_dropped: u64,
    pub map_reloads: u64,
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CycleOutcome {
    /// A frame was written.
    Frame {
        frame_id: u64,
        stats: FrameStats,
        /// The frame is flagged STALE_INPUT.
        stale: bool,
    },
    /// No EgoStatus yet: nothing to plan from.
    NoEgoYet,
    /// The history is still filling (`warmup_cycles`).
    WarmingUp { cycle: u64 },
}

struct Track {
    id: u64,
    kind: AgentType,
    length_m: f32,
    width_m: f32,
    size_is_default: bool,
    states: [MapState; T_H],
    /// The cycle each ring slot holds (0: none); slot = cycle % T_H.
    cycle_of: [u64; T_H],
    last_cycle: u64,
}

/// The tracks at one cycle, ascending id (the order that breaks distance ties, as the log's
/// agent index does in replay).
struct TrackTable {
    tracks: Vec<Track>,
    cycle: u64,
}

fn ring_get(
    states: &[MapState; T_H],
    cycle_of: &[u64; T_H],
    now: u64,
    back: usize,
) -> Option<MapState> {
    let k = now.checked_sub(back as u64).filter(|&k| k >= 1)?;
    let slot = (k % T_H as u64) as usize;
    (back < T_H && cycle_of[slot] == k).then(|| states[slot])
}

impl TrackSource for TrackTable {
    fn len(&self) -> usize {
        self.tracks.len()
    }
    fn is_ego(&self, _i: usize) -> bool {
        false
    }
    fn track_id(&self, i: usize) -> u64 {
        self.tracks[i].id
    }
    fn agent_type(&self, i: usize) -> AgentType {
        self.tracks[i].kind
    }
    fn size(&self, i: usize) -> (f32, f32) {
        (self.tracks[i].length_m, self.tracks[i].width_m)
    }
    fn size_is_default(&self, i: usize) -> bool {
        self.tracks[i].size_is_default
    }
    fn state(&self, i: usize, back: usize) -> Option<MapState> {
        let t = &self.tracks[i];
        ring_get(&t.states, &t.cycle_of, self.cycle, back)
    }
}

fn kind_of(code: u8) -> AgentType {
    match code {
        object_type::VEHICLE => AgentType::Vehicle,
        object_type::PEDESTRIAN => AgentType::Pedestrian,
        object_type::CYCLIST => AgentType::Cyclist,
        object_type::STATIC => AgentType::Static,
        _ => AgentType::Other,
    }
}

fn code_of(kind: AgentType) -> u8 {
    match kind {
        AgentType::Vehicle => object_type::VEHICLE,
        AgentType::Pedestrian => object_type::PEDESTRIAN,
        AgentType::Cyclist => object_type::CYCLIST,
        AgentType::Static => object_type::STATIC,
        AgentType::Other => object_type::OTHER,
    }
}

fn map_state(x: f64, y: f64, heading: f64, vx: f64, vy: f64) -> MapState {
    MapState {
        x,
        y,
        heading: scenario::wrap_angle(heading),
        vx,
        vy,
    }
}

fn lost(previous: Option<u64>, sequence: u64) -> u64 {
    previous.map_or(0, |p| sequence.saturating_sub(p).saturating_sub(1))
}

/// The live feed: inputs in, one PerceptionFrame per cycle out. No allocation per input or
/// per frame (the buffers are sized at start; only a map reload allocates).
pub struct LiveFeed {
    config: LiveConfig,
    map: LiveMap,
    core: BuilderCore,
    tracks: TrackTable,
    ego_states: [MapState; T_H],
    ego_cycle_of: [u64; T_H],
    /// The last accepted EgoStatus and whether it came after the last cycle.
    ego_last: Option<EgoStatus>,
    ego_fresh: bool,
    /// The last accepted ObjectList (a copy: the sample goes back at once).
    objects: Box<ObjectList>,
    objects_seen: bool,
    objects_fresh: bool,
    cycles_without_ego: u32,
    cycles_without_objects: u32,
    /// Cycles since the first EgoStatus (the history's clock; 0 before).
    cycle: u64,
    last_frame_time_us: Option<i64>,
    next_frame_id: u64,
    counters: LiveCounters,
}

impl LiveFeed {
    pub fn new(map: LiveMap, config: LiveConfig) -> Self {
        let core = BuilderCore::new(Arc::clone(&map.prepared), MAX_TRACKS);
        Self {
            config,
            map,
            core,
            tracks: TrackTable {
                tracks: Vec::with_capacity(MAX_TRACKS),
                cycle: 0,
            },
            ego_states: [MapState::default(); T_H],
            ego_cycle_of: [0; T_H],
            ego_last: None,
            ego_fresh: false,
            objects: ObjectList::boxed_zeroed(),
            objects_seen: false,
            objects_fresh: false,
            cycles_without_ego: 0,
            cycles_without_objects: 0,
            cycle: 0,
            last_frame_time_us: None,
            next_frame_id: 1,
            counters: LiveCounters::default(),
        }
    }

    pub fn config(&self) -> &LiveConfig {
        &self.config
    }

    pub fn map(&self) -> &LiveMap {
        &self.map
    }

    pub fn counters(&self) -> &LiveCounters {
        &self.counters
    }

    /// Tracks kept now (seen within the last `T_H` cycles).
    pub fn track_count(&self) -> usize {
        self.tracks.tracks.len()
    }

    /// Takes an EgoStatus as the latest ego state, or refuses it (NaN, a box that is not
    /// positive, time not after the last accepted one, another contract), counted and logged.
    pub fn on_ego_status(&mut self, e: &EgoStatus) -> Result<(), InputRefusal> {
        let previous = self.ego_last.map(|p| (p.timestamp_us, p.sequence));
        if let Err(reason) = validate_ego_status(e, previous.map(|p| p.0)) {
            self.counters.ego_refused += 1;
            let refusal = InputRefusal::EgoStatus {
                sequence: e.sequence,
                reason,
            };
            tracing::warn!(refused = self.counters.ego_refused, "{refusal}");
            return Err(refusal);
        }
        self.counters.ego_lost += lost(previous.map(|p| p.1), e.sequence);
        self.counters.ego_accepted += 1;
        self.ego_last = Some(*e);
        self.ego_fresh = true;
        Ok(())
    }

    /// Takes an ObjectList as the latest objects, or refuses it (NaN, a type out of range, a
    /// count over the capacity, a zero or repeated track id, time not after the last accepted
    /// one, another contract), counted and logged.
    pub fn on_object_list(&mut self, l: &ObjectList) -> Result<(), InputRefusal> {
        let previous = self.objects_seen.then_some(self.objects.timestamp_us);
        if let Err(reason) = validate_object_list(l, previous) {
            self.counters.objects_refused += 1;
            let refusal = InputRefusal::ObjectList {
                sequence: l.sequence,
                reason,
            };
            tracing::warn!(refused = self.counters.objects_refused, "{refusal}");
            return Err(refusal);
        }
        let previous_sequence = self.objects_seen.then_some(self.objects.sequence);
        self.counters.objects_lost += lost(previous_sequence, l.sequence);
        self.counters.objects_accepted += 1;
        // only the part in use: the rest of the copy is never read
        let n = l.count as usize;
        self.objects.contract_hash = l.contract_hash;
        self.objects.sequence = l.sequence;
        self.objects.timestamp_us = l.timestamp_us;
        self.objects.count = l.count;
        self.objects.over_capacity = l.over_capacity;
        self.objects.objects[..n].copy_from_slice(&l.objects[..n]);
        self.objects_seen = true;
        self.objects_fresh = true;
        Ok(())
    }

    /// Replaces the map (a reload validated elsewhere); the histories stay.
    pub fn replace_map(&mut self, map: LiveMap) {
        self.core = BuilderCore::new(Arc::clone(&map.prepared), MAX_TRACKS);
        self.map = map;
        self.counters.map_reloads += 1;
    }

    /// One cycle: moves the histories on by one step with the inputs that came since the last
    /// cycle, then (past the warm-up) builds the frame into `out`.
    pub fn cycle(&mut self, out: &mut PerceptionFrame) -> Result<CycleOutcome, BuildError> {
        let Some(ego) = self.ego_last else {
            return Ok(CycleOutcome::NoEgoYet);
        };
        self.cycle += 1;
        self.counters.cycles += 1;
        let c = self.cycle;
        let slot = (c % T_H as u64) as usize;
        if self.ego_fresh {
            self.ego_states[slot] =
                map_state(ego.x_m, ego.y_m, ego.heading_rad, ego.vx_mps, ego.vy_mps);
            self.ego_cycle_of[slot] = c;
            self.cycles_without_ego = 0;
        } else {
            self.cycles_without_ego = self.cycles_without_ego.saturating_add(1);
        }
        // tracks that have no state left in the window go
        self.tracks.cycle = c;
        self.tracks
            .tracks
            .retain(|t| c.saturating_sub(t.last_cycle) < T_H as u64);
        let mut truncated = false;
        if self.objects_fresh {
            self.cycles_without_objects = 0;
            truncated |= self.objects.over_capacity == 1;
            truncated |= self.apply_objects(c, slot);
        } else {
            self.cycles_without_objects = self.cycles_without_objects.saturating_add(1);
        }
        let fresh_ego = self.ego_fresh;
        self.ego_fresh = false;
        self.objects_fresh = false;
        if c <= self.config.warmup_cycles {
            return Ok(CycleOutcome::WarmingUp { cycle: c });
        }

        clear(out);
        for h in 0..T_H {
            if let Some(s) = ring_get(&self.ego_states, &self.ego_cycle_of, c, T_H - 1 - h) {
                out.ego.history[h] = s;
                out.ego.history_valid[h] = 1;
            }
        }
        if !fresh_ego {
            // held: the last known state stands for now (the frame is flagged when too old)
            out.ego.history[T_H - 1] =
                map_state(ego.x_m, ego.y_m, ego.heading_rad, ego.vx_mps, ego.vy_mps);
            out.ego.history_valid[T_H - 1] = 1;
        }
        out.ego.ax_mps2 = ego.ax_mps2;
        out.ego.ay_mps2 = ego.ay_mps2;
        out.ego.yaw_rate_radps = ego.yaw_rate_radps;
        out.ego.steering_rad = ego.steering_rad;

        let period_us = self.config.period_ms as i64 * 1000;
        let time_us = match (fresh_ego, self.last_frame_time_us) {
            (true, Some(last)) => ego.timestamp_us.max(last + 1),
            (true, None) => ego.timestamp_us,
            (false, Some(last)) => last + period_us,
            (false, None) => ego.timestamp_us,
        };
        let stale_after = self.config.stale_after_cycles;
        let stale = self.cycles_without_ego > stale_after
            || self.cycles_without_objects > stale_after
            || !self.objects_seen;
        let mut extra = 0;
        if stale {
            extra |= flags::STALE_INPUT;
        }
        if truncated {
            extra |= flags::TRUNCATED;
        }
        let frame_id = self.next_frame_id;
        let meta = FrameMeta {
            frame_id,
            time_us,
            ego_length_m: ego.length_m,
            ego_width_m: ego.width_m,
            flags: extra,
        };
        let stats = self
            .core
            .finish(&self.map.scenario.lanes, &self.tracks, meta, out)?;
        self.next_frame_id += 1;
        self.last_frame_time_us = Some(time_us);
        self.counters.frames += 1;
        self.counters.stale_frames += u64::from(stale);
        let truncated = out.header.flags & flags::TRUNCATED != 0;
        self.counters.truncated_frames += u64::from(truncated);
        if stale {
            tracing::debug!(
                frame_id,
                cycles_without_ego = self.cycles_without_ego,
                cycles_without_objects = self.cycles_without_objects,
                "stale inputs: frame flagged"
            );
        }
        Ok(CycleOutcome::Frame {
            frame_id,
            stats,
            stale,
        })
    }

    /// Records the latest ObjectList at cycle `c`; true when a new track found no room.
    fn apply_objects(&mut self, c: u64, slot: usize) -> bool {
        let mut dropped = false;
        let n = (self.objects.count as usize).min(OBJECT_LIST_CAP);
        for o in &self.objects.objects[..n] {
            let tracks = &mut self.tracks.tracks;
            let at = match tracks.binary_search_by_key(&o.track_id, |t| t.id) {
                Ok(at) => at,
                Err(at) if tracks.len() < MAX_TRACKS => {
                    tracks.insert(
                        at,
                        Track {
                            id: o.track_id,
                            kind: AgentType::Other,
                            length_m: 0.0,
                            width_m: 0.0,
                            size_is_default: false,
                            states: [MapState::default(); T_H],
                            cycle_of: [0; T_H],
                            last_cycle: c,
                        },
                    );
                    at
                }
                Err(_) => {
                    self.counters.tracks_dropped += 1;
                    dropped = true;
                    continue;
                }
            };
            let t = &mut tracks[at];
            t.kind = kind_of(o.object_type);
            t.length_m = o.length_m;
            t.width_m = o.width_m;
            t.size_is_default = o.size_is_default == 1;
            t.states[slot] = map_state(o.x_m, o.y_m, o.heading_rad, o.vx_mps, o.vy_mps);
            t.cycle_of[slot] = c;
            t.last_cycle = c;
        }
        dropped
    }
}

/// Merges the two input streams in the order they were sent, for the step-synchronous trigger:
/// every ObjectList stamped no later than the next EgoStatus is taken before that EgoStatus's
/// cycle, a later one waits for the cycle after. A producer that sends each step's ObjectList
/// before its EgoStatus (the replay publisher does) so gets each frame built from the objects of
/// its own step, however the two queues are drained, also while it goes on sending: an
/// ObjectList is taken with no EgoStatus waiting only after the ego queue was read again once
/// the list was in hand (any EgoStatus sent before the list is then seen).
pub struct StepMerge {
    ego: Option<EgoStatus>,
    objects: Box<ObjectList>,
    objects_pending: bool,
}

impl Default for StepMerge {
    fn default() -> Self {
        Self::new()
    }
}

impl StepMerge {
    pub fn new() -> Self {
        Self {
            ego: None,
            objects: ObjectList::boxed_zeroed(),
            objects_pending: false,
        }
    }

    /// Feeds what is waiting into `feed` and runs a cycle per EgoStatus it accepts, calling
    /// `on_cycle` after each. `next_ego` yields the next waiting EgoStatus; `next_objects`
    /// copies the next waiting ObjectList into its argument and says whether there was one.
    /// Refused inputs are counted by the feed and skipped.
    pub fn pump<X>(
        &mut self,
        feed: &mut LiveFeed,
        mut next_ego: impl FnMut() -> Result<Option<EgoStatus>, X>,
        mut next_objects: impl FnMut(&mut ObjectList) -> Result<bool, X>,
        mut on_cycle: impl FnMut(&mut LiveFeed) -> Result<(), X>,
    ) -> Result<(), X> {
        loop {
            if self.ego.is_none() {
                self.ego = next_ego()?;
            }
            loop {
                if !self.objects_pending {
                    self.objects_pending = next_objects(&mut self.objects)?;
                }
                if self.objects_pending && self.ego.is_none() {
                    // the producer may have sent an EgoStatus since the ego queue was last
                    // read, and this ObjectList after it (the next step's): with it taken
                    // now, the list waits for the cycle after that EgoStatus's
                    self.ego = next_ego()?;
                }
                let due = self.objects_pending
                    && self
                        .ego
                        .is_none_or(|e| self.objects.timestamp_us <= e.timestamp_us);
                if !due {
                    break;
                }
                // a refusal is counted and logged by the feed
                let _ = feed.on_object_list(&self.objects);
                self.objects_pending = false;
            }
            let Some(e) = self.ego.take() else {
                return Ok(());
            };
            if feed.on_ego_status(&e).is_ok() {
                on_cycle(feed)?;
            }
        }
    }
}

/// Copies an ObjectList sample into `out` (only the objects in use; a count over the capacity
/// is kept as it is, for the feed to refuse).
pub fn copy_object_list(from: &ObjectList, out: &mut ObjectList) {
    let n = (from.count as usize).min(OBJECT_LIST_CAP);
    out.contract_hash = from.contract_hash;
    out.sequence = from.sequence;
    out.timestamp_us = from.timestamp_us;
    out.count = from.count;
    out.over_capacity = from.over_capacity;
    out._pad = [0; 3];
    out.objects[..n].copy_from_slice(&from.objects[..n]);
}

/// A scenario played as the inputs a vehicle would send: at step `t`, the ego's logged state as
/// an EgoStatus (its dynamics as replay derives them, [`FrameBuilder::logged_ego_dynamics`]) and
/// every other agent observed at `t` as a tracked object (track id = the replay's,
/// [`crate::track_id_of`]; headings as logged, the feed wraps them as replay does). Fed into a
/// [`LiveFeed`] step by step from step 0, the frames from step `warmup_cycles` on are the
/// replayed ones, bit for bit.
pub struct ReplayInputs<'a> {
    builder: FrameBuilder<'a>,
    sequence: u64,
}

impl<'a> ReplayInputs<'a> {
    pub fn new(scenario: &'a Scenario, config: FrameBuilderConfig) -> Result<Self, BuildError> {
        Ok(Self {
            builder: FrameBuilder::new(scenario, config)?,
            sequence: 0,
        })
    }

    pub fn scenario(&self) -> &'a Scenario {
        self.builder.scenario()
    }

    /// The scenario time of step `t`, microseconds: what replay puts in the frame's header.
    pub fn time_us(&self, t: usize) -> i64 {
        crate::builder::step_time_us(t, self.scenario().dt_s)
    }

    /// Writes the inputs of step `t`. Fails where the ego is not observed at `t` (a vehicle
    /// without localisation sends nothing). `objects` is cleared first; objects beyond its
    /// capacity are dropped and flagged, as a vehicle's perception would.
    pub fn fill(
        &mut self,
        t: usize,
        ego: &mut EgoStatus,
        objects: &mut ObjectList,
    ) -> Result<(), BuildError> {
        let d = self.builder.logged_ego_dynamics(t)?;
        let sc = self.scenario();
        let time_us = self.time_us(t);
        self.sequence += 1;
        let e = sc.ego();
        *ego = EgoStatus {
            contract_hash: contract_hash(),
            sequence: self.sequence,
            timestamp_us: time_us,
            x_m: e.x[t],
            y_m: e.y[t],
            heading_rad: e.heading[t],
            vx_mps: e.vx[t],
            vy_mps: e.vy[t],
            ax_mps2: d.ax_mps2,
            ay_mps2: d.ay_mps2,
            yaw_rate_radps: d.yaw_rate_radps,
            steering_rad: d.steering_rad,
            length_m: e.length_m,
            width_m: e.width_m,
        };
        logged_object_list(sc, t, time_us, self.sequence, objects);
        Ok(())
    }
}

/// Every agent but the ego observed at step `t` of `scenario` as the tracked objects a vehicle's
/// perception would report (track id = the replay's, [`crate::track_id_of`]; headings as
/// logged, the feed wraps them as replay does), into `out` (cleared first; objects beyond its
/// capacity are dropped and flagged). What [`ReplayInputs`] sends, and what a simulator that
/// shows the planner the logged agents publishes each step.
pub fn logged_object_list(
    scenario: &Scenario,
    t: usize,
    time_us: i64,
    sequence: u64,
    out: &mut ObjectList,
) {
    let sc = scenario;
    out.contract_hash = contract_hash();
    out.sequence = sequence;
    out.timestamp_us = time_us;
    out.count = 0;
    out.over_capacity = 0;
    out._pad = [0; 3];
    for (i, a) in sc.agents.iter().enumerate() {
        if i == sc.ego_index || !a.is_valid(t) {
            continue;
        }
        let (x, y, h, vx, vy) = (a.x[t], a.y[t], a.heading[t], a.vx[t], a.vy[t]);
        // replay treats a valid step with a non-finite value as not observed
        if ![x, y, h, vx, vy].iter().all(|v| v.is_finite()) {
            continue;
        }
        out.push(TrackedObject {
            track_id: crate::track_id_of(i),
            x_m: x,
            y_m: y,
            heading_rad: h,
            vx_mps: vx,
            vy_mps: vy,
            length_m: a.length_m as f32,
            width_m: a.width_m as f32,
            object_type: code_of(a.agent_type),
            size_is_default: u8::from(a.size_is_default),
            _pad: [0; 6],
        });
    }
}

/// The identity of a file: device, inode, size, mtime s and ns (what a rename or a rewrite
/// changes).
type FileIdentity = (u64, u64, u64, i64, i64);

/// The map file's identity and the route file's, `None` where a file is missing.
type FilesIdentity = [Option<FileIdentity>; 2];

fn file_identity(path: &Path) -> Option<FileIdentity> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.dev(), m.ino(), m.size(), m.mtime(), m.mtime_nsec()))
}

/// Watches the map file (and the route file) like the inference stage watches its model: a
/// changed file is loaded once it has looked the same on two polls in a row (not half
/// written), on a side thread (a big map takes a while to prepare); a valid one is handed over
/// between two cycles, a refused one is reported and the serving map stays.
pub struct MapWatcher {
    map: PathBuf,
    route: Option<PathBuf>,
    config: FrameBuilderConfig,
    serving: Option<FilesIdentity>,
    candidate: Option<FilesIdentity>,
    loading: Option<Receiver<Result<LiveMap, LiveMapError>>>,
}

impl MapWatcher {
    /// Starts from the files as they are now (the map loaded at start).
    pub fn new(map: &Path, route: Option<&Path>, config: FrameBuilderConfig) -> Self {
        let mut w = Self {
            map: map.to_path_buf(),
            route: route.map(Path::to_path_buf),
            config,
            serving: None,
            candidate: None,
            loading: None,
        };
        w.serving = Some(w.identity());
        w
    }

    fn identity(&self) -> FilesIdentity {
        [
            file_identity(&self.map),
            self.route.as_deref().and_then(file_identity),
        ]
    }

    /// Looks at the files (a stat each); starts a load when they changed and held still since
    /// the last poll.
    pub fn poll(&mut self) {
        if self.loading.is_some() {
            return;
        }
        let now = self.identity();
        if Some(now) == self.serving {
            self.candidate = None;
            return;
        }
        if self.candidate != Some(now) {
            self.candidate = Some(now);
            return;
        }
        // stable over two polls: load it; the serving identity moves on either way, so a bad
        // file is tried once, not on every poll
        self.serving = Some(now);
        self.candidate = None;
        let (tx, rx) = mpsc::channel();
        let (map, route, config) = (self.map.clone(), self.route.clone(), self.config);
        let spawned = std::thread::Builder::new()
            .name("map-loader".into())
            .spawn(move || {
                let _ = tx.send(LiveMap::load(&map, route.as_deref(), config));
            });
        match spawned {
            Ok(_) => self.loading = Some(rx),
            Err(e) => tracing::error!(error = %e, "cannot start the map loader thread"),
        }
    }

    /// The outcome of a finished load, once.
    pub fn take_loaded(&mut self) -> Option<Result<LiveMap, LiveMapError>> {
        let rx = self.loading.as_ref()?;
        match rx.try_recv() {
            Ok(r) => {
                self.loading = None;
                Some(r)
            }
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => {
                self.loading = None;
                Some(Err(LiveMapError::Load {
                    path: self.map.clone(),
                    message: "the loader thread died".into(),
                }))
            }
        }
    }

    /// Waits for a load in progress (tests; the stage polls [`MapWatcher::take_loaded`]).
    pub fn wait_loaded(&mut self) -> Option<Result<LiveMap, LiveMapError>> {
        let rx = self.loading.take()?;
        Some(rx.recv().unwrap_or_else(|_| {
            Err(LiveMapError::Load {
                path: self.map.clone(),
                message: "the loader thread died".into(),
            })
        }))
    }
}
