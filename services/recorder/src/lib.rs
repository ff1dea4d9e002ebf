//! Records a run to MCAP (`launcher run --record FILE.mcap`). The recorder is one more
//! observer of the pipeline's links, with the links' own settings (no safe overflow: it is
//! never overwritten, and a recorder that falls behind slows the chain instead of losing
//! frames). It writes:
//!
//! - every message of the four links (and, in live mode, the EgoStatus and ObjectList inputs)
//!   as the contract's raw little-endian bytes, topic = the service name, schema = the
//!   message's layout from the contract (`contract.json`'s `layouts`), message encoding
//!   `emoe-raw`: tools map it with `emoe_contract.h` or `emoe_ipc.py`;
//! - for each answered frame, on `/scene` a `foxglove.SceneUpdate` (map, boxes, ego, every
//!   candidate coloured by probability, the published plan, status and reasons as text), on
//!   `/tf` the `map` -> `ego` transform and on `/emoe/status` the plan's status, reasons, flags,
//!   routed scene, model and end-to-end latency (JSON);
//! - at the end, the run file (per-frame stamps, restart events) and the stages' log lines
//!   (the launcher tees them into a file while recording) as attachments.
//!
//! `docs/foxglove-layout.json` arranges a 3D panel following the ego, the status table and a
//! plot of the latency. Log time is the frame's scenario (or vehicle) time.

mod scene;

pub use scene::{scene_update, status, transform};

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ipc_link::{
    Ipc, IpcSettings, LinkSubscriber, LoopControl, LoopExit, PlannerConfig, run_event_loop,
};
use ipc_types::{
    EgoStatus, FeatureTensors, ObjectList, PerceptionFrame, PlanCandidates, SafeTrajectory,
    ZeroCopySend, Zeroable, contract_hash_hex, monotonic_ns,
};
use mcap::records::MessageHeader;

/// The JSON topics besides the links.
pub const SCENE_TOPIC: &str = "/scene";
pub const TF_TOPIC: &str = "/tf";
pub const STATUS_TOPIC: &str = "/emoe/status";
/// The message encoding of the raw link topics.
pub const RAW_ENCODING: &str = "emoe-raw";

/// Frames and candidates kept until their plan comes (more than the links hold in flight).
const KEEP: usize = 16;

/// What a recording holds, per topic.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordCounts {
    pub messages: BTreeMap<String, u64>,
    /// Plans whose frame was no longer (or never) held: recorded raw, without a scene.
    pub plans_without_frame: u64,
}

/// The MCAP file being written.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    counts: RecordCounts,
    frames: VecDeque<Box<PerceptionFrame>>,
    candidates: VecDeque<Box<PlanCandidates>>,
    /// Plans that came before their frame reached the recorder (its frame queue was full while
    /// the chain ran ahead): their scene is written when the frame comes.
    early_plans: VecDeque<Box<SafeTrajectory>>,
}

/// The raw bytes of a message in shared memory.
fn bytes_of<T>(v: &T) -> &[u8] {
    // SAFETY: the contract's messages are repr(C) plain data; a sample in shared memory is
    // fully initialised (a publisher's loan is zeroed or written whole before it is sent)
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The layout of `type_name` (e.g. "SafeTrajectory") from the contract, as JSON.
fn layout_json(type_name: &str) -> Vec<u8> {
    let layout = ipc_types::layouts()
        .into_iter()
        .find(|l| l.name == type_name);
    serde_json::to_vec(&serde_json::json!({
        "contract_hash": contract_hash_hex(),
        "layout": layout,
        "all_layouts": "models/emoe/contract.json (layouts), ipc-types/include/emoe_contract.h",
    }))
    .unwrap_or_default()
}

impl Recorder {
    /// Creates `path` and its channels: the raw links named in `services`, the scene, the
    /// transform and the status.
    pub fn create(path: &Path, links: &[(&str, &str)]) -> anyhow::Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("emoe recorder, contract {}", contract_hash_hex()))
            .create(BufWriter::new(file))
            .context("starting the MCAP file")?;
        let mut channels = BTreeMap::new();
        let meta: BTreeMap<String, String> =
            [("contract_hash".to_string(), contract_hash_hex())].into();
        for (topic, type_name) in links {
            let schema = writer.add_schema(
                &format!("emoe::{type_name}"),
                "emoe-layout-json",
                &layout_json(type_name),
            )?;
            let id = writer.add_channel(schema, topic, RAW_ENCODING, &meta)?;
            channels.insert((*topic).to_string(), id);
        }
        for (topic, name, schema) in [
            (
                SCENE_TOPIC,
                "foxglove.SceneUpdate",
                scene::SCENE_UPDATE_SCHEMA,
            ),
            (
                TF_TOPIC,
                "foxglove.FrameTransform",
                scene::FRAME_TRANSFORM_SCHEMA,
            ),
            (STATUS_TOPIC, "emoe.PlanStatus", scene::STATUS_SCHEMA),
        ] {
            let s = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
            let id = writer.add_channel(s, topic, "json", &BTreeMap::new())?;
            channels.insert(topic.to_string(), id);
        }
        Ok(Self {
            writer,
            channels,
            sequence: 0,
            counts: RecordCounts::default(),
            frames: VecDeque::with_capacity(KEEP),
            candidates: VecDeque::with_capacity(KEEP),
            early_plans: VecDeque::with_capacity(KEEP),
        })
    }

    fn write(&mut self, topic: &str, log_time_ns: u64, data: &[u8]) -> anyhow::Result<()> {
        let channel_id = *self
            .channels
            .get(topic)
            .with_context(|| format!("no channel {topic}"))?;
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: log_time_ns,
                publish_time: monotonic_ns(),
            },
            data,
        )?;
        // the channels are made at `create`: a topic's count exists from its first message on
        match self.counts.messages.get_mut(topic) {
            Some(n) => *n += 1,
            None => {
                self.counts.messages.insert(topic.to_string(), 1);
            }
        }
        Ok(())
    }

    /// A raw message on its link topic, logged at `time_us`.
    pub fn raw<T>(&mut self, topic: &str, time_us: i64, message: &T) -> anyhow::Result<()> {
        self.write(topic, time_us.max(0) as u64 * 1000, bytes_of(message))
    }

    /// Keeps a frame until its plan comes; writes the scene of a plan that came before it.
    pub fn hold_frame(&mut self, frame: &PerceptionFrame) -> anyhow::Result<()> {
        let mut b = if self.frames.len() >= KEEP {
            self.frames
                .pop_front()
                .unwrap_or_else(PerceptionFrame::boxed_zeroed)
        } else {
            PerceptionFrame::boxed_zeroed()
        };
        *b = *frame;
        self.frames.push_back(b);
        let id = frame.header.frame_id;
        if let Some(i) = self
            .early_plans
            .iter()
            .position(|p| p.header.frame_id == id)
            && let Some(plan) = self.early_plans.remove(i)
        {
            self.write_scene(&plan)?;
        }
        Ok(())
    }

    /// Keeps the candidates until their plan comes.
    pub fn hold_candidates(&mut self, c: &PlanCandidates) {
        let mut b = if self.candidates.len() >= KEEP {
            self.candidates
                .pop_front()
                .unwrap_or_else(PlanCandidates::boxed_zeroed)
        } else {
            PlanCandidates::boxed_zeroed()
        };
        *b = *c;
        self.candidates.push_back(b);
    }

    /// The status of a plan, and its scene and transform once its frame is held (now, or when
    /// the frame comes: see [`Recorder::hold_frame`]).
    pub fn on_plan(&mut self, plan: &SafeTrajectory) -> anyhow::Result<()> {
        let id = plan.header.frame_id;
        let time_ns = plan.header.scenario_time_us.max(0) as u64 * 1000;
        let candidates = self
            .candidates
            .iter()
            .find(|c| c.header.frame_id == id)
            .map(|c| &**c);
        let status = serde_json::to_vec(&scene::status(plan, candidates))?;
        self.write(STATUS_TOPIC, time_ns, &status)?;
        if self.frames.iter().any(|f| f.header.frame_id == id) {
            return self.write_scene(plan);
        }
        if self.early_plans.len() >= KEEP {
            // the oldest early plan's frame is not coming
            self.early_plans.pop_front();
            self.counts.plans_without_frame += 1;
        }
        self.early_plans.push_back(Box::new(*plan));
        Ok(())
    }

    /// The scene and transform of `plan`, whose frame is held.
    fn write_scene(&mut self, plan: &SafeTrajectory) -> anyhow::Result<()> {
        let id = plan.header.frame_id;
        let time_ns = plan.header.scenario_time_us.max(0) as u64 * 1000;
        let Some(frame) = self.frames.iter().find(|f| f.header.frame_id == id) else {
            self.counts.plans_without_frame += 1;
            return Ok(());
        };
        let candidates = self
            .candidates
            .iter()
            .find(|c| c.header.frame_id == id)
            .map(|c| &**c);
        let scene = serde_json::to_vec(&scene::scene_update(frame, candidates, plan))?;
        let tf = serde_json::to_vec(&scene::transform(frame))?;
        self.write(SCENE_TOPIC, time_ns, &scene)?;
        self.write(TF_TOPIC, time_ns, &tf)
    }

    /// Attaches files (name, media type, path; a missing one is skipped with a warning) and
    /// writes the summary.
    pub fn finish(mut self, attachments: &[(&str, &str, &Path)]) -> anyhow::Result<RecordCounts> {
        // plans whose frame never reached the recorder: recorded raw and with a status only
        self.counts.plans_without_frame += self.early_plans.len() as u64;
        self.early_plans.clear();
        for (name, media_type, p) in attachments {
            match std::fs::read(p) {
                Ok(data) => self.writer.attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: (*name).to_string(),
                    media_type: (*media_type).to_string(),
                    data: std::borrow::Cow::Owned(data),
                })?,
                Err(e) => tracing::warn!(file = %p.display(), "not attached: {e}"),
            }
        }
        self.writer.finish().context("finishing the MCAP file")?;
        Ok(self.counts)
    }
}

/// How to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub out: PathBuf,
    /// Also record the live feed's inputs.
    pub live: bool,
    /// Attached at the end.
    pub run_file: Option<PathBuf>,
    /// The stages' log lines (the launcher writes them while recording), attached at the end.
    pub stage_log: Option<PathBuf>,
}

fn drain_raw<T: core::fmt::Debug + ZeroCopySend + 'static>(
    sub: &LinkSubscriber<T>,
    rec: &mut Recorder,
    time_us: impl Fn(&T) -> i64,
    mut also: impl FnMut(&mut Recorder, &T) -> anyhow::Result<()>,
    problem: &mut Option<anyhow::Error>,
) -> Result<(), ipc_link::LinkError> {
    let topic = sub.name();
    sub.drain(|m| {
        if problem.is_none()
            && let Err(e) = rec.raw(topic, time_us(m), m).and_then(|()| also(rec, m))
        {
            *problem = Some(e);
        }
        Ok(())
    })?;
    Ok(())
}

/// Subscribes to the pipeline's links on `settings` and records until SIGINT/SIGTERM, then
/// takes what is still waiting, attaches the run file and closes the file.
pub fn run(
    config: &PlannerConfig,
    settings: &IpcSettings,
    options: &RecordOptions,
) -> anyhow::Result<RecordCounts> {
    let names = &config.services;
    let ipc = Ipc::open(settings, "recorder")?;
    let frames = ipc.subscriber::<PerceptionFrame>(&names.perception_frame)?;
    let features = ipc.subscriber::<FeatureTensors>(&names.feature_tensors)?;
    let candidates = ipc.subscriber::<PlanCandidates>(&names.plan_candidates)?;
    let plans = ipc.subscriber::<SafeTrajectory>(&names.safe_trajectory)?;
    let inputs = if options.live {
        Some((
            ipc.subscriber::<EgoStatus>(&names.ego_status)?,
            ipc.subscriber::<ObjectList>(&names.object_list)?,
        ))
    } else {
        None
    };
    let mut links = vec![
        (names.perception_frame.as_str(), "PerceptionFrame"),
        (names.feature_tensors.as_str(), "FeatureTensors"),
        (names.plan_candidates.as_str(), "PlanCandidates"),
        (names.safe_trajectory.as_str(), "SafeTrajectory"),
    ];
    if options.live {
        links.push((names.ego_status.as_str(), "EgoStatus"));
        links.push((names.object_list.as_str(), "ObjectList"));
    }
    let mut rec = Recorder::create(&options.out, &links)?;
    frames.connect()?;
    features.connect()?;
    candidates.connect()?;
    plans.connect()?;
    if let Some((e, o)) = &inputs {
        e.connect()?;
        o.connect()?;
    }
    tracing::info!(out = %options.out.display(), "recording");
    let mut problem: Option<anyhow::Error> = None;
    let pass = |rec: &mut Recorder, problem: &mut Option<anyhow::Error>| {
        if let Some((e, o)) = &inputs {
            drain_raw(e, rec, |m| m.timestamp_us, |_, _| Ok(()), problem)?;
            drain_raw(o, rec, |m| m.timestamp_us, |_, _| Ok(()), problem)?;
        }
        drain_raw(
            &frames,
            rec,
            |m| m.header.scenario_time_us,
            |r, m| r.hold_frame(m),
            problem,
        )?;
        drain_raw(
            &features,
            rec,
            |m| m.header.scenario_time_us,
            |_, _| Ok(()),
            problem,
        )?;
        drain_raw(
            &candidates,
            rec,
            |m| m.header.scenario_time_us,
            |r, m| {
                r.hold_candidates(m);
                Ok(())
            },
            problem,
        )?;
        drain_raw(
            &plans,
            rec,
            |m| m.header.scenario_time_us,
            |r, m| r.on_plan(m),
            problem,
        )
    };
    let mut attached: Vec<&dyn ipc_link::Wakeable> = vec![&frames, &features, &candidates, &plans];
    if let Some((e, o)) = &inputs {
        attached.push(e);
        attached.push(o);
    }
    let exit = run_event_loop(
        &attached,
        || None,
        |_| {
            pass(&mut rec, &mut problem)?;
            Ok(if problem.is_some() {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )?;
    // what came before the signal and is still waiting
    pass(&mut rec, &mut problem)?;
    if let Some(p) = problem {
        return Err(p.context("recording"));
    }
    if exit == LoopExit::Stopped {
        tracing::warn!("recording stopped early");
    }
    let mut attachments: Vec<(&str, &str, &Path)> = Vec::new();
    if let Some(p) = &options.run_file {
        attachments.push(("run.jsonl", "application/x-ndjson", p));
    }
    if let Some(p) = &options.stage_log {
        attachments.push(("stages.log", "text/plain", p));
    }
    let counts = rec.finish(&attachments)?;
    tracing::info!(?counts, out = %options.out.display(), "recording closed");
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u64) -> Box<PerceptionFrame> {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.header.frame_id = id;
        f.header.scenario_time_us = id as i64 * 100_000;
        f
    }

    fn plan(id: u64) -> Box<SafeTrajectory> {
        let mut p = SafeTrajectory::boxed_zeroed();
        p.header.frame_id = id;
        p.header.scenario_time_us = id as i64 * 100_000;
        p
    }

    #[test]
    fn a_plan_that_overtakes_its_frame_still_gets_its_scene() {
        let dir = std::env::temp_dir().join(format!("emoe-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let links = [
            ("emoe/perception_frame", "PerceptionFrame"),
            ("emoe/safe_trajectory", "SafeTrajectory"),
        ];
        let mut rec = Recorder::create(&dir.join("r.mcap"), &links).expect("create");
        // frame 1 in order; plan 2 before its frame (the recorder's frame queue was full); plan 3
        // whose frame never comes
        rec.hold_frame(&frame(1)).expect("frame 1");
        rec.on_plan(&plan(1)).expect("plan 1");
        rec.on_plan(&plan(2)).expect("plan 2");
        rec.hold_frame(&frame(2)).expect("frame 2");
        rec.on_plan(&plan(3)).expect("plan 3");
        let counts = rec.finish(&[]).expect("finish");
        assert_eq!(counts.messages.get(SCENE_TOPIC), Some(&2));
        assert_eq!(counts.messages.get(TF_TOPIC), Some(&2));
        assert_eq!(counts.messages.get(STATUS_TOPIC), Some(&3));
        assert_eq!(counts.plans_without_frame, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
