//! The safety stage's bookkeeping, out of its `main.rs` so it is unit-tested: which frames wait
//! for an answer, which candidates answer which frame, and when a frame's turn has come without
//! candidates. The stage binary feeds it from its two iceoryx2 subscribers and publishes what it
//! writes; the logic here knows no transport (a frame is anything that derefs to a
//! [`PerceptionFrame`]: a sample in shared memory there, a box in the tests).
//!
//! The rules:
//! - every frame is answered exactly once, in frame order;
//! - candidates answer their frame, and first every earlier frame still waiting (the chain is
//!   first in, first out: candidates for those will not come any more);
//! - **candidates are checked against their own frame**: candidates that overtook their frame
//!   (they came while the frame still sat in the frame link's queue, untaken) make the book take
//!   the queued frames first. Candidates whose frame the stage does not hold (it failed
//!   validation, or a restarted stage was not handed it) are not published: the frame gets the
//!   flagged fallback, with reason `frame_mismatch` (not held) or `invalid_message`;
//! - candidates that can answer no frame of the run are refused (another contract's header, or an
//!   id beyond every frame the feed can have sent);
//! - a frame past its deadline, or refused by validation, is answered with a fallback.

use std::collections::VecDeque;
use std::fmt::Display;
use std::ops::Deref;

use ipc_types::{
    Header, PerceptionFrame, PlanCandidates, SafeTrajectory, reason, validate_header,
    validate_perception_frame,
};

use crate::Supervisor;

/// Where the book's answers go: the stage publishes and records them; tests keep them.
pub trait Answers {
    /// The transport's error.
    type Error;

    /// Loans an output message, lets `write` fill it (it returns false when the frame was
    /// answered already and nothing is to be sent), stamps it as received at `received_ns`,
    /// records and sends it. Returns whether it was sent.
    fn publish(
        &mut self,
        received_ns: u64,
        candidates: Option<&PlanCandidates>,
        write: &mut dyn FnMut(&mut SafeTrajectory) -> bool,
    ) -> Result<bool, Self::Error>;

    /// Candidates that came after their frame was answered: recorded, not published.
    fn late(&mut self, candidates: &PlanCandidates, received_ns: u64);

    /// A refused input (a frame that failed validation, candidates that answer no frame): to be
    /// counted and logged.
    fn reject(&mut self, frame_id: u64, why: &dyn Display);
}

/// The book's counters, for the stage's exit line.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct BookCounters {
    /// Frames taken from the link.
    pub received: u64,
    /// Answers sent.
    pub published: u64,
    /// Frames answered at their deadline (no candidates in time).
    pub deadline_answers: u64,
    /// Candidates that came after their frame was answered.
    pub late_candidates: u64,
    /// Frames taken early because their candidates overtook them.
    pub frames_taken_for_candidates: u64,
    /// Candidates whose frame the stage did not hold (answered with the fallback).
    pub candidates_without_frame: u64,
}

/// A frame waiting for its answer.
struct Pending<F> {
    header: Header,
    /// The frame; `None` when it failed validation.
    frame: Option<F>,
    /// Why it failed validation (answered with a fallback when its turn comes).
    invalid: Option<String>,
}

/// The frames waiting for an answer, and the rules above.
pub struct FrameBook<F> {
    pending: VecDeque<Pending<F>>,
    max_held: usize,
    queue_capacity: u64,
    answered: u64,
    newest_taken: u64,
    previous: Option<Header>,
    counters: BookCounters,
}

impl<F: Deref<Target = PerceptionFrame>> FrameBook<F> {
    /// A book holding at most `max_held` frames (the subscriber's borrow limit), for a link
    /// whose queue holds `queue_capacity` frames (buffer plus history), going on after frame
    /// `answered` (0 at a first start; a restarted stage's last recorded answer).
    pub fn new(max_held: usize, queue_capacity: u64, answered: u64) -> Self {
        Self {
            pending: VecDeque::with_capacity(max_held),
            max_held: max_held.max(1),
            queue_capacity,
            answered,
            newest_taken: answered,
            previous: None,
            counters: BookCounters::default(),
        }
    }

    /// The last frame id answered.
    pub fn answered(&self) -> u64 {
        self.answered
    }

    /// The counters so far.
    pub fn counters(&self) -> BookCounters {
        self.counters
    }

    /// The earliest deadline of a frame still waiting (for the WaitSet to wake at).
    pub fn next_deadline_ns(&self) -> Option<u64> {
        self.pending.front().map(|p| p.header.deadline_ns)
    }

    /// Whether a frame slot is free.
    pub fn has_room(&self) -> bool {
        self.pending.len() < self.max_held
    }

    /// Takes frames from `source` while a slot is free. Returns true when the source ran dry
    /// (false: every slot is held and frames may be left in the link).
    pub fn take_frames<E>(
        &mut self,
        source: &mut dyn FnMut() -> Result<Option<F>, E>,
        answers: &mut dyn Answers<Error = E>,
    ) -> Result<bool, E> {
        while self.has_room() {
            let Some(frame) = source()? else {
                return Ok(true);
            };
            self.keep(frame, answers);
        }
        Ok(false)
    }

    /// Books one frame taken from the link.
    fn keep<E>(&mut self, frame: F, answers: &mut dyn Answers<Error = E>) {
        self.counters.received += 1;
        let header = frame.header;
        self.newest_taken = self.newest_taken.max(header.frame_id);
        if header.frame_id <= self.answered {
            return; // answered already (a restarted stage is handed frames it answered)
        }
        match validate_perception_frame(&frame, self.previous.as_ref()) {
            Ok(()) => {
                self.previous = Some(header);
                self.pending.push_back(Pending {
                    header,
                    frame: Some(frame),
                    invalid: None,
                });
            }
            Err(e) => {
                answers.reject(header.frame_id, &e);
                self.pending.push_back(Pending {
                    header,
                    frame: None,
                    invalid: Some(e.to_string()),
                });
            }
        }
    }

    /// Answers `candidates` (received at `received_ns`), and first every earlier frame still
    /// waiting. Takes frames from `source` first when the candidates overtook theirs.
    pub fn on_candidates<E>(
        &mut self,
        candidates: &PlanCandidates,
        received_ns: u64,
        source: &mut dyn FnMut() -> Result<Option<F>, E>,
        supervisor: &mut Supervisor,
        answers: &mut dyn Answers<Error = E>,
    ) -> Result<(), E> {
        let id = candidates.header.frame_id;
        if let Err(e) = validate_header(&candidates.header, None) {
            answers.reject(id, &e);
            return Ok(());
        }
        if id > self.newest_taken + self.queue_capacity {
            let (newest, capacity) = (self.newest_taken, self.queue_capacity);
            answers.reject(
                id,
                &format_args!(
                    "candidates for frame {id}, beyond the newest frame taken ({newest}) and \
                     the {capacity} the queue holds"
                ),
            );
            return Ok(());
        }
        // Overtaken: the frame was sent before its candidates (the tensorizer saw it), so it is
        // in the link's queue. Take it, answering the earlier frames on the way: their
        // candidates will not come any more, and their slots are needed.
        if id > self.newest_taken {
            self.counters.frames_taken_for_candidates += 1;
            while self.newest_taken < id {
                self.answer_before(id, received_ns, supervisor, answers)?;
                let Some(frame) = source()? else {
                    break; // not in the queue: refused or answered below
                };
                self.keep(frame, answers);
            }
        }
        if id <= self.answered {
            // answered at its deadline already: recorded (not published) so the report still
            // shows where the time went
            self.counters.late_candidates += 1;
            tracing::debug!(frame_id = id, "candidates after the frame was answered");
            answers.late(candidates, received_ns);
            return Ok(());
        }
        self.answer_before(id, received_ns, supervisor, answers)?;
        let held = self
            .pending
            .front()
            .is_some_and(|p| p.header.frame_id == id);
        match held.then(|| self.pending.pop_front()).flatten() {
            Some(p) if p.frame.is_some() => {
                let frame = p.frame.as_deref();
                let sent = answers.publish(received_ns, Some(candidates), &mut |out| {
                    let now = ipc_types::monotonic_ns();
                    !supervisor
                        .on_candidates(candidates, frame, now, out)
                        .already_answered
                })?;
                if sent {
                    self.answered = id;
                    self.counters.published += 1;
                }
            }
            Some(p) => {
                // the frame failed validation: its fallback, not the candidates
                self.answer_without_candidates(&p, received_ns, supervisor, answers)?;
            }
            None => {
                // the stage does not hold the frame these candidates answer (a restarted stage
                // was not handed it): nothing to check them against, so the frame gets the
                // flagged fallback
                self.counters.candidates_without_frame += 1;
                answers.reject(
                    id,
                    &format_args!("candidates for frame {id}, which this stage does not hold"),
                );
                let sent = answers.publish(received_ns, Some(candidates), &mut |out| {
                    let now = ipc_types::monotonic_ns();
                    !supervisor
                        .on_refused_frame(&candidates.header, reason::FRAME_MISMATCH, now, out)
                        .already_answered
                })?;
                if sent {
                    self.answered = id;
                    self.counters.published += 1;
                }
            }
        }
        Ok(())
    }

    /// Answers, without candidates, every frame waiting that is older than `id`.
    fn answer_before<E>(
        &mut self,
        id: u64,
        received_ns: u64,
        supervisor: &mut Supervisor,
        answers: &mut dyn Answers<Error = E>,
    ) -> Result<(), E> {
        while self.pending.front().is_some_and(|p| p.header.frame_id < id) {
            if let Some(p) = self.pending.pop_front() {
                self.answer_without_candidates(&p, received_ns, supervisor, answers)?;
            }
        }
        Ok(())
    }

    /// Answers the frames whose turn has come at `now_ns` without candidates: those refused by
    /// validation, and those past their deadline.
    pub fn answer_due<E>(
        &mut self,
        now_ns: u64,
        supervisor: &mut Supervisor,
        answers: &mut dyn Answers<Error = E>,
    ) -> Result<(), E> {
        while let Some(p) = self.pending.front() {
            if p.invalid.is_none() && now_ns < p.header.deadline_ns {
                break;
            }
            if let Some(p) = self.pending.pop_front() {
                self.answer_without_candidates(&p, now_ns, supervisor, answers)?;
            }
        }
        Ok(())
    }

    /// Answers a frame with no candidates: a fallback, for a frame that failed validation with
    /// reason `invalid_message`, else as a missed deadline.
    fn answer_without_candidates<E>(
        &mut self,
        p: &Pending<F>,
        received_ns: u64,
        supervisor: &mut Supervisor,
        answers: &mut dyn Answers<Error = E>,
    ) -> Result<(), E> {
        let sent = answers.publish(received_ns, None, &mut |out| {
            let now = ipc_types::monotonic_ns();
            if p.invalid.is_some() {
                // not a missed deadline: the frame itself was refused
                !supervisor
                    .on_refused_frame(&p.header, reason::INVALID_MESSAGE, now, out)
                    .already_answered
            } else {
                !supervisor
                    .on_deadline(&p.header, p.frame.as_deref(), now, out)
                    .already_answered
            }
        })?;
        if p.invalid.is_none() {
            self.counters.deadline_answers += 1;
        }
        self.answered = p.header.frame_id;
        if sent {
            self.counters.published += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SafetyConfig;
    use ipc_types::prelude::*;
    use ipc_types::{K_A, MapState, N_SCENE, T_H, plan_status};

    // far beyond the monotonic clock: only `answer_due` with an explicit time passes it
    const DEADLINE_NS: u64 = u64::MAX / 2;

    fn frame(id: u64) -> Box<PerceptionFrame> {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.header.contract_hash = contract_hash();
        f.header.frame_id = id;
        f.header.scenario_time_us = id as i64 * 100_000;
        f.header.deadline_ns = DEADLINE_NS + id;
        f.ego.history_valid[T_H - 1] = 1;
        f.ego.history[T_H - 1] = MapState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            vx: 10.0,
            vy: 0.0,
        };
        f
    }

    fn candidates(id: u64) -> Box<PlanCandidates> {
        let mut c = PlanCandidates::boxed_zeroed();
        c.header = frame(id).header;
        c.candidate_count = K_A as u32;
        for k in 0..K_A {
            c.trajectories[k] = crate::limits::straight(10.0, 0.0);
            c.probabilities[k] = 1.0 / K_A as f32;
        }
        c.scene_probabilities = [1.0 / N_SCENE as f32; N_SCENE];
        c
    }

    /// What the stage would have sent.
    #[derive(Default)]
    struct Kept {
        sent: Vec<(u64, u8, u32, bool)>,
        late: Vec<u64>,
        rejected: Vec<(u64, String)>,
    }

    impl Answers for Kept {
        type Error = ();
        fn publish(
            &mut self,
            _received_ns: u64,
            candidates: Option<&PlanCandidates>,
            write: &mut dyn FnMut(&mut SafeTrajectory) -> bool,
        ) -> Result<bool, ()> {
            let mut out = SafeTrajectory::boxed_zeroed();
            if !write(&mut out) {
                return Ok(false);
            }
            assert_eq!(validate_safe_trajectory(&out, None), Ok(()));
            self.sent.push((
                out.header.frame_id,
                out.status,
                out.reasons,
                candidates.is_some(),
            ));
            Ok(true)
        }
        fn late(&mut self, c: &PlanCandidates, _: u64) {
            self.late.push(c.header.frame_id);
        }
        fn reject(&mut self, frame_id: u64, why: &dyn Display) {
            self.rejected.push((frame_id, why.to_string()));
        }
    }

    /// A frame link's queue.
    struct Link(VecDeque<Box<PerceptionFrame>>);

    impl Link {
        fn of(ids: &[u64]) -> Self {
            Self(ids.iter().map(|&i| frame(i)).collect())
        }
        fn source(&mut self) -> impl FnMut() -> Result<Option<Box<PerceptionFrame>>, ()> + '_ {
            || Ok(self.0.pop_front())
        }
    }

    fn supervisor() -> Supervisor {
        Supervisor::new(SafetyConfig::default()).expect("default config")
    }

    #[test]
    fn candidates_that_overtook_their_frame_are_checked_against_it() {
        // the race of issue 13: the frame still in the link's queue when its candidates come
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[1, 2]));
        let mut book = FrameBook::new(4, 8, 0);
        book.on_candidates(&candidates(2), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(book.counters().frames_taken_for_candidates, 1);
        assert_eq!(book.answered(), 2);
        // frame 1 answered first, without candidates; frame 2 with its candidates, checked
        assert_eq!(kept.sent.len(), 2);
        assert_eq!(kept.sent[0].0, 1);
        assert!(!kept.sent[0].3);
        assert_eq!(kept.sent[1].0, 2);
        assert_eq!(kept.sent[1].1, plan_status::CANDIDATE, "{:?}", kept.sent);
        assert!(kept.sent[1].3);
        assert!(link.0.is_empty());
        assert!(kept.rejected.is_empty(), "{:?}", kept.rejected);
    }

    #[test]
    fn overtaking_candidates_free_held_slots_to_reach_their_frame() {
        // every slot held: the frames before the candidates' are answered to make room
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[1, 2, 3]));
        let mut book = FrameBook::new(2, 8, 0);
        assert!(
            !book
                .take_frames(&mut link.source(), &mut kept)
                .expect("answered")
        );
        book.on_candidates(&candidates(3), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        let ids: Vec<u64> = kept.sent.iter().map(|a| a.0).collect();
        assert_eq!(ids, [1, 2, 3]);
        assert_eq!(kept.sent[2].1, plan_status::CANDIDATE);
    }

    #[test]
    fn candidates_whose_frame_is_not_held_get_the_flagged_fallback() {
        // a restarted stage that was not handed frame 5: the candidates are not published
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[]));
        let mut book = FrameBook::new(4, 8, 4);
        book.on_candidates(&candidates(5), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(kept.sent.len(), 1);
        let (id, status, reasons, _) = kept.sent[0];
        assert_eq!(id, 5);
        assert_ne!(status, plan_status::CANDIDATE);
        assert_ne!(reasons & reason::FRAME_MISMATCH, 0);
        assert_eq!(book.counters().candidates_without_frame, 1);
        assert_eq!(book.answered(), 5);
    }

    #[test]
    fn candidates_for_an_invalid_frame_get_its_fallback() {
        let (mut s, mut kept) = (supervisor(), Kept::default());
        let mut bad = frame(1);
        bad.ego.history[T_H - 1].x = f64::NAN;
        let mut link = Link(VecDeque::from([bad]));
        let mut book = FrameBook::new(4, 8, 0);
        book.on_candidates(&candidates(1), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(kept.sent.len(), 1);
        assert_ne!(kept.sent[0].1, plan_status::CANDIDATE);
        assert_ne!(kept.sent[0].2 & reason::INVALID_MESSAGE, 0);
        assert_eq!(kept.rejected.len(), 1);
    }

    #[test]
    fn candidates_beyond_every_frame_sent_are_refused_and_later_frames_still_answered() {
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[1]));
        let mut book = FrameBook::new(4, 8, 0);
        book.on_candidates(&candidates(1000), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(kept.rejected.len(), 1, "{:?}", kept.rejected);
        // refused before anything else: frame 1 is still queued, unanswered
        assert_eq!(book.answered(), 0);
        assert!(kept.sent.is_empty());
        assert_eq!(link.0.len(), 1);
        book.on_candidates(&candidates(1), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(book.answered(), 1);
        assert_eq!(kept.sent.last().expect("sent").1, plan_status::CANDIDATE);
    }

    #[test]
    fn late_candidates_are_recorded_not_published() {
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[1]));
        let mut book = FrameBook::new(4, 8, 0);
        book.take_frames(&mut link.source(), &mut kept)
            .expect("answered");
        assert_eq!(book.next_deadline_ns(), Some(DEADLINE_NS + 1));
        book.answer_due(DEADLINE_NS + 1, &mut s, &mut kept)
            .expect("answered");
        assert_eq!(kept.sent.len(), 1);
        assert_ne!(kept.sent[0].2 & reason::DEADLINE_MISSED, 0);
        book.on_candidates(&candidates(1), 0, &mut link.source(), &mut s, &mut kept)
            .expect("answered");
        assert_eq!(kept.sent.len(), 1);
        assert_eq!(kept.late, [1]);
        assert_eq!(book.counters().deadline_answers, 1);
        assert_eq!(book.next_deadline_ns(), None);
    }

    #[test]
    fn frames_not_yet_due_wait_and_a_restarted_book_skips_answered_frames() {
        let (mut s, mut kept, mut link) = (supervisor(), Kept::default(), Link::of(&[3, 4, 5]));
        let mut book = FrameBook::new(4, 8, 4);
        book.take_frames(&mut link.source(), &mut kept)
            .expect("answered");
        book.answer_due(DEADLINE_NS, &mut s, &mut kept)
            .expect("answered");
        assert!(kept.sent.is_empty());
        assert_eq!(book.next_deadline_ns(), Some(DEADLINE_NS + 5));
        assert_eq!(book.counters().received, 3);
    }
}
