//! The supervisor: checks what arrives, lets the post-processor choose, and falls back so that
//! every frame is answered (like Autoware's planning validator: publish a checked plan, else the
//! last valid one, else stop).

use crate::basic::ego_speed_mps;
use crate::error::SafetyError;
use crate::limits::KinematicLimits;
use crate::stop::{StartState, StopProfile, comfortable_stop};
use crate::{PostProcessor, post_processor_by_name};
use ipc_types::prelude::*;

/// Configuration of the safety stage's library.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// Which [`PostProcessor`] chooses among candidates (default "basic").
    pub post_processor: String,
    pub limits: KinematicLimits,
    /// Collision, drivable-area and emergency-brake thresholds of the "basic" post-processor.
    pub checks: crate::CheckConfig,
    pub stop: StopProfile,
    /// Tuning of the "scoring" post-processor (unused by "basic").
    pub scoring: crate::ScoringConfig,
    /// The last safe plan is reused (shifted in time) while at least this much of it is left
    /// (default 3 s: more than the controller looks ahead); after that: stop.
    pub min_horizon_s: f64,
    /// The last safe plan is reused only while the ego is within this distance of where the
    /// plan says it is now (default 2 m, like Autoware's trajectory deviation check); farther
    /// off: stop.
    pub max_plan_deviation_m: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            post_processor: "basic".into(),
            limits: KinematicLimits::default(),
            checks: crate::CheckConfig::default(),
            stop: StopProfile::default(),
            scoring: crate::ScoringConfig::default(),
            min_horizon_s: 3.0,
            max_plan_deviation_m: 2.0,
        }
    }
}

/// What the supervisor published into `out`, for logs and counters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// [`plan_status`]
    pub status: u8,
    /// [`reason`] bits.
    pub reasons: u32,
    pub candidate_index: i32,
    /// True when this frame id was already answered (by [`Supervisor::on_deadline`], say): the
    /// caller should not publish a second answer for it. `out` is written anyway.
    pub already_answered: bool,
}

/// The last plan that came from a checked candidate, in the map frame.
#[derive(Clone, Copy)]
struct SafePlan {
    scenario_time_us: i64,
    points: [[f64; TRAJ_CH]; T_F],
    model_version: [u8; MODEL_VERSION_LEN],
}

/// Answers every frame: [`Supervisor::on_candidates`] when candidates arrive,
/// [`Supervisor::on_deadline`] when a frame's deadline passes without them.
pub struct Supervisor {
    config: SafetyConfig,
    post: Box<dyn PostProcessor>,
    last_safe: Option<SafePlan>,
    // What was published last (any status), as the best guess of the ego's motion when neither
    // a frame nor a safe plan says more.
    last_published: Option<SafePlan>,
    answered_frame_id: Option<u64>,
}

impl core::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Supervisor")
            .field("post_processor", &self.post.name())
            .field("answered_frame_id", &self.answered_frame_id)
            .finish_non_exhaustive()
    }
}

fn ego_start(frame: &PerceptionFrame) -> StartState {
    let s = &frame.ego.history[T_H - 1];
    StartState {
        x: s.x,
        y: s.y,
        heading: s.heading,
        v_mps: ego_speed_mps(frame),
        a_mps2: frame.ego.ax_mps2,
    }
}

fn steps_between(from_us: i64, to_us: i64) -> Option<usize> {
    let dt_us = (DT_S * 1e6) as i64;
    let d = to_us.checked_sub(from_us)?;
    if d < 0 {
        return None;
    }
    // round to the nearest step: feeds stamp times with microsecond jitter
    usize::try_from((d + dt_us / 2) / dt_us).ok()
}

impl Supervisor {
    /// A supervisor with the post-processor named in `config`.
    pub fn new(config: SafetyConfig) -> Result<Supervisor, SafetyError> {
        let post = post_processor_by_name(&config.post_processor, &config)?;
        Self::with_post_processor(config, post)
    }

    /// A supervisor around a post-processor built elsewhere.
    pub fn with_post_processor(
        config: SafetyConfig,
        post: Box<dyn PostProcessor>,
    ) -> Result<Supervisor, SafetyError> {
        Self::check_config(&config)?;
        Ok(Supervisor {
            config,
            post,
            last_safe: None,
            last_published: None,
            answered_frame_id: None,
        })
    }

    /// Checks every value of `config` lies in its range (the stop profile, the kinematic limits,
    /// the checks, the scoring tuning, the supervisor's own horizons).
    pub fn check_config(config: &SafetyConfig) -> Result<(), SafetyError> {
        config.stop.validate().map_err(SafetyError::InvalidConfig)?;
        config
            .limits
            .validate()
            .map_err(SafetyError::InvalidConfig)?;
        config
            .scoring
            .validate()
            .map_err(SafetyError::InvalidConfig)?;
        config
            .checks
            .validate()
            .map_err(SafetyError::InvalidConfig)?;
        if !(config.min_horizon_s > 0.0 && config.min_horizon_s <= T_F as f64 * DT_S) {
            return Err(SafetyError::InvalidConfig(
                "min_horizon_s must be in (0, 8] s",
            ));
        }
        if !(config.max_plan_deviation_m >= 0.0 && config.max_plan_deviation_m <= 50.0) {
            return Err(SafetyError::InvalidConfig(
                "max_plan_deviation_m must be in [0, 50] m",
            ));
        }
        Ok(())
    }

    /// The post-processor's name.
    pub fn post_processor_name(&self) -> &'static str {
        self.post.name()
    }

    /// Answers a frame's candidates. Refused (with the reason, then a fallback) when the message
    /// is invalid (NaN, counts, probabilities), empty, for another frame than `frame`, older than
    /// a frame already answered, or past its deadline at `now_ns` (`CLOCK_MONOTONIC`; 0 skips
    /// the deadline check). `frame` is the perception frame of the same id when the stage has
    /// it; a frame that fails validation is ignored (reason `INVALID_MESSAGE`). Writes `out`
    /// completely except the safety stage's stamps.
    pub fn on_candidates(
        &mut self,
        candidates: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        now_ns: u64,
        out: &mut SafeTrajectory,
    ) -> Outcome {
        let header = candidates.header;
        let mut reasons = reason::NONE;
        let frame = match frame {
            Some(f) if validate_perception_frame(f, None).is_err() => {
                reasons |= reason::INVALID_MESSAGE;
                None
            }
            Some(f) if f.header.frame_id != header.frame_id => {
                reasons |= reason::FRAME_MISMATCH;
                None
            }
            other => other,
        };
        let already_answered = self
            .answered_frame_id
            .is_some_and(|id| header.frame_id <= id);
        if already_answered {
            reasons |= reason::STALE_INPUT;
        }
        if now_ns != 0 && header.deadline_ns != 0 && now_ns > header.deadline_ns {
            reasons |= reason::STALE_INPUT | reason::DEADLINE_MISSED;
        }
        match validate_plan_candidates(candidates, None) {
            Ok(()) => {}
            Err(ValidationError::NonFinite { .. } | ValidationError::BeyondF32 { .. }) => {
                reasons |= reason::NON_FINITE
            }
            Err(_) => reasons |= reason::INVALID_MESSAGE,
        }
        if candidates.candidate_count == 0 {
            reasons |= reason::NO_CANDIDATES;
        }
        if header.flags & flags::INFERENCE_SKIPPED != 0 {
            reasons |= reason::INFERENCE_SKIPPED;
        }
        // the live feed built the frame without fresh inputs (it held the last ones): no plan
        // from it, the flagged fallback instead
        if header.flags & flags::STALE_INPUT != 0 {
            reasons |= reason::STALE_INPUT;
        }
        if !already_answered {
            self.answered_frame_id = Some(header.frame_id);
        }
        let refused = reason::INVALID_MESSAGE
            | reason::NON_FINITE
            | reason::FRAME_MISMATCH
            | reason::STALE_INPUT
            | reason::NO_CANDIDATES;
        if reasons & refused == 0 {
            match self.post.process(candidates, frame, out) {
                Ok(choice) => {
                    out.header = header;
                    out.status = choice.status;
                    out._pad = [0; 3];
                    out.candidate_index = choice.candidate_index;
                    out.probability = choice.probability;
                    out.reasons = reasons | choice.reasons;
                    if choice.status != plan_status::CANDIDATE {
                        out.header.flags |= flags::FALLBACK;
                    }
                    // Kept inline (2.6 KB each), not boxed: no allocation per frame.
                    let plan = SafePlan {
                        scenario_time_us: header.scenario_time_us,
                        points: out.points,
                        model_version: header.model_version,
                    };
                    if choice.status == plan_status::CANDIDATE {
                        self.last_safe = Some(plan);
                    }
                    self.last_published = Some(plan);
                    return self.outcome(out, already_answered);
                }
                Err(none) => reasons |= none.reasons,
            }
        }
        tracing::debug!(
            frame_id = header.frame_id,
            reasons,
            "candidates refused, falling back"
        );
        self.fallback(&header, frame, reasons, out);
        self.outcome(out, already_answered)
    }

    /// Answers a frame whose deadline passed without candidates: the last safe plan shifted to
    /// the frame's time while enough of it is left, else a comfortable stop (from the frame's
    /// ego state when `frame` is given). Reason `DEADLINE_MISSED`, header flag
    /// `DEADLINE_MISSED`. `now_ns` is recorded for symmetry with [`Supervisor::on_candidates`]
    /// and not otherwise used: the caller decided the deadline passed.
    pub fn on_deadline(
        &mut self,
        frame_header: &Header,
        frame: Option<&PerceptionFrame>,
        now_ns: u64,
        out: &mut SafeTrajectory,
    ) -> Outcome {
        let _ = now_ns;
        let mut reasons = reason::DEADLINE_MISSED;
        let frame = match frame {
            Some(f) if validate_perception_frame(f, None).is_err() => {
                reasons |= reason::INVALID_MESSAGE;
                None
            }
            Some(f) if f.header.frame_id != frame_header.frame_id => {
                reasons |= reason::FRAME_MISMATCH;
                None
            }
            other => other,
        };
        let already_answered = self
            .answered_frame_id
            .is_some_and(|id| frame_header.frame_id <= id);
        if !already_answered {
            self.answered_frame_id = Some(frame_header.frame_id);
        }
        self.fallback(frame_header, frame, reasons, out);
        out.header.flags |= flags::DEADLINE_MISSED;
        self.outcome(out, already_answered)
    }

    /// Answers a frame that was refused before any candidates could exist (it failed validation
    /// upstream, say): a fallback as in [`Supervisor::on_deadline`], with the caller's `reasons`
    /// (e.g. [`reason::INVALID_MESSAGE`]) instead of a missed deadline. The frame's content is
    /// not used: it was refused.
    pub fn on_refused_frame(
        &mut self,
        frame_header: &Header,
        reasons: u32,
        now_ns: u64,
        out: &mut SafeTrajectory,
    ) -> Outcome {
        let _ = now_ns;
        let already_answered = self
            .answered_frame_id
            .is_some_and(|id| frame_header.frame_id <= id);
        if !already_answered {
            self.answered_frame_id = Some(frame_header.frame_id);
        }
        self.fallback(frame_header, None, reasons, out);
        self.outcome(out, already_answered)
    }

    fn outcome(&self, out: &SafeTrajectory, already_answered: bool) -> Outcome {
        Outcome {
            status: out.status,
            reasons: out.reasons,
            candidate_index: out.candidate_index,
            already_answered,
        }
    }

    /// Writes the fallback for the frame of `header` into `out`.
    fn fallback(
        &mut self,
        header: &Header,
        frame: Option<&PerceptionFrame>,
        reasons: u32,
        out: &mut SafeTrajectory,
    ) {
        let now_us = header.scenario_time_us;
        out.header = *header;
        // this stage's message, whatever contract the refused input claimed (found by fuzzing:
        // candidates with a foreign hash were answered under that hash, and the controller
        // would refuse the answer)
        out.header.contract_hash = ipc_types::contract_hash();
        out.header.flags |= flags::FALLBACK;
        out._pad = [0; 3];
        out.candidate_index = -1;
        out.probability = 0.0;
        out.reasons = reasons;
        let min_left = (self.config.min_horizon_s / DT_S).ceil() as usize;

        // The last plan stays valid while enough of it is left and the ego (when a frame says
        // where it is) is still on it: the plan's point for now is within the deviation bound.
        let on_plan = |plan: &SafePlan, k: usize| -> bool {
            let Some(f) = frame else { return true };
            let Some(i) = k.checked_sub(1) else {
                return true;
            };
            let e = &f.ego.history[T_H - 1];
            let q = plan.points[i.min(T_F - 1)];
            (q[0] - e.x).hypot(q[1] - e.y) <= self.config.max_plan_deviation_m
        };
        if let Some(plan) = &self.last_safe
            && let Some(k) = steps_between(plan.scenario_time_us, now_us)
            && k + min_left <= T_F
            && on_plan(plan, k)
        {
            shift_into(plan, k, &self.config.stop, &mut out.points);
            out.status = plan_status::LAST_VALID;
            out.header.model_version = plan.model_version;
        } else {
            // Where to stop from: the frame's ego state, else where the last published plan
            // says we are now, else (nothing ever seen) standing where the header's time is.
            let shifted_start = self.last_published.as_ref().and_then(|p| {
                let k = steps_between(p.scenario_time_us, now_us)?;
                let i = k.checked_sub(1)?.min(T_F - 1);
                let q = p.points[i];
                Some(StartState {
                    x: q[0],
                    y: q[1],
                    heading: q[2],
                    v_mps: if k > T_F { 0.0 } else { q[3] },
                    a_mps2: 0.0,
                })
            });
            let Some(start) = frame.map(ego_start).or(shifted_start) else {
                out.points = [[0.0; TRAJ_CH]; T_F];
                out.status = plan_status::STOP;
                out.reasons |= reason::UPSTREAM_SILENT;
                tracing::warn!("no ego state known: publishing an empty stop");
                return;
            };
            let path = self.last_safe.as_ref().map(|p| &p.points[..]);
            comfortable_stop(&start, path, &self.config.stop, &mut out.points);
            out.status = plan_status::STOP;
        }
        self.last_published = Some(SafePlan {
            scenario_time_us: now_us,
            points: out.points,
            model_version: out.header.model_version,
        });
    }
}

/// `plan` moved `k` steps on: point i is the plan's point i + k; past the plan's end, a
/// comfortable stop continues from its last point.
fn shift_into(plan: &SafePlan, k: usize, stop: &StopProfile, out: &mut [[f64; TRAJ_CH]; T_F]) {
    let kept = T_F - k;
    out[..kept].copy_from_slice(&plan.points[k..]);
    if k == 0 {
        return;
    }
    let last = plan.points[T_F - 1];
    let prev = plan.points[T_F - 2];
    let start = StartState {
        x: last[0],
        y: last[1],
        heading: last[2],
        v_mps: last[3],
        a_mps2: (last[3] - prev[3]) / DT_S,
    };
    let mut tail = [[0.0; TRAJ_CH]; T_F];
    comfortable_stop(&start, None, stop, &mut tail);
    out[kept..].copy_from_slice(&tail[..k]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::limits::straight;
    use crate::{Choice, NoCandidate};

    const T0_US: i64 = 1_000_000;

    fn candidates(frame_id: u64, time_us: i64) -> Box<PlanCandidates> {
        let mut c = PlanCandidates::boxed_zeroed();
        c.header.contract_hash = contract_hash();
        c.header.frame_id = frame_id;
        c.header.scenario_time_us = time_us;
        c.header.set_model_version("model-a");
        c.map_from_ego = [100.0, 50.0, std::f64::consts::FRAC_PI_2];
        c.candidate_count = K_A as u32;
        for k in 0..K_A {
            c.trajectories[k] = straight(10.0, 0.0);
            c.probabilities[k] = 0.5 / (K_A - 1) as f32;
        }
        c.probabilities[5] = 0.5;
        c.scene_probabilities = [1.0 / N_SCENE as f32; N_SCENE];
        c
    }

    fn frame(frame_id: u64, time_us: i64) -> Box<PerceptionFrame> {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.header.contract_hash = contract_hash();
        f.header.frame_id = frame_id;
        f.header.scenario_time_us = time_us;
        f.ego.history_valid[T_H - 1] = 1;
        f.ego.history[T_H - 1] = MapState {
            x: 100.0,
            y: 50.0,
            heading: std::f64::consts::FRAC_PI_2,
            vx: 0.0,
            vy: 10.0,
        };
        f
    }

    fn supervisor() -> Supervisor {
        Supervisor::new(SafetyConfig::default()).expect("default config")
    }

    fn answer(
        s: &mut Supervisor,
        c: &PlanCandidates,
        f: Option<&PerceptionFrame>,
    ) -> (Outcome, Box<SafeTrajectory>) {
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_candidates(c, f, 0, &mut out);
        assert_eq!(validate_safe_trajectory(&out, None), Ok(()), "{o:?}");
        (o, out)
    }

    #[test]
    fn candidates_of_another_contract_get_a_fallback_under_this_builds_contract() {
        // found by fuzzing: the fallback copied the refused candidates' header, foreign hash
        // included, and the controller would have refused the answer
        let mut s = supervisor();
        let mut c = candidates(1, T0_US);
        c.header.contract_hash ^= 0xff;
        let f = frame(1, T0_US);
        let (o, out) = answer(&mut s, &c, Some(&f));
        assert_ne!(o.status, plan_status::CANDIDATE);
        assert_ne!(o.reasons & reason::INVALID_MESSAGE, 0);
        assert_eq!(out.header.contract_hash, contract_hash());
        assert_eq!(out.header.frame_id, 1);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
    }

    #[test]
    fn takes_the_most_probable_valid_candidate_in_the_map_frame() {
        let mut s = supervisor();
        let c = candidates(1, T0_US);
        let f = frame(1, T0_US);
        let (o, out) = answer(&mut s, &c, Some(&f));
        assert_eq!(o.status, plan_status::CANDIDATE);
        assert_eq!((o.candidate_index, o.reasons), (5, reason::NONE));
        assert_eq!(out.probability, 0.5);
        assert_eq!(out.header.frame_id, 1);
        assert_eq!(out.header.model_version_str(), Some("model-a"));
        assert_eq!(out.header.flags & flags::FALLBACK, 0);
        // 1 m ahead of an ego facing +y at (100, 50): (100, 51)
        assert!((out.points[0][0] - 100.0).abs() < 1e-6 && (out.points[0][1] - 51.0).abs() < 1e-6);
        assert!((out.points[0][2] - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn passes_over_an_invalid_best_candidate() {
        let mut s = supervisor();
        let mut c = candidates(1, T0_US);
        c.trajectories[5] = straight(45.0, 0.0); // too fast
        c.probabilities[7] = 0.4;
        let (o, _) = answer(&mut s, &c, None);
        assert_eq!(o.status, plan_status::CANDIDATE);
        assert_eq!(o.candidate_index, 7);
        assert_eq!(o.reasons, reason::KINEMATIC_LIMIT);
    }

    #[test]
    fn no_valid_candidate_reuses_the_last_safe_plan_shifted() {
        let mut s = supervisor();
        let (_, first) = answer(&mut s, &candidates(1, T0_US), None);
        let mut bad = candidates(4, T0_US + 300_000);
        for k in 0..K_A {
            bad.trajectories[k] = straight(45.0, 0.0);
        }
        let (o, out) = answer(&mut s, &bad, None);
        assert_eq!(o.status, plan_status::LAST_VALID);
        assert_eq!(o.candidate_index, -1);
        assert_eq!(o.reasons, reason::KINEMATIC_LIMIT);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
        assert_eq!(out.header.frame_id, 4);
        // 3 steps later: point i is the old point i + 3
        assert_eq!(out.points[0], first.points[3]);
        assert_eq!(out.points[T_F - 4], first.points[T_F - 1]);
        // the tail slows down from the old plan's end
        assert!(out.points[T_F - 1][3] < first.points[T_F - 1][3]);
        assert!(out.points[T_F - 1][1] > first.points[T_F - 1][1]);
    }

    #[test]
    fn a_plan_with_too_little_left_gives_a_stop_along_its_path() {
        let mut s = supervisor();
        answer(&mut s, &candidates(1, T0_US), None);
        // 5.1 s later only 2.9 s of the plan is left (< 3 s): stop
        let mut empty = candidates(52, T0_US + 5_100_000);
        empty.candidate_count = 0;
        let f = frame(52, T0_US + 5_100_000);
        let (o, out) = answer(&mut s, &empty, Some(&f));
        assert_eq!(o.status, plan_status::STOP);
        assert_eq!(o.reasons, reason::NO_CANDIDATES);
        // from the frame's ego (100, 50) at 10 m/s along +y, slowing down to standstill
        assert!((out.points[0][0] - 100.0).abs() < 1e-6);
        assert!(out.points[0][1] > 50.0 && out.points[0][3] < 10.0);
        assert_eq!(out.points[T_F - 1][3], 0.0);
    }

    #[test]
    fn a_plan_the_ego_has_left_is_not_reused() {
        let mut s = supervisor();
        answer(&mut s, &candidates(1, T0_US), None);
        // 0.5 s later the plan says (100, 55); the frame puts the ego 3 m to the side
        let mut f = frame(6, T0_US + 500_000);
        f.ego.history[T_H - 1].x = 97.0;
        f.ego.history[T_H - 1].y = 55.0;
        let mut empty = candidates(6, T0_US + 500_000);
        empty.candidate_count = 0;
        let (o, out) = answer(&mut s, &empty, Some(&f));
        assert_eq!(o.status, plan_status::STOP);
        assert!(
            (out.points[0][0] - 97.0).abs() < 1e-6,
            "stop starts at the ego"
        );
        // on the plan, the same frame reuses it
        let mut f = frame(7, T0_US + 600_000);
        f.ego.history[T_H - 1].y = 56.0;
        let mut empty = candidates(7, T0_US + 600_000);
        empty.candidate_count = 0;
        let (o, _) = answer(&mut s, &empty, Some(&f));
        assert_eq!(o.status, plan_status::LAST_VALID);
    }

    #[test]
    fn nan_candidates_are_refused_whole() {
        let mut s = supervisor();
        let mut c = candidates(1, T0_US);
        c.trajectories[3][10][0] = f32::NAN;
        let f = frame(1, T0_US);
        let (o, out) = answer(&mut s, &c, Some(&f));
        assert_eq!(o.status, plan_status::STOP);
        assert_ne!(o.reasons & reason::NON_FINITE, 0);
        assert!(out.points.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn a_frame_id_mismatch_is_refused() {
        let mut s = supervisor();
        let c = candidates(3, T0_US);
        let f = frame(2, T0_US);
        let (o, _) = answer(&mut s, &c, Some(&f));
        assert_ne!(o.reasons & reason::FRAME_MISMATCH, 0);
        assert_ne!(o.status, plan_status::CANDIDATE);
    }

    #[test]
    fn stale_and_late_candidates_are_refused() {
        let mut s = supervisor();
        answer(&mut s, &candidates(5, T0_US), None);
        // an older frame's answer arriving after frame 5
        let (o, _) = answer(&mut s, &candidates(4, T0_US - 100_000), None);
        assert_ne!(o.reasons & reason::STALE_INPUT, 0);
        assert!(o.already_answered);
        // a newer frame, but past its deadline
        let mut late = candidates(6, T0_US + 100_000);
        late.header.deadline_ns = 1_000;
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_candidates(&late, None, 2_000, &mut out);
        assert_eq!(o.status, plan_status::LAST_VALID);
        assert_eq!(
            o.reasons & (reason::STALE_INPUT | reason::DEADLINE_MISSED),
            reason::STALE_INPUT | reason::DEADLINE_MISSED
        );
        assert!(!o.already_answered);
    }

    #[test]
    fn a_frame_the_live_feed_flagged_stale_gets_the_flagged_fallback() {
        let mut s = supervisor();
        answer(&mut s, &candidates(1, T0_US), Some(&frame(1, T0_US)));
        let mut c = candidates(2, T0_US + 100_000);
        c.header.flags |= flags::STALE_INPUT;
        let mut f = frame(2, T0_US + 100_000);
        f.header.flags |= flags::STALE_INPUT;
        let (o, out) = answer(&mut s, &c, Some(&f));
        assert_ne!(o.status, plan_status::CANDIDATE);
        assert_eq!(o.candidate_index, -1);
        assert_ne!(o.reasons & reason::STALE_INPUT, 0);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
        assert!(!o.already_answered);
    }

    #[test]
    fn an_invalid_message_is_refused() {
        let mut s = supervisor();
        let mut c = candidates(1, T0_US);
        c.candidate_count = K_A as u32 + 1;
        let (o, _) = answer(&mut s, &c, None);
        assert_ne!(o.reasons & reason::INVALID_MESSAGE, 0);
        // and a wrong contract hash too
        let mut c = candidates(2, T0_US);
        c.header.contract_hash ^= 1;
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_candidates(&c, None, 0, &mut out);
        assert_ne!(o.reasons & reason::INVALID_MESSAGE, 0);
    }

    #[test]
    fn the_deadline_supervisor_answers_without_candidates() {
        let mut s = supervisor();
        answer(&mut s, &candidates(1, T0_US), None);
        let f = frame(2, T0_US + 100_000);
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_deadline(&f.header, Some(&f), 5, &mut out);
        assert_eq!(o.status, plan_status::LAST_VALID);
        assert_eq!(o.reasons, reason::DEADLINE_MISSED);
        assert_ne!(out.header.flags & flags::DEADLINE_MISSED, 0);
        assert_eq!(out.header.frame_id, 2);
        assert_eq!(out.header.model_version_str(), Some("model-a"));
        assert_eq!(validate_safe_trajectory(&out, None), Ok(()));
        // the late candidates of frame 2 are then a second answer
        let (o, _) = answer(&mut s, &candidates(2, T0_US + 100_000), None);
        assert!(o.already_answered);
    }

    #[test]
    fn a_deadline_with_nothing_known_is_an_empty_stop_flagged_silent() {
        let mut s = supervisor();
        let mut h = frame(1, T0_US).header;
        h.frame_id = 9;
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_deadline(&h, None, 0, &mut out);
        assert_eq!(o.status, plan_status::STOP);
        assert_eq!(o.reasons, reason::DEADLINE_MISSED | reason::UPSTREAM_SILENT);
        assert_eq!(validate_safe_trajectory(&out, None), Ok(()));
    }

    #[test]
    fn repeated_deadlines_move_on_from_the_last_stop() {
        let mut s = supervisor();
        let f = frame(1, T0_US);
        let mut out = SafeTrajectory::boxed_zeroed();
        s.on_deadline(&f.header, Some(&f), 0, &mut out);
        let first = out.points;
        // next frame's deadline without a frame: continue from where the stop says we are
        let mut h = f.header;
        h.frame_id = 2;
        h.scenario_time_us += 100_000;
        let o = s.on_deadline(&h, None, 0, &mut out);
        assert_eq!(o.status, plan_status::STOP);
        assert!(
            (out.points[0][1] - first[1][1]).abs() < 0.05,
            "{} vs {}",
            out.points[0][1],
            first[1][1]
        );
    }

    #[test]
    fn a_frame_refused_upstream_gets_a_fallback_with_the_given_reason() {
        let mut s = supervisor();
        answer(&mut s, &candidates(1, T0_US), None);
        let h = frame(2, T0_US + 100_000).header;
        let mut out = SafeTrajectory::boxed_zeroed();
        let o = s.on_refused_frame(&h, reason::INVALID_MESSAGE, 0, &mut out);
        assert_eq!(o.status, plan_status::LAST_VALID);
        assert_eq!(o.reasons, reason::INVALID_MESSAGE);
        assert_eq!(out.header.flags & flags::DEADLINE_MISSED, 0);
        assert_ne!(out.header.flags & flags::FALLBACK, 0);
        assert!(!o.already_answered);
        assert_eq!(validate_safe_trajectory(&out, None), Ok(()));
    }

    struct AlwaysRefuse;
    impl PostProcessor for AlwaysRefuse {
        fn name(&self) -> &'static str {
            "refuse"
        }
        fn process(
            &mut self,
            _: &PlanCandidates,
            _: Option<&PerceptionFrame>,
            _: &mut SafeTrajectory,
        ) -> Result<Choice, NoCandidate> {
            Err(NoCandidate {
                reasons: reason::COLLISION_RISK,
            })
        }
    }

    #[test]
    fn another_post_processor_plugs_in() {
        let mut s =
            Supervisor::with_post_processor(SafetyConfig::default(), Box::new(AlwaysRefuse))
                .expect("config");
        assert_eq!(s.post_processor_name(), "refuse");
        let f = frame(1, T0_US);
        let (o, _) = answer(&mut s, &candidates(1, T0_US), Some(&f));
        assert_eq!(
            (o.status, o.reasons),
            (plan_status::STOP, reason::COLLISION_RISK)
        );
    }

    #[test]
    fn unknown_names_and_bad_configs_are_errors() {
        let config = SafetyConfig {
            post_processor: "nope".into(),
            ..Default::default()
        };
        assert_eq!(
            Supervisor::new(config).err(),
            Some(SafetyError::UnknownPostProcessor)
        );
        let config = SafetyConfig {
            min_horizon_s: 9.0,
            ..Default::default()
        };
        assert!(matches!(
            Supervisor::new(config),
            Err(SafetyError::InvalidConfig(_))
        ));
    }
}
