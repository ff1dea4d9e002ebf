//! The safety stage: PlanCandidates (and the PerceptionFrame they answer) in, exactly one
//! SafeTrajectory per frame out, in frame order. `safety::Supervisor` chooses: a checked
//! candidate, else the last safe plan shifted, else a comfortable stop. The stage holds each
//! PerceptionFrame in shared memory (no copy) until its candidates arrive or its deadline
//! passes; the WaitSet wakes it at the earliest pending deadline, so a silent or slow
//! inference still gets every frame answered on time. A frame that fails validation here
//! (the same check, against the previous frame, as the tensorizer's) is answered with a
//! fallback and reason `invalid_message` when its turn comes. Every answer is appended to the
//! run file (stamps and what was planned) for `launcher report`.

use std::collections::VecDeque;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use ipc_link::{
    Ipc, LoopControl, PlannerConfig, Received, RunFileWriter, RunRecord, StageCounters,
    run_event_loop,
};
use ipc_types::{
    Header, PerceptionFrame, PlanCandidates, SafeTrajectory, Stage, flags, monotonic_ns, reason,
    validate_header, validate_perception_frame,
};
use safety::Supervisor;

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

/// A frame waiting for its answer.
struct Pending {
    header: Header,
    /// The frame itself, in shared memory; `None` when it failed validation here.
    frame: Option<Received<PerceptionFrame>>,
    /// Why it failed validation (answered with a fallback when its turn comes).
    invalid: Option<String>,
}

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
    // shared by the answer path and the late-candidates path
    let run_file = std::cell::RefCell::new(match &args.run_file {
        Some(p) => Some(RunFileWriter::create(p)?),
        None => None,
    });
    let record = |r: &RunRecord| {
        if let Some(w) = run_file.borrow_mut().as_mut()
            && let Err(e) = w.write(r)
        {
            tracing::error!(stage = STAGE, error = %e, "run file");
        }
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
    let mut deadline_answers: u64 = 0;
    let mut late_candidates: u64 = 0;
    let mut previous: Option<Header> = None;
    let mut pending: VecDeque<Pending> = VecDeque::new();
    // Frames the feed may have sent that this stage has not taken yet: its queue, and the
    // link's history a restarted stage is handed.
    let queue_capacity = (ipc_settings.subscriber_buffer + ipc_settings.frame_history) as u64;
    // The last frame id answered: answers go out in frame order, each exactly once. A stage
    // restarted after a crash goes on after the last answer its run file holds (the frames
    // still in flight then come from the PerceptionFrame link's history).
    let mut answered: u64 = match &args.run_file {
        Some(p) => ipc_link::last_answered_frame_id(p)?.unwrap_or(0),
        None => 0,
    };
    // the newest frame id taken from the link (a restarted stage starts from its last answer)
    let mut newest_taken = answered;
    if answered > 0 {
        tracing::warn!(
            stage = STAGE,
            answered,
            "restarted: going on after frame {answered}"
        );
    }

    // Publishes the answer written by `write` for `header`'s frame and records it.
    let mut publish = |received_ns: u64,
                       candidates: Option<&PlanCandidates>,
                       write: &mut dyn FnMut(&mut SafeTrajectory) -> bool|
     -> Result<bool, ipc_link::LinkError> {
        let mut out = plans.loan_for_overwrite()?;
        if !write(&mut out) {
            return Ok(false);
        }
        let stamp = out.header.stamp_mut(Stage::Safety);
        stamp.received_ns = received_ns;
        stamp.published_ns = monotonic_ns();
        // Recorded before it is sent: a stage restarted after a crash goes on after the last
        // answer of the run file, so an answer sent but not recorded would go out twice. (The
        // window left: killed between the two, the frame is recorded but never answered.)
        if run_file.borrow().is_some() {
            record(&RunRecord::of(&out, candidates));
        }
        out.send()?;
        Ok(true)
    };

    // The earliest deadline of a frame still waiting, for the WaitSet to wake at.
    let next_deadline_ns = std::cell::Cell::new(None);
    let exit = run_event_loop(
        &[&frames, &candidates],
        || next_deadline_ns.get(),
        |wake| {
            let now = monotonic_ns();
            frames.consume_events()?;
            loop {
                // 1. new frames: keep them (in shared memory) until answered
                let mut queue_empty = false;
                while pending.len() < max_held {
                    let Some(frame) = frames.take()? else {
                        queue_empty = true;
                        break;
                    };
                    counters.received += 1;
                    let header = frame.header;
                    newest_taken = newest_taken.max(header.frame_id);
                    if header.frame_id <= answered {
                        continue; // answered already (its candidates came first)
                    }
                    match validate_perception_frame(&frame, previous.as_ref()) {
                        Ok(()) => {
                            previous = Some(header);
                            pending.push_back(Pending {
                                header,
                                frame: Some(frame),
                                invalid: None,
                            });
                        }
                        Err(e) => {
                            counters.reject(STAGE, header.frame_id, &e);
                            pending.push_back(Pending {
                                header,
                                frame: None,
                                invalid: Some(e.to_string()),
                            });
                        }
                    }
                }
                // 2. candidates: answer their frame, and first every earlier frame still waiting
                // (the chain is first in, first out: their candidates will not come any more)
                candidates.drain(|c| {
                    let received_ns = monotonic_ns();
                    let id = c.header.frame_id;
                    // Candidates that can answer no frame of this run are refused, not
                    // published: a header of another contract, or an id beyond every frame the
                    // feed can have sent by now (the newest frame taken plus those the queue
                    // holds). Their frame, where it exists, is answered at its deadline. (Found
                    // by fuzzing the stage's logic: such candidates went out under their own
                    // header, and an id far ahead made every later frame look answered.)
                    if let Err(e) = validate_header(&c.header, None) {
                        counters.reject(STAGE, id, &e);
                        return Ok(());
                    }
                    if id > newest_taken + queue_capacity {
                        counters.reject(
                            STAGE,
                            id,
                            &format_args!(
                                "candidates for frame {id}, beyond the newest frame taken \
                                 ({newest_taken}) and the {queue_capacity} the queue holds"
                            ),
                        );
                        return Ok(());
                    }
                    if id <= answered {
                        // answered at its deadline already: recorded (not published) so the
                        // report still shows where the time went
                        late_candidates += 1;
                        tracing::debug!(
                            stage = STAGE,
                            frame_id = id,
                            "candidates after the frame was answered"
                        );
                        record(&RunRecord::of_late(c, received_ns));
                        return Ok(());
                    }
                    while pending.front().is_some_and(|p| p.header.frame_id < id) {
                        if let Some(p) = pending.pop_front() {
                            answer_without_candidates(
                                &mut supervisor,
                                &p,
                                received_ns,
                                &mut publish,
                            )?;
                            answered = p.header.frame_id;
                            counters.published += 1;
                        }
                    }
                    let held = pending
                        .front()
                        .filter(|p| p.header.frame_id == id)
                        .is_some();
                    let p = if held { pending.pop_front() } else { None };
                    let frame = p.as_ref().and_then(|p| p.frame.as_deref());
                    let sent = publish(received_ns, Some(c), &mut |out| {
                        let outcome = supervisor.on_candidates(c, frame, monotonic_ns(), out);
                        !outcome.already_answered
                    })?;
                    if sent {
                        answered = id;
                        counters.published += 1;
                    }
                    Ok(())
                })?;
                // 3. frames whose turn has come without candidates: invalid ones, and those past
                // their deadline
                while let Some(p) = pending.front() {
                    let due = p.invalid.is_some() || monotonic_ns() >= p.header.deadline_ns;
                    if !due {
                        break;
                    }
                    if let Some(p) = pending.pop_front() {
                        if p.invalid.is_none() {
                            deadline_answers += 1;
                        }
                        answer_without_candidates(&mut supervisor, &p, now, &mut publish)?;
                        answered = p.header.frame_id;
                        counters.published += 1;
                    }
                }
                // frames left in the queue while all slots were held: take them now that
                // answers freed slots (their wake-up was consumed above)
                if queue_empty || pending.len() >= max_held {
                    break;
                }
            }
            let _ = wake;
            next_deadline_ns.set(pending.front().map(|p| p.header.deadline_ns));
            Ok(LoopControl::Continue)
        },
    )?;
    tracing::info!(
        stage = STAGE,
        ?exit,
        deadline_answers,
        late_candidates,
        "{}",
        counters.summary()
    );
    Ok(())
}

/// Answers a frame with no candidates: a fallback, for a frame that failed validation with
/// reason `invalid_message`, else as a missed deadline.
fn answer_without_candidates(
    supervisor: &mut Supervisor,
    p: &Pending,
    received_ns: u64,
    publish: &mut impl FnMut(
        u64,
        Option<&PlanCandidates>,
        &mut dyn FnMut(&mut SafeTrajectory) -> bool,
    ) -> Result<bool, ipc_link::LinkError>,
) -> Result<(), ipc_link::LinkError> {
    publish(received_ns, None, &mut |out| {
        let outcome = supervisor.on_deadline(&p.header, p.frame.as_deref(), monotonic_ns(), out);
        if p.invalid.is_some() {
            // Not a missed deadline: the frame itself was refused (the Supervisor has no
            // entry point for that yet, so its deadline answer is relabelled).
            out.reasons = (out.reasons & !reason::DEADLINE_MISSED) | reason::INVALID_MESSAGE;
            out.header.flags &= !flags::DEADLINE_MISSED;
        }
        !outcome.already_answered
    })?;
    Ok(())
}
