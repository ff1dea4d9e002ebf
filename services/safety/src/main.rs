//! The safety stage: PlanCandidates (and the PerceptionFrame they answer) in, exactly one
//! SafeTrajectory per frame out, in frame order. `safety::Supervisor` chooses: a checked
//! candidate, else the last safe plan shifted, else a comfortable stop. The stage holds each
//! PerceptionFrame in shared memory (no copy) until its candidates arrive or its deadline
//! passes; the WaitSet wakes it at the earliest pending deadline, so a silent or slow
//! inference still gets every frame answered on time. A frame that fails validation here
//! (the same check, against the previous frame, as the tensorizer's) is answered with a
//! fallback and reason `invalid_message` when its turn comes. Every answer is appended to the
//! run file (stamps and what was planned) for `launcher report`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use ipc_link::{
    Ipc, LinkError, LoopControl, PlannerConfig, RunFileWriter, RunRecord, StageCounters,
    run_event_loop,
};
use ipc_types::{PerceptionFrame, PlanCandidates, SafeTrajectory, Stage, monotonic_ns};
use safety::{Answers, FrameBook, Supervisor};

#[derive(Parser)]
#[command(about = "Safety stage: PlanCandidates -> SafeTrajectory, every frame answered")]
struct Args {
    /// The pipeline config.
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Where to append one JSON line per answered frame (stamps, plan); none if absent.
    #[arg(long)]
    run_file: Option<PathBuf>,
}

const STAGE: &str = "safety";

fn main() -> anyhow::Result<()> {
    // first: a SIGTERM during start-up must end in a clean stop, not the default action
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let ipc_settings = config.ipc_for(args.prefix.as_deref());
    let mut supervisor = Supervisor::new(safety::safety_config_from_section(&config.safety)?)
        .context("config key safety.post_processor")?;
    let mut run_file = match &args.run_file {
        Some(p) => Some(RunFileWriter::create(p)?),
        None => None,
    };

    let ipc = Ipc::open(&ipc_settings, STAGE)?;
    let frames = ipc.subscriber::<PerceptionFrame>(&config.services.perception_frame)?;
    let candidates = ipc.subscriber::<PlanCandidates>(&config.services.plan_candidates)?;
    let plans = ipc.publisher::<SafeTrajectory>(&config.services.safe_trajectory)?;
    frames.connect()?;
    candidates.connect()?;
    let max_held = ipc_settings.subscriber_max_borrowed;
    // tell the feed this stage is (back) up: it hands over the frames in flight
    plans.announce()?;
    tracing::info!(stage = STAGE, prefix = %ipc_settings.prefix, post_processor = supervisor.post_processor_name(), "ready");

    let mut counters = StageCounters::default();
    // Frames the feed may have sent that this stage has not taken yet: its queue, and the
    // link's history a restarted stage is handed.
    let queue_capacity = (ipc_settings.subscriber_buffer + ipc_settings.frame_history) as u64;
    // The last frame id answered: answers go out in frame order, each exactly once. A stage
    // restarted after a crash goes on after the last answer its run file holds (the frames
    // still in flight then come from the PerceptionFrame link's history).
    let answered: u64 = match &args.run_file {
        Some(p) => ipc_link::last_answered_frame_id(p)?.unwrap_or(0),
        None => 0,
    };
    if answered > 0 {
        tracing::warn!(
            stage = STAGE,
            answered,
            "restarted: going on after frame {answered}"
        );
    }
    let mut book = FrameBook::new(max_held, queue_capacity, answered);

    let exit = {
        let mut out = StageAnswers {
            plans: &plans,
            run_file: run_file.as_mut(),
            counters: &mut counters,
        };
        let book = &mut book;
        let next_deadline_ns = std::cell::Cell::new(None);
        run_event_loop(
            &[&frames, &candidates],
            || next_deadline_ns.get(),
            |_wake| {
                frames.consume_events()?;
                let mut source = || frames.take();
                loop {
                    // 1. new frames: kept (in shared memory) until answered
                    let queue_empty = book.take_frames(&mut source, &mut out)?;
                    // 2. candidates: answer their frame (taken from the queue first when they
                    // overtook it), and first every earlier frame still waiting
                    candidates.drain(|c| {
                        book.on_candidates(
                            c,
                            monotonic_ns(),
                            &mut source,
                            &mut supervisor,
                            &mut out,
                        )
                    })?;
                    // 3. frames whose turn has come without candidates
                    book.answer_due(monotonic_ns(), &mut supervisor, &mut out)?;
                    // frames left in the queue while all slots were held: take them now that
                    // answers freed slots (their wake-up was consumed above)
                    if queue_empty || !book.has_room() {
                        break;
                    }
                }
                next_deadline_ns.set(book.next_deadline_ns());
                Ok(LoopControl::Continue)
            },
        )?
    };
    let c = book.counters();
    counters.received = c.received;
    counters.published = c.published;
    tracing::info!(
        stage = STAGE,
        ?exit,
        deadline_answers = c.deadline_answers,
        late_candidates = c.late_candidates,
        frames_taken_for_candidates = c.frames_taken_for_candidates,
        candidates_without_frame = c.candidates_without_frame,
        "{}",
        counters.summary()
    );
    Ok(())
}

/// The stage's side of the book: answers are loaned from the SafeTrajectory publisher, recorded
/// in the run file, then sent; refusals are counted and logged.
struct StageAnswers<'a> {
    plans: &'a ipc_link::LinkPublisher<SafeTrajectory>,
    run_file: Option<&'a mut RunFileWriter>,
    counters: &'a mut StageCounters,
}

impl StageAnswers<'_> {
    fn record(&mut self, r: &RunRecord) {
        if let Some(w) = self.run_file.as_deref_mut()
            && let Err(e) = w.write(r)
        {
            tracing::error!(stage = STAGE, error = %e, "run file");
        }
    }
}

impl Answers for StageAnswers<'_> {
    type Error = LinkError;

    fn publish(
        &mut self,
        received_ns: u64,
        candidates: Option<&PlanCandidates>,
        write: &mut dyn FnMut(&mut SafeTrajectory) -> bool,
    ) -> Result<bool, LinkError> {
        let mut out = self.plans.loan_for_overwrite()?;
        if !write(&mut out) {
            return Ok(false);
        }
        let stamp = out.header.stamp_mut(Stage::Safety);
        stamp.received_ns = received_ns;
        stamp.published_ns = monotonic_ns();
        // Recorded before it is sent: a stage restarted after a crash goes on after the last
        // answer of the run file, so an answer sent but not recorded would go out twice. (The
        // window left: killed between the two, the frame is recorded but never answered.)
        if self.run_file.is_some() {
            self.record(&RunRecord::of(&out, candidates));
        }
        out.send()?;
        Ok(true)
    }

    fn late(&mut self, candidates: &PlanCandidates, received_ns: u64) {
        self.record(&RunRecord::of_late(candidates, received_ns));
    }

    fn reject(&mut self, frame_id: u64, why: &dyn std::fmt::Display) {
        self.counters.reject(STAGE, frame_id, why);
    }
}
