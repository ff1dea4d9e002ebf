//! Training samples (EMoE issue 5): cut from scenarios with the same `FrameBuilder` and
//! `Tensorizer::tensorize` the running service uses, plus ground truth (ego future, agent
//! futures aligned to the FeatureTensors agent order, scene label, interaction intervals),
//! written as safetensors shards with a JSON manifest.
//!
//! Layout of `out_dir`:
//! - `manifest.json`: contract hash, config, tensor specs, per-split sample counts per scene
//!   type, shards, source scenarios with their split, dropped-sample counts;
//! - `{split}-{k:05}.safetensors`: tensors with a leading sample axis, names and per-sample
//!   shapes in [`sample_tensor_specs`]. The model inputs carry exactly the names of
//!   `ipc_types::model_inputs()`.
//!
//! Splits are by scenario (a hash of its id), so no scenario feeds two splits. Per-scene-type
//! caps keep a deterministic subset (ordered by a hash of scenario id and step) so a
//! frequent type (straight driving) does not drown the rare ones.

pub mod augment;

use augment::{AugmentConfig, Clutter, Perturbation, Stream};
use ipc_types::{
    EGO_CH, FeatureTensors, MapState, N_A, N_SCENE, PerceptionFrame, SCENE_NAMES, T_F, TRAJ_CH,
    Zeroable, contract_hash_hex,
};
use perception_adapter::{
    BuildError, EgoDynamics, EgoInput, FrameBuilder, FrameBuilderConfig, agent_index_of,
    track_id_of,
};
use rayon::prelude::*;
use safetensors::Dtype;
use scenario::{InteractionConfig, InteractionKind, LabelConfig, Scenario, SceneLabeller};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tensorizer::{
    TensorizeError, TensorizeStats, Tensorizer, TensorizerConfig, agent_futures_in_ego_frame,
    ego_future_in_ego_frame,
};

/// One scenario's samples, its frame errors and its augmentation counts (or why it failed).
type ScenarioResult = Result<(Vec<Sample>, usize, Augmented), DatasetError>;

/// A dataset split.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl core::str::FromStr for Split {
    type Err = DatasetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Split::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| DatasetError::Config(format!("unknown split {s:?} (train, val, test)")))
    }
}

/// How samples are cut and split.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// A sample every this many steps of a scenario.
    pub stride_steps: usize,
    /// First step sampled: `T_H - 1` gives every sample a full 2 s history.
    pub first_step: usize,
    /// Keep only samples whose ego future is observed for all T_F steps.
    pub require_full_ego_future: bool,
    /// Samples per shard file.
    pub shard_samples: usize,
    /// Most training samples per scene type (None: no cap).
    pub max_per_scene_train: Option<usize>,
    /// Most validation / test samples per scene type (None: no cap).
    pub max_per_scene_eval: Option<usize>,
    pub val_fraction: f64,
    pub test_fraction: f64,
    /// Put every scenario into this split (for example the real recordings into `test`).
    pub force_split: Option<Split>,
    pub frame: FrameBuilderConfig,
    pub tensorizer: TensorizerConfig,
    /// Perturbed starts and other vehicles as demonstrators (off by default).
    pub augment: AugmentConfig,
    /// JSON-lines files of closed-loop states labelled by the expert (DAgger rounds); their
    /// samples join the split of their scenario. Scenarios not among the inputs are refused.
    pub visited: Vec<PathBuf>,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            stride_steps: 1,
            first_step: ipc_types::T_H - 1,
            require_full_ego_future: true,
            shard_samples: 512,
            max_per_scene_train: Some(4000),
            max_per_scene_eval: None,
            val_fraction: 0.1,
            test_fraction: 0.1,
            force_split: None,
            frame: FrameBuilderConfig::default(),
            tensorizer: TensorizerConfig::default(),
            augment: AugmentConfig::default(),
            visited: Vec::new(),
        }
    }
}

/// Why the dataset could not be built.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Scenario(#[from] scenario::ScenarioError),
    #[error("frame builder: {0}")]
    Build(#[from] BuildError),
    #[error(transparent)]
    Tensorize(#[from] TensorizeError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: safetensors: {message}")]
    Safetensors { path: PathBuf, message: String },
    #[error("dataset config: {0}")]
    Config(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// 64-bit FNV-1a followed by the splitmix64 finalizer: a stable hash (std's hasher may change
/// between releases) for splits and cap order. FNV alone leaves the high bits of similar ids
/// (`scenario-17`, `scenario-18`) correlated; the finalizer spreads them.
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// The split of a scenario: its id hashed to [0, 1): test below `test_fraction`, then val.
pub fn split_of(scenario_id: &str, config: &DatasetConfig) -> Split {
    if let Some(s) = config.force_split {
        return s;
    }
    let u = (fnv1a(scenario_id.bytes()) >> 11) as f64 / (1u64 << 53) as f64;
    if u < config.test_fraction {
        Split::Test
    } else if u < config.test_fraction + config.val_fraction {
        Split::Val
    } else {
        Split::Train
    }
}

/// Interaction kind codes in `interaction_kind`.
/// Codes of the `sample_kind` tensor (bit flags).
pub mod sample_kind {
    /// The logged ego at a logged step.
    pub const LOGGED: u8 = 0;
    /// The ego's start was perturbed and the scene re-normalised around it.
    pub const PERTURBED: u8 = 1;
    /// Another vehicle of the log stands in for the ego.
    pub const AGENT_DEMO: u8 = 2;
    /// A state the learned planner reached in closed loop, labelled by the expert (DAgger).
    pub const VISITED: u8 = 4;
}

/// One state a learned planner visited in closed loop, with the expert's label: what the
/// DAgger collector (`learned-planner`'s `dagger-collect`) writes, one JSON object per line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VisitedState {
    /// The scenario file (as given to the collector).
    pub scenario: String,
    pub scenario_id: String,
    pub step: usize,
    /// The simulated ego at the logged reference point (box centre) as `[x, y, heading, vx,
    /// vy]` (map frame), oldest first, the last one at `step` (at most T_H used).
    pub history: Vec<[f64; 5]>,
    /// The expert's plan from that state: logged-point states at steps+1 ..= step+T_F, same
    /// channels.
    pub label: Vec<[f64; 5]>,
}

impl VisitedState {
    pub fn map_state(v: &[f64; 5]) -> MapState {
        MapState {
            x: v[0],
            y: v[1],
            heading: scenario::wrap_angle(v[2]),
            vx: v[3],
            vy: v[4],
        }
    }
}

/// Reads a JSON-lines file of [`VisitedState`]s; a bad line is an error naming the line.
pub fn read_visited(path: &Path) -> Result<Vec<VisitedState>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let v: VisitedState = serde_json::from_str(l)
                .map_err(|e| DatasetError::Config(format!("{}:{}: {e}", path.display(), i + 1)))?;
            if v.history.is_empty() || v.label.len() != T_F {
                return Err(DatasetError::Config(format!(
                    "{}:{}: a visited state needs a history and {T_F} label states (has {} and {})",
                    path.display(),
                    i + 1,
                    v.history.len(),
                    v.label.len()
                )));
            }
            let finite = v
                .history
                .iter()
                .chain(&v.label)
                .all(|m| m.iter().all(|x| x.is_finite()));
            if !finite {
                return Err(DatasetError::Config(format!(
                    "{}:{}: non-finite state",
                    path.display(),
                    i + 1
                )));
            }
            Ok(v)
        })
        .collect()
}

pub mod interaction_code {
    pub const NONE: u8 = 0;
    pub const OVERTAKE: u8 = 1;
    pub const YIELD: u8 = 2;
}

/// One training sample. Heap-allocated (FeatureTensors alone is ~110 KiB).
pub struct Sample {
    /// Exactly what the service's tensorizer publishes for this frame (header included).
    pub features: Box<FeatureTensors>,
    /// `TRAJ_CHANNELS` (x, y, heading, v), ego frame of `features`, steps t+1 ..= t+T_F.
    pub ego_future: Box<[[f32; TRAJ_CH]; T_F]>,
    pub ego_future_mask: [u8; T_F],
    /// Row a is `features.agent_track_ids[a]`.
    pub agent_futures: Box<[[[f32; TRAJ_CH]; T_F]; N_A]>,
    pub agent_futures_mask: Box<[[u8; T_F]; N_A]>,
    /// Index into `SCENE_NAMES`.
    pub scene: u8,
    /// Per agent row: agent t_in, t_out, ego t_in, ego t_out (future step offsets, 1 = 0.1 s);
    /// zero where `interaction_kind` is NONE.
    pub interaction_steps: Box<[[i32; 4]; N_A]>,
    /// [`interaction_code`] per agent row.
    pub interaction_kind: [u8; N_A],
    /// Interactions whose agent is not among the sample's agents (a static object, or beyond
    /// the N_A nearest).
    pub interactions_unaligned: u32,
    pub step: u32,
    /// [`sample_kind`] bits.
    pub kind: u8,
}

impl Sample {
    pub fn new() -> Self {
        Self {
            features: FeatureTensors::boxed_zeroed(),
            ego_future: Box::new([[0.0; TRAJ_CH]; T_F]),
            ego_future_mask: [0; T_F],
            agent_futures: Box::new([[[0.0; TRAJ_CH]; T_F]; N_A]),
            agent_futures_mask: Box::new([[0; T_F]; N_A]),
            scene: 0,
            interaction_steps: Box::new([[0; 4]; N_A]),
            interaction_kind: [0; N_A],
            interactions_unaligned: 0,
            step: 0,
            kind: sample_kind::LOGGED,
        }
    }
}

impl Default for Sample {
    fn default() -> Self {
        Self::new()
    }
}

fn logged_state(s: &Scenario, agent_index: usize, t: usize) -> Option<MapState> {
    let a = s.agents.get(agent_index)?;
    if !a.is_valid(t) {
        return None;
    }
    let m = MapState {
        x: *a.x.get(t)?,
        y: *a.y.get(t)?,
        heading: scenario::wrap_angle(*a.heading.get(t)?),
        vx: *a.vx.get(t)?,
        vy: *a.vy.get(t)?,
    };
    [m.x, m.y, m.heading, m.vx, m.vy]
        .iter()
        .all(|v| v.is_finite())
        .then_some(m)
}

/// Builds the samples of one scenario: the service's frame builder and tensorizer plus the
/// scenario crate's labeller.
pub struct SampleBuilder<'a> {
    scenario: &'a Scenario,
    frames: FrameBuilder<'a>,
    tensorizer: Tensorizer,
    labeller: SceneLabeller<'a>,
    interaction: InteractionConfig,
    frame: Box<PerceptionFrame>,
    augment: AugmentConfig,
    history: Vec<MapState>,
}

impl<'a> SampleBuilder<'a> {
    pub fn new(scenario: &'a Scenario, config: &DatasetConfig) -> Result<Self, DatasetError> {
        Ok(Self {
            scenario,
            frames: FrameBuilder::new(scenario, config.frame)?,
            tensorizer: Tensorizer::new(config.tensorizer),
            labeller: SceneLabeller::new(scenario, LabelConfig::default()),
            interaction: InteractionConfig::default(),
            frame: PerceptionFrame::boxed_zeroed(),
            augment: config.augment,
            history: Vec::with_capacity(ipc_types::T_H),
        })
    }

    /// The PerceptionFrame of the last `build` (what the replay feed would publish).
    pub fn frame(&self) -> &PerceptionFrame {
        &self.frame
    }

    /// Fills `out` with the sample at step `t`; `frame_id` goes into the headers. The features
    /// are `FrameBuilder::build_logged` then `Tensorizer::tensorize`: the service's path.
    pub fn build(
        &mut self,
        t: usize,
        frame_id: u64,
        out: &mut Sample,
    ) -> Result<TensorizeStats, DatasetError> {
        self.build_with(t, frame_id, None, None, out)
    }

    /// [`SampleBuilder::build`] with the ego's start moved by `perturbation`: the frame is
    /// built by `FrameBuilder::build` from the perturbed ego history (the closed loop's path),
    /// so the whole scene is re-normalised around the perturbed pose, and the target is the
    /// expert's logged future in that frame, its first `refit_s` refitted from the perturbed
    /// start (see [`AugmentConfig`]). Not applied (and `out.kind` says so) when the logged
    /// speed is below `perturb_min_speed_mps` or the moved box would touch another box.
    /// `clutter` adds distractor lanes and parked vehicles to the frame before it is
    /// tensorized, clear of the ego's logged 8-s path and the route (see [`Clutter`]).
    pub fn build_with(
        &mut self,
        t: usize,
        frame_id: u64,
        perturbation: Option<&Perturbation>,
        clutter: Option<&Clutter>,
        out: &mut Sample,
    ) -> Result<TensorizeStats, DatasetError> {
        self.frames.build_logged(t, frame_id, &mut self.frame)?;
        out.kind = sample_kind::LOGGED;
        let mut start = None;
        if let Some(p) = perturbation
            && let Some(dynamics) = self.perturbed_history(p)
        {
            let ego = EgoInput {
                history: &self.history,
                dynamics: Some(dynamics),
            };
            self.frames.build(t, frame_id, &ego, &mut self.frame)?;
            out.kind |= sample_kind::PERTURBED;
            let now = self.history[self.history.len() - 1];
            start = Some([
                now.vx.hypot(now.vy),
                dynamics.ax_mps2,
                dynamics.yaw_rate_radps,
            ]);
        }
        if let Some(c) = clutter {
            let s = self.scenario;
            let path: Vec<[f64; 2]> = (0..=T_F)
                .filter_map(|k| logged_state(s, s.ego_index, t + k))
                .map(|m| [m.x, m.y])
                .collect();
            c.apply(&mut self.frame, &path);
        }
        let stats = self.tensorizer.tensorize(&self.frame, &mut out.features)?;
        let s = self.scenario;
        let ego = s.ego_index;
        ego_future_in_ego_frame(
            &out.features,
            |k| logged_state(s, ego, t + k),
            &mut out.ego_future,
            &mut out.ego_future_mask,
        );
        self.finish(t, start, out);
        Ok(stats)
    }

    /// A sample from a state the closed loop visited (DAgger): the frame built from the
    /// visited ego history exactly as the closed loop builds it (`FrameBuilder::build`,
    /// dynamics derived from the history), the target `label` (the expert's plan from that
    /// state: map-frame logged-point states at steps t+1..=t+T_F) in its ego frame.
    /// `clutter` adds distractors as [`SampleBuilder::build_with`] does, clear of the visited
    /// pose and the expert's plan from it.
    pub fn build_visited(
        &mut self,
        t: usize,
        frame_id: u64,
        history: &[MapState],
        label: &[MapState],
        clutter: Option<&Clutter>,
        out: &mut Sample,
    ) -> Result<TensorizeStats, DatasetError> {
        let ego = EgoInput {
            history,
            dynamics: None,
        };
        self.frames.build(t, frame_id, &ego, &mut self.frame)?;
        out.kind = sample_kind::VISITED;
        if let Some(c) = clutter {
            let path: Vec<[f64; 2]> = history
                .last()
                .into_iter()
                .chain(label)
                .map(|m| [m.x, m.y])
                .collect();
            c.apply(&mut self.frame, &path);
        }
        let stats = self.tensorizer.tensorize(&self.frame, &mut out.features)?;
        ego_future_in_ego_frame(
            &out.features,
            |k| label.get(k.wrapping_sub(1)).copied(),
            &mut out.ego_future,
            &mut out.ego_future_mask,
        );
        self.finish(t, None, out);
        Ok(stats)
    }

    /// What every sample shares once its features and ego target are in `out`: the start
    /// refit of a perturbed sample, the agents' logged futures, scene and interaction labels.
    fn finish(&mut self, t: usize, start: Option<[f64; 3]>, out: &mut Sample) {
        let s = self.scenario;
        if let Some(start) = start {
            let steps = (self.augment.refit_s / s.dt_s).round() as usize;
            if steps >= 2 {
                augment::refit_start(
                    &mut out.ego_future,
                    &out.ego_future_mask,
                    steps,
                    s.dt_s,
                    start,
                );
            }
        }
        // track ids are the frame builder's (perception_adapter::track_id_of)
        agent_futures_in_ego_frame(
            &out.features,
            |id, k| logged_state(s, agent_index_of(id)?, t + k),
            &mut out.agent_futures,
            &mut out.agent_futures_mask,
        );
        let labels = self.labeller.label_sample(t, &self.interaction);
        out.scene = labels.scene.scene.index() as u8;
        *out.interaction_steps = [[0; 4]; N_A];
        out.interaction_kind = [interaction_code::NONE; N_A];
        out.interactions_unaligned = 0;
        let n = out.features.agent_count as usize;
        for i in &labels.interactions {
            let id = track_id_of(i.agent_index);
            let Some(row) = out.features.agent_track_ids[..n]
                .iter()
                .position(|&x| x == id)
            else {
                out.interactions_unaligned += 1;
                continue;
            };
            let clamp = |v: usize| i32::try_from(v).unwrap_or(i32::MAX);
            out.interaction_steps[row] = [
                clamp(i.t_in),
                clamp(i.t_out),
                clamp(i.ego_t_in),
                clamp(i.ego_t_out),
            ];
            out.interaction_kind[row] = match i.kind {
                InteractionKind::Overtake => interaction_code::OVERTAKE,
                InteractionKind::Yield => interaction_code::YIELD,
            };
        }
        out.step = t as u32;
    }
}

impl SampleBuilder<'_> {
    /// Whether the ego of the last built (logged) frame is slower than the perturbation's
    /// minimum speed.
    fn logged_speed_below_min(&self) -> bool {
        let now = self.frame.ego.history[ipc_types::T_H - 1];
        let (s, c) = now.heading.sin_cos();
        now.vx * c + now.vy * s < self.augment.perturb_min_speed_mps
    }

    /// The perturbed ego history of the logged frame in `self.frame` into `self.history`,
    /// and the perturbed dynamics; `None` when the perturbation does not apply.
    fn perturbed_history(&mut self, p: &Perturbation) -> Option<EgoDynamics> {
        let e = &self.frame.ego;
        let now = e.history[ipc_types::T_H - 1];
        let (s, c) = now.heading.sin_cos();
        if now.vx * c + now.vy * s < self.augment.perturb_min_speed_mps {
            return None;
        }
        if !p.apply_to_history(&e.history, &e.history_valid, &mut self.history) {
            return None;
        }
        let cur = *self.history.last()?;
        let ego_box = [cur.x, cur.y, cur.heading, e.length_m, e.width_m];
        let margin = self.augment.collision_margin_m;
        let f = &*self.frame;
        let agents = f.agents[..(f.agent_count as usize).min(f.agents.len())]
            .iter()
            .filter(|a| a.history_valid[ipc_types::T_H - 1] == 1)
            .map(|a| {
                let h = a.history[ipc_types::T_H - 1];
                [
                    h.x,
                    h.y,
                    h.heading,
                    f64::from(a.length_m),
                    f64::from(a.width_m),
                ]
            });
        let statics = f.statics[..(f.static_count as usize).min(f.statics.len())]
            .iter()
            .map(|o| {
                [
                    o.x,
                    o.y,
                    o.heading,
                    f64::from(o.length_m),
                    f64::from(o.width_m),
                ]
            });
        if agents
            .chain(statics)
            .any(|b| augment::boxes_overlap(ego_box, b, margin))
        {
            return None;
        }
        Some(p.apply_to_dynamics(EgoDynamics {
            ax_mps2: e.ax_mps2,
            ay_mps2: e.ay_mps2,
            yaw_rate_radps: e.yaw_rate_radps,
            steering_rad: e.steering_rad,
        }))
    }
}

/// Name, dtype and per-sample shape of every tensor in a shard, in file order.
pub fn sample_tensor_specs() -> Vec<(&'static str, Dtype, Vec<usize>)> {
    use ipc_types::*;
    vec![
        ("ego_state", Dtype::F32, vec![EGO_CH]),
        ("agents", Dtype::F32, vec![N_A, T_H, AGENT_CH]),
        ("agents_mask", Dtype::U8, vec![N_A, T_H]),
        ("static_objects", Dtype::F32, vec![N_S, STATIC_CH]),
        ("static_mask", Dtype::U8, vec![N_S]),
        ("map_points", Dtype::F32, vec![N_M, L_P, MAP_POINT_CH]),
        ("map_points_mask", Dtype::U8, vec![N_M, L_P]),
        ("map_attrs", Dtype::F32, vec![N_M, MAP_ATTR_CH]),
        ("map_mask", Dtype::U8, vec![N_M]),
        ("reference_line", Dtype::F32, vec![N_R, REF_CH]),
        ("reference_mask", Dtype::U8, vec![N_R]),
        ("map_from_ego", Dtype::F64, vec![3]),
        ("agent_track_ids", Dtype::U64, vec![N_A]),
        ("header_flags", Dtype::U32, vec![]),
        ("ego_future", Dtype::F32, vec![T_F, TRAJ_CH]),
        ("ego_future_mask", Dtype::U8, vec![T_F]),
        ("agent_futures", Dtype::F32, vec![N_A, T_F, TRAJ_CH]),
        ("agent_futures_mask", Dtype::U8, vec![N_A, T_F]),
        ("scene_label", Dtype::I64, vec![]),
        ("interaction_steps", Dtype::I32, vec![N_A, 4]),
        ("interaction_kind", Dtype::U8, vec![N_A]),
        ("scenario_index", Dtype::I32, vec![]),
        ("step", Dtype::I32, vec![]),
        ("sample_kind", Dtype::U8, vec![]),
    ]
}

fn put_f32(buf: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

/// Appends one sample's bytes for tensor `name` (little-endian, row-major).
fn append(name: &str, s: &Sample, scenario_index: i32, buf: &mut Vec<u8>) {
    let f = &s.features;
    match name {
        "ego_state" => put_f32(buf, &f.ego_state),
        "agents" => put_f32(buf, f.agents.as_flattened().as_flattened()),
        "agents_mask" => buf.extend_from_slice(f.agents_mask.as_flattened()),
        "static_objects" => put_f32(buf, f.static_objects.as_flattened()),
        "static_mask" => buf.extend_from_slice(&f.static_mask),
        "map_points" => put_f32(buf, f.map_points.as_flattened().as_flattened()),
        "map_points_mask" => buf.extend_from_slice(f.map_points_mask.as_flattened()),
        "map_attrs" => put_f32(buf, f.map_attrs.as_flattened()),
        "map_mask" => buf.extend_from_slice(&f.map_mask),
        "reference_line" => put_f32(buf, f.reference_line.as_flattened()),
        "reference_mask" => buf.extend_from_slice(&f.reference_mask),
        "map_from_ego" => f
            .map_from_ego
            .iter()
            .for_each(|x| buf.extend_from_slice(&x.to_le_bytes())),
        "agent_track_ids" => f
            .agent_track_ids
            .iter()
            .for_each(|x| buf.extend_from_slice(&x.to_le_bytes())),
        "header_flags" => buf.extend_from_slice(&f.header.flags.to_le_bytes()),
        "ego_future" => put_f32(buf, s.ego_future.as_flattened()),
        "ego_future_mask" => buf.extend_from_slice(&s.ego_future_mask),
        "agent_futures" => put_f32(buf, s.agent_futures.as_flattened().as_flattened()),
        "agent_futures_mask" => buf.extend_from_slice(s.agent_futures_mask.as_flattened()),
        "scene_label" => buf.extend_from_slice(&i64::from(s.scene).to_le_bytes()),
        "interaction_steps" => s
            .interaction_steps
            .as_flattened()
            .iter()
            .for_each(|x| buf.extend_from_slice(&x.to_le_bytes())),
        "interaction_kind" => buf.extend_from_slice(&s.interaction_kind),
        "scenario_index" => buf.extend_from_slice(&scenario_index.to_le_bytes()),
        "step" => buf.extend_from_slice(&(s.step as i32).to_le_bytes()),
        "sample_kind" => buf.push(s.kind),
        _ => debug_assert!(false, "no writer for tensor {name}"),
    }
}

/// Accumulates samples of one split and writes them as numbered shard files.
struct ShardWriter {
    dir: PathBuf,
    split: Split,
    specs: Vec<(&'static str, Dtype, Vec<usize>)>,
    buffers: Vec<Vec<u8>>,
    in_shard: usize,
    shards: Vec<ShardInfo>,
}

/// One written shard.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShardInfo {
    pub file: String,
    pub samples: usize,
}

impl ShardWriter {
    fn new(dir: &Path, split: Split) -> Self {
        let specs = sample_tensor_specs();
        Self {
            dir: dir.to_owned(),
            split,
            buffers: vec![Vec::new(); specs.len()],
            specs,
            in_shard: 0,
            shards: Vec::new(),
        }
    }

    fn push(
        &mut self,
        s: &Sample,
        scenario_index: i32,
        shard_samples: usize,
    ) -> Result<(), DatasetError> {
        for ((name, _, _), buf) in self.specs.iter().zip(&mut self.buffers) {
            append(name, s, scenario_index, buf);
        }
        self.in_shard += 1;
        if self.in_shard >= shard_samples.max(1) {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), DatasetError> {
        if self.in_shard == 0 {
            return Ok(());
        }
        let file = format!("{}-{:05}.safetensors", self.split.name(), self.shards.len());
        let path = self.dir.join(&file);
        let sa_err = |e: safetensors::SafeTensorError| DatasetError::Safetensors {
            path: path.clone(),
            message: e.to_string(),
        };
        let mut views = Vec::with_capacity(self.specs.len());
        for ((name, dtype, shape), buf) in self.specs.iter().zip(&self.buffers) {
            let mut full = vec![self.in_shard];
            full.extend_from_slice(shape);
            views.push((
                *name,
                safetensors::tensor::TensorView::new(*dtype, full, buf).map_err(sa_err)?,
            ));
        }
        // one key only: safetensors writes the metadata map in hash order, and a second key
        // would make two runs' files differ byte-wise (the split is in the file name)
        let meta =
            std::collections::HashMap::from([("contract_hash".to_owned(), contract_hash_hex())]);
        safetensors::serialize_to_file(views, Some(meta), &path).map_err(sa_err)?;
        tracing::info!(file, samples = self.in_shard, "shard written");
        self.shards.push(ShardInfo {
            file,
            samples: self.in_shard,
        });
        self.buffers.iter_mut().for_each(Vec::clear);
        self.in_shard = 0;
        Ok(())
    }
}

/// What the manifest says about one source scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScenarioEntry {
    pub path: String,
    pub id: String,
    pub source: String,
    pub split: Split,
    pub samples: usize,
    pub per_scene: BTreeMap<String, usize>,
}

/// Samples and shards of one split.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitEntry {
    pub samples: usize,
    pub scenarios: usize,
    pub per_scene: BTreeMap<String, usize>,
    pub shards: Vec<ShardInfo>,
}

/// Samples that were not written, by reason.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Dropped {
    /// Over the per-scene cap of their split.
    pub capped: usize,
    /// The ego future is not observed for all T_F steps.
    pub short_future: usize,
    /// The frame could not be built or tensorized (logged with the reason).
    pub frame_errors: usize,
    /// Interactions with objects that are not among a sample's agents (statics, far agents).
    pub interactions_unaligned: usize,
}

/// What the augmentation added (the switches themselves are in `config.augment`).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Augmented {
    /// Samples written with a perturbed start.
    pub perturbed: usize,
    /// Perturbations drawn but not applied: the logged speed was below the minimum.
    pub perturb_too_slow: usize,
    /// Perturbations drawn but not applied: the moved box would touch another box.
    pub perturb_collision: usize,
    /// Samples written with another vehicle as the ego.
    pub agent_demos: usize,
    /// Demonstrator variants whose route could not be derived (not on the lanes).
    pub agent_demo_off_map: usize,
    /// Samples from closed-loop states labelled by the expert (DAgger).
    #[serde(default)]
    pub visited: usize,
    /// Samples whose map got distractor lanes and parked vehicles, or lost its speed limits.
    #[serde(default)]
    pub cluttered: usize,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub contract_hash: String,
    pub contract_version: u32,
    pub scene_names: Vec<String>,
    pub config: DatasetConfig,
    /// (name, dtype, per-sample shape) in file order.
    pub tensors: Vec<(String, String, Vec<usize>)>,
    pub splits: BTreeMap<Split, SplitEntry>,
    pub scenarios: Vec<ScenarioEntry>,
    pub dropped: Dropped,
    #[serde(default)]
    pub augmented: Augmented,
}

/// Scenario files among `inputs`: files as given, directories' `.json` / `.bin` / `.bincode`
/// entries (not recursive), sorted so the dataset does not depend on directory order.
pub fn scenario_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = scenario::scenario_files(inputs)?;
    // one global order (explicit files too): the dataset does not depend on argument order
    out.sort();
    out.dedup();
    Ok(out)
}

/// One sample to build: a step, and the agent standing in for the ego (`None`: the ego).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Cut {
    demo: Option<usize>,
    step: usize,
    /// Index into the visited states (DAgger), for samples from a closed-loop state.
    visited: Option<usize>,
}

/// The random stream of one sample: scenario id, step and demonstrator hashed.
fn sample_stream(scenario_id: &str, cut: Cut) -> Stream {
    let demo = cut.demo.map_or(u64::MAX, |a| a as u64);
    Stream::new(fnv1a(
        scenario_id
            .bytes()
            .chain(b"augment".iter().copied())
            .chain((cut.step as u64).to_le_bytes())
            .chain(demo.to_le_bytes()),
    ))
}

/// The samples of one scenario at `cuts` (sorted: the ego's first, then each demonstrator's),
/// how many failed (logged) and what augmentation did.
fn build_scenario(
    path: &Path,
    cuts: &[Cut],
    config: &DatasetConfig,
    visited: &[VisitedState],
) -> Result<(Vec<Sample>, usize, Augmented), DatasetError> {
    let mut aug = Augmented::default();
    if cuts.is_empty() {
        return Ok((Vec::new(), 0, aug));
    }
    let s = Scenario::load(path)?;
    let mut out = Vec::with_capacity(cuts.len());
    let mut errors = 0;
    let mut i = 0;
    while i < cuts.len() {
        let demo = cuts[i].demo;
        let j = i + cuts[i..].iter().take_while(|c| c.demo == demo).count();
        let variant;
        let scen = match demo {
            None => &s,
            Some(a) => {
                variant = augment::as_ego(&s, a);
                &variant
            }
        };
        let mut builder = SampleBuilder::new(scen, config)?;
        for &cut in &cuts[i..j] {
            let t = cut.step;
            let mut sample = Sample::new();
            if let Some(v) = cut.visited.and_then(|i| visited.get(i)) {
                let history: Vec<MapState> =
                    v.history.iter().map(VisitedState::map_state).collect();
                let label: Vec<MapState> = v.label.iter().map(VisitedState::map_state).collect();
                let clutter = Clutter::draw(&config.augment, &mut sample_stream(&s.id, cut));
                match builder.build_visited(
                    t,
                    t as u64 + 1,
                    &history,
                    &label,
                    clutter.as_ref(),
                    &mut sample,
                ) {
                    Ok(_) => {
                        aug.visited += 1;
                        if clutter.is_some() {
                            aug.cluttered += 1;
                        }
                        out.push(sample);
                    }
                    Err(e) => {
                        tracing::warn!(scenario = %path.display(), step = t, error = %e, "visited state skipped");
                        errors += 1;
                    }
                }
                continue;
            }
            let mut stream = sample_stream(&s.id, cut);
            let perturbation = Perturbation::draw(&config.augment, &mut stream);
            let clutter = Clutter::draw(&config.augment, &mut stream);
            match builder.build_with(
                t,
                t as u64 + 1,
                perturbation.as_ref(),
                clutter.as_ref(),
                &mut sample,
            ) {
                Ok(_) => {
                    if clutter.is_some() {
                        aug.cluttered += 1;
                    }
                    if demo.is_some() {
                        sample.kind |= sample_kind::AGENT_DEMO;
                        aug.agent_demos += 1;
                    }
                    if sample.kind & sample_kind::PERTURBED != 0 {
                        aug.perturbed += 1;
                    } else if perturbation.is_some() {
                        if builder.logged_speed_below_min() {
                            aug.perturb_too_slow += 1;
                        } else {
                            aug.perturb_collision += 1;
                        }
                    }
                    out.push(sample);
                }
                Err(e) => {
                    tracing::warn!(scenario = %path.display(), step = t, demo = ?demo, error = %e, "sample skipped");
                    errors += 1;
                }
            }
        }
        i = j;
    }
    Ok((out, errors, aug))
}

/// Builds the dataset from `inputs` into `out_dir`, writes `manifest.json` and returns it.
/// Two passes: labels of every candidate sample (for the caps), then frames of the kept ones.
/// `progress` is called after each scenario of the second pass with (done, total). The
/// second pass runs on rayon's pool (`RAYON_NUM_THREADS`); the output does not depend on it.
pub fn build_dataset(
    inputs: &[PathBuf],
    out_dir: &Path,
    config: &DatasetConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<Manifest, DatasetError> {
    if config.stride_steps == 0 {
        return Err(DatasetError::Config(
            "stride_steps must be at least 1".into(),
        ));
    }
    config
        .tensorizer
        .validate()
        .map_err(|e| DatasetError::Config(e.to_string()))?;
    config.augment.validate().map_err(DatasetError::Config)?;
    std::fs::create_dir_all(out_dir).map_err(io_err(out_dir))?;
    let files = scenario_files(inputs)?;
    let mut dropped = Dropped::default();

    // pass 1: candidates with their scene type
    struct Candidate {
        scenario: usize,
        cut: Cut,
        scene: usize,
        key: u64,
    }
    let mut augmented = Augmented::default();
    let mut entries = Vec::new();
    let mut candidates: Vec<Candidate> = Vec::new();
    for (si, path) in files.iter().enumerate() {
        let s = Scenario::load(path)?;
        let split = split_of(&s.id, config);
        let labeller = SceneLabeller::new(&s, LabelConfig::default());
        let ego = s.ego();
        let mut t = config.first_step;
        while t < s.num_steps {
            let future_ok = (1..=T_F).all(|k| ego.is_valid(t + k));
            if config.require_full_ego_future && !future_ok {
                if t + T_F >= s.num_steps {
                    // every later step is short too
                    dropped.short_future += (s.num_steps - t).div_ceil(config.stride_steps);
                    break;
                }
                dropped.short_future += 1;
            } else if ego.is_valid(t) {
                candidates.push(Candidate {
                    scenario: si,
                    cut: Cut {
                        demo: None,
                        step: t,
                        visited: None,
                    },
                    scene: labeller.label(t).scene.index(),
                    key: fnv1a(s.id.bytes().chain((t as u64).to_le_bytes())),
                });
            }
            t += config.stride_steps;
        }
        // other vehicles as the ego: up to `agent_demos_per_step` per step, chosen by hash
        if config.augment.agent_demos_per_step > 0 {
            let mut on_map: BTreeMap<usize, bool> = BTreeMap::new();
            let mut chosen: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
            let mut t = config.first_step;
            while t + T_F < s.num_steps {
                let mut pool = augment::demo_candidates(&s, t, &config.augment);
                let key = |a: usize| {
                    fnv1a(
                        s.id.bytes()
                            .chain((t as u64).to_le_bytes())
                            .chain((a as u64 + 1).to_le_bytes()),
                    )
                };
                pool.sort_by_key(|&a| key(a));
                let mut taken = 0;
                for a in pool {
                    if taken >= config.augment.agent_demos_per_step {
                        break;
                    }
                    let ok = *on_map
                        .entry(a)
                        .or_insert_with(|| !augment::as_ego(&s, a).derive_route().is_empty());
                    if ok {
                        chosen.entry(a).or_default().push(t);
                        taken += 1;
                    }
                }
                t += config.stride_steps;
            }
            augmented.agent_demo_off_map += on_map.values().filter(|ok| !**ok).count();
            for (a, steps) in chosen {
                let v = augment::as_ego(&s, a);
                let labeller = SceneLabeller::new(&v, LabelConfig::default());
                for t in steps {
                    candidates.push(Candidate {
                        scenario: si,
                        cut: Cut {
                            demo: Some(a),
                            step: t,
                            visited: None,
                        },
                        scene: labeller.label(t).scene.index(),
                        key: fnv1a(
                            s.id.bytes()
                                .chain((t as u64).to_le_bytes())
                                .chain((a as u64 + 1).to_le_bytes()),
                        ),
                    });
                }
            }
        }
        entries.push(ScenarioEntry {
            path: path.display().to_string(),
            id: s.id.clone(),
            source: s.source.clone(),
            split,
            samples: 0,
            per_scene: BTreeMap::new(),
        });
    }

    // closed-loop states (DAgger): each joins its scenario, matched by file path or id
    let mut visited: Vec<VisitedState> = Vec::new();
    for f in &config.visited {
        visited.extend(read_visited(f)?);
    }
    if !visited.is_empty() {
        let by_id: BTreeMap<&str, usize> = entries
            .iter()
            .enumerate()
            .map(|(i, e)| (e.id.as_str(), i))
            .collect();
        for (vi, v) in visited.iter().enumerate() {
            let Some(&si) = by_id.get(v.scenario_id.as_str()) else {
                return Err(DatasetError::Config(format!(
                    "visited state of scenario {} ({}) step {}: that scenario is not among the inputs",
                    v.scenario_id, v.scenario, v.step
                )));
            };
            let s = Scenario::load(&files[si])?;
            let scene = SceneLabeller::new(&s, LabelConfig::default())
                .label(v.step)
                .scene
                .index();
            candidates.push(Candidate {
                scenario: si,
                cut: Cut {
                    demo: None,
                    step: v.step,
                    visited: Some(vi),
                },
                scene,
                key: fnv1a(
                    s.id.bytes()
                        .chain(b"visited".iter().copied())
                        .chain((vi as u64).to_le_bytes()),
                ),
            });
        }
    }

    // caps per (split, scene), keeping the candidates with the smallest hash keys
    let mut keep = vec![false; candidates.len()];
    let mut groups: BTreeMap<(Split, usize), Vec<usize>> = BTreeMap::new();
    for (i, c) in candidates.iter().enumerate() {
        groups
            .entry((entries[c.scenario].split, c.scene))
            .or_default()
            .push(i);
    }
    for ((split, _), mut idx) in groups {
        let cap = match split {
            Split::Train => config.max_per_scene_train,
            _ => config.max_per_scene_eval,
        }
        .unwrap_or(usize::MAX);
        idx.sort_by_key(|&i| (candidates[i].key, candidates[i].scenario, candidates[i].cut));
        for (n, &i) in idx.iter().enumerate() {
            if n < cap {
                keep[i] = true;
            } else {
                dropped.capped += 1;
            }
        }
    }
    let mut per_scenario: Vec<Vec<Cut>> = vec![Vec::new(); files.len()];
    for (i, c) in candidates.iter().enumerate() {
        if keep[i] {
            per_scenario[c.scenario].push(c.cut);
        }
    }
    for cuts in &mut per_scenario {
        cuts.sort();
    }

    // pass 2: build and write
    let mut writers: BTreeMap<Split, ShardWriter> = Split::ALL
        .into_iter()
        .map(|s| (s, ShardWriter::new(out_dir, s)))
        .collect();
    let mut splits: BTreeMap<Split, SplitEntry> = Split::ALL
        .into_iter()
        .map(|s| (s, SplitEntry::default()))
        .collect();
    // scenarios are built in parallel a few at a time and written in input order, so the
    // shards do not depend on the thread count
    let chunk = rayon::current_num_threads().max(1) * 2;
    let order: Vec<usize> = (0..files.len()).collect();
    for group in order.chunks(chunk) {
        let built: Vec<ScenarioResult> = group
            .par_iter()
            .map(|&si| build_scenario(&files[si], &per_scenario[si], config, &visited))
            .collect();
        for (&si, result) in group.iter().zip(built) {
            let (samples, errors, aug) = result?;
            dropped.frame_errors += errors;
            augmented.perturbed += aug.perturbed;
            augmented.perturb_too_slow += aug.perturb_too_slow;
            augmented.perturb_collision += aug.perturb_collision;
            augmented.agent_demos += aug.agent_demos;
            augmented.visited += aug.visited;
            augmented.cluttered += aug.cluttered;
            let split = entries[si].split;
            for sample in &samples {
                dropped.interactions_unaligned += sample.interactions_unaligned as usize;
                let scene = SCENE_NAMES[usize::from(sample.scene).min(N_SCENE - 1)].to_owned();
                let writer = writers
                    .get_mut(&split)
                    .ok_or_else(|| DatasetError::Config("missing split writer".into()))?;
                writer.push(sample, si as i32, config.shard_samples)?;
                let e = &mut entries[si];
                e.samples += 1;
                *e.per_scene.entry(scene.clone()).or_default() += 1;
                let sp = splits.entry(split).or_default();
                sp.samples += 1;
                *sp.per_scene.entry(scene).or_default() += 1;
            }
            progress(si + 1, files.len());
        }
    }
    for (split, mut w) in writers {
        w.flush()?;
        let sp = splits.entry(split).or_default();
        sp.shards = w.shards;
        sp.scenarios = entries.iter().filter(|e| e.split == split).count();
    }
    let manifest = Manifest {
        format: "emoe-dataset".into(),
        version: 1,
        contract_hash: contract_hash_hex(),
        contract_version: ipc_types::CONTRACT_VERSION,
        scene_names: SCENE_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        config: config.clone(),
        tensors: sample_tensor_specs()
            .into_iter()
            .map(|(n, d, s)| (n.to_owned(), d.to_string(), s))
            .collect(),
        splits,
        scenarios: entries,
        dropped,
        augmented,
    };
    let path = out_dir.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest)
        .map_err(|e| DatasetError::Config(format!("manifest: {e}")))?;
    std::fs::write(&path, text).map_err(io_err(&path))?;
    Ok(manifest)
}

const _: () = assert!(EGO_CH == 8 && N_SCENE == SCENE_NAMES.len());
